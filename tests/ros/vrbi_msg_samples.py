"""Deterministic, fully populated samples of every vrbi_msgs message, and a field-by-field compare.

Shared by the in-process tests and by the publisher subprocess (dds_publisher.py), so both
sides build bit-identical messages.  Every field of every sample differs from its default
(tests check this), so a round trip that drops or mixes up a field is caught.
"""

from __future__ import annotations

import array
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Vector3

from vrbi_msgs.msg import (BridgeState, BridgeStateBatch, ContactForces, ContactForcesBatch, CriterionStatus,
                           DerailmentStatus, EndOfStream, GroundMotion, GroundMotionBatch, RunEnd, RunInfo, SinkReport,
                           WheelsetSafety, WheelsetSafetyBatch)

MSG_DIR = Path(__file__).resolve().parents[2] / "msg_defs" / "msg"

MESSAGE_TYPES = {cls.__name__: cls for cls in (
    GroundMotion, ContactForces, WheelsetSafety, DerailmentStatus, BridgeState, RunInfo,
    EndOfStream, CriterionStatus, SinkReport, RunEnd,
    GroundMotionBatch, ContactForcesBatch, BridgeStateBatch, WheelsetSafetyBatch)}

CARS = 3
WHEELSETS = 4
RUN_ID = "0f3c9a52-7d1e-4b8a-9c3f-2a6b1e0d4c5f"     # every sample's run (RunInfo.run_id, a UUID)


def stamp_of(time_s: float) -> Time:
    sec = int(time_s)
    return Time(sec=sec, nanosec=int(round((time_s - sec) * 1e9)))


def wheel_index(car: int, wheelset: int, side: int, wheelsets_per_car: int = WHEELSETS) -> int:
    """Documented index order of the per-wheel arrays (ContactForces, WheelsetSafety.syq)."""
    return (car * wheelsets_per_car + wheelset) * 2 + side


def wheelset_index(car: int, wheelset: int, wheelsets_per_car: int = WHEELSETS) -> int:
    return car * wheelsets_per_car + wheelset


def ground_motion(seq: int = 41) -> GroundMotion:
    t = 1.0 + 0.005 * seq + 0.0005
    return GroundMotion(
        run_id=RUN_ID, seq=seq, stamp=stamp_of(t), time_s=t,
        acceleration=Vector3(x=0.125 + seq, y=-2.5, z=9.80665e-1),
        velocity=Vector3(x=-0.0625, y=0.3125, z=-1e-3),
        displacement=Vector3(x=1e-4, y=-0.04375, z=7.5e-3),
        # one Vector3 per ground zone (left roadbed, left bearing, right bearing, right roadbed)
        zone_acceleration=[Vector3(x=0.0, y=0.0, z=0.0), Vector3(x=0.125 + seq, y=-2.5, z=9.80665e-1),
                           Vector3(x=0.25, y=-1.25, z=0.5 + 0.001 * seq), Vector3(x=0.0, y=1e-300, z=-7.0)],
        zone_velocity=[Vector3(x=0.0625 * z, y=-0.3125 * z, z=1e-3 * z) for z in range(4)],
        zone_displacement=[Vector3(x=1e-4 * z, y=0.04375, z=-7.5e-3 * z - seq) for z in range(4)])


def contact_forces() -> ContactForces:
    n_wheels = CARS * WHEELSETS * 2
    vertical = [0.0] * n_wheels
    lateral = [0.0] * n_wheels
    for car in range(CARS):
        for ws in range(WHEELSETS):
            for side in range(2):
                i = wheel_index(car, ws, side)
                vertical[i] = 70e3 + 1000.0 * car + 100.0 * ws + 10.0 * side + 0.5
                lateral[i] = (-1.0) ** side * (5e3 + 1000.0 * car + 100.0 * ws) + 0.25
    vertical[wheel_index(2, 3, 1)] = -12.5                      # an unloaded (lifted) wheel
    positions = [100.0 - 25.0 * car - {0: 2.5, 1: 5.0, 2: 20.0, 3: 22.5}[ws]
                 for car in range(CARS) for ws in range(WHEELSETS)]
    return ContactForces(
        run_id=RUN_ID, seq=2**40 + 7, stamp=stamp_of(12.345678901), time_s=12.345678901,
        cars=CARS, wheelsets_per_car=WHEELSETS,
        vertical_force_n=vertical, lateral_force_n=lateral, wheelset_position_m=positions)


def wheelset_safety() -> WheelsetSafety:
    n_ws = CARS * WHEELSETS
    return WheelsetSafety(
        run_id=RUN_ID, seq=123456, stamp=stamp_of(3.25), time_s=3.25,
        cars=CARS, wheelsets_per_car=WHEELSETS,
        yq=[0.05 * i + 0.01 for i in range(n_ws)],
        syq=[0.025 * i - 0.3 for i in range(2 * n_ws)],
        level=array.array("B", [i % 3 for i in range(n_ws)]),
        max_yq_so_far=0.61, worst_level_so_far=WheelsetSafety.LEVEL_DERAILMENT,
        wheel_yq=[0.0125 * i + 0.002 for i in range(2 * n_ws)],
        yq_duration=[0.01 * i + 0.001 for i in range(2 * n_ws)],
        unloading=[0.03 * i - 0.25 for i in range(2 * n_ws)],
        lift_off_s=[0.005 * (i % 3) for i in range(2 * n_ws)],
        criteria_peak_so_far=[0.61, 0.3125, 0.5, 0.75, 0.015],
        criteria_exceeded_so_far=[False, False, False, True, True])


def criterion_status(name: str = "wheel_yq") -> CriterionStatus:
    return CriterionStatus(
        name=name, unit="-", limit=0.8, standard="EN 14363:2016 running safety: 2 m sliding mean",
        parameter_names=["window_m"], parameter_values=[2.0], applicable=True,
        note="a note (normally only when not applicable)", has_peak=True, peak=0.9375, peak_located=True,
        peak_car=2, peak_wheelset=3, peak_side=CriterionStatus.SIDE_RIGHT, peak_time_s=4.25, peak_x_m=-31.5,
        exceeded=True, first_car=1, first_wheelset=2, first_side=CriterionStatus.SIDE_WHEELSET,
        first_time_s=3.125, first_x_m=12.75)


def derailment_status() -> DerailmentStatus:
    lift = CriterionStatus(name="lift_off", unit="s", limit=0.0, standard="any lift-off", applicable=True,
                           has_peak=True, peak=0.015, peak_located=True, peak_car=2, peak_wheelset=3,
                           peak_side=CriterionStatus.SIDE_LEFT, peak_time_s=7.25, peak_x_m=40.0, exceeded=True,
                           first_car=2, first_wheelset=3, first_side=CriterionStatus.SIDE_LEFT, first_time_s=7.24,
                           first_x_m=39.5)
    return DerailmentStatus(
        stamp=stamp_of(7.5), time_s=7.5, level=DerailmentStatus.LEVEL_POSSIBLE_DERAILMENT,
        max_yq=0.4375, car=2, wheelset=3, current_time_s=9.0, jump_detected=True, seq=5,
        run_id=RUN_ID, criteria=[criterion_status(), lift],
        tripped_first="wheel_yq", tripped_first_time_s=3.125)


def bridge_state() -> BridgeState:
    return BridgeState(
        run_id=RUN_ID, seq=999, stamp=stamp_of(1.0625), time_s=1.0625,
        midspan_displacement=Vector3(x=1e-5, y=-0.012, z=-0.0035),
        midspan_acceleration=Vector3(x=0.01, y=1.75, z=-0.5),
        midspan_torsion_rad=-2.5e-4, midspan_torsion_acceleration_radps2=0.0125,
        max_ballast_relative_displacement_m=0.0123,
        max_ballast_lateral_relative_displacement_m=0.011,
        max_ballast_vertical_relative_displacement_m=0.0042)


def run_info() -> RunInfo:
    return RunInfo(
        run_id=RUN_ID, run_name="shinkansen_box_girder_kobe_jma_1995_818gal_20240101T000000Z-é",
        scenario="shinkansen_box_girder", record="kobe_jma_1995",
        pga_lateral_gal=818.0, pga_vertical_gal=332.5, speed_kmh=270.0, cars=CARS,
        dt_s=5e-4, duration_s=20.0, software_version="0.1.0", direction="bidirectional",
        excitation="wave-passage 500 m/s",
        excitation_json='{"model": "wave-passage", "apparent_velocity_m_s": 500.0, "zones": {'
                        '"left_roadbed": {"factor": 1.0, "delay_s": 0.0}, '
                        '"left_bearing": {"factor": 1.0, "delay_s": 0.0}, '
                        '"right_bearing": {"factor": 1.0, "delay_s": 0.08}, '
                        '"right_roadbed": {"factor": 1.0, "delay_s": 0.08}}}',
        vehicle="shinkansen300",
        criteria_json='{"yq": 1.5, "wheel_yq": 0.8, "wheel_yq_window_m": 2.0, "yq_duration": 0.8, '
                      '"yq_duration_time_s": 0.05, "unloading": 0.6, "lift_off": 0.0}')


def end_of_stream() -> EndOfStream:
    return EndOfStream(run_id=RUN_ID, stamp=stamp_of(20.0005), time_s=20.0005, last_seq=39999, total_count=40000,
                       topic="/vrbi/ground_motion", reason="completed")


def sink_report() -> SinkReport:
    return SinkReport(
        run_id=RUN_ID, seq=17, stamp=stamp_of(8.79), time_s=8.79, sink="rerun_logger", path="bags/run.rrd",
        acked_seq=1757, final=True, outcome="incomplete", reason="wrote 1081 of 1759 samples of /vrbi/wheelset_safety",
        streams=["/vrbi/ground_motion", "/vrbi/wheelset_safety"], expected=[1759, -1], received=[1759, 1082],
        written=[1758, 1081], foreign_messages=12)


def run_end() -> RunEnd:
    return RunEnd(run_id=RUN_ID, seq=3, stamp=stamp_of(3.215), time_s=3.215, outcome="aborted",
                  reason="node vrbi_solver died (killed by SIGKILL)", failed_node="vrbi_solver")


def batch_of(sample, n: int = 2):
    """A stream batch of ``n`` consecutive samples starting with ``sample`` (each next one a copy
    with seq + 1 and its time one 5 ms step later), header fields as msg_defs/msg/*Batch.msg say."""
    import copy

    items = [sample]
    for _ in range(n - 1):
        nxt = copy.deepcopy(items[-1])
        nxt.seq += 1
        nxt.time_s += 0.005
        nxt.stamp = stamp_of(nxt.time_s)
        items.append(nxt)
    cls = {GroundMotion: GroundMotionBatch, ContactForces: ContactForcesBatch, BridgeState: BridgeStateBatch,
           WheelsetSafety: WheelsetSafetyBatch}[type(sample)]
    return cls(run_id=sample.run_id, seq=sample.seq, stamp=sample.stamp, time_s=sample.time_s, count=n,
               last_time_s=items[-1].time_s, samples=items)


def samples() -> dict:
    """One fully populated message of every type, by type name."""
    return {
        "GroundMotionBatch": batch_of(ground_motion()),
        "ContactForcesBatch": batch_of(contact_forces()),
        "BridgeStateBatch": batch_of(bridge_state()),
        "WheelsetSafetyBatch": batch_of(wheelset_safety(), 3),
        "GroundMotion": ground_motion(),
        "ContactForces": contact_forces(),
        "WheelsetSafety": wheelset_safety(),
        "DerailmentStatus": derailment_status(),
        "BridgeState": bridge_state(),
        "RunInfo": run_info(),
        "EndOfStream": end_of_stream(),
        "CriterionStatus": criterion_status(),
        "SinkReport": sink_report(),
        "RunEnd": run_end(),
    }


def is_message(value) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def assert_msg_equal(a, b, path: str = "") -> None:
    """Field-by-field equality (recursing into nested messages, element-wise for arrays)."""
    assert type(a) is type(b), f"{path or 'message'}: {type(a).__name__} != {type(b).__name__}"
    for field in type(a).get_fields_and_field_types():
        va, vb = getattr(a, field), getattr(b, field)
        where = f"{path}.{field}" if path else field
        if is_message(va):
            assert_msg_equal(va, vb, where)
        elif isinstance(va, (array.array, list, tuple)):
            assert type(va) is type(vb), f"{where}: {type(va)} != {type(vb)}"
            assert len(va) == len(vb), f"{where}: length {len(va)} != {len(vb)}"
            for i, (ea, eb) in enumerate(zip(va, vb)):
                if is_message(ea):
                    assert_msg_equal(ea, eb, f"{where}[{i}]")
                else:
                    assert ea == eb, f"{where}[{i}]: {ea!r} != {eb!r}"
        else:
            assert type(va) is type(vb) and va == vb, f"{where}: {va!r} != {vb!r}"
    assert a == b, f"{path or type(a).__name__}: generated __eq__ disagrees"


def fields_equal_to_default(msg, path: str = "") -> list[str]:
    """Fields (dotted paths) of ``msg`` still at their default value."""
    default = type(msg)()
    out = []
    for field in type(msg).get_fields_and_field_types():
        value, dflt = getattr(msg, field), getattr(default, field)
        where = f"{path}.{field}" if path else field
        if is_message(value):
            out += fields_equal_to_default(value, where)
        elif value == dflt:
            out.append(where)
    return out
