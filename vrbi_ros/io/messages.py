"""Engine values <-> vrbi_msgs messages: pure conversion, no node, no ``rclpy.init``.

The engine frame (x along the track, y up, z lateral to the right) meets REP 103 (x forward,
y left, z up) here, and only through :func:`vrbi_ros.engine.frames.engine_to_rep103` /
:func:`~vrbi_ros.engine.frames.rep103_to_engine`.  Both maps are signed permutations, so a
round trip engine -> message -> engine is exact (bit for bit) for finite values.

Per-wheel arrays: engine ``(cars, wheelsets, 2)`` with the last axis (left, right) flattens in
C order to the message index ``((car * wheelsets + wheelset) * 2 + side)`` of the 0-based car and
wheelset indices, side 0 left, 1 right (msg_defs/msg/ContactForces.msg).  Vertical forces keep
their sign (compression > 0 in both); lateral forces change sign: the engine's H is along +z
(right), the message's along +y (left).

Cars and wheelsets: an array index is 0-based, as in the engine; a field that names a car or a
wheelset (DerailmentStatus.car / wheelset, CriterionStatus.peak_car, first_wheelset, ...) holds
its number from 1, as every output does (:mod:`vrbi_ros.engine.numbering`; 0 = no place yet).
The criteria report already names its places by number; a
:class:`~vrbi_ros.engine.safety.SafetySummary`'s 0-based indices are numbered here.

Running-safety criteria (:mod:`vrbi_ros.engine.criteria`): the report of a
:class:`~vrbi_ros.engine.criteria.CriteriaTracker` travels as ``DerailmentStatus.criteria``
(one ``CriterionStatus`` per criterion) and comes back as the same dict
(:func:`criteria_report_from_msg`); each step's signals and running peaks travel in
``WheelsetSafety``; the limits in ``RunInfo.criteria_json``.

Run identity: every message of a run carries ``run_id`` (RunInfo.run_id, a UUID from
:func:`new_run_id`) as its first field, so that consumers ignore another run's messages on the
same ROS domain - decoded (``msg.run_id``) or straight from the raw CDR bytes
(:func:`cdr_run_id`, what the recorder uses).  ``make_run_id`` gives the run's readable *name*
(RunInfo.run_name: the bag's and the recording's file name).

Sinks' accounts (:func:`sink_report_msg`, :func:`sink_report_from_msg`) and the launcher's
verdict (:func:`run_end_msg`) are built here too.

Streams travel in batches (:data:`BATCH_OF`: ``GroundMotionBatch`` of ``GroundMotion``
samples, ...): :func:`batch_msg` puts consecutive samples into one message,
:func:`batch_samples` takes them out and checks the batch's invariants, and
:func:`cdr_batch_header` reads a batch's run, first seq, count and times from its raw bytes.

Also here: sequence checking of the streams (:class:`SequenceChecker`, :class:`SequenceTally`)
and ``diagnostic_msgs`` statuses.
"""

from __future__ import annotations

import array
import dataclasses
import json
import math
import re
import struct
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3
from vrbi_msgs.msg import (BridgeState, BridgeStateBatch, ContactForces, ContactForcesBatch, CriterionStatus,
                           DerailmentStatus, EndOfStream, GroundMotion, GroundMotionBatch, RunEnd, RunInfo, SinkReport,
                           WheelsetSafety, WheelsetSafetyBatch)

from vrbi_ros.engine import numbering
from vrbi_ros.engine.criteria import CRITERIA, CriteriaConfig, first_tripped
from vrbi_ros.engine.frames import engine_to_rep103, rep103_to_engine
from vrbi_ros.engine.results import ZONES, BridgeSample

__all__ = [
    "time_to_stamp", "stamp_to_time", "vector3_from_engine", "vector3_to_engine",
    "lateral_engine_to_rep103", "lateral_rep103_to_engine",
    "ground_motion_to_msg", "ground_motion_from_msg",
    "contact_forces_to_msg", "contact_forces_from_msg",
    "bridge_state_to_msg", "bridge_state_from_msg",
    "wheelset_safety_to_msg", "wheelset_safety_from_msg", "wheelset_safety_criteria_from_msg",
    "criteria_to_msgs", "criteria_report_from_msg", "tripped_first_from_msg",
    "derailment_status_to_msg", "derailment_status_worst", "end_of_stream_msg", "run_info_msg", "run_info_excitation", "run_info_criteria",
    "make_run_id", "new_run_id", "cdr_run_id", "cdr_stream_header", "cdr_batch_header",
    "BATCH_OF", "batch_msg", "batch_samples", "BatchError", "sink_report_msg", "sink_report_from_msg", "run_end_msg",
    "diagnostic_status", "SequenceError", "SequenceChecker", "SequenceTally",
]

_NS = 1_000_000_000


# ----------------------------------------------------------------------------- time, vectors
def time_to_stamp(time_s: float) -> Time:
    """Simulation time [s] (>= 0) -> ``builtin_interfaces/Time`` (sec, nanosec rounded to 1 ns)."""
    t = float(time_s)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"time_s must be finite and >= 0 s, got {time_s}")
    ns = round(t * _NS)
    return Time(sec=ns // _NS, nanosec=ns % _NS)


def stamp_to_time(stamp: Time) -> float:
    """``builtin_interfaces/Time`` -> [s]."""
    return stamp.sec + stamp.nanosec * 1e-9


def vector3_from_engine(vec) -> Vector3:
    """Engine-frame 3-vector -> ``geometry_msgs/Vector3`` in REP 103."""
    x, y, z = engine_to_rep103(_vec3(vec, "vec"))
    return Vector3(x=float(x), y=float(y), z=float(z))


def vector3_to_engine(v: Vector3) -> np.ndarray:
    """``geometry_msgs/Vector3`` in REP 103 -> engine-frame (3,) array."""
    return rep103_to_engine(np.array([v.x, v.y, v.z]))


def lateral_engine_to_rep103(H) -> np.ndarray:
    """Lateral components along engine +z (right) -> along REP 103 +y (left): ``-H``."""
    H = np.asarray(H, dtype=float)
    vec = np.zeros(H.shape + (3,))
    vec[..., 2] = H
    return engine_to_rep103(vec)[..., 1]


def lateral_rep103_to_engine(y) -> np.ndarray:
    """Lateral components along REP 103 +y (left) -> along engine +z (right): ``-y``."""
    y = np.asarray(y, dtype=float)
    vec = np.zeros(y.shape + (3,))
    vec[..., 1] = y
    return rep103_to_engine(vec)[..., 2]


# ----------------------------------------------------------------------------- GroundMotion
def ground_motion_to_msg(seq: int, time_s: float, acc, vel, disp, zones=None, *, run_id: str = "") -> GroundMotion:
    """One ground sample -> message.

    ``acc`` [m/s^2], ``vel`` [m/s], ``disp`` [m], each (3,) engine frame: the scenario record's
    motion (``Simulation.ground_sample``).  ``zones``: None (uniform: every zone moves with it,
    the zone arrays stay empty) or (acc, vel, disp) each (4, 3), one row per zone of
    :data:`vrbi_ros.engine.results.ZONES` (``Simulation.zone_sample``).  ``run_id``: the run's.
    """
    msg = GroundMotion(run_id=str(run_id), seq=int(seq), stamp=time_to_stamp(time_s), time_s=float(time_s),
                       acceleration=vector3_from_engine(acc), velocity=vector3_from_engine(vel),
                       displacement=vector3_from_engine(disp))
    if zones is not None:
        za, zv, zd = (_zone_rows(z, name) for z, name in zip(zones, ("zone acc", "zone vel", "zone disp")))
        msg.zone_acceleration, msg.zone_velocity, msg.zone_displacement = za, zv, zd
    return msg


def ground_motion_from_msg(msg: GroundMotion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Message -> (acc, vel, disp) engine frame [SI], the argument of ``Simulation.step``: each
    (3,) (the main fields) when the zone arrays are empty (uniform), else each (4, 3) by zone.

    Raises ValueError naming the field when the zone arrays are not all empty or all of
    length ``len(ZONES)``."""
    zones = (msg.zone_acceleration, msg.zone_velocity, msg.zone_displacement)
    if not any(len(z) for z in zones):
        return (vector3_to_engine(msg.acceleration), vector3_to_engine(msg.velocity),
                vector3_to_engine(msg.displacement))
    for z, name in zip(zones, ("zone_acceleration", "zone_velocity", "zone_displacement")):
        if len(z) != len(ZONES):
            raise ValueError(f"{name}: expected {len(ZONES)} zones {ZONES} (or all three zone arrays empty), "
                             f"got {len(z)}")
    return tuple(rep103_to_engine(np.array([[v.x, v.y, v.z] for v in z])) for z in zones)


def _zone_rows(values, name: str) -> list[Vector3]:
    a = np.asarray(values, dtype=float)
    if a.shape != (len(ZONES), 3):
        raise ValueError(f"{name}: expected shape ({len(ZONES)}, 3) by zone {ZONES}, got {a.shape}")
    return [Vector3(x=float(x), y=float(y), z=float(z)) for x, y, z in engine_to_rep103(a)]


# ----------------------------------------------------------------------------- ContactForces
def contact_forces_to_msg(seq: int, time_s: float, vertical_force, lateral_force, wheelset_x, *,
                          run_id: str = "") -> ContactForces:
    """Contact forces of the train at one step -> message.

    Parameters
    ----------
    vertical_force, lateral_force : array_like (cars, wheelsets, 2)
        V [N] (compression > 0) and H [N] (engine: + to the right) of every wheel, (left, right).
    wheelset_x : array_like (cars, wheelsets)
        Position of every wheelset along the track [m].
    """
    V = np.asarray(vertical_force, dtype=float)
    H = np.asarray(lateral_force, dtype=float)
    x = np.asarray(wheelset_x, dtype=float)
    if V.ndim != 3 or V.shape[-1] != 2 or H.shape != V.shape:
        raise ValueError(f"vertical_force, lateral_force: expected equal shapes (cars, wheelsets, 2), "
                         f"got {V.shape} and {H.shape}")
    if x.shape != V.shape[:2]:
        raise ValueError(f"wheelset_x: expected shape {V.shape[:2]}, got {x.shape}")
    cars, wheelsets, _ = V.shape
    return ContactForces(run_id=str(run_id), seq=int(seq), stamp=time_to_stamp(time_s), time_s=float(time_s),
                         cars=cars, wheelsets_per_car=wheelsets,
                         vertical_force_n=_f64(V), lateral_force_n=_f64(lateral_engine_to_rep103(H)),
                         wheelset_position_m=_f64(x))


def contact_forces_from_msg(msg: ContactForces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Message -> (V, H, wheelset_x): (cars, wheelsets, 2) [N], engine H (+ right), (cars, wheelsets) [m].

    Raises ValueError naming the field whose length does not match ``cars`` and
    ``wheelsets_per_car``.
    """
    shape = (int(msg.cars), int(msg.wheelsets_per_car))
    V = _array(msg.vertical_force_n, "vertical_force_n", shape + (2,))
    H = lateral_rep103_to_engine(_array(msg.lateral_force_n, "lateral_force_n", shape + (2,)))
    x = _array(msg.wheelset_position_m, "wheelset_position_m", shape)
    return V, H, x


# ----------------------------------------------------------------------------- BridgeState
def bridge_state_to_msg(seq: int, time_s: float, bridge: BridgeSample, *, run_id: str = "") -> BridgeState:
    """Bridge state of one step (engine :class:`BridgeSample`) -> message.

    ``max_ballast_relative_displacement_m`` carries the quantity the engine checks against the
    DS-804 2 mm limit (the run summary's ``max_ballast_relative_displacement_m``: the lateral
    relative displacement through the ballast, :func:`vrbi_ros.engine.safety.linear_validity`).
    """
    torsion = engine_to_rep103([bridge.midspan_torsion, 0.0, 0.0])[0]          # rotation about x
    torsion_acc = engine_to_rep103([bridge.midspan_torsion_acceleration, 0.0, 0.0])[0]
    return BridgeState(run_id=str(run_id), seq=int(seq), stamp=time_to_stamp(time_s), time_s=float(time_s),
                       midspan_displacement=vector3_from_engine(bridge.midspan_displacement),
                       midspan_acceleration=vector3_from_engine(bridge.midspan_acceleration),
                       midspan_torsion_rad=float(torsion),
                       midspan_torsion_acceleration_radps2=float(torsion_acc),
                       max_ballast_relative_displacement_m=float(bridge.ballast_lateral),
                       max_ballast_lateral_relative_displacement_m=float(bridge.ballast_lateral),
                       max_ballast_vertical_relative_displacement_m=float(bridge.ballast_vertical))


def bridge_state_from_msg(msg: BridgeState) -> BridgeSample:
    """Message -> engine :class:`BridgeSample`."""
    return BridgeSample(vector3_to_engine(msg.midspan_displacement), vector3_to_engine(msg.midspan_acceleration),
                        float(rep103_to_engine([msg.midspan_torsion_rad, 0.0, 0.0])[0]),
                        float(rep103_to_engine([msg.midspan_torsion_acceleration_radps2, 0.0, 0.0])[0]),
                        float(msg.max_ballast_lateral_relative_displacement_m),
                        float(msg.max_ballast_vertical_relative_displacement_m))


# ----------------------------------------------------------------------------- WheelsetSafety
def wheelset_safety_to_msg(seq: int, time_s: float, yq, syq, level, max_yq_so_far: float,
                           worst_level_so_far: int, *, criteria_signals: dict | None = None,
                           criteria_report: dict | None = None, run_id: str = "") -> WheelsetSafety:
    """Safety indices of one step -> message.

    Parameters
    ----------
    yq, level : array_like (cars, wheelsets)
        YQ [-] and level (0 safe, 1 possible derailment, 2 derailment) of every wheelset.
    syq : array_like (cars, wheelsets, 2)
        |H/V| [-] of every wheel (inf where the wheel is unloaded, V <= 0).
    criteria_signals : dict, optional
        This step's signals of the running-safety criteria (one row of
        :meth:`CriteriaTracker.signals <vrbi_ros.engine.criteria.CriteriaTracker.signals>`):
        ``wheel_yq`` (None when not applicable), ``yq_duration``, ``unloading``, ``lift_off``,
        each (cars, wheelsets, 2); the fields stay empty without it.
    criteria_report : dict, optional
        The tracker's report after this step (``report()``, or the lighter ``peaks()``: only
        each criterion's ``peak`` and ``exceeded`` are read): the running peak and exceeded flag
        of every criterion (order :data:`~vrbi_ros.engine.criteria.CRITERIA`; a peak None is NaN).
    """
    yq = np.asarray(yq, dtype=float)
    syq = np.asarray(syq, dtype=float)
    level = np.asarray(level)
    if yq.ndim != 2 or level.shape != yq.shape or syq.shape != yq.shape + (2,):
        raise ValueError(f"yq, level, syq: expected shapes (cars, wheelsets), (cars, wheelsets) and "
                         f"(cars, wheelsets, 2), got {yq.shape}, {level.shape} and {syq.shape}")
    if np.any((level < 0) | (level > 2)):
        raise ValueError(f"level: values must be 0, 1 or 2, got {np.unique(level).tolist()}")
    cars, wheelsets = yq.shape
    msg = WheelsetSafety(run_id=str(run_id), seq=int(seq), stamp=time_to_stamp(time_s), time_s=float(time_s),
                         cars=cars, wheelsets_per_car=wheelsets, yq=_f64(yq), syq=_f64(syq),
                         level=array.array("B", level.astype(np.uint8).tobytes()),
                         max_yq_so_far=float(max_yq_so_far), worst_level_so_far=int(worst_level_so_far))
    if criteria_signals is not None:
        for key, name in (("wheel_yq", "wheel_yq"), ("yq_duration", "yq_duration"), ("unloading", "unloading"),
                          ("lift_off", "lift_off_s")):
            value = criteria_signals.get(key)
            if value is None:
                if key != "wheel_yq":
                    raise ValueError(f"criteria_signals: {key} missing")
                continue                         # the sliding mean does not apply (train at rest)
            value = np.asarray(value, dtype=float)
            if value.shape != syq.shape:
                raise ValueError(f"criteria_signals {key}: expected shape {syq.shape}, got {value.shape}")
            setattr(msg, name, _f64(value))
    if criteria_report is not None:
        entries = [criteria_report[c] for c in CRITERIA]
        msg.criteria_peak_so_far = _f64([math.nan if e["peak"] is None else e["peak"] for e in entries])
        msg.criteria_exceeded_so_far = [bool(e["exceeded"]) for e in entries]
    return msg


def wheelset_safety_from_msg(msg: WheelsetSafety) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Message -> (yq (cars, wheelsets), syq (cars, wheelsets, 2), level (cars, wheelsets) int)."""
    shape = (int(msg.cars), int(msg.wheelsets_per_car))
    level = np.frombuffer(bytes(msg.level), dtype=np.uint8)
    if level.size != shape[0] * shape[1]:
        raise ValueError(f"level: expected {shape[0] * shape[1]} values for {shape[0]} cars x {shape[1]} "
                         f"wheelsets, got {level.size}")
    return (_array(msg.yq, "yq", shape), _array(msg.syq, "syq", shape + (2,)),
            level.reshape(shape).astype(int))


def wheelset_safety_criteria_from_msg(msg) -> dict:
    """The criteria part of a WheelsetSafety (rclpy, decoded or dict): ``wheel_yq``,
    ``yq_duration``, ``unloading``, ``lift_off`` (cars, wheelsets, 2) or None where the message
    carries none, and ``peak_so_far`` / ``exceeded_so_far``: {criterion: value} (empty dicts
    when it carries none; a NaN peak is None)."""
    shape = (int(_get(msg, "cars")), int(_get(msg, "wheelsets_per_car")), 2)
    out = {}
    for key, name in (("wheel_yq", "wheel_yq"), ("yq_duration", "yq_duration"), ("unloading", "unloading"),
                      ("lift_off", "lift_off_s")):
        values = _get(msg, name, None)
        out[key] = _array(values, name, shape) if values is not None and len(values) else None
    peaks, flags = _get(msg, "criteria_peak_so_far", None), _get(msg, "criteria_exceeded_so_far", None)
    peaks = [] if peaks is None else [float(v) for v in peaks]
    flags = [] if flags is None else [bool(v) for v in flags]
    for name, values in (("criteria_peak_so_far", peaks), ("criteria_exceeded_so_far", flags)):
        if values and len(values) != len(CRITERIA):
            raise ValueError(f"{name}: expected {len(CRITERIA)} values ({', '.join(CRITERIA)}), got {len(values)}")
    out["peak_so_far"] = {c: (None if math.isnan(v) else v) for c, v in zip(CRITERIA, peaks)}
    out["exceeded_so_far"] = dict(zip(CRITERIA, flags))
    return out


# ----------------------------------------------------------------------------- criteria
#: keys of a criterion's report entry that have fields of their own in CriterionStatus; any other
#: numeric key (window_m, duration_s, derailment_limit) travels in parameter_names / _values
_ENTRY_FIELDS = ("limit", "unit", "standard", "applicable", "peak", "exceeded", "peak_at", "first_exceedance", "note")
_SIDE = {"left": CriterionStatus.SIDE_LEFT, "right": CriterionStatus.SIDE_RIGHT, None: CriterionStatus.SIDE_WHEELSET}
_SIDE_NAME = {v: k for k, v in _SIDE.items()}


def criteria_to_msgs(report: dict) -> list[CriterionStatus]:
    """A criteria report (:meth:`CriteriaTracker.report
    <vrbi_ros.engine.criteria.CriteriaTracker.report>`, ``summary["criteria"]``) -> one
    CriterionStatus per criterion, in the report's order.  Places keep the report's car and
    wheelset numbers (from 1); a place that is absent leaves them 0."""
    out = []
    for name, e in report.items():
        params = [(k, v) for k, v in e.items() if k not in _ENTRY_FIELDS]
        for k, v in params:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"criterion {name}: {k} = {v!r} is not a number (no field carries it)")
        m = CriterionStatus(name=str(name), unit=str(e["unit"]), limit=float(e["limit"]),
                            standard=str(e.get("standard", "")), parameter_names=[k for k, _ in params],
                            parameter_values=_f64([float(v) for _, v in params]),
                            applicable=bool(e["applicable"]), note=str(e.get("note") or ""),
                            has_peak=e["peak"] is not None,
                            peak=math.nan if e["peak"] is None else float(e["peak"]),
                            peak_time_s=math.nan, peak_x_m=math.nan, exceeded=bool(e["exceeded"]),
                            first_time_s=math.nan, first_x_m=math.nan)
        at = e.get("peak_at")
        if at is not None:
            m.peak_located = True
            m.peak_car, m.peak_wheelset, m.peak_side = int(at["car"]), int(at["wheelset"]), _SIDE[at["wheel"]]
            m.peak_time_s, m.peak_x_m = float(at["time_s"]), _nan_if_none(at.get("x_m"))
        first = e.get("first_exceedance")
        if first is not None:
            m.first_car, m.first_wheelset, m.first_side = (int(first["car"]), int(first["wheelset"]),
                                                           _SIDE[first["wheel"]])
            m.first_time_s, m.first_x_m = float(first["time_s"]), _nan_if_none(first.get("x_m"))
        out.append(m)
    return out


def criteria_report_from_msg(msg) -> dict:
    """DerailmentStatus (rclpy, ``mcap_ros2``-decoded or dict), or its ``criteria`` list ->
    the criteria report as the engine gives it (``Simulation(...).run().summary["criteria"]``):
    {criterion: {limit, unit, standard, <parameters>, applicable, peak, exceeded, peak_at,
    first_exceedance[, note]}}; {} when the message carries no criteria."""
    items = msg if isinstance(msg, (list, tuple)) else (_get(msg, "criteria", None) or [])
    out = {}
    for m in items:
        e = {"limit": float(_get(m, "limit")), "unit": str(_get(m, "unit")), "standard": str(_get(m, "standard"))}
        for k, v in zip(_get(m, "parameter_names", None) or [], _get(m, "parameter_values", None) or []):
            e[str(k)] = float(v)
        e["applicable"] = bool(_get(m, "applicable"))
        has_peak = bool(_get(m, "has_peak"))
        e["peak"] = float(_get(m, "peak")) if has_peak else None
        e["exceeded"] = bool(_get(m, "exceeded"))
        if has_peak:
            e["peak_at"] = (_place(m, "peak") if bool(_get(m, "peak_located")) else None)
        e["first_exceedance"] = _place(m, "first") if e["exceeded"] else None
        note = str(_get(m, "note", "") or "")
        if note:
            e["note"] = note
        out[str(_get(m, "name"))] = e
    return out


def tripped_first_from_msg(msg) -> dict | None:
    """{"criterion", "time_s"} of the criterion a DerailmentStatus says was exceeded first, or None."""
    name = str(_get(msg, "tripped_first", "") or "")
    return {"criterion": name, "time_s": float(_get(msg, "tripped_first_time_s"))} if name else None


def _place(m, prefix: str) -> dict:
    return {"car": int(_get(m, f"{prefix}_car")), "wheelset": int(_get(m, f"{prefix}_wheelset")),
            "wheel": _SIDE_NAME.get(int(_get(m, f"{prefix}_side"))), "time_s": float(_get(m, f"{prefix}_time_s")),
            "x_m": _none_if_nan(_get(m, f"{prefix}_x_m"))}


# ----------------------------------------------------------------------------- latched messages
def _field_number(i: int | None) -> int:
    """A message field naming a car or wheelset: the number of 0-based index ``i``, NO_PLACE for None."""
    return numbering.NO_PLACE if i is None else numbering.number(i)


def derailment_status_to_msg(summary, seq: int, current_time_s: float, run_id: str,
                             criteria: dict | None = None) -> DerailmentStatus:
    """A :class:`vrbi_ros.engine.safety.SafetySummary` (and a criteria report) -> latched status message.

    ``car`` and ``wheelset`` are the numbers (from 1) of the summary's 0-based indices; before
    any step (no maximum yet: ``summary.car is None``) the time is 0 and car and wheelset are
    :data:`~vrbi_ros.engine.numbering.NO_PLACE` (0).
    ``criteria``: the report of a :class:`~vrbi_ros.engine.criteria.CriteriaTracker`; the
    criterion exceeded first (:func:`~vrbi_ros.engine.criteria.first_tripped`) goes in
    ``tripped_first``.  Without it the criteria list is empty.
    """
    t = float(summary.time) if summary.time is not None else 0.0
    msg = DerailmentStatus(stamp=time_to_stamp(t), time_s=t, level=int(summary.level),
                           max_yq=float(summary.max_yq),
                           car=_field_number(summary.car), wheelset=_field_number(summary.wheelset),
                           current_time_s=float(current_time_s), jump_detected=bool(summary.jump),
                           seq=int(seq), run_id=str(run_id), tripped_first_time_s=math.nan)
    if criteria is not None:
        msg.criteria = criteria_to_msgs(criteria)
        first = first_tripped(criteria)
        if first is not None:
            msg.tripped_first, msg.tripped_first_time_s = str(first["criterion"]), float(first["time_s"])
    return msg


def derailment_status_worst(msg) -> dict | None:
    """Where a DerailmentStatus (rclpy, decoded or dict) puts its max_yq: {"car", "wheelset"
    (numbers from 1, as the message holds them), "time_s"}; None while it names no place (0)."""
    car, wheelset = int(_get(msg, "car")), int(_get(msg, "wheelset"))
    if numbering.NO_PLACE in (car, wheelset):
        return None
    return {"car": car, "wheelset": wheelset, "time_s": float(_get(msg, "time_s"))}


def end_of_stream_msg(topic: str, last_seq: int, total_count: int, time_s: float, reason: str, *,
                      run_id: str = "") -> EndOfStream:
    """The EndOfStream of ``topic``: ``total_count`` samples, seq 0 .. ``last_seq``, sent up to
    ``time_s`` [s].  With no sample sent, ``last_seq`` is 0 and ``total_count`` 0."""
    return EndOfStream(run_id=str(run_id), stamp=time_to_stamp(max(0.0, time_s)), time_s=float(max(0.0, time_s)),
                       last_seq=max(0, int(last_seq)), total_count=int(total_count),
                       topic=str(topic), reason=str(reason))


def run_info_msg(run_id: str, scenario, *, pga_lateral_gal: float, pga_vertical_gal: float,
                 duration_s: float, software_version: str, span_m: float, vehicle: str = "",
                 run_name: str = "") -> RunInfo:
    """RunInfo of a run of ``scenario`` (a :class:`ScenarioConfig`); PGAs [gal] as scaled for the
    run, ``duration_s`` [s] the simulated length, ``span_m`` [m] the bridge span (the
    wave-passage delay of the far zones is span / apparent velocity), ``vehicle`` the car
    type's name (``VehicleConfig.name``), ``run_name`` the run's readable name (:func:`make_run_id`);
    the scenario's criteria limits go in ``criteria_json``."""
    exc = scenario.excitation
    return RunInfo(run_id=str(run_id), run_name=str(run_name), scenario=scenario.name, record=str(scenario.record),
                   pga_lateral_gal=float(pga_lateral_gal), pga_vertical_gal=float(pga_vertical_gal),
                   speed_kmh=float(scenario.speed_kmh), cars=int(scenario.cars), dt_s=float(scenario.dt_s),
                   duration_s=float(duration_s), software_version=str(software_version),
                   direction=scenario.direction, excitation=exc.label(),
                   excitation_json=json.dumps(exc.describe(float(span_m))), vehicle=str(vehicle),
                   criteria_json=json.dumps(dataclasses.asdict(scenario.criteria)))


def run_info_excitation(msg) -> dict | None:
    """The excitation a RunInfo (message, or a decoded / dict one) describes:
    ``{"model": ..., "zones": {...}, "label": ...}`` (the ``describe()`` dict with the label), or
    None when it carries none (a RunInfo from before the field existed)."""
    get = msg.get if isinstance(msg, dict) else (lambda k, d=None: getattr(msg, k, d))
    label, text = get("excitation", "") or "", get("excitation_json", "") or ""
    if not label and not text:
        return None
    out = json.loads(text) if text else {}
    return {**out, "label": label or out.get("model", "")}


def run_info_criteria(msg) -> CriteriaConfig | None:
    """The criteria limits a RunInfo (message, decoded or dict) carries, or None when it carries
    none (a RunInfo from before the field existed, or one built by hand).  ConfigError (a
    ValueError) naming ``RunInfo criteria_json`` for a text that is not a valid CriteriaConfig."""
    from vrbi_ros.engine.config import ConfigError, from_mapping

    text = _get(msg, "criteria_json", "") or ""
    if not text:
        return None
    try:
        mapping = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"RunInfo criteria_json: not JSON ({exc}): {text!r}") from None
    if not isinstance(mapping, dict):
        raise ConfigError(f"RunInfo criteria_json: expected a JSON object, got {text!r}")
    return from_mapping(CriteriaConfig, mapping, source="RunInfo criteria_json")


# ----------------------------------------------------------------------------- sinks, verdict
def sink_report_msg(run_id: str, seq: int, sink: str, path: str, *, time_s: float, acked_seq: int,
                    streams: dict, final: bool = False, outcome: str = "", reason: str = "",
                    foreign_messages: int = 0) -> SinkReport:
    """A :class:`SinkReport`: ``streams`` maps each stream (topic) to a dict with ``expected``
    (the publisher's EndOfStream total_count, None while unknown), ``received`` and ``written``."""
    names = list(streams)
    return SinkReport(run_id=str(run_id), seq=int(seq), stamp=time_to_stamp(max(0.0, time_s)),
                      time_s=float(max(0.0, time_s)), sink=str(sink), path=str(path or ""),
                      acked_seq=int(acked_seq), final=bool(final), outcome=str(outcome), reason=str(reason),
                      streams=names,
                      expected=[-1 if streams[s].get("expected") is None else int(streams[s]["expected"])
                                for s in names],
                      received=[int(streams[s].get("received", 0)) for s in names],
                      written=[int(streams[s].get("written", 0)) for s in names],
                      foreign_messages=int(foreign_messages))


def sink_report_from_msg(msg) -> dict:
    """A SinkReport (rclpy, decoded or dict) -> ``{"sink", "path", "final", "outcome", "reason",
    "acked_seq", "time_s", "foreign_messages", "streams": {topic: {"expected" (None: unknown),
    "received", "written"}}}``."""
    streams = {}
    for name, exp, rec, wr in zip(_get(msg, "streams"), _get(msg, "expected"), _get(msg, "received"),
                                  _get(msg, "written")):
        streams[str(name)] = {"expected": None if int(exp) < 0 else int(exp), "received": int(rec),
                              "written": int(wr)}
    return {"sink": str(_get(msg, "sink")), "path": str(_get(msg, "path")) or None, "final": bool(_get(msg, "final")),
            "outcome": str(_get(msg, "outcome")), "reason": str(_get(msg, "reason")),
            "acked_seq": int(_get(msg, "acked_seq")), "time_s": float(_get(msg, "time_s")),
            "foreign_messages": int(_get(msg, "foreign_messages")), "streams": streams}


def run_end_msg(run_id: str, outcome: str, reason: str, *, time_s: float, failed_node: str = "") -> RunEnd:
    """The launcher's verdict: ``outcome`` completed / aborted / incomplete, ``reason``, the last
    simulated time reached [s] and the node that failed first."""
    return RunEnd(run_id=str(run_id), seq=0, stamp=time_to_stamp(max(0.0, time_s)), time_s=float(max(0.0, time_s)),
                  outcome=str(outcome), reason=str(reason), failed_node=str(failed_node))


def new_run_id() -> str:
    """A fresh run identifier (RunInfo.run_id): a random UUID, e.g. ``3f0c9a52-...``."""
    return str(uuid.uuid4())


def cdr_run_id(data: bytes) -> str | None:
    """The ``run_id`` of a serialized vrbi_msgs message whose first field it is (every stream,
    RunInfo, DerailmentStatus, EndOfStream, SinkReport, RunEnd), read from the raw CDR bytes
    without decoding the rest; None when ``data`` is not such a message (too short, not CDR)."""
    if len(data) < 8 or data[0] != 0:
        return None
    little = data[1] & 1                       # encapsulation: 0x0000 CDR_BE, 0x0001 CDR_LE (or PL_CDR_*)
    (n,) = struct.unpack_from("<I" if little else ">I", data, 4)
    if n == 0 or 8 + n > len(data) or data[8 + n - 1] != 0:
        return None
    try:
        return bytes(data[8:8 + n - 1]).decode("utf-8")
    except UnicodeDecodeError:
        return None


def cdr_stream_header(data: bytes) -> tuple[str, int, float] | None:
    """``(run_id, seq, time_s)`` of a serialized stream message (GroundMotion, ContactForces,
    BridgeState, WheelsetSafety all begin ``run_id, seq (uint64), stamp, time_s (float64)``) from
    the raw CDR bytes, without decoding the rest; None when ``data`` is not such a message.  In
    the CDR body (after the 4-byte encapsulation header) the uint64 and the float64 are aligned
    to 8 bytes, the stamp's two 4-byte integers to 4."""
    got = _cdr_after_run_id(data, "Q8xd")          # seq; stamp at + 8; time_s at + 16
    if got is None:
        return None
    run_id, (seq, time_s) = got
    return run_id, int(seq), float(time_s)


def cdr_batch_header(data: bytes) -> tuple[str, int, float, int, float] | None:
    """``(run_id, seq, time_s, count, last_time_s)`` of a serialized stream batch
    (``GroundMotionBatch``, ...: the first sample's ``run_id, seq, stamp, time_s`` as in
    :func:`cdr_stream_header`, then ``count`` (uint32) and ``last_time_s`` (float64, aligned to 8))
    from the raw CDR bytes; None when ``data`` is not such a message."""
    got = _cdr_after_run_id(data, "Q8xdI4xd")      # seq; stamp + 8; time_s + 16; count + 24; last_time_s + 32
    if got is None:
        return None
    run_id, (seq, time_s, count, last) = got
    return run_id, int(seq), float(time_s), int(count), float(last)


def _cdr_after_run_id(data: bytes, fields: str) -> tuple[str, tuple] | None:
    """``(run_id, values)``: the run id of a serialized message whose first field it is and the
    ``struct`` ``fields`` that follow it from the next 8-byte boundary of the CDR body (which
    starts after the 4-byte encapsulation header); None when ``data`` is too short or not such
    a message."""
    run_id = cdr_run_id(data)
    if run_id is None:
        return None
    n = len(run_id.encode("utf-8")) + 1
    pos = 4 + ((4 + n + 7) // 8) * 8
    fmt = ("<" if data[1] & 1 else ">") + fields
    if pos + struct.calcsize(fmt) > len(data):
        return None
    return run_id, struct.unpack_from(fmt, data, pos)


#: sample type -> its batch type (the message a stream topic carries)
BATCH_OF = {GroundMotion: GroundMotionBatch, ContactForces: ContactForcesBatch, BridgeState: BridgeStateBatch,
            WheelsetSafety: WheelsetSafetyBatch}


class BatchError(ValueError):
    """A stream batch that breaks its invariants (msg_defs/msg/*Batch.msg)."""


def batch_msg(samples: list):
    """The batch message of consecutive stream samples (at least one, all of one type and run,
    seq consecutive): header from the first sample, ``count``, ``last_time_s``."""
    if not samples:
        raise BatchError("a batch needs at least one sample")
    first, last = samples[0], samples[-1]
    try:
        cls = BATCH_OF[type(first)]
    except KeyError:
        raise BatchError(f"{type(first).__name__} is not a stream sample type") from None
    return cls(run_id=first.run_id, seq=first.seq, stamp=first.stamp, time_s=first.time_s, count=len(samples),
               last_time_s=last.time_s, samples=samples)


def batch_samples(batch) -> list:
    """The samples of a stream batch, after checking its invariants: ``count`` = the number of
    samples >= 1, each sample of the batch's run, seq consecutive from the batch's ``seq``.
    Raises :class:`BatchError` naming the first broken one."""
    samples = batch.samples
    name = type(batch).__name__
    if batch.count != len(samples) or not samples:
        raise BatchError(f"{name} seq {batch.seq}: count {batch.count} but {len(samples)} sample(s)")
    seq, rid = batch.seq, batch.run_id
    for i, m in enumerate(samples):
        if m.seq != seq + i or m.run_id != rid:
            what = f"seq {m.seq}, expected {seq + i}" if m.seq != seq + i else f"run_id {m.run_id!r}, batch {rid!r}"
            raise BatchError(f"{name} seq {seq}: sample {i} has {what}")
    return samples


def make_run_id(scenario: str, record: str, pga_gal: float, when: datetime | None = None) -> str:
    """The run's readable name (RunInfo.run_name; the run's *id* is :func:`new_run_id`'s UUID):
    ``<scenario>_<record>_<pga>gal_<UTC timestamp>``, e.g. ``moving_train_tcu068_80gal_20260101T120000Z``;
    characters other than letters, digits, ``.``, ``-`` and ``_`` become ``_``."""
    when = (when or datetime.now(timezone.utc)).astimezone(timezone.utc)
    record_name = re.sub(r"\.(at2|txt|dat|cwb)$", "", str(record).replace("\\", "/").rsplit("/", 1)[-1],
                         flags=re.IGNORECASE)
    text = f"{scenario}_{record_name}_{float(pga_gal):g}gal_{when.strftime('%Y%m%dT%H%M%SZ')}"
    return re.sub(r"[^A-Za-z0-9._-]", "_", text)


def diagnostic_status(name: str, level: int, message: str, hardware_id: str = "", values: dict | None = None
                      ) -> DiagnosticStatus:
    """A ``diagnostic_msgs/DiagnosticStatus``; ``level`` one of DiagnosticStatus.OK/WARN/ERROR/STALE
    (as int 0..3 or bytes); ``values`` rendered with ``str`` (floats with repr precision)."""
    lvl = level if isinstance(level, bytes) else bytes([int(level)])
    kv = [KeyValue(key=str(k), value=repr(v) if isinstance(v, float) else str(v))
          for k, v in (values or {}).items()]
    return DiagnosticStatus(level=lvl, name=name, message=message, hardware_id=hardware_id, values=kv)


# ----------------------------------------------------------------------------- sequence numbers
class SequenceError(ValueError):
    """A stream's ``seq`` jumped (samples lost) or went back (reordered or duplicated)."""


class SequenceChecker:
    """Strict order check of one stream: ``check(seq)`` accepts exactly the next seq (0, 1, 2, ...)
    and raises :class:`SequenceError` for anything else, naming the stream and both numbers."""

    def __init__(self, stream: str, first: int = 0):
        self.stream = stream
        self.next_seq = int(first)
        self.count = 0

    def check(self, seq: int) -> None:
        seq = int(seq)
        if seq != self.next_seq:
            if seq > self.next_seq:
                raise SequenceError(f"sequence gap on {self.stream}: expected seq {self.next_seq}, got {seq} "
                                    f"({seq - self.next_seq} sample(s) missing)")
            raise SequenceError(f"sequence out of order on {self.stream}: expected seq {self.next_seq}, "
                                f"got {seq} (reordered or duplicated sample)")
        self.next_seq = seq + 1
        self.count += 1

    @property
    def last_seq(self) -> int:
        """Seq of the last accepted sample (-1 before the first)."""
        return self.next_seq - 1


@dataclass
class SequenceTally:
    """Lenient bookkeeping of one stream for an observer (the launcher): counts what arrives,
    and after the EndOfStream, how many of ``total_count`` samples never arrived."""

    stream: str
    received: int = 0
    out_of_order: int = 0        # samples whose seq was not above every earlier one
    max_seq: int = -1
    expected: int | None = None  # total_count of the EndOfStream, once received
    _seen: set = field(default_factory=set, repr=False)

    def add(self, seq: int) -> None:
        seq = int(seq)
        self.received += 1
        if seq <= self.max_seq:
            self.out_of_order += 1
        self.max_seq = max(self.max_seq, seq)
        self._seen.add(seq)

    @property
    def distinct(self) -> int:
        return len(self._seen)

    @property
    def lost(self) -> int:
        """Samples missing: of ``expected`` (after the EndOfStream) or below the highest seq seen."""
        total = self.expected if self.expected is not None else self.max_seq + 1
        inside = self.distinct if self.max_seq < total else sum(1 for s in self._seen if s < total)
        return max(0, total - inside)

    @property
    def complete(self) -> bool:
        """EndOfStream received and every one of its samples too."""
        return self.expected is not None and self.lost == 0


# ----------------------------------------------------------------------------- helpers
def _get(msg, name: str, *default):
    """Field ``name`` of an rclpy message, an ``mcap_ros2``-decoded one or a dict."""
    if isinstance(msg, dict):
        return msg[name] if not default else msg.get(name, default[0])
    return getattr(msg, name, *default)


def _nan_if_none(value) -> float:
    return math.nan if value is None else float(value)


def _none_if_nan(value) -> float | None:
    value = float(value)
    return None if math.isnan(value) else value


def _f64(a) -> array.array:
    return array.array("d", np.ascontiguousarray(a, dtype=np.float64).tobytes())


def _array(values, name: str, shape: tuple) -> np.ndarray:
    a = np.frombuffer(values, dtype=np.float64) if isinstance(values, array.array) else np.asarray(values, float)
    if a.size != int(np.prod(shape)):
        raise ValueError(f"{name}: expected {int(np.prod(shape))} values for shape {shape}, got {a.size}")
    return a.reshape(shape).copy()


def _vec3(vec, name: str) -> np.ndarray:
    v = np.asarray(vec, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"{name}: expected a 3-vector, got shape {v.shape}")
    return v
