"""vrbi_ros.io.messages: engine <-> vrbi_msgs conversion, without any node or rclpy.init.

Exact answers: the engine frame (x along, y up, z right) maps to REP 103 (x along, y left,
z up) as x_rep = x, y_rep = -z, z_rep = y - a signed permutation, so every round trip is exact
(compared with ``==``, not a tolerance) and a lateral force changes sign.  The per-wheel index is
((car * wheelsets + wheelset) * 2 + side) with side 0 left, 1 right.
"""

from __future__ import annotations

import math
from datetime import datetime, timezone

import numpy as np
import pytest

pytest.importorskip("vrbi_msgs.msg")

from vrbi_ros.engine import safety  # noqa: E402
from vrbi_ros.engine.studies.simulate import BridgeSample  # noqa: E402
from vrbi_ros.io import messages as M  # noqa: E402

pytestmark = pytest.mark.ros

RNG = np.random.default_rng(20020101)


def test_vectors_map_engine_axes_to_rep103():
    """Engine (along, up, right) = (1, 2, 3) -> REP 103 (along, left, up) = (1, -3, 2)."""
    v = M.vector3_from_engine([1.0, 2.0, 3.0])
    assert (v.x, v.y, v.z) == (1.0, -3.0, 2.0)
    assert M.vector3_to_engine(v).tolist() == [1.0, 2.0, 3.0]


def test_lateral_sign():
    """A force to the right (engine +z) is a negative REP 103 y (left)."""
    assert M.lateral_engine_to_rep103(np.array([5.0, -2.0])).tolist() == [-5.0, 2.0]
    assert M.lateral_rep103_to_engine(np.array([-5.0, 2.0])).tolist() == [5.0, -2.0]


def test_stamp():
    """1.005 s = 1 s + 5 000 000 ns; the stamp and time_s agree to 1 ns."""
    stamp = M.time_to_stamp(1.005)
    assert (stamp.sec, stamp.nanosec) == (1, 5_000_000)
    assert abs(M.stamp_to_time(stamp) - 1.005) < 1e-9
    assert (M.time_to_stamp(0.0).sec, M.time_to_stamp(0.0).nanosec) == (0, 0)
    with pytest.raises(ValueError, match="time_s"):
        M.time_to_stamp(-0.1)
    with pytest.raises(ValueError, match="time_s"):
        M.time_to_stamp(math.nan)


def test_ground_motion_round_trip():
    acc, vel, disp = RNG.normal(size=(3, 3))
    msg = M.ground_motion_to_msg(7, 0.035, acc, vel, disp)
    assert msg.seq == 7 and msg.time_s == 0.035
    assert (msg.acceleration.x, msg.acceleration.y, msg.acceleration.z) == (acc[0], -acc[2], acc[1])
    back = M.ground_motion_from_msg(msg)
    for a, b in zip((acc, vel, disp), back):
        assert np.array_equal(a, b)


def test_ground_motion_uniform_leaves_the_zone_arrays_empty():
    """Uniform excitation: no zone arrays, the same bytes as before they existed."""
    acc, vel, disp = RNG.normal(size=(3, 3))
    msg = M.ground_motion_to_msg(0, 0.0, acc, vel, disp)
    assert len(msg.zone_acceleration) == len(msg.zone_velocity) == len(msg.zone_displacement) == 0
    assert all(a.shape == (3,) for a in M.ground_motion_from_msg(msg))


def test_ground_motion_zone_round_trip():
    """Zone samples (4, 3) by zone in ZONES order, REP 103 per element, back exactly; the main
    fields stay the reference motion."""
    from vrbi_ros.engine.excitation import ZONES

    acc, vel, disp = RNG.normal(size=(3, 3))
    zones = tuple(RNG.normal(size=(len(ZONES), 3)) for _ in range(3))
    msg = M.ground_motion_to_msg(3, 0.015, acc, vel, disp, zones)
    assert len(msg.zone_acceleration) == len(msg.zone_velocity) == len(msg.zone_displacement) == 4
    right_bearing = ZONES.index("right_bearing")
    v = msg.zone_velocity[right_bearing]
    za = zones[1][right_bearing]
    assert (v.x, v.y, v.z) == (za[0], -za[2], za[1])
    assert (msg.acceleration.x, msg.acceleration.y, msg.acceleration.z) == (acc[0], -acc[2], acc[1])
    back = M.ground_motion_from_msg(msg)
    for a, b in zip(zones, back):
        assert b.shape == (4, 3) and np.array_equal(a, b)


def test_ground_motion_bad_zone_arrays_name_the_field():
    zones = tuple(np.zeros((4, 3)) for _ in range(3))
    msg = M.ground_motion_to_msg(0, 0.0, np.zeros(3), np.zeros(3), np.zeros(3), zones)
    msg.zone_velocity = msg.zone_velocity[:3]
    with pytest.raises(ValueError, match="zone_velocity: expected 4 zones"):
        M.ground_motion_from_msg(msg)
    with pytest.raises(ValueError, match=r"zone disp: expected shape \(4, 3\)"):
        M.ground_motion_to_msg(0, 0.0, np.zeros(3), np.zeros(3), np.zeros(3), (zones[0], zones[1], np.zeros(3)))


def test_run_info_carries_the_excitation():
    """RunInfo: the label and the describe() dict as JSON; run_info_excitation reads both back."""
    import json

    from vrbi_ros.engine.excitation import ExcitationConfig
    from vrbi_ros.engine.studies.scenario import load_scenario

    sc = load_scenario("moving_train").with_overrides(excitation={"model": "wave-passage",
                                                                  "apparent_velocity_m_s": 500.0})
    msg = M.run_info_msg("r", sc, pga_lateral_gal=80.0, pga_vertical_gal=0.0, duration_s=1.0,
                         software_version="x", span_m=40.0)
    assert msg.excitation == "wave-passage 500 m/s"
    assert json.loads(msg.excitation_json) == sc.excitation.describe(40.0)
    assert json.loads(msg.excitation_json)["zones"]["right_bearing"]["delay_s"] == pytest.approx(0.08, rel=1e-12)
    assert M.run_info_excitation(msg) == {**sc.excitation.describe(40.0), "label": "wave-passage 500 m/s"}
    uniform = M.run_info_msg("r", load_scenario("resting_car"), pga_lateral_gal=80.0, pga_vertical_gal=0.0,
                             duration_s=1.0, software_version="x", span_m=40.0)
    assert uniform.excitation == "uniform"
    assert json.loads(uniform.excitation_json) == ExcitationConfig().describe(40.0)
    assert M.run_info_excitation({"run_id": "old bag"}) is None


def test_contact_forces_round_trip_and_index_order():
    cars, wheelsets = 3, 4
    V = RNG.uniform(5e4, 9e4, size=(cars, wheelsets, 2))
    H = RNG.normal(0.0, 5e3, size=(cars, wheelsets, 2))
    x = RNG.uniform(0.0, 100.0, size=(cars, wheelsets))
    msg = M.contact_forces_to_msg(12, 0.06, V, H, x)
    assert (msg.cars, msg.wheelsets_per_car) == (cars, wheelsets)
    car, ws, side = 2, 1, 1                               # right wheel of car 3, wheelset 2
    k = (car * wheelsets + ws) * 2 + side
    assert msg.vertical_force_n[k] == V[car, ws, side]
    assert msg.lateral_force_n[k] == -H[car, ws, side]    # +y (left) in the message
    assert msg.wheelset_position_m[car * wheelsets + ws] == x[car, ws]
    V2, H2, x2 = M.contact_forces_from_msg(msg)
    assert np.array_equal(V, V2) and np.array_equal(H, H2) and np.array_equal(x, x2)


def test_contact_forces_bad_lengths_name_the_field():
    msg = M.contact_forces_to_msg(0, 0.0, np.ones((1, 4, 2)), np.zeros((1, 4, 2)), np.zeros((1, 4)))
    msg.cars = 2
    with pytest.raises(ValueError, match="vertical_force_n"):
        M.contact_forces_from_msg(msg)
    with pytest.raises(ValueError, match="wheelset_x"):
        M.contact_forces_to_msg(0, 0.0, np.ones((1, 4, 2)), np.zeros((1, 4, 2)), np.zeros((2, 4)))


def test_bridge_state_round_trip():
    """Torsion is a rotation about x, the same axis in both frames: its sign is kept."""
    b = BridgeSample(RNG.normal(size=3), RNG.normal(size=3), 1.5e-4, -2.5e-3, 1.2e-4, 3.4e-5)
    msg = M.bridge_state_to_msg(3, 0.015, b)
    assert msg.midspan_torsion_rad == 1.5e-4 and msg.midspan_torsion_acceleration_radps2 == -2.5e-3
    assert msg.midspan_displacement.y == -b.midspan_displacement[2]
    assert msg.max_ballast_relative_displacement_m == b.ballast_lateral     # what DS-804 is checked on
    back = M.bridge_state_from_msg(msg)
    assert np.array_equal(back.midspan_displacement, b.midspan_displacement)
    assert np.array_equal(back.midspan_acceleration, b.midspan_acceleration)
    assert (back.midspan_torsion, back.midspan_torsion_acceleration, back.ballast_lateral,
            back.ballast_vertical) == (b.midspan_torsion, b.midspan_torsion_acceleration, b.ballast_lateral,
                                       b.ballast_vertical)


def test_wheelset_safety_round_trip_with_unloaded_wheel():
    """A wheel with V <= 0 has SYQ = inf, YQ reported as 2.0 and level 2 (safety module)."""
    V = np.full((2, 4, 2), 7e4)
    H = np.full((2, 4, 2), 1e4)
    V[1, 3, 0] = -1.0
    res = safety.wheelset_yq(V, H)
    msg = M.wheelset_safety_to_msg(5, 0.025, res.yq, res.syq, res.level, float(res.yq.max()), int(res.level.max()))
    yq, syq, level = M.wheelset_safety_from_msg(msg)
    assert np.array_equal(yq, res.yq) and np.array_equal(syq, res.syq) and np.array_equal(level, res.level)
    assert math.isinf(msg.syq[(1 * 4 + 3) * 2 + 0]) and msg.level[1 * 4 + 3] == 2
    assert msg.worst_level_so_far == 2 and msg.max_yq_so_far == 2.0
    with pytest.raises(ValueError, match="level"):
        M.wheelset_safety_to_msg(0, 0.0, res.yq, res.syq, res.level + 3, 0.0, 0)


def test_derailment_status_from_tracker():
    tracker = safety.SafetyTracker(2)
    V = np.full((2, 4, 2), 7e4)
    H = np.zeros((2, 4, 2))
    tracker.update(0.0, V, H)
    H[1, 2, 1] = 1.12e5                                   # YQ = 1.6: possible derailment at t = 0.005
    tracker.update(0.005, V, H)
    msg = M.derailment_status_to_msg(tracker.summary(), 1, 0.005, "run")
    # the index [1, 2] of the tracker is car 2, wheelset 3 in the message (numbers from 1)
    assert (tracker.summary().car, tracker.summary().wheelset) == (1, 2)
    assert (msg.level, msg.car, msg.wheelset, msg.time_s, msg.seq, msg.run_id) == (1, 2, 3, 0.005, 1, "run")
    assert M.derailment_status_worst(msg) == {"car": 2, "wheelset": 3, "time_s": 0.005}
    assert msg.max_yq == pytest.approx(1.6, rel=1e-12) and not msg.jump_detected
    empty = M.derailment_status_to_msg(safety.SafetyTracker(0).summary(), 0, 0.0, "")
    assert (empty.max_yq, empty.level, empty.car, empty.wheelset) == (0.0, 0, 0, 0)       # 0: no place yet
    assert M.derailment_status_worst(empty) is None


# ----------------------------------------------------------------------------- running-safety criteria
def criteria_run(speed=50.0, limits=None, lift=True):
    """A CriteriaTracker over 40 steps (dt 5 ms) of 2 cars at V = 70 kN: the left wheel of car 1,
    wheelset 2 (index [0, 1, 0]) takes H = 40 kN from step 10 (Y/Q 0.57, below every default
    limit); with ``lift`` the right wheel of car 2, wheelset 3 (index [1, 2, 1]) is off the rail
    (V = -1 kN) for steps 20..22, which exceeds every default limit at t = 0.1 s."""
    from vrbi_ros.engine.criteria import CriteriaConfig, CriteriaTracker

    cfg = CriteriaConfig(**(limits or {}))
    n, dt = 40, 0.005
    V = np.full((n, 2, 4, 2), 7.0e4)
    H = np.zeros((n, 2, 4, 2))
    H[10:, 0, 1, 0] = 4.0e4
    if lift:
        V[20:23, 1, 2, 1] = -1.0e3
    x = np.broadcast_to(np.arange(n)[:, None, None] * dt * speed + np.arange(4) * 2.5, (n, 2, 4))
    tracker = CriteriaTracker(cfg, dt=dt, speed=speed, Q0=V[0], shape=(2, 4, 2))
    tracker.update_batch(np.arange(n) * dt, V, H, x)
    return tracker


@pytest.mark.parametrize("speed, limits, lift, tripped", [
    (50.0, None, True, ("yq", 0.1)),                 # every criterion at t = 0.1: a tie goes to yq (report order)
    (0.0, None, False, None),                        # at rest: wheel_yq not applicable; nothing exceeded
    (50.0, {"yq": 0.2, "wheel_yq": 0.1, "lift_off": 0.004}, True, ("yq", 0.05))])
def test_criteria_report_round_trip_through_derailment_status(speed, limits, lift, tripped):
    """The tracker's report -> DerailmentStatus (and through CDR) -> the same dict, exactly;
    tripped_first is first_tripped of the report."""
    from rclpy.serialization import deserialize_message, serialize_message
    from vrbi_msgs.msg import DerailmentStatus

    from vrbi_ros.engine.criteria import CRITERIA, first_tripped

    report = criteria_run(speed, limits, lift).report()
    msg = M.derailment_status_to_msg(safety.SafetyTracker(2).summary(), 3, 0.195, "run", criteria=report)
    assert [c.name for c in msg.criteria] == list(CRITERIA)
    back = deserialize_message(serialize_message(msg), DerailmentStatus)
    for m in (msg, back):
        assert M.criteria_report_from_msg(m) == report
        assert M.tripped_first_from_msg(m) == first_tripped(report)
    if tripped:
        assert (msg.tripped_first, msg.tripped_first_time_s) == tripped
    else:
        assert msg.tripped_first == "" and math.isnan(msg.tripped_first_time_s)
    yq, lift_off, wheel = (msg.criteria[CRITERIA.index(c)] for c in ("yq", "lift_off", "wheel_yq"))
    if lift:
        assert lift_off.peak == 0.015 and lift_off.peak_located
        assert (lift_off.peak_car, lift_off.peak_wheelset, lift_off.peak_side) == (2, 3, lift_off.SIDE_RIGHT)
        assert (lift_off.first_car, lift_off.first_wheelset) == (2, 3)
        assert report["lift_off"]["peak_at"]["car"] == 2 and report["lift_off"]["peak_at"]["wheelset"] == 3
        assert yq.peak == 2.0 and yq.peak_side == yq.SIDE_WHEELSET
    else:
        assert lift_off.has_peak and lift_off.peak == 0.0 and not lift_off.peak_located
        assert report["lift_off"]["peak_at"] is None
    if speed:
        assert wheel.applicable and list(wheel.parameter_names) == ["window_m"] and wheel.parameter_values[0] == 2.0
    else:
        assert not wheel.applicable and not wheel.has_peak and math.isnan(wheel.peak) and wheel.note
        assert "note" in report["wheel_yq"] and "peak_at" not in report["wheel_yq"]


def test_criteria_report_before_any_sample_and_without_lift_off():
    """No sample yet (no peak, no peak_at key) and a lift_off peak of 0 (peak_at None) survive."""
    from vrbi_ros.engine.criteria import CriteriaConfig, CriteriaTracker

    tracker = CriteriaTracker(CriteriaConfig(), dt=0.005, speed=0.0, Q0=7e4, shape=(1, 4, 2))
    empty = tracker.report()
    assert M.criteria_report_from_msg(M.criteria_to_msgs(empty)) == empty
    tracker.update_batch([0.0], np.full((1, 1, 4, 2), 7e4), np.zeros((1, 1, 4, 2)))   # no positions
    report = tracker.report()
    assert report["yq"]["peak_at"]["x_m"] is None
    assert M.criteria_report_from_msg(M.criteria_to_msgs(report)) == report
    assert M.criteria_report_from_msg({"run_id": "old"}) == {} and M.tripped_first_from_msg({"tripped_first": ""}) is None


def test_wheelset_safety_carries_the_criteria_signals():
    """Each step's signals (per wheel, ContactForces order) and the running peaks / flags."""
    from vrbi_ros.engine.criteria import CRITERIA

    tracker = criteria_run()
    V = np.full((1, 2, 4, 2), 7.0e4)
    H = np.zeros((1, 2, 4, 2))
    V[0, 1, 2, 1] = -1.0e3
    sig = {k: v[0] for k, v in tracker.signals(V, H).items()}
    report = tracker.report()
    res = safety.wheelset_yq(V[0], H[0])
    msg = M.wheelset_safety_to_msg(7, 0.035, res.yq, res.syq, res.level, 2.0, 2, criteria_signals=sig,
                                   criteria_report=report)
    back = M.wheelset_safety_criteria_from_msg(msg)
    for k in ("wheel_yq", "yq_duration", "unloading", "lift_off"):
        assert np.array_equal(back[k], sig[k]), k
    assert msg.lift_off_s[(1 * 4 + 2) * 2 + 1] == 0.005 and msg.unloading[(1 * 4 + 2) * 2 + 1] == 1.0 + 1.0 / 70.0
    assert back["peak_so_far"] == {c: report[c]["peak"] for c in CRITERIA}
    assert back["exceeded_so_far"] == {c: report[c]["exceeded"] for c in CRITERIA}
    still = criteria_run(speed=0.0)                       # at rest: no sliding mean, the field stays empty
    sig0 = {k: (None if v is None else v[0]) for k, v in still.signals(V, H).items()}
    msg0 = M.wheelset_safety_to_msg(0, 0.0, res.yq, res.syq, res.level, 0.0, 0, criteria_signals=sig0,
                                    criteria_report=still.report())
    assert len(msg0.wheel_yq) == 0 and math.isnan(msg0.criteria_peak_so_far[1])
    back0 = M.wheelset_safety_criteria_from_msg(msg0)
    assert back0["wheel_yq"] is None and back0["peak_so_far"]["wheel_yq"] is None
    plain = M.wheelset_safety_criteria_from_msg(M.wheelset_safety_to_msg(0, 0.0, res.yq, res.syq, res.level, 0.0, 0))
    assert plain == {"wheel_yq": None, "yq_duration": None, "unloading": None, "lift_off": None,
                     "peak_so_far": {}, "exceeded_so_far": {}}
    with pytest.raises(ValueError, match="unloading: expected shape"):
        M.wheelset_safety_to_msg(0, 0.0, res.yq, res.syq, res.level, 0.0, 0,
                                 criteria_signals={**sig, "unloading": sig["unloading"][:1]})


def test_run_info_carries_vehicle_and_criteria_limits():
    import dataclasses
    import json

    from vrbi_ros.engine.config import ConfigError
    from vrbi_ros.engine.studies.scenario import load_scenario

    sc = load_scenario("resting_car").with_overrides(criteria={"yq": 1.2, "unloading": 0.8})
    msg = M.run_info_msg("r", sc, pga_lateral_gal=80.0, pga_vertical_gal=0.0, duration_s=1.0,
                         software_version="x", span_m=40.0, vehicle="paper")
    assert msg.vehicle == "paper" and json.loads(msg.criteria_json) == dataclasses.asdict(sc.criteria)
    assert M.run_info_criteria(msg) == sc.criteria and M.run_info_criteria(msg).yq == 1.2
    assert M.run_info_criteria({"run_id": "old bag"}) is None
    with pytest.raises(ConfigError, match="RunInfo criteria_json: key .unloading.: value 1.5"):
        M.run_info_criteria({"criteria_json": '{"unloading": 1.5}'})
    with pytest.raises(ConfigError, match="RunInfo criteria_json: not JSON"):
        M.run_info_criteria({"criteria_json": "{yq"})


def test_end_of_stream_and_run_id():
    eos = M.end_of_stream_msg("/vrbi/ground_motion", 99, 100, 0.495, "completed")
    assert (eos.last_seq, eos.total_count, eos.topic, eos.reason) == (99, 100, "/vrbi/ground_motion", "completed")
    assert M.end_of_stream_msg("/t", -1, 0, 0.0, "error: x").last_seq == 0
    when = datetime(2026, 1, 2, 3, 4, 5, tzinfo=timezone.utc)
    assert M.make_run_id("moving_train", "tcu068", 80.0, when) == "moving_train_tcu068_80gal_20260102T030405Z"
    assert M.make_run_id("s", "/data/my rec.AT2", 12.5, when) == "s_my_rec_12.5gal_20260102T030405Z"


def test_every_message_carries_the_run_id_first():
    """Every *_to_msg takes run_id; serialized, the id is the first field and cdr_run_id reads it
    from the raw bytes (what the recorder filters by), for every vrbi message type."""
    from rclpy.serialization import serialize_message
    from vrbi_msgs.msg import BridgeState, ContactForces, DerailmentStatus, EndOfStream, GroundMotion, RunInfo

    rid = M.new_run_id()
    assert len(rid) == 36 and rid.count("-") == 4 and rid != M.new_run_id()
    z3 = np.zeros(3)
    built = [M.ground_motion_to_msg(3, 0.015, z3, z3, z3, run_id=rid),
             M.contact_forces_to_msg(3, 0.015, np.ones((1, 4, 2)), np.zeros((1, 4, 2)), np.zeros((1, 4)), run_id=rid),
             M.bridge_state_to_msg(3, 0.015, BridgeSample(z3, z3, 0.0, 0.0, 0.0, 0.0), run_id=rid),
             M.wheelset_safety_to_msg(3, 0.015, np.zeros((1, 4)), np.zeros((1, 4, 2)), np.zeros((1, 4), int), 0.0, 0,
                                      run_id=rid),
             M.end_of_stream_msg("/t", 3, 4, 0.015, "completed", run_id=rid),
             M.derailment_status_to_msg(safety.SafetyTracker(1).summary(), 0, 0.0, rid),
             M.sink_report_msg(rid, 0, "mcap_recorder", "a.mcap", time_s=0.0, acked_seq=-1, streams={}),
             M.run_end_msg(rid, "completed", "completed", time_s=1.0)]
    for msg in built:
        assert msg.run_id == rid and list(type(msg).get_fields_and_field_types())[0] == "run_id", type(msg)
        assert M.cdr_run_id(serialize_message(msg)) == rid, type(msg)
    for cls in (GroundMotion, ContactForces, BridgeState, EndOfStream, DerailmentStatus, RunInfo):
        assert M.cdr_run_id(serialize_message(cls())) == ""
    assert M.cdr_run_id(b"") is None and M.cdr_run_id(b"\0\1\0\0\xff\0\0\0abc") is None
    # the streams' seq and time after it (aligned to 8 in the CDR body), for run ids of every padding
    for n in range(0, 9):
        run = "r" * n
        for seq, t in ((0, 0.0), (7, 0.035), (2**40 + 3, 1.0e6 + 0.005), (2**64 - 1, 2.5)):
            for msg in (M.ground_motion_to_msg(seq, t, z3, z3, z3, run_id=run),
                        M.contact_forces_to_msg(seq, t, np.ones((1, 4, 2)), np.zeros((1, 4, 2)), np.zeros((1, 4)),
                                                run_id=run),
                        M.bridge_state_to_msg(seq, t, BridgeSample(z3, z3, 0.0, 0.0, 0.0, 0.0), run_id=run),
                        M.wheelset_safety_to_msg(seq, t, np.zeros((1, 4)), np.zeros((1, 4, 2)),
                                                 np.zeros((1, 4), int), 0.0, 0, run_id=run)):
                assert M.cdr_stream_header(serialize_message(msg)) == (run, seq, msg.time_s), type(msg)
    assert M.cdr_stream_header(serialize_message(M.ground_motion_to_msg(5, 0.0, z3, z3, z3, run_id=rid))[:60]) is None


def test_stream_batches():
    """A batch of consecutive samples: header = the first sample's run, seq, stamp, time_s, then
    count and the last time; its raw header read back for run ids of every padding and seq up to
    2^64 - 2 on all four streams; batch_samples refuses a wrong count, a gap and a foreign sample,
    naming them; a batch needs a sample, of a stream type."""
    from rclpy.serialization import serialize_message
    from vrbi_msgs.msg import ContactForcesBatch, GroundMotionBatch, RunInfo

    z3 = np.zeros(3)
    makers = (lambda i, t, run: M.ground_motion_to_msg(i, t, z3, z3, z3, run_id=run),
              lambda i, t, run: M.contact_forces_to_msg(i, t, np.ones((1, 4, 2)), np.zeros((1, 4, 2)), np.zeros((1, 4)),
                                                        run_id=run),
              lambda i, t, run: M.bridge_state_to_msg(i, t, BridgeSample(z3, z3, 0.0, 0.0, 0.0, 0.0), run_id=run),
              lambda i, t, run: M.wheelset_safety_to_msg(i, t, np.zeros((1, 4)), np.zeros((1, 4, 2)),
                                                         np.zeros((1, 4), int), 0.0, 0, run_id=run))
    for n in range(0, 9):
        run = "r" * n
        for seq, count in ((0, 1), (7, 3), (2**64 - 3, 2)):
            for make in makers:
                samples = [make(seq + k, 0.005 * k + 1.25, run) for k in range(count)]
                batch = M.batch_msg(samples)
                assert type(batch) is M.BATCH_OF[type(samples[0])]
                assert (batch.run_id, batch.seq, batch.count, batch.stamp) == (run, seq, count, samples[0].stamp)
                assert M.batch_samples(batch) == samples
                head = M.cdr_batch_header(serialize_message(batch))
                assert head == (run, seq, 1.25, count, 0.005 * (count - 1) + 1.25), (type(batch), head)
                assert M.cdr_stream_header(serialize_message(batch)) == (run, seq, 1.25)
    good = [makers[0](i, 0.005 * i, "a") for i in range(3)]
    assert M.cdr_batch_header(serialize_message(M.batch_msg(good))[:40]) is None
    bad = M.batch_msg(good)
    bad.count = 4
    with pytest.raises(M.BatchError, match="GroundMotionBatch seq 0: count 4 but 3 sample"):
        M.batch_samples(bad)
    with pytest.raises(M.BatchError, match="sample 2 has seq 3, expected 2"):
        M.batch_samples(GroundMotionBatch(run_id="a", seq=0, count=3, samples=[*good[:2], makers[0](3, 0.0, "a")]))
    with pytest.raises(M.BatchError, match="sample 1 has run_id 'b', batch 'a'"):
        M.batch_samples(GroundMotionBatch(run_id="a", seq=0, count=2, samples=[good[0], makers[0](1, 0.0, "b")]))
    with pytest.raises(M.BatchError, match="count 0 but 0 sample"):
        M.batch_samples(ContactForcesBatch(run_id="a", seq=0, count=0))
    with pytest.raises(M.BatchError, match="at least one sample"):
        M.batch_msg([])
    with pytest.raises(M.BatchError, match="RunInfo is not a stream sample type"):
        M.batch_msg([RunInfo()])


def test_sink_report_and_run_end_round_trip():
    streams = {"/vrbi/ground_motion": {"expected": 1759, "received": 1759, "written": 1759},
               "/vrbi/wheelset_safety": {"expected": None, "received": 1082, "written": 1081}}
    msg = M.sink_report_msg("r", 4, "rerun_logger", "x.rrd", time_s=5.4, acked_seq=1080, streams=streams,
                            final=True, outcome="incomplete", reason="wrote 1081 of 1759", foreign_messages=3)
    back = M.sink_report_from_msg(msg)
    assert back == {"sink": "rerun_logger", "path": "x.rrd", "final": True, "outcome": "incomplete",
                    "reason": "wrote 1081 of 1759", "acked_seq": 1080, "time_s": 5.4, "foreign_messages": 3,
                    "streams": streams}
    assert list(msg.expected) == [1759, -1] and msg.seq == 4
    end = M.run_end_msg("r", "aborted", "node vrbi_solver died (killed by SIGKILL)", time_s=3.215,
                        failed_node="vrbi_solver")
    assert (end.outcome, end.failed_node, end.time_s, end.stamp.sec, end.stamp.nanosec) == (
        "aborted", "vrbi_solver", 3.215, 3, 215_000_000)


def test_engine_step_round_trip():
    """A real engine step: contact forces and bridge state survive engine -> msg -> engine exactly."""
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation

    sim = Simulation(load_scenario("resting_car").with_overrides(duration_s=0.02))
    r = sim.step(sim.motion.sample(1))
    V, H, x = M.contact_forces_from_msg(M.contact_forces_to_msg(r.step, r.time_s, r.vertical_force,
                                                                r.lateral_force, r.wheelset_x))
    assert np.array_equal(V, r.vertical_force) and np.array_equal(H, r.lateral_force)
    assert np.array_equal(x, r.wheelset_x)
    b = M.bridge_state_from_msg(M.bridge_state_to_msg(r.step, r.time_s, r.bridge))
    assert np.array_equal(b.midspan_displacement, r.bridge.midspan_displacement)


def test_engine_zone_step_through_messages():
    """A fixed-approaches run stepped with its samples through GroundMotion gives the batch
    engine's forces bit for bit (the from-function returns what Simulation.step takes), and a
    uniform (3,) sample is refused."""
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation

    sc = load_scenario("resting_car").with_overrides(duration_s=0.02, excitation={"model": "fixed-approaches"})
    batch, graph = Simulation(sc), Simulation(sc)
    for i in (1, 2):
        msg = M.ground_motion_to_msg(i, i * graph.dt, *graph.ground_sample(i), graph.zone_sample(i))
        a, b = batch.step(), graph.step(M.ground_motion_from_msg(msg))
        assert np.array_equal(a.vertical_force, b.vertical_force) and np.array_equal(a.lateral_force, b.lateral_force)
    with pytest.raises(ValueError, match="zones"):
        graph.step(M.ground_motion_from_msg(M.ground_motion_to_msg(3, 3 * graph.dt, *graph.ground_sample(3))))


# ----------------------------------------------------------------------------- sequence numbers
def test_sequence_checker_accepts_consecutive():
    c = M.SequenceChecker("/s")
    for seq in range(5):
        c.check(seq)
    assert (c.count, c.last_seq, c.next_seq) == (5, 4, 5)


def test_sequence_checker_gap():
    c = M.SequenceChecker("/vrbi/ground_motion")
    c.check(0)
    c.check(1)
    with pytest.raises(M.SequenceError, match=r"gap on /vrbi/ground_motion: expected seq 2, got 4 \(2 sample"):
        c.check(4)
    assert c.count == 2                                   # the bad sample is not accepted


@pytest.mark.parametrize("seq", [0, 1])
def test_sequence_checker_reorder_or_duplicate(seq):
    c = M.SequenceChecker("/s")
    c.check(0)
    c.check(1)
    with pytest.raises(M.SequenceError, match="out of order"):
        c.check(seq)


def test_sequence_tally_counts_lost_against_end_of_stream():
    t = M.SequenceTally("/s")
    for seq in (0, 1, 3, 2, 5):
        t.add(seq)
    assert (t.received, t.out_of_order, t.lost) == (5, 1, 1)   # 4 missing below the highest seq
    t.expected = 8
    assert t.lost == 3 and not t.complete                      # 4, 6, 7
    for seq in (4, 6, 7):
        t.add(seq)
    assert t.lost == 0 and t.complete
