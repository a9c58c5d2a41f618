"""Safety maps: the train's maximum YQ over speed x lateral PGA (Yang & Wu 2002, study 3).

A map is made of runs, one per (record, speed, arrival offset): :class:`MapRun`, the unit
of the cache and of the results.  The model is linear, so the state columns
gravity, lateral motion at 1 gal and vertical motion scaled by the same factor give the
contact forces at every PGA level p of both directions:

    lateral        F(p) = F_gravity + p F_lateral
    bidirectional  F(p) = F_gravity + p (F_lateral + F_vertical)

and a cell's value is the train index (max YQ over every wheelset and time) of F(p) after
the 20 Hz safety filter (linear too, so it is applied to the columns).  Records without a
vertical component give the lateral direction only.

The map can be made for any running-safety criterion of :mod:`vrbi_ros.engine.criteria`
(``MapGrid.criterion``; default ``yq``, the paper's): a cell is then the criterion's peak
over the run, computed exactly from the same superposed forces at each PGA level
(:func:`criterion_rows`, :func:`~vrbi_ros.engine.criteria.peaks_against_levels`), and its
verdict the scenario's limit of it (``ScenarioConfig.criteria``).

Linearity goes further: the train, its speed and the mesh do not depend on the record or
the arrival offset, only the ground motion does.  So the runs of one speed share one
engine run (:class:`MapBatch`): one gravity column and, for each run, its lateral column
and, if it has one, its vertical column (``Simulation(..., members=...)``).  The
structure's factorisation, the interface matrix of the moving contacts and the vehicle
states are computed once per step for all of them; the tests show that this equals
separate runs to round-off.

This module is pure (no Dask, no files): the grid and its validation, the plan of runs
(:func:`plan_map`), their batches (:func:`batch_runs`), the task a worker runs
(:func:`run_map_batch`), the envelope over the
arrival offsets with the governing offset of every cell and the maximum allowable speed
(:func:`assemble_maps`, :func:`allowable_speed`).  Caching is in :mod:`.map_cache`, the
Dask layer in :mod:`.distributed`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .. import safety
from ..config import ConfigError
from ..criteria import CRITERIA, peaks_against_levels
from ..records import registry
from .scenario import ScenarioConfig, scenario_record
from .superposition import column_layout, filter_columns, split_column_layout

DIRECTIONS = ("lateral", "bidirectional")
#: names of the grid's fields in error messages (the CLI passes its option names instead)
FIELD_NAMES = {"records": "records", "speeds_kmh": "speeds_kmh", "pga_gal": "pga_gal",
               "directions": "directions", "arrival_offsets_s": "arrival_offsets_s",
               "approach_factors": "approach_factors", "criterion": "criterion"}


@dataclass(frozen=True)
class MapGrid:
    """What to map: records x speeds [km/h] x lateral PGA [gal] x directions, each run at
    every arrival offset [s] (the map is the envelope over the offsets)."""

    records: tuple[str, ...]
    speeds_kmh: tuple[float, ...]
    pga_gal: tuple[float, ...]
    directions: tuple[str, ...] = DIRECTIONS
    arrival_offsets_s: tuple[float, ...] = (0.0,)
    #: factors [-] on the approaches' (roadbed) ground motion mapped as a third axis; None: none
    approach_factors: tuple[float, ...] | None = None
    #: the running-safety criterion mapped (:data:`vrbi_ros.engine.criteria.CRITERIA`)
    criterion: str = "yq"


def map_grid(records, speeds_kmh, pga_gal, directions=DIRECTIONS, arrival_offsets_s=(0.0,), *,
             approach_factors=None, criterion: str = "yq", names: dict | None = None) -> MapGrid:
    """A validated :class:`MapGrid`.

    Speeds must be > 0 and PGA levels >= 0, each strictly increasing; records known
    (bundled name or an existing file); directions among ``lateral``, ``bidirectional``;
    offsets finite and distinct (they are sorted); the criterion one of ``CRITERIA``.  Raises
    ValueError naming the argument (``names`` maps field names to the labels used in
    messages, e.g. ``--speeds``).
    """
    n = {**FIELD_NAMES, **(names or {})}
    records = tuple(str(r).strip() for r in records)
    if not records or any(not r for r in records):
        raise ValueError(f"{n['records']}: give at least one record (and no empty names), got {list(records)}")
    if len(set(records)) != len(records):
        raise ValueError(f"{n['records']}: a record is listed twice in {list(records)}")
    known = registry()
    for r in records:
        if r not in known and not _is_file(r):
            raise ValueError(f"{n['records']}: unknown record {r!r} (bundled: {', '.join(sorted(known))}; "
                             "or give a file)")
    speeds = _increasing(speeds_kmh, n["speeds_kmh"], "km/h")
    if speeds[0] <= 0:
        raise ValueError(f"{n['speeds_kmh']}: speeds must be > 0 km/h, got {speeds[0]:g}")
    pgas = _increasing(pga_gal, n["pga_gal"], "gal")
    if pgas[0] < 0:
        raise ValueError(f"{n['pga_gal']}: PGA levels must be >= 0 gal, got {pgas[0]:g}")
    directions = tuple(str(d).strip() for d in directions)
    if not directions:
        raise ValueError(f"{n['directions']}: give at least one of {', '.join(DIRECTIONS)}")
    for d in directions:
        if d not in DIRECTIONS:
            raise ValueError(f"{n['directions']}: unknown direction {d!r} (choose from {', '.join(DIRECTIONS)})")
    directions = tuple(d for d in DIRECTIONS if d in directions)
    offsets = [float(o) for o in arrival_offsets_s]
    if not offsets or not all(math.isfinite(o) for o in offsets):
        raise ValueError(f"{n['arrival_offsets_s']}: give one or more finite offsets [s], got {offsets}")
    if len(set(offsets)) != len(offsets):
        raise ValueError(f"{n['arrival_offsets_s']}: an offset is listed twice in {offsets}")
    factors = None
    if approach_factors is not None:
        factors = _increasing(approach_factors, n["approach_factors"], "-")
    criterion = str(criterion).strip()
    if criterion not in CRITERIA:
        raise ValueError(f"{n['criterion']}: unknown criterion {criterion!r} (choose from {', '.join(CRITERIA)})")
    return MapGrid(records, speeds, pgas, directions, tuple(sorted(offsets)), factors, criterion)


def _is_file(name: str) -> bool:
    from pathlib import Path
    return Path(name).is_file()


def _increasing(values, label: str, unit: str) -> tuple[float, ...]:
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        raise ValueError(f"{label}: empty")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{label}: values must be finite [{unit}], got {v.tolist()}")
    if np.any(np.diff(v) <= 0):
        raise ValueError(f"{label}: values must be strictly increasing [{unit}], got {v.tolist()}")
    return tuple(float(x) for x in v)


# ---------------------------------------------------------------------------------- the plan

@dataclass(frozen=True)
class MapRun:
    """One engine run of a map: one (record, speed, arrival offset), every PGA level.

    ``scenario`` carries the record, speed and offset, and ``direction="bidirectional"``
    when the record has a vertical component (both directions are then derived from the
    same columns); ``directions`` are the directions this run gives.
    """

    scenario: ScenarioConfig
    track_a: tuple[float, float]          # [m] track A before / after the bridge (one mesh per map)
    pga_gal: tuple[float, ...]            # [gal]
    directions: tuple[str, ...]
    estimated_steps: int                  # for progress and scheduling (longest first)
    key: str = ""                         # cache key (:func:`.map_cache.run_key`)
    approach_factors: tuple[float, ...] | None = None   # [-] the third axis, if mapped
    criterion: str = "yq"                 # the criterion whose peak the run gives

    @property
    def result_field(self) -> str:
        """The field of the run's result that holds its rows: ``max_yq`` (the paper's YQ) or
        ``peak`` (another criterion), ``..._by_approach_factor`` when that axis is mapped."""
        field_ = "max_yq" if self.criterion == "yq" else "peak"
        return field_ if self.approach_factors is None else f"{field_}_by_approach_factor"

    @property
    def record(self) -> str:
        return self.scenario.record

    @property
    def speed_kmh(self) -> float:
        return self.scenario.speed_kmh

    @property
    def arrival_offset_s(self) -> float:
        return self.scenario.arrival_offset_s

    def sort_key(self) -> tuple:
        return (self.record, self.speed_kmh, self.arrival_offset_s)


@dataclass
class MapPlan:
    """The runs of a map and what it will contain."""

    grid: MapGrid
    base: ScenarioConfig
    track_a: tuple[float, float]
    runs: list[MapRun]                                # sorted by (record, speed, offset)
    has_vertical: dict[str, bool]
    maps: list[tuple[str, str]]                       # (record, direction) pairs mapped
    skipped: list[dict] = field(default_factory=list)  # {"record", "direction", "reason"}


def plan_map(base: ScenarioConfig, grid: MapGrid, *, key=None, names: dict | None = None) -> MapPlan:
    """Check everything and list the runs, before any long work.

    Plans two :class:`Simulation` objects (``build=False``: nothing assembled, no steps): at
    the lowest and the highest speed, for the track-A extents that hold the train over the
    whole sweep (one mesh, so that each worker assembles and factorises the structure once);
    the first holds every (record, offset) as a member, which checks that each record and
    offset fit (errors name the argument).
    ``key(run)`` gives each run its cache key (default: record, speed and offset).
    """
    from .simulate import Simulation

    n = {**FIELD_NAMES, **(names or {})}
    if base.kind != "moving":
        raise ConfigError(f"scenario {base.name!r} is of resting cars; a safety map needs a moving train")
    has_vertical = {}
    for r in grid.records:
        try:
            has_vertical[r] = "vertical" in scenario_record(base.with_overrides(record=r)).components
        except (ValueError, OSError) as exc:
            raise ValueError(f"{n['records']}: record {r!r}: {exc}") from None
    maps, skipped = [], []
    for r in grid.records:
        for d in grid.directions:
            if d == "bidirectional" and not has_vertical[r]:
                skipped.append({"record": r, "direction": d,
                                "reason": f"record {r!r} has no vertical component: lateral + vertical cannot be mapped"})
            else:
                maps.append((r, d))
    if grid.directions == ("bidirectional",) and skipped:
        bad = ", ".join(s["record"] for s in skipped)
        raise ValueError(f"{n['records']}: no vertical component in {bad}: a bidirectional map needs one "
                         f"(map it lateral only, with {n['directions']} lateral)")

    def scenario(record, speed, offset):
        try:
            return base.with_overrides(record=record, speed_kmh=speed, arrival_offset_s=offset,
                                       direction="bidirectional" if has_vertical[record] else "lateral")
        except ConfigError as exc:
            field_ = ("speeds_kmh" if "speed_kmh" in str(exc) else
                      "arrival_offsets_s" if "arrival_offset" in str(exc) else None)
            raise (ValueError(f"{n[field_]}: {exc}") if field_ else exc) from None

    r0, o0 = grid.records[0], grid.arrival_offsets_s[0]
    v_lo, v_hi = grid.speeds_kmh[0], grid.speeds_kmh[-1]
    ends = {}
    for v in (v_lo, v_hi):
        # at the lowest speed, every (record, offset) as a member: each must fit its record
        members = [scenario(r, v, o) for r in grid.records for o in grid.arrival_offsets_s] if v == v_lo else None
        sim = _checked_sim(Simulation, scenario(r0, v, o0), n, members=members, build=False)
        ends[v] = (*sim.track_a_extent_m, sim.n_steps)
    track_a = (max(e[0] for e in ends.values()), max(e[1] for e in ends.values()))
    steps = _steps_model(v_lo, ends[v_lo][2], v_hi, ends[v_hi][2])
    directions = {r: ("lateral", "bidirectional") if has_vertical[r] else ("lateral",) for r in grid.records}
    runs = []
    for r in grid.records:
        for v in grid.speeds_kmh:
            for o in grid.arrival_offsets_s:
                run = MapRun(scenario(r, v, o), track_a, grid.pga_gal, directions[r], steps(v),
                             approach_factors=grid.approach_factors, criterion=grid.criterion)
                default = f"{r}|{v!r}|{o!r}" + ("" if grid.criterion == "yq" else f"|{grid.criterion}")
                runs.append(dataclasses.replace(run, key=key(run) if key else default))
    runs.sort(key=MapRun.sort_key)
    return MapPlan(grid, base, track_a, runs, has_vertical, maps, skipped)


def _checked_sim(Simulation, sc, n, **kw):
    try:
        return Simulation(sc, columns="superposition", **kw)
    except ConfigError as exc:
        msg = str(exc)
        if "outside the processed motion" in msg:
            raise ValueError(f"{n['arrival_offsets_s']}: {msg}") from None
        if "beyond the modelled track" in msg:
            raise ValueError(f"{n['speeds_kmh']}: {msg}") from None
        raise


def _steps_model(v1, n1, v2, n2):
    """Steps of a run against speed, n(v) = a / v + b through two measured runs (a moving
    train's run length is (span + train + lead-in distance) / v + constant)."""
    if v1 == v2 or n1 == n2:
        return lambda v: int(max(n1, n2))
    a = (n1 - n2) / (1.0 / v1 - 1.0 / v2)
    b = n1 - a / v1
    return lambda v: max(1, int(round(a / v + b)))


# ---------------------------------------------------------------------------------- one run

#: most state columns in one engine run: memory for the force histories grows with them
#: (two (steps, columns, cars, 4, 2) arrays: 0.3 GB at 20 km/h, 15 cars and 12 columns)
MAX_BATCH_COLUMNS = 12


@dataclass(frozen=True)
class MapBatch:
    """One engine run of a map: runs of one speed (records x arrival offsets) that share the
    train, the mesh and the time step, each with its own ground-motion columns."""

    runs: tuple[MapRun, ...]

    @property
    def key(self) -> str:
        return hashlib.sha256("|".join(r.key for r in self.runs).encode()).hexdigest()[:32]

    @property
    def speed_kmh(self) -> float:
        return self.runs[0].speed_kmh

    @property
    def estimated_steps(self) -> int:
        return self.runs[0].estimated_steps

    @property
    def columns(self) -> int:
        """State columns of the engine run (:func:`.superposition.column_layout`, or
        :func:`.superposition.split_column_layout` when the approach factor is mapped)."""
        directions = [r.scenario.direction for r in self.runs]
        if self.runs[0].approach_factors is not None:
            return split_column_layout(directions)[0]
        return column_layout(directions)[0]

    def sort_key(self) -> tuple:
        return self.runs[0].sort_key()


def batch_runs(runs, max_columns: int = MAX_BATCH_COLUMNS) -> list[MapBatch]:
    """Group runs into engine runs: those of one speed (and mesh and PGA grid) together, in
    their sorted order, at most ``max_columns`` state columns each.  Deterministic: the same
    runs always give the same batches."""
    if max_columns < 3:
        raise ValueError(f"max_columns must be >= 3 (gravity, lateral, vertical), got {max_columns}")
    groups: dict[tuple, list[MapRun]] = {}
    for r in sorted(runs, key=MapRun.sort_key):
        groups.setdefault((r.speed_kmh, r.track_a, r.pga_gal, r.estimated_steps, r.approach_factors, r.criterion),
                          []).append(r)
    out = []
    for group in groups.values():
        chunk = []
        for r in group:
            if chunk and MapBatch(tuple(chunk + [r])).columns > max_columns:
                out.append(MapBatch(tuple(chunk)))
                chunk = []
            chunk.append(r)
        out.append(MapBatch(tuple(chunk)))
    return sorted(out, key=MapBatch.sort_key)


def run_map_batch(batch: MapBatch, *, cache: dict | None = None, progress=None) -> list[dict]:
    """The worker's task: one engine run for the runs of ``batch`` and, for each run, the
    train's max YQ (or the peak of the runs' criterion) at every PGA level of every direction
    it gives.

    Returns one JSON-ready dict per run (in the batch's order): ``record``, ``speed_kmh``,
    ``arrival_offset_s``, ``pga_gal``, ``criterion``, ``max_yq`` (direction -> list over PGA;
    ``peak`` for a criterion other than ``yq``; :attr:`MapRun.result_field`), ``steps``
    (of the engine run), ``wall_time_s`` and ``cpu_time_s`` (this run's share of the engine
    run: its time divided by the number of runs in it; CPU time of this process, less than
    the wall time when the machine is shared), ``batch`` (runs, columns, wall and CPU time
    of the whole engine run, and its wall time split into ``build_s`` (set-up), ``steps_s``
    (the engine steps) and ``post_s`` (filter and max YQ or peaks), and ``setup_cache``: how the
    set-up got its system and structure inverse, ``memory`` (this worker's ``cache``), ``hit``
    or ``miss`` (the disk cache, :mod:`.setup_cache`) or ``off``), ``key``.  ``cache`` is the
    Simulation cache of this worker (system and structure inverse).
    """
    from .simulate import Simulation

    t0, c0 = _time.perf_counter(), _time.process_time()
    runs = batch.runs
    factors = runs[0].approach_factors
    sim = Simulation(runs[0].scenario, columns="superposition", track_a=runs[0].track_a, cache=cache,
                     members=[r.scenario for r in runs] if len(runs) > 1 else None,
                     approach_split=factors is not None)
    t1 = _time.perf_counter()
    _, V, H = sim.run_superposition(progress=progress)
    t2 = _time.perf_counter()
    V, H = filter_columns(V, H, sim.dt, runs[0].scenario.yq_filter_hz)

    def evaluate(Vj, Hj, run, d):
        return criterion_rows(Vj, Hj, run.pga_gal, d == "bidirectional", run.criterion, cfg=run.scenario.criteria,
                              dt=sim.dt, speed=sim.speed).tolist()

    rows = []
    for j, run in enumerate(runs):
        if factors is None:
            Vj, Hj = sim.member_columns(V, j), sim.member_columns(H, j)
            rows.append({d: evaluate(Vj, Hj, run, d) for d in run.directions})
            continue
        by_factor = {}
        for f in factors:
            Vj, Hj = sim.member_columns(V, j, f), sim.member_columns(H, j, f)
            by_factor[repr(float(f))] = {d: evaluate(Vj, Hj, run, d) for d in run.directions}
        rows.append(by_factor)
    wall, cpu = _time.perf_counter() - t0, _time.process_time() - c0
    info = {"runs": len(runs), "columns": sim.n_columns, "wall_time_s": wall, "cpu_time_s": cpu,
            "build_s": t1 - t0, "steps_s": t2 - t1, "post_s": _time.perf_counter() - t2,
            "setup_cache": sim.cache_status}
    return [{"key": run.key, "record": run.record, "speed_kmh": run.speed_kmh,
             "arrival_offset_s": run.arrival_offset_s, "pga_gal": list(run.pga_gal), "criterion": run.criterion,
             run.result_field: r,
             "steps": int(sim.n_steps), "wall_time_s": wall / len(runs), "cpu_time_s": cpu / len(runs),
             "batch": info}
            for run, r in zip(runs, rows)]


def run_map_task(run: MapRun, *, cache: dict | None = None, progress=None) -> dict:
    """One run on its own (a batch of one): what :func:`run_map_batch` gives for it."""
    return run_map_batch(MapBatch((run,)), cache=cache, progress=progress)[0]


def max_yq_rows(V: np.ndarray, H: np.ndarray, pga_gal, bidirectional: bool, *, block: int = 64) -> np.ndarray:
    """Train index at each lateral PGA [gal] from filtered force columns (n, 3, cars, 4, 2).

    The same numbers as :func:`.superposition.max_yq_against_pga` (to rounding: the columns
    are summed in another order), much faster.  The samples are cut into blocks of
    ``block`` steps per wheelset; over a block, at PGA p >= 0,

        |H_g + p H_d| <= max|H_g| + p max|H_d|,   V_g + p V_d >= min V_g - p max|V_d|

    bound each wheel's |H|/V from above.  The exact YQ is evaluated only in the blocks whose
    bound reaches the largest YQ found so far (first in the block of the highest bound), so
    the result is the exact maximum over all samples.  Exact values use YQ = |H_L|/V_L +
    |H_R|/V_R, and :func:`~vrbi_ros.engine.safety.wheelset_yq` (its V <= 0 rule: YQ 2.0)
    where a wheel may unload (a bound with V <= 0 is infinite, so such blocks are always
    evaluated).
    """
    n = V.shape[0]
    m = -(-n // block)                                                  # blocks
    pad = m * block - n

    def cells(X):                                                       # (n, ..., 2) -> (cells, block, 2)
        X = np.ascontiguousarray(X).reshape(n, -1, 2)
        if pad:
            X = np.concatenate([X, np.repeat(X[-1:], pad, axis=0)])     # repeating a sample keeps the bounds
        return X.reshape(m, block, -1, 2).transpose(0, 2, 1, 3).reshape(-1, block, 2)

    V0, H0 = cells(V[:, 0]), cells(H[:, 0])
    Vd = cells((V[:, 1] + V[:, 2]) if bidirectional else V[:, 1])       # F(p) = F_g + p F_d
    Hd = cells((H[:, 1] + H[:, 2]) if bidirectional else H[:, 1])
    h0, hd = np.abs(H0).max(axis=1), np.abs(Hd).max(axis=1)             # (cells, 2)
    v0, vd = V0.min(axis=1), np.abs(Vd).max(axis=1)
    pgas = np.atleast_1d(np.asarray(pga_gal, dtype=float))
    out = np.empty(pgas.size)
    for i, p in enumerate(pgas):
        den = v0 - p * vd
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = np.where(den > 0.0, (h0 + p * hd) / np.where(den > 0.0, den, 1.0), np.inf).sum(axis=1)
        best = _exact_max_yq(V0, H0, Vd, Hd, p, np.array([int(np.argmax(bound))]))
        rest = np.flatnonzero(bound >= best)
        out[i] = max(best, _exact_max_yq(V0, H0, Vd, Hd, p, rest)) if rest.size else best
    return out


def _exact_max_yq(V0, H0, Vd, Hd, p: float, idx: np.ndarray) -> float:
    """Max YQ over the samples of cells ``idx`` at PGA p (the rule of max_yq_rows)."""
    Vp = Vd[idx] * p
    Vp += V0[idx]
    Hp = Hd[idx] * p
    Hp += H0[idx]
    np.abs(Hp, out=Hp)
    loaded = Vp > 0.0
    if not loaded.all():
        # the rule of safety.wheelset_yq, same arithmetic: |H|/V of the loaded wheels summed,
        # YQ 2.0 where a wheel of the wheelset is unloaded (V <= 0)
        np.divide(Hp, Vp, out=Hp, where=loaded)
        Hp[~loaded] = 0.0
        yq = Hp[..., 0] + Hp[..., 1]
        yq[~(loaded[..., 0] & loaded[..., 1])] = safety.YQ_DERAILMENT_LIMIT
        return float(yq.max())
    Hp /= Vp
    return float((Hp[..., 0] + Hp[..., 1]).max())                     # Yang & Wu (2002) §6.2


def criterion_rows(V: np.ndarray, H: np.ndarray, pga_gal, bidirectional: bool, criterion: str, *, cfg,
                   dt: float, speed: float) -> np.ndarray:
    """Peak of ``criterion`` over the run at each lateral PGA [gal] from filtered force columns
    (n, 3, cars, 4, 2): :func:`max_yq_rows` for ``yq``, else
    :func:`~vrbi_ros.engine.criteria.peaks_against_levels` of the forces gravity + p (lateral
    [+ vertical]) with the limits' windows ``cfg`` (:class:`~vrbi_ros.engine.criteria.CriteriaConfig`),
    the time step ``dt`` [s] and the train speed [m/s]; the static wheel loads of ``unloading``
    are each level's first sample, as in a single run."""
    if criterion == "yq":
        return max_yq_rows(V, H, pga_gal, bidirectional)
    Vd = (V[:, 1] + V[:, 2]) if bidirectional else V[:, 1]                # F(p) = F_g + p F_d
    Hd = (H[:, 1] + H[:, 2]) if bidirectional else H[:, 1]
    return peaks_against_levels(criterion, V[:, 0], H[:, 0], Vd, Hd, pga_gal, cfg=cfg, dt=dt, speed=speed)


# ---------------------------------------------------------------------------------- the maps

#: the two regions of a criterion other than ``yq``
CRITERION_LEVEL_NAMES = ("within_limit", "exceeded")


@dataclass(frozen=True)
class SafetyMap:
    """One record and direction: max YQ (or the peak of another criterion) over speed x PGA,
    enveloped over arrival offsets."""

    record: str
    direction: str
    speeds_kmh: np.ndarray            # (S,) [km/h]
    pga_gal: np.ndarray               # (P,) [gal]
    peak: np.ndarray                  # (S, P) the criterion's peak: max YQ [-] for yq
    governing_offset_s: np.ndarray    # (S, P) arrival offset giving the maximum [s]
    allowable_speed_kmh: np.ndarray   # (P,) max allowable speed [km/h], NaN where none
    approach_factor: float | None = None   # [-] factor on the approaches' motion (third axis), if mapped
    criterion: str = "yq"
    limit: float = safety.YQ_SAFE_LIMIT    # the criterion's limit (yq: safe up to it)

    @property
    def max_yq(self) -> np.ndarray:
        """(S, P) the peak (the max YQ of a ``yq`` map)."""
        return self.peak

    @property
    def level(self) -> np.ndarray:
        """(S, P) yq: 0 safe (<= the limit, 1.5), 1 possible derailment, 2 derailment (> 2.0,
        Yang & Wu 2002 section 6.2); another criterion: 0 within its limit, 1 exceeded."""
        if self.criterion != "yq":
            return np.where(self.peak > self.limit, 1, 0)
        derail = max(safety.YQ_DERAILMENT_LIMIT, self.limit)
        return np.where(self.peak > derail, safety.DERAILMENT,
                        np.where(self.peak > self.limit, safety.POSSIBLE_DERAILMENT, safety.SAFE))

    @property
    def level_names(self) -> tuple[str, ...]:
        """Names of the :attr:`level` values."""
        return safety.LEVEL_NAMES if self.criterion == "yq" else CRITERION_LEVEL_NAMES


def assemble_maps(plan: MapPlan, results: dict[str, dict]) -> list[SafetyMap]:
    """The maps of ``plan`` from the run results (keyed by run key), in the plan's order."""
    g = plan.grid
    S, P, O = len(g.speeds_kmh), len(g.pga_gal), len(g.arrival_offsets_s)
    index = {(run.record, run.speed_kmh, run.arrival_offset_s): run for run in plan.runs}
    criterion = g.criterion
    limit = plan.base.criteria.limit(criterion)
    out = []
    for record, direction in plan.maps:
        for f in (g.approach_factors or (None,)):
            cube = np.empty((O, S, P))
            for k, o in enumerate(g.arrival_offsets_s):
                for i, v in enumerate(g.speeds_kmh):
                    run = index[(record, v, o)]
                    res = results[run.key][run.result_field]
                    cube[k, i] = (res if f is None else res[repr(float(f))])[direction]
            env, which = envelope(cube)
            offsets = np.asarray(g.arrival_offsets_s)[which]
            speeds = np.asarray(g.speeds_kmh)
            out.append(SafetyMap(record, direction, speeds, np.asarray(g.pga_gal), env, offsets,
                                 allowable_speed(speeds, env, limit), f, criterion, limit))
    return out


def envelope(cube: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Worst case over the first axis (arrival offsets): (max, index of the first maximum)."""
    cube = np.asarray(cube, dtype=float)
    which = np.argmax(cube, axis=0)
    return np.take_along_axis(cube, which[None], axis=0)[0], which


def allowable_speed(speeds_kmh, max_yq, limit: float = safety.YQ_SAFE_LIMIT) -> np.ndarray:
    """Maximum allowable speed at each PGA: the highest mapped speed such that every mapped
    speed up to it keeps YQ (or the criterion's peak) <= ``limit``; NaN where the lowest speed
    already exceeds it.

    Parameters
    ----------
    speeds_kmh : (S,) increasing [km/h]
    max_yq : (S, P) the peaks
    """
    speeds = np.asarray(speeds_kmh, dtype=float)
    yq = np.asarray(max_yq, dtype=float)
    unsafe = ~(yq <= limit)                                   # NaN counts as unsafe
    first = np.where(unsafe.any(axis=0), unsafe.argmax(axis=0), speeds.size)   # first unsafe speed
    return np.where(first > 0, speeds[np.maximum(first - 1, 0)], np.nan)
