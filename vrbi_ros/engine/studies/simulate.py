"""A train on the shaking bridge: one scenario run, step by step or in one batch.

:class:`Simulation` builds everything from a :class:`ScenarioConfig` before the first
step (record, processed motion, track-bridge system long enough for the whole train,
coupled stepper at static equilibrium), so that bad input fails before any work.
:meth:`Simulation.step` advances one time step with one ground sample and returns that
step's contact forces, safety indices and bridge state (what the solver node publishes);
:meth:`Simulation.run` runs the whole scenario through the same ``step`` (identical
numbers by construction).

Timing.  t = 0 is the static start.  Moving train: the head is
``v * lead_in_s`` before the bridge and enters it at t = lead_in_s, when the record's
``arrival`` time (default: strong-motion onset, 5 % of the Arias intensity) occurs; the
run ends ``after_bridge_s`` after the tail leaves the bridge.  Resting cars: the arrival
time occurs at t = lead_in_s and the run ends at the end of the record.  The motion starts
from rest at t = 0 (:func:`~vrbi_ros.engine.excitation.start_from_rest`,
with the scenario record's common motion re-based — a rigid translation, exact — and each
zone's difference from it faded in), so that no offset or drift is added between zones
that move differently.

Ground motion by zone (:mod:`vrbi_ros.engine.excitation`): the scenario's ``excitation``
gives every zone (left roadbed, left bearing, right bearing, right roadbed) its motion; a
run steps with the zones' samples, (4, 3) per quantity.  ``uniform`` moves every zone alike.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .. import criteria, numbering, safety
from ..config import ConfigError, load
from ..coupling import CoupledStepper, TrackLine, VehicleModel
from ..excitation import ZONES, start_from_rest, support_motion
from ..frames import ENGINE_FRAME
from ..integration import kernels
from ..motion import GroundMotion, ProcessingConfig, process_record
from ..results import REGIONS, BridgeSample, StepResult
from ..track_bridge import TrackBridgeSystem
from ..track_bridge.config import TrackBridgeConfig
from ..track_bridge.system import TRACK_A
from ..vehicle import Car, Train, load_vehicle
from . import setup_cache
from .scenario import ScenarioConfig, resolve_config_path, scenario_record
from .superposition import column_layout, split_column_layout

GAL = 0.01  # [m/s^2 per gal]
MAX_TRACK_LENGTH_M = 5000.0  # [m] longest track A modelled (a train placed beyond it is an input error)


@dataclass
class RunResult:
    """Time histories of a whole run and its summary (see :meth:`Simulation.summary`)."""

    time: np.ndarray
    vertical_force: np.ndarray      # (n, cars, 4, 2) [N]
    lateral_force: np.ndarray       # (n, cars, 4, 2) [N]
    wheelset_x: np.ndarray          # (n, cars, 4) [m]
    yq: np.ndarray                  # (n, cars, 4) [-]
    syq: np.ndarray                 # (n, cars, 4, 2) [-]
    level: np.ndarray               # (n, cars, 4)
    midspan_displacement: np.ndarray  # (n, 4) u, v, w [m], theta [rad]
    midspan_acceleration: np.ndarray  # (n, 4) [m/s^2], [rad/s^2]
    ballast_lateral: np.ndarray     # (n,) [m]
    ballast_vertical: np.ndarray    # (n,) [m]
    ground: np.ndarray              # (n, 3, 3) acc, vel, disp x, y, z of the scenario's record (reference)
    filtered_vertical_force: np.ndarray = None  # (n, cars, 4, 2) forces the indices use [N]
    filtered_lateral_force: np.ndarray = None
    abutment_kink: np.ndarray = None  # (n, 2, 2) rail kink across [left, right] abutment, [lateral, vertical] [m]
    ballast_by_region: np.ndarray = None  # (n, 3, 2) max |rail - support| per REGIONS, [lateral, vertical] [m]
    energy: np.ndarray = None       # (n, len(ENERGY_TERMS)) energy balance [J] (runs with energy=True)
    criteria_signals: dict = None   # criterion -> (n, cars, 4[, 2]) signal (criteria.CRITERIA; None: not applicable)
    #: what the run took on the clock [s]: set-up (the Simulation's construction) + stepping + post-processing
    wall_time_s: float = 0.0
    summary: dict = field(default_factory=dict)
    setup_s: float = 0.0            # [s] construction of the Simulation (record, system, inverse, stepper)
    stepping_s: float = 0.0         # [s] the time steps (with their outputs)
    post_s: float = 0.0             # [s] the summary (criteria) and the disk cache's update


class Simulation:
    """One scenario run of the coupled train-track-bridge system.

    Parameters
    ----------
    scenario : ScenarioConfig
    columns : str
        ``"single"`` (one state: gravity + ground motion) or ``"superposition"``
        (three states: gravity, unit-scaled lateral, unit-scaled vertical motion), which
        the maps and PGA sweeps combine linearly.
    track_a : (before, after), optional
        Modelled length [m] of track A before and after the bridge, instead of the minimum
        the scenario needs (it must hold the train; the maps use one mesh for every speed).
    cache : dict, optional
        Shared between Simulations: the assembled system and the structure inverse are
        reused when the configuration, mesh and time step are the same.
    members : sequence of ScenarioConfig, optional
        Superposition runs only: several ground motions in one run (the safety maps put
        every record and arrival offset of one speed in one run).  Each member is
        ``scenario`` with another record, arrival or direction (the train, its speed, the
        mesh and the time step are shared); it gets its own lateral column and, if its
        direction is bidirectional, its own vertical column, after the gravity column 0
        (:attr:`layout`, :meth:`member_columns`).  Default: ``scenario`` alone, in the
        three columns gravity, lateral, vertical.
    build : bool
        False: only check the scenario and its members, place the train and time the run
        (``n_steps``, ``t_end``, ``track_a_extent_m``), without assembling anything; such a
        Simulation cannot step (the safety maps plan with it).
    disk_cache : bool, optional
        Read the structural set-up (system, track line, structure inverse) from the disk
        cache of :mod:`.setup_cache`, or compute it and write it there; None (default): unless
        ``VRBI_NO_CACHE`` is set.  The numbers are the same either way, to the bit.

    Attributes (timing)
    -------------------
    setup_s : float
        [s] the construction's wall time (record, system, inverse, stepper at equilibrium).
    cache_status : str
        How the structural set-up was got: ``"memory"`` (``cache``), ``"hit"`` / ``"miss"``
        (the disk cache) or ``"off"``.
    """

    def __init__(self, scenario: ScenarioConfig, *, columns: str = "single", track_a: tuple | None = None,
                 cache: dict | None = None, members=None, build: bool = True, approach_split: bool = False,
                 energy: bool = False, disk_cache: bool | None = None):
        t_start = _time.perf_counter()
        self.scenario = sc = scenario
        self.cache_status = "off"
        self.setup_s = 0.0
        self._disk_entry = None
        if energy and columns != "single":
            raise ValueError('the energy balance follows one state column: use columns="single"')
        if approach_split and columns != "superposition":
            raise ValueError('approach_split splits the columns of a superposition run: use columns="superposition"')
        self.approach_split = approach_split
        tb_cfg = load(TrackBridgeConfig, resolve_config_path(sc.track_bridge))
        veh_cfg = load_vehicle(sc.vehicle)
        if abs(veh_cfg.geometry.gauge - tb_cfg.rail.gauge) > 1e-9:
            raise ConfigError(f"vehicle gauge {veh_cfg.geometry.gauge} m differs from the track gauge "
                              f"{tb_cfg.rail.gauge} m ({sc.vehicle} vs {sc.track_bridge})")
        self.car = Car(veh_cfg, gravity=tb_cfg.gravity)
        self.train = Train(self.car, sc.cars)
        self.tb_cfg = tb_cfg
        self.speed = sc.speed
        self.dt = sc.dt_s
        span = tb_cfg.bridge.span
        # --- record and alignment (read first: bad input fails before any assembly)
        if members is not None and columns != "superposition":
            raise ValueError('members are the ground motions of a superposition run: use columns="superposition"')
        self.members = (sc,) if members is None else tuple(members)
        if not self.members:
            raise ValueError("members: give at least one scenario")
        for m in self.members:
            _check_member(sc, m)
        aligned = [self._aligned_motion(m, columns, tb_cfg.bridge.span) for m in self.members]
        # approach split: every member's bridge part (approaches at rest) and approaches' part
        # (the motion at factor 1 minus that at factor 0: linear, so factor f = bridge + f approach)
        self.approach_supports = None
        if approach_split:
            bridge, unit = [], []
            for m in self.members:
                for f, out in ((0.0, bridge), (1.0, unit)):
                    mf = m.with_overrides(excitation=dataclasses.asdict(m.excitation.with_approach_factor(f, span)))
                    out.append(self._aligned_motion(mf, columns, span)[0])
            aligned = [(b,) + a[1:] for b, a in zip(bridge, aligned)]
            self.approach_supports = tuple(
                dataclasses.replace(b, zones=tuple(dataclasses.replace(zu, acc=zu.acc - zb.acc, vel=zu.vel - zb.vel,
                                                                       disp=zu.disp - zb.disp)
                                                   for zb, zu in zip(b.zones, u.zones)))
                for b, u in zip(bridge, unit))
        self.supports = tuple(a[0] for a in aligned)
        self.support = self.supports[0]
        self.motions = tuple(sm.reference for sm in self.supports)
        self.motion = self.motions[0]
        self.processed_motion = aligned[0][3]
        self.start_record_time_s = aligned[0][4]          # [s] on the processed motion's time axis
        self.excitation = sc.excitation
        self.arrival_record_time_s = aligned[0][1]
        record, motion, start = aligned[0][2], aligned[0][3], aligned[0][4]
        # --- train placement and run length
        length = self.train.length
        if sc.kind == "moving":
            head0 = -self.speed * sc.lead_in_s
            t_end = (span + length - head0) / self.speed + sc.after_bridge_s
        else:
            head0 = sc.first_wheelset_x_m - (self.train.car_offsets[0] + self.car.wheelset_offsets[0])
            t_end = (motion.record_start + record.duration) - start
        if sc.duration_s > 0:
            t_end = sc.duration_s
        self.n_steps = int(np.floor(t_end / self.dt + 1e-9))
        self.t_end = self.n_steps * self.dt
        self.head0 = head0
        x_ws0 = self.train.wheelset_positions(head0)                       # (cars, 4)
        x_min = x_ws0.min()
        x_max = x_ws0.max() + self.speed * self.t_end
        before = max(0.0, -x_min) + sc.track_margin_m
        after = max(0.0, x_max - span) + sc.track_margin_m
        if before + span + after > MAX_TRACK_LENGTH_M:
            what = "first_wheelset_x_m" if sc.kind == "resting" else "cars / speed_kmh / lead_in_s"
            raise ConfigError(f"scenario {sc.name}: {what} put the train beyond the modelled track: it would need "
                              f"{before + span + after:.0f} m of track A (at most {MAX_TRACK_LENGTH_M:.0f} m)")
        if track_a is not None:
            if track_a[0] < before - 1e-9 or track_a[1] < after - 1e-9:
                raise ConfigError(f"scenario {sc.name}: track A of {track_a[0]:.1f} m before / {track_a[1]:.1f} m after "
                                  f"the bridge cannot hold the train (needs {before:.1f} / {after:.1f} m)")
            before, after = track_a
        h = tb_cfg.mesh.element_length                                    # whole elements, as the system builds them
        self.track_a_extent_m = tuple(float(np.ceil(e / h - 1e-9) * h) for e in (before, after))
        if not build:
            self.stepper = None
            return
        cache = {} if cache is None else cache
        self.cache_status = self._structure(cache, tb_cfg, before, after, setup_cache.enabled(disk_cache))
        self.system = cache["system"]
        line = cache["line"]
        self.columns = columns
        self.approach_layout = None
        if columns == "single":
            self.n_columns, self.layout = 1, [(0, None)]
        elif approach_split:
            self.n_columns, self.layout, self.approach_layout = split_column_layout(m.direction for m in self.members)
        else:
            self.n_columns, self.layout = column_layout(m.direction for m in self.members)
        gravity = np.zeros(self.n_columns)
        gravity[0] = 1.0
        centres = head0 + self.train.car_offsets
        self.stepper = CoupledStepper(self.system, line, VehicleModel.from_car(self.car), centres, self.speed,
                                      self.dt, gravity=gravity, t_end=self.t_end, inverse=cache["inverse"])
        V0, H0 = self.contact_forces()
        self.force_filter = safety.ContactForceFilter(self.dt, sc.yq_filter_hz, V0[0], H0[0], disk_cache=disk_cache)
        self._on_span = np.array([on for _, _, on in self.system.ballast_nodes], dtype=bool)
        self._region_masks = [self.system.ballast_region == r for r in REGIONS]
        self.step_index = 0
        self.energy = None
        if energy:
            from ..coupling.energy import EnergyBalance
            self.energy = EnergyBalance(self.system, self.stepper, VehicleModel.from_car(self.car))
        # the zones' ground sample of every step, (n + 1, 12, k) for acc, vel, disp
        self._ground = self._ground_table() if columns == "superposition" else tuple(
            q[:self.n_steps + 1].reshape(-1, 3 * len(ZONES), 1) for q in self._padded_arrays(self.support))
        self.setup_s = _time.perf_counter() - t_start

    def _structure(self, cache: dict, tb_cfg, before: float, after: float, disk: bool) -> str:
        """Put the track-bridge system, its track line A and the structure inverse of this
        run's mesh and time step into ``cache`` (kept there for the next Simulation on the same
        mesh and step); from the disk cache (:mod:`.setup_cache`) when ``disk``.  Returns how:
        ``"memory"`` (all in ``cache`` already), ``"hit"`` (loaded from the disk cache),
        ``"miss"`` (computed, then written to it) or ``"off"`` (computed, no disk cache; also when
        only the inverse is computed, on a system held in ``cache``)."""
        from ..coupling.stepper import StructureInverse

        key = (resolve_config_path(self.scenario.track_bridge).resolve(), round(before, 9), round(after, 9))
        if cache.get("system_key") == key and cache.get("inverse_dt") == self.dt:
            self._disk_entry = cache.get("disk")
            return "memory"
        if cache.get("system_key") != key:
            cache.clear()

        def build() -> setup_cache.SetupEntry:
            if cache.get("system_key") == key:
                system, line = cache["system"], cache["line"]
            else:
                system = TrackBridgeSystem(tb_cfg, track_a_before=before, track_a_after=after)
                line = TrackLine(system, TRACK_A)
            return setup_cache.SetupEntry(system, line, StructureInverse(system, line, self.dt, (line.start, line.end)))

        status = "off"
        if disk and cache.get("system_key") != key:      # (a system held in memory may be changed: not stored)
            store = cache.get("disk_store") or setup_cache.SetupCache()
            disk_key = setup_cache.setup_key(tb_cfg, (before, after), self.dt)
            entry, status = setup_cache.load_or_build(disk_key, tb_cfg, build, cache=store)
            cache["disk_store"] = store
            cache["disk"] = self._disk_entry = (store, disk_key, entry)
            setup_cache.record_windows(entry.inverse)     # the windows the runs make, for the entry
        else:
            entry = build()
            cache.pop("disk", None)
        cache.update(system_key=key, system=entry.system, line=entry.line, inverse=entry.inverse, inverse_dt=self.dt)
        return status

    def save_setup(self) -> bool:
        """Add the windows of the Woodbury correction this run made to its disk-cache entry, for
        the next run on the same mesh (:meth:`run` and :meth:`run_superposition` do it at their
        end; a caller that steps itself may call it).  True if the entry's windows file was
        rewritten."""
        if self._disk_entry is None:
            return False
        store, key, entry = self._disk_entry
        return store.update(key, entry)

    def _aligned_motion(self, sc: ScenarioConfig, columns: str, span: float):
        """Every zone's processed motion of ``sc`` from the run's start on, faded in from rest
        (:class:`~vrbi_ros.engine.excitation.SupportMotion`), the arrival time in record time
        [s], the record, the scenario record's unshifted motion and the start [s]."""
        record = scenario_record(sc)
        if sc.direction == "bidirectional" and "vertical" not in record.components:
            raise ConfigError(f"record {sc.record!r} has no vertical component: a bidirectional run needs one")
        processing = scenario_processing(sc)
        motion = process_record(record, sc.pga_lateral_gal * GAL if columns == "single" else GAL, processing)
        if sc.direction == "lateral":
            motion = motion.lateral_only()

        def own_record(name: str) -> GroundMotion:
            zone_record = scenario_record(sc, name)
            if abs(zone_record.dt - record.dt) > 1e-9 * record.dt:
                raise ConfigError(f"scenario {sc.name}: zone record {name!r} has time step {zone_record.dt:g} s, "
                                  f"the scenario's record {sc.record!r} {record.dt:g} s: the zones' records "
                                  f"must share one time step")
            if sc.direction == "bidirectional" and "vertical" not in zone_record.components:
                raise ConfigError(f"scenario {sc.name}: zone record {name!r} has no vertical component: "
                                  f"a bidirectional run needs one")
            own = process_record(zone_record, None, processing)
            own = dataclasses.replace(own, acc=own.acc * motion.scale_factor, vel=own.vel * motion.scale_factor,
                                      disp=own.disp * motion.scale_factor, scale_factor=motion.scale_factor)
            return own.lateral_only() if sc.direction == "lateral" else own

        try:
            support = support_motion(motion, sc.excitation, span, own_record)
        except ValueError as exc:
            raise ConfigError(f"scenario {sc.name}: excitation {sc.excitation.model}: {exc}") from None
        arrival = {"onset": motion.arias_onset(0.05), "start": motion.record_start,
                   "time": motion.record_start + sc.arrival_time_s}[sc.arrival] + sc.arrival_offset_s
        start = arrival - sc.lead_in_s
        if not 0 <= start < motion.duration:
            raise ConfigError(f"scenario {sc.name}: the run would start at record time "
                              f"{start - motion.record_start:.3f} s, outside the processed motion "
                              f"(record {sc.record!r}, arrival offset {sc.arrival_offset_s:g} s)")
        return start_from_rest(support, start, sc.fade_in), arrival - motion.record_start, record, motion, start

    def _ground_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Superposition runs: the zones' ground sample of every step in every column,
        (n + 1, 12, k) each for acc, vel, disp (zone-major, then x, y, z): a member's lateral
        column carries its zones' x and z components, its vertical column their y component;
        column 0 (gravity) none."""
        n, k = self.n_steps + 1, self.n_columns
        table = np.zeros((3, n, len(ZONES), 3, k))
        parts = list(zip(self.supports, self.layout))
        if self.approach_split:
            parts += list(zip(self.approach_supports, self.approach_layout))
        for support, (lat, ver) in parts:
            m = min(n, support.npts)
            for q, series in enumerate(support.arrays()):
                table[q, :m, :, 0, lat] = series[:m, :, 0]
                table[q, :m, :, 2, lat] = series[:m, :, 2]
                if ver is not None:
                    table[q, :m, :, 1, ver] = series[:m, :, 1]
        table = table.reshape(3, n, 3 * len(ZONES), k)
        return table[0], table[1], table[2]

    def _padded_arrays(self, support) -> tuple:
        """acc, vel, disp (n + 1, 4, 3) of ``support`` over the run, at rest past its end."""
        n = self.n_steps + 1
        out = []
        for q in support.arrays():
            a = np.zeros((n,) + q.shape[1:])
            m = min(n, q.shape[0])
            a[:m] = q[:m]
            out.append(a)
        return tuple(out)

    def member_columns(self, X: np.ndarray, member: int = 0, approach_factor: float | None = None) -> np.ndarray:
        """Columns (gravity, lateral, vertical) of one member from an array (n, k, ...) of a
        superposition run: (n, 3, ...), the vertical column zero when the member has none.
        A run with ``approach_split`` combines the bridge's part and ``approach_factor`` [-]
        times the approaches' part (required there)."""
        lat, ver = self.layout[member]
        out = np.zeros(X.shape[:1] + (3,) + X.shape[2:])
        out[:, 0], out[:, 1] = X[:, 0], X[:, lat]
        if ver is not None:
            out[:, 2] = X[:, ver]
        if self.approach_split:
            if approach_factor is None:
                raise ValueError("an approach-split run needs the approach_factor to combine its columns")
            lat_a, ver_a = self.approach_layout[member]
            out[:, 1] += approach_factor * X[:, lat_a]
            if ver_a is not None:
                out[:, 2] += approach_factor * X[:, ver_a]
        elif approach_factor is not None:
            raise ValueError("approach_factor needs a run with approach_split=True")
        return out

    # ------------------------------------------------------------------ stepping
    def ground_sample(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(acc, vel, disp) of the scenario's record at step i (time i * dt), engine frame
        [SI], each (3,): under ``uniform`` the motion of every zone."""
        return self.motion.sample(i)

    def zone_sample(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(acc, vel, disp) of every zone's ground at step i, each (4, 3) (ZONES x x, y, z)."""
        return self.support.sample(i)

    def step(self, ground=None) -> StepResult:
        """Advance one step with the ground sample ``ground = (acc, vel, disp)`` at the new
        time: each the zones' (4, 3), or (3,) when the excitation is uniform (every zone
        alike); default: the scenario's own motion.  Returns that step's results (column 0
        for superposition runs: gravity only)."""
        acc, vel, disp = self._advance_balanced(ground)
        return self._result(acc, disp)

    def _advance_balanced(self, ground=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_advance`, then the energy balance's update (runs with energy=True)."""
        acc, vel, disp = self._advance(ground)
        if self.energy is not None:
            self.energy.update(self.system.seismic_force(*(np.asarray(g, dtype=float).reshape(-1)
                                                           for g in (acc, vel, disp))))
        return acc, vel, disp

    def _advance(self, ground=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step the coupled system once; returns the ground sample (acc, vel, disp) used."""
        if self.stepper is None:
            raise RuntimeError("this Simulation was made with build=False (planning only): it cannot step")
        if self.step_index >= self.n_steps:
            raise RuntimeError(f"the run has ended after {self.n_steps} steps")
        i = self.step_index + 1
        if self.columns == "superposition":
            if ground is not None:
                raise ValueError("a superposition run steps with its members' own ground motions")
            self.stepper.step(self._ground[0][i], self._ground[1][i], self._ground[2][i])
            self.step_index = i
            return self.ground_sample(i)
        if ground is None:
            acc, vel, disp = (q[i] for q in self._ground)
            self.stepper.step(acc, vel, disp)
            self.step_index = i
            return tuple(q.reshape(len(ZONES), 3) for q in (acc, vel, disp))
        else:
            acc, vel, disp = (np.asarray(g, dtype=float) for g in ground)
            if acc.shape == (3,) and not self.excitation.is_uniform:
                raise ValueError(f"a (3,) ground sample moves every zone alike, but the excitation is "
                                 f"{self.excitation.label()}: give the zones' (4, 3) samples")
            if acc.shape == (3,):
                acc, vel, disp = (np.broadcast_to(g, (len(ZONES), 3)) for g in (acc, vel, disp))
            if not acc.shape == vel.shape == disp.shape == (len(ZONES), 3):
                raise ValueError(f"ground sample: expected (acc, vel, disp) each (4, 3) by zone {ZONES} "
                                 f"or (3,) uniform, got {acc.shape}, {vel.shape}, {disp.shape}")
        self.stepper.step(acc.reshape(-1), vel.reshape(-1), disp.reshape(-1))
        self.step_index = i
        return acc, vel, disp

    def _result(self, acc, disp, *, initial: bool = False) -> StepResult:
        """Results of state column 0 (gravity + ground motion; gravity only in a
        superposition run, whose column 0 carries no ground motion).  A step of a single-column
        run with its force filter is written by :meth:`_recorder` into a one-row buffer, then
        copied out; the rest takes the general path below (the same numbers)."""
        if not initial:
            if getattr(self, "_step_row", None) is None:
                self._step_row = self._result_arrays(1)
                self._step_record = self._recorder(self._step_row)
            if self._step_record is not None:
                self._step_record(0, acc, disp)
                o = {k: v[0].copy() for k, v in self._step_row.items()}
                bridge = BridgeSample(o["md"][:3], o["ma"][:3], float(o["md"][3]), float(o["ma"][3]), float(o["bl"]),
                                      float(o["bv"]), o["kink"], o["reg"])
                return StepResult(self.step_index, self.step_index * self.dt, o["V"], o["H"], o["x"], o["yq"],
                                  o["syq"], o["lvl"], bridge, o["Vf"], o["Hf"])
        return self._general_result(acc, disp, initial=initial)

    def _general_result(self, acc, disp, *, initial: bool = False) -> StepResult:
        """:meth:`_result` computed result by result (any run; the recorder's reference)."""
        V, H = self.contact_forces()
        V0, H0 = V[0], H[0]
        if initial or not self.force_filter.enabled:
            Vf, Hf = (V0, H0) if initial else self.force_filter.step(V0, H0)
            res = safety.wheelset_yq(Vf, Hf)
        else:
            Vf, Hf, res = self._filtered_yq(V0, H0)
        st = self.stepper
        if self.columns != "single":
            acc, disp = np.zeros((len(ZONES), 3)), np.zeros((len(ZONES), 3))
        sys_ = self.system
        rows = self._output_rows()
        if rows is None:                                   # the general path: full-size state copies
            d0 = st.d[:, 0]
            md, ma = sys_.midspan_response(d0, st.ddd[:, 0])
            lat, ver = np.abs(sys_.ballast_relative_displacement(d0, np.asarray(disp, dtype=float)))
            regions = np.array([[lat[m].max(initial=0.0), ver[m].max(initial=0.0)] for m in self._region_masks])
            lat_max, ver_max, kink = float(lat.max()), float(ver.max()), sys_.abutment_kink(d0)
        else:
            md, ma, lat_max, ver_max, regions, kink = rows.outputs(st, disp)
        bridge = BridgeSample(md[:3], ma[:3] + sys_.midspan_quasi_static(acc), float(md[3]), float(ma[3]),
                              lat_max, ver_max, kink, regions)
        return StepResult(self.step_index, self.step_index * self.dt, V0, H0,
                          st.wheel_x(st.t), res.yq, res.syq, res.level, bridge, Vf, Hf)

    def _filtered_yq(self, V, H) -> tuple[np.ndarray, np.ndarray, safety.YQResult]:
        """``force_filter.step(V, H)`` and ``safety.wheelset_yq`` of the filtered forces in one
        compiled kernel (:func:`~vrbi_ros.engine.integration.kernels.filter_yq`: the same
        operations, bit-identical results)."""
        f = self.force_filter
        shape = f.V0.shape
        Vf, Hf, syq = np.empty(shape), np.empty(shape), np.empty(shape)
        yq, level, jump = np.empty(shape[:-1]), np.empty(shape[:-1], dtype=int), np.empty(shape[:-1], dtype=bool)
        ns = f.sos.shape[0]
        ok = kernels.filter_yq(f.sos, np.ascontiguousarray(V, dtype=float).reshape(-1),
                               np.ascontiguousarray(H, dtype=float).reshape(-1), f.V0.reshape(-1), f.H0.reshape(-1),
                               f._zv.reshape(ns, 2, -1), f._zh.reshape(ns, 2, -1), Vf.reshape(-1), Hf.reshape(-1),
                               yq.reshape(-1), level.reshape(-1), syq.reshape(-1), jump.reshape(-1),
                               safety.YQ_SAFE_LIMIT, safety.YQ_DERAILMENT_LIMIT)
        if not ok:
            return Vf, Hf, safety.wheelset_yq(Vf, Hf)          # raises: the forces are not finite
        return Vf, Hf, safety.YQResult(yq, level, syq, jump)

    def _output_rows(self) -> "_OutputRows | None":
        """The bridge outputs' rows of the part the stepper steps now (built when it changes),
        or None where they cannot be (a system without ballast rows)."""
        part = self.stepper._part
        cached = getattr(self, "_output_rows_cache", None)
        if cached is None or cached.part is not part:
            cached = self._output_rows_cache = _OutputRows.build(self.system, part, self.stepper.coef.a[0])
        return cached if cached.ok else None

    def disturb_vehicles(self, velocity) -> None:
        """Add ``velocity`` (broadcast to (cars, 15): car body and bogies' v, w, theta, phi, psi
        [m/s, rad/s]) to the cars' sprung velocities at t = 0, with their accelerations made
        consistent with their equations of motion again (a kick, e.g. a bogie-yaw rate, to
        watch a mode ring down).  Single-column runs, before the first step."""
        st = self.stepper
        if self.step_index != 0 or st.k != 1:
            raise RuntimeError("disturb_vehicles: a single-column run before its first step")
        a0, a1 = st.coef.a[:2]
        dv = np.broadcast_to(np.asarray(velocity, dtype=float), (self.scenario.cars, st.free.size))
        qf = st.qf[:, :, 0]
        qfd = st.qfd[:, :, 0] + dv
        qw, qwd, _ = (x[:, :, 0] for x in st._contact_state())
        qfdd = np.linalg.solve(st.Mff, (st.gf[None, :] - qfd @ st.Cff.T - qf @ st.Kff.T - qw @ st.Kfw.T
                                        - qwd @ st.Cfw.T).T).T
        st._Q[1, :, :, 0] = a0 * qf - qfdd
        st._Q[2, :, :, 0] = a1 * qf - qfd

    def record_window(self) -> dict:
        """The record time [s] (from the record's first sample) the run covers: its start (t = 0)
        and end, and when the head enters and the tail leaves the bridge (moving trains)."""
        m = self.processed_motion
        start = self.start_record_time_s - m.record_start
        out = {"start": float(start), "end": float(start + self.t_end)}
        if self.scenario.kind == "moving":
            span = self.tb_cfg.bridge.span
            out["head_enters_bridge"] = float(start - self.head0 / self.speed)
            out["tail_leaves_bridge"] = float(start + (span + self.train.length - self.head0) / self.speed)
        return out

    def window_peaks(self) -> dict:
        """PGA [m/s^2], PGV [m/s], PGD [m] of the scenario's processed record over the window
        the run covers (from the start to the end of the run), per component present."""
        m = self.processed_motion
        i0 = int(round(self.start_record_time_s / m.dt))
        sl = slice(i0, min(m.npts, i0 + self.n_steps + 1))
        from ..motion import AXIS
        return {c: {"pga": float(np.abs(m.acc[sl, AXIS[c]]).max()), "pgv": float(np.abs(m.vel[sl, AXIS[c]]).max()),
                    "pgd": float(np.abs(m.disp[sl, AXIS[c]]).max())} for c in m.components}

    def contact_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """V, H of every wheel in every state column: (k, cars, 4, 2) [N].

        The car's wheelset equations include its weight; a column whose gravity factor is
        g_k carries g_k times it (0 for the ground-motion columns of a superposition run)."""
        st, car = self.stepper, self.car
        a0, a1 = st.coef.a[:2]
        F = np.empty((st.k, st.n_vehicles, car._weight_forces.size))
        qw = [np.ascontiguousarray(x) for x in st._qw]
        kernels.contact_forces(st._Q, *qw, np.ascontiguousarray(st.free, dtype=np.int64),
                               np.ascontiguousarray(st.cdofs, dtype=np.int64), a0, a1, *car._force_maps,
                               car._weight_forces, np.ascontiguousarray(st.gravity, dtype=float), F)
        F = F.reshape(F.shape[:-1] + (2, 4, 2))                 # as Car.contact_forces of vehicle_state
        return F[..., 0, :, :], F[..., 1, :, :]

    def initial_result(self) -> StepResult:
        """The state at t = 0 (static equilibrium) in the form of a step result."""
        acc, _, disp = self.zone_sample(0)
        return self._result(acc, disp, initial=True)

    # ------------------------------------------------------------------ batch
    def run(self, progress=None) -> RunResult:
        """Run every remaining step; ``progress(i, n)`` is called after each step if given."""
        n = self.n_steps + 1
        out = self._result_arrays(n)
        t0 = _time.perf_counter()
        if self.step_index != 0:
            raise RuntimeError("run() starts from t = 0; this simulation has already been stepped")
        self._store(out, 0, self.initial_result())
        energy = None
        if self.energy is not None:
            from ..coupling.energy import ENERGY_TERMS
            energy = np.zeros((n, len(ENERGY_TERMS)))
            energy[0] = list(self.energy.start(self.system.seismic_force(
                *(g.reshape(-1) for g in self.zone_sample(0)))).values())
        record = self._recorder(out)
        for i in range(1, n):
            if record is None:
                self._store(out, i, self.step())
            else:
                acc, _, disp = self._advance_balanced()
                record(i, acc, disp)
            if energy is not None:
                energy[i] = list(self.energy.values().values())
            if progress is not None:
                progress(i, n - 1)
        if record is not None:                            # as _store: an unloaded wheel's inf as NaN
            out["syq"][1:][~np.isfinite(out["syq"][1:])] = np.nan
        t1 = _time.perf_counter()
        result = RunResult(np.arange(n) * self.dt, out["V"], out["H"], out["x"], out["yq"], out["syq"],
                           out["lvl"].astype(np.int8), out["md"], out["ma"], out["bl"], out["bv"], out["g"],
                           out["Vf"], out["Hf"], abutment_kink=out["kink"],
                           ballast_by_region=out["reg"], energy=energy, setup_s=self.setup_s, stepping_s=t1 - t0)
        result.summary = self.summary(result)
        self.save_setup()
        result.post_s = _time.perf_counter() - t1
        result.wall_time_s = result.setup_s + result.stepping_s + result.post_s
        result.summary.update(wall_time_s=result.wall_time_s, post_s=result.post_s)
        return result

    def _result_arrays(self, n: int) -> dict:
        """The arrays of n steps' results (:meth:`_store`, :meth:`_recorder`), zeros; the levels
        as integers."""
        C = self.scenario.cars
        out = {k: np.zeros(s) for k, s in (
            ("V", (n, C, 4, 2)), ("H", (n, C, 4, 2)), ("x", (n, C, 4)), ("yq", (n, C, 4)),
            ("syq", (n, C, 4, 2)), ("md", (n, 4)), ("ma", (n, 4)),
            ("bl", (n,)), ("bv", (n,)), ("g", (n, 3, 3)), ("Vf", (n, C, 4, 2)), ("Hf", (n, C, 4, 2)),
            ("kink", (n, 2, 2)), ("reg", (n, len(REGIONS), 2)))}
        out["lvl"] = np.zeros((n, C, 4), dtype=int)
        return out

    def _recorder(self, out):
        """A function ``record(i, acc, disp)`` that writes step i's results of the current state
        into the run's arrays ``out`` as ``_store(out, i, _result(acc, disp))`` does, with the
        same kernels in the same order (bit-identical), straight into the arrays' rows with no
        intermediate objects (but syq's inf, which :meth:`run` turns into NaN at the end); or None
        where :meth:`_result`'s general path is needed (superposition columns, the force filter
        off, a system without the output rows)."""
        if self.columns != "single" or not self.force_filter.enabled or self._output_rows() is None:
            return None
        st, car, f, sys_ = self.stepper, self.car, self.force_filter, self.system
        a0, a1 = st.coef.a[:2]
        C = st.n_vehicles
        F = np.empty((st.k, C, car._weight_forces.size))
        free = np.ascontiguousarray(st.free, dtype=np.int64)
        cdofs = np.ascontiguousarray(st.cdofs, dtype=np.int64)
        gravity = np.ascontiguousarray(st.gravity, dtype=float)
        ns = f.sos.shape[0]
        level = np.empty(f.V0.shape[:-1], dtype=int)
        jump = np.empty(f.V0.shape[:-1], dtype=bool)
        V, H, Vf, Hf, yq, syq = (out[k] for k in ("V", "H", "Vf", "Hf", "yq", "syq"))
        md, ma, kink, reg = out["md"], out["ma"], out["kink"], out["reg"]

        def record(i: int, acc, disp) -> None:
            rows = self._output_rows()                      # (rebuilt when the stepped part changes)
            if rows is None:
                self._store(out, i, self._general_result(acc, disp))
                return
            qw = [np.ascontiguousarray(x) for x in st._qw]
            kernels.contact_forces(st._Q, *qw, free, cdofs, a0, a1, *car._force_maps, car._weight_forces, gravity, F)
            Fc = F[0].reshape(C, 2, 4, 2)
            V[i], H[i] = Fc[:, 0], Fc[:, 1]
            if not kernels.filter_yq(f.sos, V[i].reshape(-1), H[i].reshape(-1), f.V0.reshape(-1), f.H0.reshape(-1),
                                     f._zv.reshape(ns, 2, -1), f._zh.reshape(ns, 2, -1), Vf[i].reshape(-1),
                                     Hf[i].reshape(-1), yq[i].reshape(-1), level.reshape(-1), syq[i].reshape(-1),
                                     jump.reshape(-1), safety.YQ_SAFE_LIMIT, safety.YQ_DERAILMENT_LIMIT):
                safety.wheelset_yq(Vf[i], Hf[i])                # raises: the forces are not finite
            out["lvl"][i] = level
            m_d, m_a, lat_max, ver_max, regions, k_ = rows.outputs(st, disp)
            md[i] = m_d
            ma[i, :3] = m_a[:3] + sys_.midspan_quasi_static(acc)
            ma[i, 3] = m_a[3]
            out["bl"][i], out["bv"][i] = lat_max, ver_max
            kink[i], reg[i] = k_, regions
            out["x"][i] = st.wheel_x(st.t)

        return record

    def _store(self, out, i, r: StepResult) -> None:
        out["V"][i], out["H"][i], out["x"][i] = r.vertical_force, r.lateral_force, r.wheelset_x
        out["Vf"][i], out["Hf"][i] = r.filtered_vertical_force, r.filtered_lateral_force
        out["yq"][i], out["syq"][i], out["lvl"][i] = r.yq, np.where(np.isfinite(r.syq), r.syq, np.nan), r.level
        b = r.bridge
        out["md"][i] = [*b.midspan_displacement, b.midspan_torsion]
        out["ma"][i] = [*b.midspan_acceleration, b.midspan_torsion_acceleration]
        out["bl"][i], out["bv"][i] = b.ballast_lateral, b.ballast_vertical
        out["kink"][i], out["reg"][i] = b.abutment_kink, b.ballast_by_region
        out["g"][i] = np.stack(self.ground_sample(i))

    def summary(self, r: RunResult) -> dict:
        """The JSON summary of a run (SI; keys as documented for ``vrbi simulate --json``).

        Cars and wheelsets are named by number, from 1 (``worst``, the criteria's places;
        :mod:`~vrbi_ros.engine.numbering`); ``max_yq_per_wheelset`` is an array, car-major."""
        sc = self.scenario
        tracker = safety.SafetyTracker(sc.cars)
        tracker.update_batch(r.time, r.filtered_vertical_force, r.filtered_lateral_force)
        s = tracker.summary()
        V1 = r.vertical_force[:, 0, 0, :]
        ballast_max, valid = safety.linear_validity(r.ballast_lateral)
        worst = {**numbering.place(s.car, s.wheelset), "time_s": s.time, "x_m": None}
        if s.time is not None and s.car is not None:
            i = int(round(s.time / self.dt))
            worst["x_m"] = float(r.wheelset_x[i, s.car, s.wheelset])
        report = self.criteria_report(r)
        kink = None if r.abutment_kink is None else np.abs(r.abutment_kink).max(axis=0)
        by_region = None if r.ballast_by_region is None else r.ballast_by_region.max(axis=0)
        return {
            "scenario": sc.name,
            "record": sc.record,
            "pga_lateral_gal": float(np.abs(self.processed_motion.acc[:, 2]).max() / GAL),
            "pga_vertical_gal": float(np.abs(self.processed_motion.acc[:, 1]).max() / GAL),
            "direction": sc.direction,
            "speed_kmh": sc.speed_kmh,
            "cars": sc.cars,
            "dt_s": self.dt,
            "steps": int(r.time.size - 1),
            "simulated_time_s": float(r.time[-1]),
            "wall_time_s": r.wall_time_s,
            "setup_s": r.setup_s,
            "stepping_s": r.stepping_s,
            "post_s": r.post_s,
            "cache": self.cache_status,
            "max_yq": float(s.max_yq),
            "level": s.level_name,
            "max_yq_per_wheelset": s.wheelset_max_yq.reshape(-1).tolist(),
            "worst": worst,
            "frame": ENGINE_FRAME,
            "excitation": {**self.excitation.describe(self.tb_cfg.bridge.span), "label": self.excitation.label(),
                           "fade_in_s": self.scenario.fade_in},
            "abutment_kink_m": None if kink is None else {
                side: {"lateral": float(kink[j, 0]), "vertical": float(kink[j, 1])}
                for j, side in enumerate(("left", "right"))},
            "ballast_by_zone": None if by_region is None else {
                region: {"max_lateral_m": float(by_region[j, 0]), "max_vertical_m": float(by_region[j, 1]),
                         "linear_validity": bool(by_region[j, 0] < safety.BALLAST_DISPLACEMENT_LIMIT)}
                for j, region in enumerate(REGIONS)},
            "ground_peaks": {"processed": self.processed_motion.peaks(), "run_window": self.window_peaks()},
            "processing": {"ormsby_corners_hz": list(self.processed_motion.corners),
                           "baseline_order": scenario_processing(self.scenario).baseline_order},
            "vehicle": self.car.config.name,
            "criteria": report,
            "tripped_first": criteria.first_tripped(report),
            "max_syq": float(s.max_syq),
            "jump": bool(s.jump),
            "static_wheel_load_n": float(self.car.static_wheel_load()),
            "yq_filter_hz": sc.yq_filter_hz,
            "min_vertical_contact_force_n": float(r.vertical_force.min()),
            "max_vertical_contact_force_n": float(r.vertical_force.max()),
            "wheelset1_vertical_force_n": {"left": [float(V1[:, 0].min()), float(V1[:, 0].max())],
                                           "right": [float(V1[:, 1].min()), float(V1[:, 1].max())]},
            "max_ballast_relative_displacement_m": ballast_max,
            "max_ballast_vertical_relative_displacement_m": float(r.ballast_vertical.max()),
            "linear_validity": bool(valid),
            "arrival_record_time_s": self.arrival_record_time_s,
            "record_window_s": self.record_window(),
            "energy": None if r.energy is None else energy_summary(r.energy),
            "outputs": [],
        }

    def criteria_report(self, r: RunResult) -> dict:
        """Every running-safety criterion of the run (:mod:`vrbi_ros.engine.criteria`) on the
        filtered wheel forces, with the static wheel loads of the start (t = 0) as Q0."""
        Vf, Hf = r.filtered_vertical_force, r.filtered_lateral_force
        tracker = criteria.CriteriaTracker(self.scenario.criteria, dt=self.dt, speed=self.speed, Q0=Vf[0],
                                           shape=Vf.shape[1:])
        tracker.update_batch(r.time, Vf, Hf, r.wheelset_x)
        r.criteria_signals = criteria.criterion_signals(Vf, Hf, cfg=self.scenario.criteria, dt=self.dt,
                                                        speed=self.speed, Q0=Vf[0])
        return tracker.report()

    def run_superposition(self, progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For ``columns="superposition"``: contact forces of the state columns over the
        whole run: times (n,), V and H (n, k, cars, 4, 2) [N].  Column 0 is gravity; the
        others are the members' lateral (and vertical) motions scaled to 1 gal lateral PGA
        (:attr:`layout`; one member: k = 3, gravity, lateral, vertical)."""
        if self.columns != "superposition":
            raise RuntimeError('run_superposition needs Simulation(..., columns="superposition")')
        if self.step_index != 0:
            raise RuntimeError("run_superposition() starts from t = 0; this simulation has already been stepped")
        n = self.n_steps + 1
        V = np.zeros((n, self.n_columns, self.scenario.cars, 4, 2))
        H = np.zeros_like(V)
        # only the forces are kept: the vehicle states of up to 256 steps are buffered and
        # turned into forces at once (Car.contact_forces is linear and vectorised over steps)
        st = self.stepper
        states = np.empty((3, min(n, 256), self.n_columns, self.scenario.cars, self.car.mass.shape[0]))
        gravity = st.gravity[:, None]
        first = 0
        for i in range(n):
            if i > 0:
                self._advance()
                if progress is not None:
                    progress(i, n - 1)
            for buffer, q in zip(states, st.vehicle_state()):
                buffer[i - first] = q
            if i - first + 1 == states.shape[1] or i == n - 1:
                m = i - first + 1
                V[first:i + 1], H[first:i + 1] = self.car.contact_forces(*states[:, :m], gravity=gravity)
                first = i + 1
        self.save_setup()
        return np.arange(n) * self.dt, V, H


class _OutputRows:
    """The bridge outputs of state column 0 (:class:`BridgeSample`) from the stepped part's
    state, on the rows they need only (no full-size copies of d and d''): the midspan and
    abutment-kink DOFs gathered from the part (a DOF outside it is at rest, 0), the ballast's
    rail-minus-support rows restricted to the part's columns (the columns left out multiply
    exact zeros) and grouped by region.  The same arithmetic as
    :meth:`~vrbi_ros.engine.track_bridge.system.TrackBridgeSystem.midspan_response`,
    ``ballast_relative_displacement`` and ``abutment_kink`` on the full-size state, so the same
    values (bit for bit: each row sums the same products in the same order)."""

    ok = False

    @classmethod
    def build(cls, system, part, a0: float) -> "_OutputRows":
        self = cls()
        self.part = part
        nb = system.ballast_lateral.shape[0]
        try:
            mid = np.asarray(system._midspan_idx)
            kink_nodes = system._kink_nodes
        except AttributeError:
            return self
        if nb == 0 or not hasattr(system, "ballast_lateral_support"):
            return self
        from ..elements.shape import V as V_, W as W_
        self.a0 = a0
        self.n = part.n
        ndof = system.ndof

        def at(full):                                      # part row of full DOFs (n: a zero entry)
            full = np.asarray(full, dtype=int)
            i = part.index[np.where(full < 0, full + ndof, full)]
            return np.where(i >= 0, i, part.n)

        valid = mid >= 0
        self.mid_pos = np.flatnonzero(valid)              # the midspan outputs the part can hold
        self.mid_rows = at(mid[valid])
        kink = []
        for name in ("left", "right"):
            inside, outside = kink_nodes[name]
            kink += [inside[W_], outside[W_], inside[V_], outside[V_]]
        self.kink_rows = at(kink)
        # ballast rows grouped by region (lateral then vertical), restricted to the part's columns
        order = np.concatenate([np.flatnonzero(system.ballast_region == r) for r in REGIONS])
        if order.size != nb:
            return self
        bounds = np.cumsum([0] + [int((system.ballast_region == r).sum()) for r in REGIONS])
        self.bounds = np.stack([bounds[:-1], bounds[1:]], axis=1).astype(np.int64)   # (regions, 2) rows
        cols = part.dofs
        B = sp.vstack([system.ballast_lateral.tocsr()[order][:, cols],
                       system.ballast_vertical.tocsr()[order][:, cols]], format="csr")
        B.sort_indices()
        # B as the kernel takes it (unsigned 32-bit indices, whatever scipy chose: no wrap-around checks)
        self.B_csr = (np.ascontiguousarray(B.indptr, dtype=np.uint32), np.ascontiguousarray(B.indices, dtype=np.uint32),
                      np.ascontiguousarray(B.data, dtype=float))
        self.S = np.ascontiguousarray(np.vstack([system.ballast_lateral_support[order],
                                                 system.ballast_vertical_support[order]]))
        self.nb = nb
        self.zoned = system.zoned
        self.ok = True
        return self

    def outputs(self, st, disp):
        """Midspan displacement and acceleration (4,), the ballast's maxima (lateral, vertical),
        by region (3, 2), and the abutment kink (2, 2) of state column 0."""
        n, nb = self.n, self.nb
        ug = np.asarray(disp, dtype=float)
        if ug.shape[0] == 3 and ug.shape[:2] != (len(ZONES), 3):         # uniform: the ground's own
            sub = np.empty(2 * nb)
            sub[:nb], sub[nb:] = ug[2], ug[1]
        else:
            sub = self.S @ self.zoned(ug)
        md, ma, kink, regions = np.empty(4), np.empty(4), np.empty((2, 2)), np.empty((len(self.bounds), 2))
        kernels.bridge_outputs(st._state(), n, self.a0, self.mid_pos, self.mid_rows, self.kink_rows, *self.B_csr,
                               sub, nb, self.bounds, md, ma, kink, regions)
        lat_max, ver_max = regions.max(axis=0)
        return md, ma, float(lat_max), float(ver_max), regions, kink


def energy_summary(E: np.ndarray) -> dict:
    """The energy balance of a run (:mod:`vrbi_ros.engine.coupling.energy`) for its summary:
    every term at the end [J], the balance's size (the largest sum of |terms| over the run) and
    the residual relative to it (the left-over of the moving-contact work, 0 at rest)."""
    from ..coupling.energy import ENERGY_TERMS

    idx = {k: i for i, k in enumerate(ENERGY_TERMS)}
    parts = [idx[k] for k in ENERGY_TERMS if k.startswith(("kinetic", "strain", "gravity", "dissipated",
                                                             "radiated", "work_ground"))]
    scale = float(np.abs(E[:, parts]).sum(axis=1).max())
    left = float(np.abs(E[:, idx["left_over"]]).max())
    return {"final_j": {k: float(E[-1, i]) for k, i in idx.items()}, "scale_j": scale,
            "max_abs_left_over_j": left, "relative_residual": left / scale if scale > 0 else 0.0,
            "terms": list(ENERGY_TERMS)}


def scenario_processing(sc: ScenarioConfig) -> ProcessingConfig:
    """How the scenario's record is processed: the record's settings (registry) with the
    scenario's ``ormsby_corners_hz`` and ``baseline_order`` over them, at the solver step."""
    from ..records import processing_config
    try:
        return processing_config(sc.record, sc.dt_s, corners=sc.ormsby_corners_hz, baseline_order=sc.baseline_order)
    except ValueError as exc:
        raise ConfigError(f"scenario {sc.name}: record processing: {exc}") from None


#: scenario fields a member of a superposition run may change (its ground motion only)
MEMBER_FIELDS = ("name", "record", "pga_lateral_gal", "direction", "arrival", "arrival_time_s", "arrival_offset_s")


def _check_member(base: ScenarioConfig, member: ScenarioConfig) -> None:
    """A member shares everything but its ground motion with the run's scenario."""
    a, b = dataclasses.asdict(base), dataclasses.asdict(member)
    diff = sorted(k for k in a if k not in MEMBER_FIELDS and a[k] != b[k])
    if diff:
        raise ValueError(f"members of one superposition run may differ only in their ground motion "
                         f"({', '.join(MEMBER_FIELDS[1:])}); member {member.name!r} (record {member.record!r}) "
                         f"also changes {', '.join(diff)}")
