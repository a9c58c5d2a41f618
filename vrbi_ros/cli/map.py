"""``vrbi map``: safety maps, the maximum allowable train speed against earthquake intensity.

For each record and direction: the train's maximum YQ over speed x lateral PGA, the three
regions (safe / possible derailment / derailment) and the maximum allowable speed at each
PGA (Yang & Wu 2002, study 3).  Each run (record, speed, arrival offset) gives every PGA
level of both directions by superposition, and the runs of one speed share
one engine run (their ground motions in separate state columns).  The engine runs go to
Dask (a local cluster, or ``--scheduler ADDRESS``); every run is cached in ``DIR/cache/``
as soon as its engine run finishes (an interrupted map resumes), and the map is the
envelope over ``--arrival-offsets``.

Outputs in ``--out DIR``: ``allowable_speed.csv`` (record, direction, pga_gal,
max_allowable_speed_kmh; empty where no speed is safe), ``max_yq_<record>_<direction>.csv``
(the grid, with the governing offset of every cell) and ``safety_map_<record>_<direction>.png``.

``--criterion NAME`` maps another running-safety criterion of
:mod:`vrbi_ros.engine.criteria` instead of the paper's YQ: each cell is the criterion's peak
over the run, judged against the scenario's limit (``--limit NAME=VALUE``, ``--vehicle``),
in ``allowable_speed_<criterion>.csv``, ``peak_<criterion>_<record>_<direction>.csv`` and
``safety_map_<criterion>_<record>_<direction>.png``, so that the maps of several criteria
can share one ``--out`` (and its cache).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from .common import (add_excitation_options, add_record_file_options, add_vehicle_options, check_output_dir, atomic_path, excitation_overrides, parse_range,
                     print_json, record_file_overrides, vehicle_overrides)

DEFAULT_RECORDS = "elcentro,northridge,tcu068,tap012"
ARGUMENTS = {"records": "--records", "speeds_kmh": "--speeds", "pga_gal": "--pga", "directions": "--directions",
             "arrival_offsets_s": "--arrival-offsets", "approach_factors": "--approach-factor",
             "criterion": "--criterion"}
CODE_LEVELS_GAL = (8.0, 25.0)        # Taiwan seismic code: Level 3 and Level 4 zones [gal]


def add_parser(sub) -> None:
    p = sub.add_parser("map", help="safety maps: max YQ over speed x PGA, allowable speed against PGA",
                       description="Map the train's maximum YQ over train speed x lateral PGA for each record "
                                   "and direction (lateral, lateral + vertical), with the three regions and the "
                                   "maximum allowable speed at each PGA. Runs on Dask; results are cached in "
                                   "DIR/cache so that an interrupted map resumes.")
    p.add_argument("--scenario", default="moving_train", metavar="NAME_OR_PATH",
                   help="moving-train scenario (default: moving_train)")
    p.add_argument("--records", default=DEFAULT_RECORDS, metavar="LIST",
                   help=f"comma-separated records, bundled names or files (default: {DEFAULT_RECORDS})")
    p.add_argument("--speeds", default="20:300:5", metavar="A:B:S|LIST", help="train speeds [km/h] (default 20:300:5)")
    p.add_argument("--pga", default="0:80:1", metavar="A:B:S|LIST", help="lateral PGA levels [gal] (default 0:80:1)")
    p.add_argument("--directions", default="lateral,bidirectional", metavar="LIST",
                   help="lateral and/or bidirectional (lateral + vertical; skipped with a note for records "
                        "without a vertical component); default both")
    p.add_argument("--arrival-offsets", default="0", metavar="LIST",
                   help="arrival offsets [s] of the record against the train's entry (comma list or A:B:S, "
                        "may be negative); the map is the worst case over them (default 0)")
    p.add_argument("--criterion", default="yq", metavar="NAME",
                   help="the running-safety criterion mapped: yq (the paper's wheelset YQ, default), wheel_yq "
                        "(EN 14363 2 m sliding-mean Y/Q), yq_duration (duration-dependent Q/P), unloading (dQ/Q0), "
                        "lift_off (time off the rail); its limit is the scenario's (--limit)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (its cache/ holds the runs)")
    w = p.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N", help="local Dask workers (default: the number of cores)")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster (e.g. tcp://host:8786)")
    p.add_argument("--cars", type=int, metavar="N", help="number of cars (scenario override)")
    p.add_argument("--duration", type=float, metavar="S", help="run length [s] (scenario override; default automatic)")
    p.add_argument("--dt", type=float, metavar="S", help="time step [s] (scenario override)")
    add_excitation_options(p, factor_range=True)
    add_record_file_options(p)
    add_vehicle_options(p)
    p.add_argument("--no-figures", action="store_true", help="write the CSV files only")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------------------- arguments

def _names(text: str) -> list[str]:
    return [t.strip() for t in text.split(",")]


def _offsets(text: str) -> list[float]:
    """Comma list or START:STOP:STEP of arrival offsets [s]; negative values allowed."""
    name = "--arrival-offsets"
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not all(math.isfinite(x) for x in (start, stop, step)) or step <= 0 or stop < start:
                raise ValueError(f"{name}: expected START:STOP:STEP with STEP > 0 and STOP >= START, got {text!r}")
            return [start + step * k for k in range(int(math.floor((stop - start) / step + 1e-9)) + 1)]
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        if str(exc).startswith(name):
            raise
        raise ValueError(f"{name}: expected a comma-separated list of offsets [s] or START:STOP:STEP, got {text!r}") from None
    if not values:
        raise ValueError(f"{name}: empty list {text!r}")
    return values


def _factor_axis(args):
    """``--approach-factor A:B:S`` or a comma list: the factors mapped as a third axis (and
    the option cleared, so that the base excitation is the model's own); None otherwise."""
    text = args.approach_factor
    if text is None or not (":" in text or "," in text):
        return None
    if args.approach_delay is not None or args.approach_record is not None:
        raise ValueError("--approach-factor as a range maps the approaches' factor of --approach (uniform, "
                         "fixed-approaches or wave-passage); --approach-delay/--approach-record take a single factor")
    factors = parse_range(text, "--approach-factor")
    args.approach_factor = None
    return factors


def _grid(args, factors=None):
    from vrbi_ros.engine.studies.maps import map_grid

    speeds = parse_range(args.speeds, "--speeds", allow_zero=False)
    pgas = parse_range(args.pga, "--pga")
    return map_grid(_names(args.records), speeds, pgas, [d for d in _names(args.directions) if d],
                    _offsets(args.arrival_offsets), approach_factors=factors, criterion=args.criterion,
                    names=ARGUMENTS)


def _scenario(args):
    from vrbi_ros.engine.studies.scenario import load_scenario

    if args.cars is not None and args.cars < 1:
        raise ValueError(f"--cars must be >= 1, got {args.cars}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if args.dt is not None and not (math.isfinite(args.dt) and args.dt > 0):
        raise ValueError(f"--dt must be > 0 s, got {args.dt}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    sc = load_scenario(args.scenario)
    if sc.kind != "moving":
        raise ValueError(f"--scenario: {sc.name!r} is of resting cars; a safety map needs a moving train")
    return sc.with_overrides(cars=args.cars, duration_s=args.duration, dt_s=args.dt, **excitation_overrides(args),
                             **vehicle_overrides(args, sc), **record_file_overrides(args))


# ---------------------------------------------------------------------------------- the command

def run(args: argparse.Namespace) -> int:
    from vrbi_ros.engine.studies.map_cache import MapCache, fingerprint, run_key
    from vrbi_ros.engine.studies.maps import assemble_maps, batch_runs, plan_map

    t0 = time.perf_counter()
    out = check_output_dir(args.out)              # before any work
    grid = _grid(args, _factor_axis(args))
    base = _scenario(args)
    prints = fingerprint(base, grid.records)
    plan = plan_map(base, grid, key=lambda r: run_key(r, prints), names=ARGUMENTS)
    cache = MapCache(out / "cache")
    results, todo = {}, []
    for r in plan.runs:
        hit = cache.load(r)
        if hit is None:
            todo.append(r)
        else:
            results[r.key] = hit
    n_cached = len(results)
    info = {"workers": 0, "scheduler": None}
    # the batches follow from the plan alone (not from what is cached), so that a resumed map
    # computes every run in the same engine run as an uninterrupted one: identical files
    batches = [b for b in batch_runs(plan.runs) if any(r.key not in results for r in b.runs)]
    if todo:
        progress = _Progress(batches, len(plan.runs), n_cached, args.quiet)

        def on_result(batch, batch_results):
            new = 0
            for r, res in zip(batch.runs, batch_results):
                if r.key not in results:                 # runs cached before keep their file
                    cache.store(r, res)
                    results[r.key] = res
                    new += 1
            progress.done(batch, batch_results, new)

        workers = args.workers or os.cpu_count() or 1
        if not args.quiet:
            where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{workers} local Dask workers"
            print(f"vrbi map: {len(todo)} runs to compute ({n_cached} cached) in {len(batches)} engine runs "
                  f"on {where}", file=sys.stderr, flush=True)
        previous = signal.signal(signal.SIGTERM, _interrupt) if threading.current_thread() is threading.main_thread() else None
        try:
            info = _run_on_dask(batches, on_result, workers=None if args.scheduler else workers,
                                scheduler=args.scheduler, on_progress=progress.steps)
        except KeyboardInterrupt:
            progress.close()
            print(f"vrbi map: {len(results)} of {len(plan.runs)} runs are cached in {out / 'cache'}; "
                  "the same command resumes from them", file=sys.stderr, flush=True)
            raise
        finally:
            progress.close()
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
    maps = assemble_maps(plan, results)
    outputs = _write_outputs(out, plan, maps, figures=not args.no_figures)
    summary = _summary(plan, maps, outputs, n_cached, len(todo), len(batches) if todo else 0, info, results,
                       time.perf_counter() - t0)
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0


def _run_on_dask(*a, **kw):
    from vrbi_ros.engine.studies.distributed import run_on_dask
    return run_on_dask(*a, **kw)


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


class _Progress:
    """Runs done and time left: a rich bar on a terminal, else one line per finished engine
    run on stderr.  Measured in estimated engine steps (runs at low speed are long), moved
    within engine runs by the workers' step events."""

    def __init__(self, batches, total_runs: int, cached: int, quiet: bool):
        self.est = {b.key: max(1, b.estimated_steps) for b in batches}
        self.total = sum(self.est.values())
        self.steps_done: dict[str, int] = {}
        self.runs, self.runs_total, self.cached = cached, total_runs, cached
        self.quiet = quiet
        self.t0 = time.perf_counter()
        self.lock = threading.Lock()
        self.bar = None
        if quiet or not sys.stderr.isatty():
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
        self.bar = Progress(TextColumn("vrbi map"), BarColumn(), TextColumn("{task.fields[runs]}"),
                            TextColumn("elapsed"), TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                            speed_estimate_period=24 * 3600.0, transient=True)
        self.task = self.bar.add_task("map", total=self.total, runs=self._runs_text())
        self.bar.start()

    def _runs_text(self) -> str:
        cached = f" ({self.cached} cached)" if self.cached else ""
        return f"{self.runs}/{self.runs_total} runs{cached}"

    def _completed(self) -> int:
        return sum(min(s, self.est[k]) for k, s in self.steps_done.items())

    def steps(self, key: str, i: int) -> None:
        with self.lock:
            if key in self.est and self.steps_done.get(key, 0) < self.est[key]:
                self.steps_done[key] = max(self.steps_done.get(key, 0), int(i))
                if self.bar is not None:
                    self.bar.update(self.task, completed=self._completed())

    def done(self, batch, results: list, new_runs: int) -> None:
        with self.lock:
            self.steps_done[batch.key] = self.est[batch.key]
            self.runs += new_runs
            completed = self._completed()
            if self.bar is not None:
                self.bar.update(self.task, completed=completed, runs=self._runs_text())
            elif not self.quiet:
                elapsed = time.perf_counter() - self.t0
                left = elapsed * (self.total - completed) / completed if completed else float("nan")
                what = ", ".join(f"{r.record} {r.arrival_offset_s:+g} s" for r in batch.runs)
                info = results[0]["batch"]
                print(f"vrbi map: {self._runs_text()}: {batch.speed_kmh:g} km/h [{what}] ({results[0]['steps']} steps, "
                      f"{info['columns']} columns, {info['wall_time_s']:.1f} s); "
                      f"elapsed {_hms(elapsed)}, about {_hms(left)} left", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "-:--:--"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


# ---------------------------------------------------------------------------------- outputs

def _stem(text: str) -> str:
    text = Path(text).stem if os.sep in text else text
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in text)


def _criterion_info(base, criterion: str) -> dict:
    """The mapped criterion: name, limit, unit, standard (and its window parameters)."""
    from vrbi_ros.engine.criteria import STANDARDS, UNITS

    cfg = base.criteria
    info = {"name": criterion, "limit": cfg.limit(criterion), "unit": UNITS[criterion],
            "standard": STANDARDS[criterion]}
    if criterion == "yq":
        from vrbi_ros.engine.safety import YQ_DERAILMENT_LIMIT
        info["derailment_limit"] = max(YQ_DERAILMENT_LIMIT, info["limit"])
    elif criterion == "wheel_yq":
        info["window_m"] = cfg.wheel_yq_window_m
    elif criterion == "yq_duration":
        info["duration_s"] = cfg.yq_duration_time_s
    return info


def _write_outputs(out: Path, plan, maps, *, figures: bool) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    criterion = plan.grid.criterion
    info = _criterion_info(plan.base, criterion)
    yq = criterion == "yq"
    unit = "" if info["unit"] == "-" else f"_{info['unit']}"
    # yq: the paper's files; another criterion: files of its own name, the criterion and its limit in each
    value_col = "max_yq" if yq else f"peak_{criterion}{unit}"
    grid_prefix, suffix = ("max_yq", "") if yq else (f"peak_{criterion}", f"_{criterion}")
    named = [] if yq else [criterion, f"{info['limit']!r}"]
    paths = []
    rows = []
    axis = plan.grid.approach_factors is not None
    for m in maps:
        tag = f"_approach{m.approach_factor:g}" if axis else ""
        grid_path = out / f"{grid_prefix}_{_stem(m.record)}_{m.direction}{tag}.csv"
        with atomic_path(grid_path) as tmp, open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["speed_kmh", "pga_gal", value_col] + ([] if yq else ["limit"])
                       + ["level", "governing_arrival_offset_s"])
            level, names = m.level, m.level_names
            for i, v in enumerate(m.speeds_kmh):
                for j, p in enumerate(m.pga_gal):
                    w.writerow([f"{v:g}", f"{p:g}", repr(float(m.peak[i, j]))] + named[1:]
                               + [names[int(level[i, j])], f"{m.governing_offset_s[i, j]:g}"])
        paths.append(str(grid_path))
        for p, s in zip(m.pga_gal, m.allowable_speed_kmh):
            rows.append(named + [m.record, m.direction] + ([f"{m.approach_factor:g}"] if axis else [])
                        + [f"{p:g}", "" if not np.isfinite(s) else f"{s:g}"])
    allow_path = out / f"allowable_speed{suffix}.csv"
    with atomic_path(allow_path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(([] if yq else ["criterion", "limit"]) + ["record", "direction"]
                   + (["approach_factor"] if axis else []) + ["pga_gal", "max_allowable_speed_kmh"])
        w.writerows(rows)
    paths.insert(0, str(allow_path))
    unit_text = "" if info["unit"] == "-" else f" {info['unit']}"
    what_criterion = "" if yq else f"{criterion} ≤ {info['limit']:g}{unit_text}, "
    if figures and axis:
        from vrbi_ros.io.map_figures import allowable_speed_curves
        for record, direction in plan.maps:
            curves = {f"{m.approach_factor:g}": (m.pga_gal, m.allowable_speed_kmh) for m in maps
                      if (m.record, m.direction) == (record, direction)}
            what = "lateral + vertical" if direction == "bidirectional" else "lateral only"
            title = (f"Maximum allowable speed against PGA — {what_criterion}{record}, {what}, "
                     f"{plan.base.cars} cars\n"
                     f"the approaches' ground motion x factor (0: at rest, 1: with the bearings; "
                     f"base model {plan.base.excitation.label()})")
            paths.append(allowable_speed_curves(curves, title,
                                                out / f"allowable_speed{suffix}_{_stem(record)}_{direction}.png",
                                                top_speed=float(plan.grid.speeds_kmh[-1])))
    elif figures:
        from vrbi_ros.io.map_figures import criterion_map, safety_map
        for m in maps:
            what = "lateral + vertical" if m.direction == "bidirectional" else "lateral only"
            offs = plan.grid.arrival_offsets_s
            env = "" if len(offs) == 1 else f", envelope over {len(offs)} arrival offsets"
            cars = f"{plan.base.cars} car{'s' if plan.base.cars > 1 else ''}"
            if yq:
                title = (f"Safety map — {m.record}, {what}, {plan.base.excitation.label()}: {cars} "
                         f"({plan.base.name}{env}); cf. Yang & Wu 2002 Figs. 12-17")
                paths.append(safety_map(m, title, out / f"safety_map_{_stem(m.record)}_{m.direction}.png"))
                continue
            title = (f"Safety map of {what_criterion}{m.record}, {what}, {plan.base.excitation.label()}: {cars} "
                     f"({plan.base.name}, {plan.base.vehicle}{env})\n{SHORT_STANDARDS[criterion]}")
            paths.append(criterion_map(m, title, out / f"safety_map{suffix}_{_stem(m.record)}_{m.direction}.png",
                                       label=f"peak of {criterion} [{info['unit']}]"))
    return paths


#: the standards in short, for the figures' titles (in full: ``criteria.STANDARDS``, in the JSON summary)
SHORT_STANDARDS = {"yq": "Yang & Wu (2002)", "wheel_yq": "EN 14363:2016, Y/Q on the 2 m sliding mean",
                   "yq_duration": "JNR / RTRI, GB 5599-85: Q/P, 0.04/t for pulses shorter than 0.05 s",
                   "unloading": "GB 5599-85, EN 14363:2016: wheel unloading dQ/Q0",
                   "lift_off": "time a wheel is off the rail (V <= 0)"}


def _allowable_at(m, pga: float):
    j = np.flatnonzero(np.isclose(m.pga_gal, pga, rtol=0, atol=1e-9))
    if j.size == 0:
        return None
    s = m.allowable_speed_kmh[j[0]]
    return float(s) if np.isfinite(s) else None


def _summary(plan, maps, outputs, n_cached, n_computed, n_engine_runs, info, results, wall) -> dict:
    g = plan.grid
    value = "max_yq" if g.criterion == "yq" else "peak"
    levels = sorted({*[p for p in CODE_LEVELS_GAL if any(np.isclose(p, g.pga_gal))], g.pga_gal[-1]})
    computed = [results[r.key] for r in plan.runs]
    return {
        "scenario": plan.base.name,
        "excitation": {**plan.base.excitation.describe(_span(plan.base)),
                       "label": plan.base.excitation.label()},
        "cars": plan.base.cars,
        "vehicle": plan.base.vehicle,
        "criterion": _criterion_info(plan.base, g.criterion),
        "records": list(g.records),
        "directions": list(g.directions),
        "speeds_kmh": list(g.speeds_kmh),
        "pga_gal": list(g.pga_gal),
        "arrival_offsets_s": list(g.arrival_offsets_s),
        "track_a_m": {"before": plan.track_a[0], "after": plan.track_a[1]},
        "runs": len(plan.runs),
        "runs_cached": n_cached,
        "runs_computed": n_computed,
        "engine_runs_computed": n_engine_runs,
        # engine steps and times of the map's runs (a run's share of its engine run)
        "steps": int(round(sum(r["steps"] / r.get("batch", {}).get("runs", 1) for r in computed))),
        "run_wall_time_s": float(sum(r["wall_time_s"] for r in computed)),
        "run_cpu_time_s": float(sum(r.get("cpu_time_s", float("nan")) for r in computed)),
        "workers": info["workers"],
        "scheduler": info["scheduler"],
        "wall_time_s": wall,
        "skipped": plan.skipped,
        "approach_factors": None if g.approach_factors is None else list(g.approach_factors),
        "maps": [{"record": m.record, "direction": m.direction, value: float(np.max(m.peak)),
                  **({} if m.approach_factor is None else {"approach_factor": m.approach_factor}),
                  "allowable_speed_kmh": {f"{p:g}": _allowable_at(m, p) for p in levels}} for m in maps],
        "outputs": outputs,
    }


def _span(base) -> float:
    """The span [m] of the scenario's bridge (for the zones' delays)."""
    from vrbi_ros.engine.config import load
    from vrbi_ros.engine.studies.scenario import resolve_config_path
    from vrbi_ros.engine.track_bridge.config import TrackBridgeConfig
    return load(TrackBridgeConfig, resolve_config_path(base.track_bridge)).bridge.span


def _print_summary(s: dict) -> None:
    print(f"vrbi map: {s['scenario']} ({s['cars']} car{'s' if s['cars'] > 1 else ''}; {s['excitation']['label']}), "
          f"{len(s['speeds_kmh'])} speeds x {len(s['pga_gal'])} PGA "
          f"levels x {len(s['arrival_offsets_s'])} arrival offset(s); {s['runs']} runs "
          f"({s['runs_cached']} cached, {s['runs_computed']} computed"
          + (f" in {s['engine_runs_computed']} engine runs" if s["runs_computed"] else "")
          + (f" on {s['workers']} worker{'s' if s['workers'] != 1 else ''}" if s["runs_computed"] else "") + f") in {s['wall_time_s']:.1f} s")
    levels = list(s["maps"][0]["allowable_speed_kmh"]) if s["maps"] else []
    c = s["criterion"]
    yq = c["name"] == "yq"
    if not yq:
        unit = "" if c["unit"] == "-" else f" {c['unit']}"
        print(f"  criterion {c['name']}: limit {c['limit']:g}{unit}; standard: {c['standard']}")
    head = "max YQ" if yq else f"peak{'' if c['unit'] == '-' else ' [' + c['unit'] + ']'}"
    print(f"  {'record':<12} {'direction':<14} {head:>8}  " + "  ".join(f"v_allow({p} gal)" for p in levels))
    for m in s["maps"]:
        cells = "  ".join(f"{'-' if v is None else f'{v:g} km/h':>{len(f'v_allow({p} gal)')}}"
                          for p, v in m["allowable_speed_kmh"].items())
        name = m["record"] + (f" x{m['approach_factor']:g}" if "approach_factor" in m else "")
        print(f"  {name:<12} {m['direction']:<14} {m['max_yq' if yq else 'peak']:>8.4f}  {cells}")
    for k in s["skipped"]:
        print(f"  note: {k['direction']} skipped for {k['record']}: {k['reason']}")
    for o in s["outputs"]:
        print(f"  wrote {o}")
