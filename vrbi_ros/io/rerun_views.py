"""The run in Rerun: one adapter that turns vrbi messages into the prepared views.

:class:`RerunViews` takes decoded vrbi messages -- rclpy messages, ``mcap_ros2`` decoded
messages or plain dicts with the same field names -- and logs them on a single timeline,
``sim_time`` (a duration, from each message's ``time_s``).  Entity tree:

``yq/car_CC/wheelset_W``           YQ of every wheelset [-], plus ``yq/limits/possible_derailment``
                                   (1.5) and ``yq/limits/derailment`` (2.0) drawn as lines
``forces/vertical/car_CC/wheelset_W``   V of the (left, right) wheels [N], compression > 0
``forces/lateral/car_CC/wheelset_W``    H of the (left, right) wheels [N], + to the left (REP 103)
``ground/acceleration|velocity|displacement``   x, y, z [m/s^2 | m/s | m]
``bridge/midspan/displacement|acceleration``    x, y, z [m | m/s^2]; ``bridge/midspan/torsion`` [rad]
``bridge/ballast/relative_displacement``  max, lateral, vertical [m], and ``bridge/ballast/limit`` (2 mm)
``bridge/deck``, ``bridge/piers``, ``bridge/track``   3-D deck segments, piers, rails
``train/car_CC``                   3-D car body box, ``train/car_CC/wheelsets`` its wheelsets (points)
``run/info``                       RunInfo as a Markdown TextDocument (static; with the excitation
                                   model: uniform, fixed-approaches, wave-passage, zones)
``run/status``                     TextLog: every DerailmentStatus (with the criterion that
                                   tripped first) and EndOfStream
``criteria/<name>``                each running-safety criterion (yq, wheel_yq, yq_duration,
                                   unloading, lift_off): its peak so far and its limit (RunInfo's)

CC and W are the car and wheelset numbers from 1, as every output has them: ``car_01`` is the
leading car, ``wheelset_1`` .. ``wheelset_4`` its wheelsets front to rear (``yq/car_03/wheelset_2``
is what the summary calls car 3, wheelset 2); the status log and the 3-D labels name them alike.

3-D view.  Rerun's 3-D space is REP 103 itself (x along the track in the direction of travel,
y left, z up: ``ViewCoordinates.FLU``, right-handed, z up), so no axis is converted; the rail
level of the deck is z = 0 and x = 0 is the entry bearing of the span.  The messages carry
the girder's midspan displacement and torsion only, so the deck is drawn as segments
following the first-mode shape ``sin(pi x / L)`` scaled to the midspan values, and each car
body rides on the deck at its position; every displacement and rotation is multiplied by
``magnification``.  Cars and wheelsets are green / orange / red by level (safe / possible
derailment / derailment).

Scalars are buffered and sent as columns (``send_columns``) every ``batch_rows`` messages or
``max_latency_s`` of wall time (live sinks only: a recording written to a file alone is sent
in large batches and at the end), so a live run of hundreds of steps per second stays cheap;
the 3-D scene is drawn every ``scene_interval_s`` of simulated time, its frames buffered and
sent as columns with the scalars (one ``send_columns`` per scene entity and batch instead of
one ``log`` per entity and frame; the recording holds the same rows).

:func:`bag_to_rrd` rebuilds the same views from an MCAP bag with no ROS graph running.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from vrbi_ros.engine.criteria import CRITERIA
from vrbi_ros.engine.numbering import NO_PLACE, flat_place, number
from vrbi_ros.engine.safety import BALLAST_DISPLACEMENT_LIMIT, YQ_DERAILMENT_LIMIT, YQ_SAFE_LIMIT

__all__ = [
    "TIMELINE", "LEVEL_COLORS", "SceneGeometry", "RerunViews", "make_blueprint", "log_bag",
    "bag_to_rrd", "VIEW_TYPES", "DEFAULT_MAGNIFICATION",
]

TIMELINE = "sim_time"
APPLICATION_ID = "vrbi_ros"
LEVEL_COLORS = {0: (46, 170, 80), 1: (255, 150, 0), 2: (220, 30, 30)}   # safe, possible, derailment
LEVEL_NAMES = {0: "safe", 1: "possible derailment", 2: "derailment"}
VIEW_TYPES = ("RunInfo", "GroundMotion", "ContactForces", "WheelsetSafety", "BridgeState",
              "DerailmentStatus", "EndOfStream")
_XYZ = ["x", "y", "z"]
_SIDES = ["left", "right"]
DEFAULT_MAGNIFICATION = 500.0   # [-] 0.3 mm of lateral midspan motion (80 gal) is drawn as 15 cm
FILE_BATCH_ROWS = 2000          # [-] messages per batch when the recording only goes to a file


@dataclass(frozen=True)
class SceneGeometry:
    """Sizes of the 3-D scene [m]; defaults are those of config/track_bridge.yaml and
    config/vehicles/shinkansen300.yaml (a 30 m box girder, 25 m cars)."""
    span_m: float = 30.0              # [m] deck length between the bearings, x = 0 at the entry
    deck_width_m: float = 13.0        # [m] box girder width
    deck_depth_m: float = 2.5         # [m] girder depth (drawing only)
    deck_segments: int = 15           # [-] boxes the deck is drawn with
    pier_height_m: float = 8.0        # [m] below the girder (drawing only)
    approach_m: float = 400.0         # [m] rails drawn before the bridge (the train waits there)
    departure_m: float = 500.0        # [m] rails drawn after the bridge (the train leaves there)
    track_offset_m: float = -2.25     # [m] y of the centreline of the track the train runs on (A)
    gauge_m: float = 1.5              # [m] contact-point spacing of the rails
    car_length_m: float = 24.5        # [m] car body (25 m pitch, a 0.5 m gap drawn)
    car_width_m: float = 3.4          # [m]
    car_height_m: float = 3.6         # [m]
    car_floor_m: float = 1.0          # [m] body underside above the rail
    car_front_overhang_m: float = 2.5  # [m] head of the car body ahead of its first wheelset

    def __post_init__(self):
        for name in ("span_m", "deck_width_m", "deck_depth_m", "car_length_m", "car_width_m",
                     "car_height_m", "gauge_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SceneGeometry.{name} must be > 0 m, got {getattr(self, name)}")
        if self.deck_segments < 1:
            raise ValueError(f"SceneGeometry.deck_segments must be >= 1, got {self.deck_segments}")

    def deck_shape(self, x) -> np.ndarray:
        """First-mode shape of the simply supported span, 0 off the deck [-]."""
        x = np.asarray(x, dtype=float)
        inside = (x >= 0.0) & (x <= self.span_m)
        return np.where(inside, np.sin(np.pi * np.clip(x, 0.0, self.span_m) / self.span_m), 0.0)


def make_blueprint(magnification: float = DEFAULT_MAGNIFICATION) -> rrb.Blueprint:
    """The layout: 3-D view and YQ on top (the story at first look), the signals below."""
    limits = f"{YQ_SAFE_LIMIT:g} possible derailment, {YQ_DERAILMENT_LIMIT:g} derailment"
    scene = rrb.Spatial3DView(
        name=f"Train on the bridge (displacements x{magnification:g}; green safe, orange possible, red derailment)",
        origin="/",
        contents=["+ /bridge/deck/**", "+ /bridge/piers/**", "+ /bridge/track/**", "+ /train/**"],
        eye_controls=rrb.EyeControls3D(position=(-35.0, -55.0, 28.0), look_target=(15.0, 0.0, 0.0),
                                       eye_up=(0.0, 0.0, 1.0)),
    )
    yq = rrb.TimeSeriesView(name=f"YQ per wheelset ({limits})", origin="/yq",
                            axis_y=rrb.ScalarAxis(range=(0.0, 2.5)),
                            plot_legend=rrb.PlotLegend(visible=False))
    forces = rrb.Tabs(
        rrb.TimeSeriesView(name="Vertical contact forces V [N]", origin="/forces/vertical",
                           plot_legend=rrb.PlotLegend(visible=False)),
        rrb.TimeSeriesView(name="Lateral contact forces H [N]", origin="/forces/lateral",
                           plot_legend=rrb.PlotLegend(visible=False)),
        name="Contact forces")
    ground = rrb.Tabs(
        rrb.TimeSeriesView(name="Ground acceleration [m/s^2]", origin="/ground/acceleration"),
        rrb.TimeSeriesView(name="Ground velocity [m/s]", origin="/ground/velocity"),
        rrb.TimeSeriesView(name="Ground displacement [m]", origin="/ground/displacement"),
        name="Ground motion")
    bridge = rrb.Tabs(
        rrb.TimeSeriesView(name="Midspan displacement [m]", origin="/bridge/midspan/displacement"),
        rrb.TimeSeriesView(name="Midspan acceleration [m/s^2]", origin="/bridge/midspan/acceleration"),
        rrb.TimeSeriesView(name="Midspan torsion [rad]", origin="/bridge/midspan/torsion"),
        rrb.TimeSeriesView(name="Ballast relative displacement [m] (2 mm limit)", origin="/bridge/ballast"),
        name="Bridge")
    run = rrb.Tabs(rrb.TextLogView(name="Status", origin="/run/status"),
                   rrb.TimeSeriesView(name="Running-safety criteria: peak so far and limit", origin="/criteria"),
                   rrb.TextDocumentView(name="Run", origin="/run/info"), name="Run")
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(scene, yq, column_shares=[3, 2]),
            rrb.Horizontal(forces, ground, bridge, run, column_shares=[1, 1, 1, 1]),
            row_shares=[3, 2]),
        collapse_panels=True,
    )


class _Columns:
    """Buffered scalar rows of one entity, sent with send_columns."""

    __slots__ = ("entity", "times", "values")

    def __init__(self, entity: str):
        self.entity, self.times, self.values = entity, [], []


class _Block:
    """Buffered scalar rows of several entities logged together (one per wheelset), each row an
    (entities, k) array: split into one send_columns per entity when sent."""

    __slots__ = ("entities", "times", "values")

    def __init__(self, entities: tuple):
        self.entities, self.times, self.values = entities, [], []


class _SceneFrames:
    """Buffered 3-D frames (deck, car bodies, wheelsets), sent with send_columns: per frame the
    time, the deck's segment centres and rolls, and per car its body centre, roll and worst level
    and its wheelsets' points and levels."""

    __slots__ = ("times", "deck_centers", "deck_roll", "car_centers", "car_roll", "car_level",
                 "wheel_points", "wheel_level")

    def __init__(self):
        self.times, self.deck_centers, self.deck_roll = [], [], []
        self.car_centers, self.car_roll, self.car_level, self.wheel_points, self.wheel_level = [], [], [], [], []


class RerunViews:
    """Logs vrbi messages into a Rerun recording as the prepared views (module docstring).

    Parameters
    ----------
    recording : rr.RecordingStream
        Where to log; its sinks are the caller's business (see :meth:`create`).
    geometry : SceneGeometry
    magnification : float
        [-] factor on every displacement and rotation drawn in the 3-D view.
    scene_interval_s : float
        [s] simulated time between two 3-D frames.
    batch_rows : int
        Scalar messages buffered before they are sent as columns.
    max_latency_s : float or None
        [s] wall time after which buffered scalars and frames are sent anyway (live viewing);
        None: only when ``batch_rows`` are buffered, before a status text and at the end.
    """

    def __init__(self, recording: rr.RecordingStream, *, geometry: SceneGeometry = SceneGeometry(),
                 magnification: float = DEFAULT_MAGNIFICATION, scene_interval_s: float = 0.02, batch_rows: int = 200,
                 max_latency_s: float | None = 0.25):
        _check_options(magnification, scene_interval_s)
        self.rec = recording
        self.geometry = geometry
        self.magnification = float(magnification)
        self.scene_interval_s = float(scene_interval_s)
        self.batch_rows = max(1, int(batch_rows))
        self.max_latency_s = None if max_latency_s is None else float(max_latency_s)
        self.counts: dict[str, int] = {}          # message type -> messages logged
        self._columns: dict[str, _Columns] = {}
        self._blocks: dict[tuple, _Block] = {}
        self._buffered = 0                            # messages whose scalars are buffered
        self._oldest: float | None = None             # monotonic time of the oldest of them
        self._styled: set[str] = set()
        self._run_info_text: str | None = None
        self._criteria_limits: dict[str, float] = {}  # RunInfo's criteria_json
        self._positions: np.ndarray | None = None     # [m] wheelset x, latest ContactForces
        self._cars = self._per_car = 0
        self._levels: np.ndarray | None = None        # latest per-wheelset level
        self._bridge = np.zeros(4)                    # midspan y, z [m], torsion [rad], x [m]
        self._last_scene: float | None = None
        self._scene_time: float | None = None
        self._frames = _SceneFrames()                 # 3-D frames not sent yet
        self._processes: list[subprocess.Popen] = []
        self.server_uri: str | None = None
        self.closed = False
        self.rec.set_log_time_enabled(False)           # one timeline: sim_time
        self._log_static_scene()

    # -- construction with sinks

    @classmethod
    def create(cls, *, rrd_path: str | Path | None = None, serve: bool = False, spawn: bool = False,
               bind: str = "127.0.0.1", grpc_port: int = 9876, web_port: int = 0,
               application_id: str = APPLICATION_ID, recording_id: str | None = None,
               **options: Any) -> RerunViews:
        """A recording with the requested sinks, the blueprint sent, and the views on it.

        ``rrd_path``: write a ``.rrd`` (rr.FileSink).  ``serve``: host a gRPC server on
        ``bind``:``grpc_port`` (default 127.0.0.1 only: ``bind="0.0.0.0"`` exposes it to the
        network on purpose); ``web_port`` > 0 also serves the web viewer there, bound to
        ``bind`` too (a ``rerun --serve-web`` child process).  ``spawn``: start a native viewer
        (a ``rerun`` child, bound to ``bind``).  ``options`` go to the constructor.
        """
        if not (rrd_path or serve or spawn):
            raise ValueError("RerunViews.create: nothing to log to (give rrd_path, serve or spawn)")
        if web_port and not serve:
            raise ValueError("RerunViews.create: web_port needs serve=True (the web viewer reads the gRPC server)")
        _check_options(options.get("magnification", DEFAULT_MAGNIFICATION), options.get("scene_interval_s", 0.02))
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        sinks: list[Any] = []
        processes: list[subprocess.Popen] = []
        if rrd_path:
            Path(rrd_path).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(rrd_path)))
        server_uri = None
        if serve:
            server = rr.GrpcServerSink(bind_ip=bind, port=int(grpc_port))
            sinks.append(server)
            server_uri = _connect_uri(bind, int(grpc_port))
        try:
            if spawn and server_uri:
                processes.append(_start_rerun(["--bind", bind, server_uri]))
            elif spawn:
                processes.append(_start_rerun(["--bind", bind, "--port", str(int(grpc_port)),
                                               "--expect-data-soon"]))
                _wait_for_port(_loopback(bind), int(grpc_port), processes[-1])
                sinks.append(rr.GrpcSink(_connect_uri(bind, int(grpc_port))))
            rec.set_sinks(*sinks, default_blueprint=make_blueprint(options.get("magnification", DEFAULT_MAGNIFICATION)))
            if web_port:
                processes.append(_start_rerun(["--serve-web", "--bind", bind, "--web-viewer-port",
                                               str(int(web_port)), server_uri]))
        except BaseException:
            _stop(processes)
            raise
        if not (serve or spawn):                  # a file only: nobody watches, send in large batches
            options.setdefault("batch_rows", FILE_BATCH_ROWS)
            options.setdefault("max_latency_s", None)
        views = cls(rec, **options)
        views._processes = processes
        views.server_uri = server_uri
        return views

    # -- dispatch

    def log_message(self, type_name: str, msg: Any) -> bool:
        """Log ``msg`` of type ``type_name`` (``GroundMotion`` or ``vrbi_msgs/msg/GroundMotion``);
        False (nothing logged) for a type the views do not show."""
        short = type_name.rsplit("/", 1)[-1]
        handler = getattr(self, f"log_{_snake(short)}", None) if short in VIEW_TYPES else None
        if handler is None:
            return False
        handler(msg)
        return True

    # -- per message type

    def log_run_info(self, msg: Any) -> None:
        """RunInfo -> ``run/info`` (static Markdown), logged again only if it changed."""
        fields = [("run", "run_id", ""), ("scenario", "scenario", ""), ("record", "record", ""),
                  ("PGA lateral", "pga_lateral_gal", " gal"), ("PGA vertical", "pga_vertical_gal", " gal"),
                  ("direction", "direction", ""), ("excitation", "excitation", ""),
                  ("speed", "speed_kmh", " km/h"), ("cars", "cars", ""),
                  ("time step", "dt_s", " s"), ("duration", "duration_s", " s"),
                  ("software", "software_version", "")]
        fields.insert(8, ("vehicle", "vehicle", ""))
        lines = ["# vrbi_ros run", "", "| | |", "|---|---|"]
        lines += [f"| {label} | {_get(msg, key, '')}{unit} |" for label, key, unit in fields]
        lines += ["", f"YQ limits: {YQ_SAFE_LIMIT:g} possible derailment, {YQ_DERAILMENT_LIMIT:g} derailment. "
                  f"3-D displacements magnified x{self.magnification:g}."]
        try:
            limits = json.loads(_get(msg, "criteria_json", "") or "{}")
        except ValueError:
            limits = {}
        self._criteria_limits = {c: float(limits[c]) for c in CRITERIA if isinstance(limits.get(c), (int, float))}
        if limits:
            lines += ["", "Running-safety criteria limits: "
                      + ", ".join(f"{k} {v:g}" for k, v in limits.items() if isinstance(v, (int, float))) + "."]
        text = "\n".join(lines)
        self._count("RunInfo")
        if text != self._run_info_text:
            self._run_info_text = text
            self.rec.log("run/info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_ground_motion(self, msg: Any) -> None:
        t = float(_get(msg, "time_s"))
        self._row("ground/acceleration", t, _vec(_get(msg, "acceleration")), names=[f"{a} [m/s^2]" for a in _XYZ])
        self._row("ground/velocity", t, _vec(_get(msg, "velocity")), names=[f"{a} [m/s]" for a in _XYZ])
        self._row("ground/displacement", t, _vec(_get(msg, "displacement")), names=[f"{a} [m]" for a in _XYZ])
        self._count("GroundMotion")

    def log_contact_forces(self, msg: Any) -> None:
        t = float(_get(msg, "time_s"))
        cars, per_car = int(_get(msg, "cars")), int(_get(msg, "wheelsets_per_car"))
        n = cars * per_car
        vertical = _array(_get(msg, "vertical_force_n")).reshape(n, 2)
        lateral = _array(_get(msg, "lateral_force_n")).reshape(n, 2)
        self._rows(_wheelset_entities("forces/vertical", n, per_car), t, vertical,
                   names=[f"V {s} [N]" for s in _SIDES])
        self._rows(_wheelset_entities("forces/lateral", n, per_car), t, lateral,
                   names=[f"H {s} [N]" for s in _SIDES])
        self._positions = _array(_get(msg, "wheelset_position_m"))[:n]
        self._cars, self._per_car = cars, per_car
        self._count("ContactForces")

    def log_wheelset_safety(self, msg: Any) -> None:
        t = float(_get(msg, "time_s"))
        cars, per_car = int(_get(msg, "cars")), int(_get(msg, "wheelsets_per_car"))
        n = cars * per_car
        yq = _array(_get(msg, "yq"))[:n]
        self._rows(_wheelset_entities("yq", n, per_car), t, yq.reshape(n, 1))
        self._row("yq/limits/possible_derailment", t, [YQ_SAFE_LIMIT],
                  names=[f"possible derailment ({YQ_SAFE_LIMIT:g})"], color=LEVEL_COLORS[1], width=2.0)
        self._row("yq/limits/derailment", t, [YQ_DERAILMENT_LIMIT],
                  names=[f"derailment ({YQ_DERAILMENT_LIMIT:g})"], color=LEVEL_COLORS[2], width=2.0)
        peaks = _array(_get(msg, "criteria_peak_so_far", ()))
        if peaks.size == len(CRITERIA):                # the criteria's running peaks, against their limits
            for name, peak in zip(CRITERIA, peaks):
                limit = self._criteria_limits.get(name, float("nan"))
                self._row(f"criteria/{name}", t, [peak, limit], names=[f"{name} peak so far", f"{name} limit"])
        self._levels = _array(_get(msg, "level"), dtype=np.int64)[:n]
        self._cars, self._per_car = cars, per_car
        self._count("WheelsetSafety")
        self._maybe_scene(t)

    def log_bridge_state(self, msg: Any) -> None:
        t = float(_get(msg, "time_s"))
        disp, acc = _vec(_get(msg, "midspan_displacement")), _vec(_get(msg, "midspan_acceleration"))
        self._row("bridge/midspan/displacement", t, disp, names=[f"{a} [m]" for a in _XYZ])
        self._row("bridge/midspan/acceleration", t, acc, names=[f"{a} [m/s^2]" for a in _XYZ])
        self._row("bridge/midspan/torsion", t,
                  [float(_get(msg, "midspan_torsion_rad")), float(_get(msg, "midspan_torsion_acceleration_radps2"))],
                  names=["torsion [rad]", "torsion acceleration [rad/s^2]"])
        self._row("bridge/ballast/relative_displacement", t,
                  [float(_get(msg, "max_ballast_relative_displacement_m")),
                   float(_get(msg, "max_ballast_lateral_relative_displacement_m")),
                   float(_get(msg, "max_ballast_vertical_relative_displacement_m"))],
                  names=["max [m]", "lateral [m]", "vertical [m]"])
        self._row("bridge/ballast/limit", t, [BALLAST_DISPLACEMENT_LIMIT],
                  names=[f"DS-804 limit ({BALLAST_DISPLACEMENT_LIMIT * 1e3:g} mm)"], color=LEVEL_COLORS[2], width=2.0)
        self._bridge = np.array([disp[1], disp[2], float(_get(msg, "midspan_torsion_rad")), disp[0]])
        self._count("BridgeState")

    def log_derailment_status(self, msg: Any) -> None:
        level = int(_get(msg, "level"))
        t_now = float(_get(msg, "current_time_s", _get(msg, "time_s")))
        car, wheelset = int(_get(msg, "car")), int(_get(msg, "wheelset"))     # numbers from 1 (0: none yet)
        where = f", car {car} wheelset {wheelset}" if NO_PLACE not in (car, wheelset) else ""
        text = (f"{LEVEL_NAMES.get(level, level)}: max YQ {float(_get(msg, 'max_yq')):.3f} at "
                f"t = {float(_get(msg, 'time_s')):.3f} s{where}"
                + ("; wheel lift (V <= 0) seen" if _get(msg, "jump_detected", False) else ""))
        tripped = _get(msg, "tripped_first", "") or ""
        if tripped:
            text += f"; {tripped} tripped first, at t = {float(_get(msg, 'tripped_first_time_s')):.3f} s"
        self._flush_columns()                          # keep the text log after the data it describes
        self.rec.set_time(TIMELINE, duration=t_now)
        self.rec.log("run/status", rr.TextLog(text, level=["INFO", "WARN", "ERROR"][min(max(level, 0), 2)],
                                               color=LEVEL_COLORS.get(level)))
        self._count("DerailmentStatus")

    def log_end_of_stream(self, msg: Any) -> None:
        t = float(_get(msg, "time_s"))
        text = (f"end of stream {_get(msg, 'topic', '') or '(unnamed)'}: {int(_get(msg, 'total_count'))} samples, "
                f"last seq {int(_get(msg, 'last_seq'))} ({_get(msg, 'reason', '')})")
        self._flush_columns()
        self.rec.set_time(TIMELINE, duration=t)
        self.rec.log("run/status", rr.TextLog(text, level="INFO"))
        self._count("EndOfStream")

    # -- flushing

    def flush(self) -> None:
        """Send everything buffered (scalars and a last 3-D frame) to the sinks."""
        if self._last_scene is not None and self._scene_time is not None and self._scene_time > self._last_scene:
            self._log_scene(self._scene_time)
        self._flush_columns()
        self.rec.flush()

    def poll(self) -> None:
        """Send buffered scalars if they are older than ``max_latency_s`` (call from a timer)."""
        if self._oldest is not None and self.max_latency_s is not None \
                and time.monotonic() - self._oldest >= self.max_latency_s:
            self._flush_columns()

    def close(self, linger_s: float = 0.0) -> None:
        """Flush, keep any server up ``linger_s`` [s] more, then end the recording and children."""
        if self.closed:
            return
        self.flush()
        if linger_s > 0:
            time.sleep(linger_s)
        self.rec.disconnect()
        _stop(self._processes)
        self.closed = True

    def __enter__(self) -> RerunViews:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals: scalars

    def _row(self, entity: str, t: float, values, *, names=None, color=None, width=None) -> None:
        if entity not in self._styled:
            self._styled.add(entity)
            style = {}
            if names is not None:
                style["names"] = names
            if color is not None:
                style["colors"] = [color] * len(names or [0])
            if width is not None:
                style["widths"] = [width] * len(names or [0])
            if style:
                self.rec.log(entity, rr.SeriesLines(**style), static=True)
        columns = self._columns.get(entity)
        if columns is None:
            columns = self._columns[entity] = _Columns(entity)
        columns.times.append(t)
        columns.values.append(np.asarray(values, dtype=float).ravel())
        if self._oldest is None:
            self._oldest = time.monotonic()

    def _rows(self, entities: tuple, t: float, values, *, names=None) -> None:
        """One row of each of ``entities`` (row i of ``values``, shape (entities, k)), as :meth:`_row`
        for each but buffered as one array."""
        block = self._blocks.get(entities)
        if block is None:
            if names is not None:
                for entity in entities:
                    if entity not in self._styled:
                        self._styled.add(entity)
                        self.rec.log(entity, rr.SeriesLines(names=names), static=True)
            block = self._blocks[entities] = _Block(entities)
        block.times.append(t)
        block.values.append(np.asarray(values, dtype=float).reshape(len(entities), -1))
        if self._oldest is None:
            self._oldest = time.monotonic()

    def _count(self, type_name: str) -> None:
        """One more message of ``type_name`` logged; sends the scalars when a batch is full."""
        self.counts[type_name] = self.counts.get(type_name, 0) + 1
        self._buffered += 1
        if self._buffered >= self.batch_rows or (
                self._oldest is not None and self.max_latency_s is not None
                and time.monotonic() - self._oldest >= self.max_latency_s):
            self._flush_columns()

    def _flush_columns(self) -> None:
        for columns in self._columns.values():
            if not columns.times:
                continue
            values = np.vstack(columns.values)
            self.rec.send_columns(
                columns.entity,
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(columns.times, dtype=float))],
                columns=rr.Scalars.columns(scalars=values[:, 0] if values.shape[1] == 1 else values))
            columns.times, columns.values = [], []
        for block in self._blocks.values():
            if not block.times:
                continue
            values = np.stack(block.values)               # (rows, entities, k)
            index = [rr.TimeColumn(TIMELINE, duration=np.asarray(block.times, dtype=float))]
            for i, entity in enumerate(block.entities):
                column = values[:, i, 0] if values.shape[2] == 1 else values[:, i, :]
                self.rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=column))
            block.times, block.values = [], []
        self._flush_frames()
        self._buffered = 0
        self._oldest = None

    # -- internals: 3-D scene

    def _log_static_scene(self) -> None:
        g = self.geometry
        self.rec.log("/", rr.ViewCoordinates.FLU, static=True)
        piers_x = [0.0, g.span_m]
        self.rec.log("bridge/piers", rr.Boxes3D(
            centers=[(x, 0.0, -g.deck_depth_m - g.pier_height_m / 2) for x in piers_x],
            half_sizes=[(1.0, g.deck_width_m * 0.3, g.pier_height_m / 2)] * 2,
            colors=[(150, 150, 150)] * 2, fill_mode=rr.components.FillMode.Solid), static=True)
        y_rails = [g.track_offset_m + g.gauge_m / 2, g.track_offset_m - g.gauge_m / 2]
        start, end = -g.approach_m, g.span_m + g.departure_m
        self.rec.log("bridge/track", rr.LineStrips3D(
            [[(start, y, 0.0), (0.0, y, 0.0)] for y in y_rails] + [[(g.span_m, y, 0.0), (end, y, 0.0)] for y in y_rails],
            colors=[(90, 90, 90)], radii=[0.05]), static=True)
        self.rec.set_time(TIMELINE, duration=0.0)
        self._log_deck()                               # the deck at rest until the first frame

    def _deck_offsets(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Magnified lateral [m], vertical [m] offsets and roll [rad] of the deck at ``x``."""
        shape = self.geometry.deck_shape(x) * self.magnification
        return shape * self._bridge[0], shape * self._bridge[1], shape * self._bridge[2]

    def _deck_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Segment centres (S, 3) and rolls (S,) [rad] of the deck as it is now."""
        g = self.geometry
        length = g.span_m / g.deck_segments
        x = (np.arange(g.deck_segments) + 0.5) * length
        dy, dz, roll = self._deck_offsets(x)
        return np.column_stack([x, dy, dz - g.deck_depth_m / 2]), roll

    def _deck_half_sizes(self) -> list:
        g = self.geometry
        return [(g.span_m / g.deck_segments / 2, g.deck_width_m / 2, g.deck_depth_m / 2)] * g.deck_segments

    def _log_deck(self) -> None:
        """The deck at rest at t = 0, until the first frame; sent as columns like the frames, so that
        the chunks keep their time order."""
        centers, roll = self._deck_frame()
        self._send_deck([0.0], [centers], [roll])

    def _send_deck(self, times, centers, rolls) -> None:
        g = self.geometry
        n = len(times)
        self.rec.send_columns("bridge/deck", indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype=float))],
                              columns=[
            *rr.Boxes3D.columns(centers=np.concatenate(centers), half_sizes=self._deck_half_sizes() * n,
                                rotation_axis_angles=_roll_rotations(np.concatenate(rolls)),
                                colors=[(185, 185, 195)] * (g.deck_segments * n)).partition([g.deck_segments] * n),
            *rr.Boxes3D.columns(fill_mode=[rr.components.FillMode.Solid] * n)])

    def _maybe_scene(self, t: float) -> None:
        self._scene_time = t
        if self._last_scene is None or t - self._last_scene >= self.scene_interval_s - 1e-12:
            self._log_scene(t)

    def _log_scene(self, t: float) -> None:
        """Buffer the 3-D frame at ``t`` (sent with the scalars, :meth:`_flush_frames`)."""
        self._last_scene = t
        if self._positions is None or self._levels is None or not self._cars:
            return
        g = self.geometry
        f = self._frames
        if f.times and (len(f.car_level[-1]) != self._cars or f.wheel_level[-1].shape[1] != self._per_car):
            self._flush_frames()                       # the train changed: one shape per batch
        positions = self._positions.reshape(self._cars, self._per_car)
        levels = self._levels.reshape(self._cars, self._per_car)
        head = positions.max(axis=1) + g.car_front_overhang_m
        x_c = head - g.car_length_m / 2
        dy, dz, roll = self._deck_offsets(x_c)
        wy, wz, _ = self._deck_offsets(positions)
        deck_centers, deck_roll = self._deck_frame()
        f.times.append(t)
        f.deck_centers.append(deck_centers)
        f.deck_roll.append(deck_roll)
        f.car_centers.append(np.column_stack([x_c, g.track_offset_m + dy, dz + g.car_floor_m + g.car_height_m / 2]))
        f.car_roll.append(roll)
        f.car_level.append(levels.max(axis=1))
        f.wheel_points.append(np.stack([positions, g.track_offset_m + wy, wz + 0.45], axis=-1))
        f.wheel_level.append(levels)
        if self._oldest is None:
            self._oldest = time.monotonic()

    def _flush_frames(self) -> None:
        """Send the buffered 3-D frames: one send_columns per entity (deck, each car, its wheelsets)."""
        f = self._frames
        if not f.times:
            return
        g = self.geometry
        n = len(f.times)
        time_index = [rr.TimeColumn(TIMELINE, duration=np.asarray(f.times, dtype=float))]
        solid = rr.components.FillMode.Solid
        self._send_deck(f.times, f.deck_centers, f.deck_roll)
        car_centers, car_roll = np.stack(f.car_centers), np.stack(f.car_roll)        # (n, cars, 3), (n, cars)
        car_level = np.stack(f.car_level)
        wheel_points, wheel_level = np.stack(f.wheel_points), np.stack(f.wheel_level)   # (n, cars, per_car, 3)
        cars, per_car = car_level.shape[1], wheel_level.shape[2]
        half = (g.car_length_m / 2, g.car_width_m / 2, g.car_height_m / 2)
        for car in range(cars):                        # the 0-based index; paths and labels show numbers
            name = number(car)
            self.rec.send_columns(f"train/{_car_path(name)}", indexes=time_index, columns=rr.Boxes3D.columns(
                centers=car_centers[:, car], half_sizes=[half] * n,
                rotation_axis_angles=_roll_rotations(car_roll[:, car]),
                colors=[LEVEL_COLORS.get(int(lv), LEVEL_COLORS[2]) for lv in car_level[:, car]],
                fill_mode=[solid] * n, labels=[f"car {name}"] * n, show_labels=[False] * n))
            self.rec.send_columns(f"train/{_car_path(name)}/wheelsets", indexes=time_index, columns=[
                *rr.Points3D.columns(
                    positions=wheel_points[:, car].reshape(-1, 3),
                    colors=[LEVEL_COLORS.get(int(lv), LEVEL_COLORS[2]) for lv in wheel_level[:, car].ravel()],
                    radii=[0.45] * (per_car * n),
                    labels=[f"car {name} wheelset {number(w)}" for w in range(per_car)] * n).partition([per_car] * n),
                *rr.Points3D.columns(show_labels=[False] * n)])
        self._frames = _SceneFrames()


# --- replaying a bag ---------------------------------------------------------------------------

def log_bag(bag, views: RerunViews, *, allow_truncated: bool = False) -> dict[str, int]:
    """Log every message of the bag that the views show; returns messages logged per type.

    ``bag``: a path or a :class:`vrbi_ros.io.mcap_io.BagReader`.  Only the vrbi types of
    :data:`VIEW_TYPES` are decoded (and their schemas checked); other topics are skipped.
    """
    from vrbi_ros.io.mcap_io import BagReader

    reader = bag if isinstance(bag, BagReader) else BagReader(bag, allow_truncated=allow_truncated)
    topics = [topic for topic, type_name in reader.topics.items()
              if type_name.rsplit("/", 1)[-1] in VIEW_TYPES]
    for message, decoded in reader.decoded_messages(topics):
        views.log_message(message.type_name, decoded)
    views.flush()
    return dict(views.counts)


def bag_to_rrd(bag_path: str | Path, rrd_path: str | Path | None = None, *, serve: bool = False,
               bind: str = "127.0.0.1", grpc_port: int = 9876, web_port: int = 0,
               allow_truncated: bool = False, linger_s: float = 0.0, **options: Any) -> dict[str, int]:
    """Rebuild the prepared views from an MCAP bag, with no ROS graph running.

    Writes ``rrd_path`` (and/or serves live, see :meth:`RerunViews.create`); returns messages
    logged per type.  The bag is opened first, so a truncated bag, a non-MCAP file or an
    undecodable vrbi schema fails before anything is written.
    """
    from vrbi_ros.io.mcap_io import BagReader

    reader = BagReader(bag_path, allow_truncated=allow_truncated)
    reader.check_decodable([t for t, ty in reader.topics.items() if ty.rsplit("/", 1)[-1] in VIEW_TYPES])
    views = RerunViews.create(rrd_path=rrd_path, serve=serve, bind=bind, grpc_port=grpc_port,
                              web_port=web_port, **options)
    try:
        return log_bag(reader, views)
    finally:
        views.close(linger_s=linger_s)


# --- helpers -----------------------------------------------------------------------------------

def _check_options(magnification: float, scene_interval_s: float) -> None:
    if not magnification > 0:
        raise ValueError(f"magnification must be > 0, got {magnification}")
    if not scene_interval_s >= 0:
        raise ValueError(f"scene_interval_s must be >= 0 s, got {scene_interval_s}")


def _roll_rotations(radians) -> list:
    """Rotations about +x (the deck's and the cars' roll) by ``radians``."""
    return [rr.RotationAxisAngle(axis=(1.0, 0.0, 0.0), radians=float(r)) for r in np.asarray(radians).ravel()]


def _snake(name: str) -> str:
    return "".join(f"_{c.lower()}" if c.isupper() and i else c.lower() for i, c in enumerate(name))


def _get(msg: Any, name: str, default: Any = ...) -> Any:
    """Field ``name`` of a message object or dict."""
    if isinstance(msg, dict):
        if name in msg:
            return msg[name]
    elif hasattr(msg, name):
        return getattr(msg, name)
    if default is ...:
        raise KeyError(f"{type(msg).__name__} has no field {name!r}")
    return default


def _array(value: Any, dtype=float) -> np.ndarray:
    if isinstance(value, (bytes, bytearray, memoryview)):
        return np.frombuffer(bytes(value), dtype=np.uint8).astype(dtype)
    return np.asarray(value, dtype=dtype).ravel()


def _vec(value: Any) -> np.ndarray:
    """A geometry_msgs/Vector3 (object or dict) or a 3-sequence -> array (3,)."""
    if isinstance(value, dict):
        return np.array([value["x"], value["y"], value["z"]], dtype=float)
    if hasattr(value, "x"):
        return np.array([value.x, value.y, value.z], dtype=float)
    return np.asarray(value, dtype=float).reshape(3)


def _car_path(car: int) -> str:
    """``car_CC`` of car number ``car`` (from 1: car_01 leads)."""
    return f"car_{car:02d}"


def _wheelset_path(index: int, per_car: int) -> str:
    """``car_CC/wheelset_W`` of position ``index`` of a per-wheelset array (0-based, car-major):
    the car and wheelset numbers from 1 (car_01/wheelset_1 is the leading wheelset)."""
    car, wheelset = flat_place(index, per_car)
    return f"{_car_path(car)}/wheelset_{wheelset}"


@functools.lru_cache(maxsize=16)
def _wheelset_paths(n: int, per_car: int) -> tuple:
    """:func:`_wheelset_path` of wheelsets 0 .. n - 1."""
    return tuple(_wheelset_path(i, per_car) for i in range(n))


@functools.lru_cache(maxsize=16)
def _wheelset_entities(prefix: str, n: int, per_car: int) -> tuple:
    """``prefix/<wheelset path>`` of wheelsets 0 .. n - 1 (built once, not for every message)."""
    return tuple(f"{prefix}/{p}" for p in _wheelset_paths(n, per_car))


def _loopback(bind: str) -> str:
    return "127.0.0.1" if bind in ("0.0.0.0", "", "::") else bind


def _connect_uri(bind: str, port: int) -> str:
    host = _loopback(bind)
    if ":" in host:
        host = f"[{host}]"
    return f"rerun+http://{host}:{port}/proxy"


def _rerun_executable() -> list[str]:
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).with_name("rerun")
        if binary.is_file():
            return [str(binary)]
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun"]


def _start_rerun(args: list[str]) -> subprocess.Popen:
    """A ``rerun`` child process that dies with this one (Linux: PR_SET_PDEATHSIG), even after a kill -9."""
    return subprocess.Popen(_rerun_executable() + args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL,
                            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)


def _die_with_parent() -> None:
    import ctypes
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)   # 1 = PR_SET_PDEATHSIG


def _wait_for_port(host: str, port: int, proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the Rerun viewer exited with status {proc.returncode} before listening on "
                               f"{host}:{port} (no display? use serve=True and connect a viewer instead)")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"no Rerun viewer listening on {host}:{port} after {timeout_s:g} s")


def _stop(processes: Iterable[subprocess.Popen]) -> None:
    for proc in processes:
        if proc.poll() is None:
            proc.terminate()
    for proc in processes:
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=3)
