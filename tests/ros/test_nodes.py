"""The graph's nodes one at a time: the test plays their neighbours, by hand-built messages.

In-process tests run the node under test and a test node in a private rclpy context (domain:
the session's ROS_DOMAIN_ID, tests/conftest.py); one test runs the solver as its own process
and feeds it a sequence gap.  Every wait is bounded.

Every message names its run (``run_id``); each node works for one run and ignores (counts)
another's: the tests publish a second run's messages beside the first and check that nothing of
it is used.

Exact answers: with the force filter off (yq_filter_hz = 0), a wheelset with V = 70 kN on both
wheels and H = 112 kN on one has YQ = 1.6 (possible derailment); H = 175 kN gives 2.5
(derailment).  The ground-motion publisher with window w and no acknowledgement sends exactly
samples 0 .. w-1; each acknowledged seq a lets it go on to a + w - with sinks named, a is the
lowest of the solver's and every sink's acknowledgement.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("vrbi_msgs.msg")

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from vrbi_msgs.msg import (BridgeState, ContactForces, DerailmentStatus, EndOfStream, GroundMotion,  # noqa: E402
                           RunInfo, SinkReport, WheelsetSafety)

from vrbi_ros.engine.studies.scenario import load_scenario  # noqa: E402
from vrbi_ros.engine.studies.simulate import Simulation  # noqa: E402
from vrbi_ros.io import messages as M  # noqa: E402
from vrbi_ros.nodes import qos as Q  # noqa: E402
from vrbi_ros.nodes import run_info_for  # noqa: E402

pytestmark = pytest.mark.ros

TIMEOUT_S = 30.0


class Harness:
    """A private context with a test node; nodes under test join its executor."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"vrbi_test_harness_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.nodes = []
        self.received: dict[str, list] = {}
        self.batches: dict[str, list] = {}      # stream -> the batches received

    def add(self, cls, **params):
        node = cls(context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def listen(self, msg_type, topic, qos=Q.STREAM_QOS) -> list:
        """Messages of ``topic`` as they arrive; of a stream, its samples (batches checked and unpacked)."""
        box = self.received.setdefault(topic, [])
        if topic in Q.STREAMS:
            assert Q.sample_types()[topic] is msg_type
            self.batches.setdefault(topic, [])
            self.node.create_subscription(Q.topic_types()[topic], topic,
                                          lambda b: (self.batches[topic].append(b), box.extend(M.batch_samples(b))), qos)
        else:
            self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def publisher(self, msg_type, topic):
        """A publisher of ``topic``; of a stream, one that sends each sample as a batch of one."""
        pub = self.node.create_publisher(Q.topic_types()[topic] if topic in Q.STREAMS else msg_type, topic,
                                         Q.qos_for(topic))
        return _OneSampleBatches(pub) if topic in Q.STREAMS else pub

    def spin_until(self, done, timeout: float = TIMEOUT_S) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def close(self):
        for node in self.nodes:
            node.destroy_node()
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


class _OneSampleBatches:
    def __init__(self, pub):
        self.pub = pub

    def publish(self, sample) -> None:
        self.pub.publish(M.batch_msg([sample]))


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


def eos_of(box, topic):
    return [m for m in box if m.topic == topic]


def short_run(duration_s=0.1):
    sc = load_scenario("resting_car").with_overrides(duration_s=duration_s)
    return sc, Simulation(sc)


# ----------------------------------------------------------------------------- ground_motion_publisher
def test_publisher_window_waits_for_the_solver(harness):
    """window 4, no acknowledgement: samples 0..3 only; ack 0 -> 0..4; ack 20 -> all 21 + EndOfStream."""
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    samples = harness.listen(GroundMotion, Q.GROUND_MOTION)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    info = harness.listen(RunInfo, Q.RUN_INFO, Q.LATCHED_QOS)
    ack = harness.publisher(BridgeState, Q.BRIDGE_STATE)
    pub = harness.add(GroundMotionPublisher, scenario="resting_car", duration_s=0.1, rate=0.0, window=4,
                      run_id="window-test")
    assert harness.spin_until(lambda: len(samples) >= 4 and info)
    harness.spin_for(0.5)
    assert [m.seq for m in samples] == [0, 1, 2, 3]
    assert info[0].run_id == "window-test" and info[0].cars == 1 and info[0].dt_s == 0.005
    ack.publish(BridgeState(run_id="another-run", seq=20))              # another run's solver: ignored
    ack.publish(BridgeState(run_id="window-test", seq=0))
    assert harness.spin_until(lambda: len(samples) >= 5)
    harness.spin_for(0.3)
    assert len(samples) == 5 and not eos and pub.runs.foreign == {"another-run": 1}
    ack.publish(BridgeState(run_id="window-test", seq=20))
    assert harness.spin_until(lambda: eos and len(samples) >= 21)     # topics are not ordered among them
    assert [m.seq for m in samples] == list(range(21)) and pub.done
    assert {m.run_id for m in samples} == {"window-test"} and eos[0].run_id == "window-test"
    assert (eos[0].topic, eos[0].last_seq, eos[0].total_count, eos[0].reason) == (Q.GROUND_MOTION, 20, 21, "completed")
    sc, sim = short_run()
    for m in samples:                                   # the engine's aligned motion, sample by sample
        for a, b in zip(M.ground_motion_from_msg(m), sim.motion.sample(m.seq)):
            assert np.array_equal(a, b)


def test_publisher_rate_clock_starts_when_the_chain_answers(harness):
    """start_on /vrbi/wheelset_safety: the solver's answer to sample 0 alone does not start the
    rate clock; another run's WheelsetSafety 0 does not either; this run's does, and the stream
    then runs to its end.  A start_on that is not a stream is refused, naming it."""
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    samples = harness.listen(GroundMotion, Q.GROUND_MOTION)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    ack = harness.publisher(BridgeState, Q.BRIDGE_STATE)
    chain_end = harness.publisher(WheelsetSafety, Q.WHEELSET_SAFETY)
    harness.add(GroundMotionPublisher, scenario="resting_car", duration_s=0.1, rate=1.0, window=40,
                run_id="chain-test", start_on=Q.WHEELSET_SAFETY)
    assert harness.spin_until(lambda: samples)
    ack.publish(BridgeState(run_id="chain-test", seq=0))
    chain_end.publish(WheelsetSafety(run_id="another-run", seq=0))
    harness.spin_for(0.5)
    assert [m.seq for m in samples] == [0] and not eos
    chain_end.publish(WheelsetSafety(run_id="chain-test", seq=0))
    assert harness.spin_until(lambda: eos and len(samples) >= 21)
    assert [m.seq for m in samples] == list(range(21)) and eos[0].reason == "completed"
    with pytest.raises(ValueError, match="parameter start_on: '/vrbi/run_info' is not a stream"):
        harness.add(GroundMotionPublisher, scenario="resting_car", duration_s=0.1, start_on=Q.RUN_INFO)
    # the refused node left nothing on the domain: a late-joining RunInfo reader gets the latched
    # RunInfo of chain-test and no other (a leaked one had made the solver tests adopt its run)
    infos = harness.listen(RunInfo, Q.RUN_INFO, Q.LATCHED_QOS)
    assert harness.spin_until(lambda: infos)
    harness.spin_for(0.5)
    assert [m.run_id for m in infos] == ["chain-test"]


def sink_ack(sink, acked_seq, run_id="sinks-test", **kw):
    return M.sink_report_msg(run_id, 0, sink, "", time_s=0.0, acked_seq=acked_seq, streams={}, **kw)


def test_publisher_waits_for_every_sink(harness):
    """sinks mcap_recorder,rerun_logger, window 4, sinks' window 6: samples 0..3 before any
    answer; the solver's ack 20 lets the sinks' window alone hold the stream (0..5, the logger
    has acknowledged nothing); recorder at 10 and logger at 2 -> samples up to 2 + 6; another
    run's sink reports count for nothing; both at 20 -> all 21 and the EndOfStream."""
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    samples = harness.listen(GroundMotion, Q.GROUND_MOTION)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    ack = harness.publisher(BridgeState, Q.BRIDGE_STATE)
    reports = {s: harness.node.create_publisher(SinkReport, Q.SINK_REPORT, Q.SINK_REPORT_QOS)
               for s in ("mcap_recorder", "rerun_logger", "other")}
    pub = harness.add(GroundMotionPublisher, scenario="resting_car", duration_s=0.1, rate=0.0, window=4,
                      sink_window=6, run_id="sinks-test", sinks="mcap_recorder,rerun_logger")
    assert harness.spin_until(lambda: len(samples) >= 4)
    harness.spin_for(0.3)
    assert [m.seq for m in samples] == [0, 1, 2, 3]                      # the solver's window
    ack.publish(BridgeState(run_id="sinks-test", seq=20))
    reports["other"].publish(sink_ack("rerun_logger", 20, run_id="another-run"))
    reports["mcap_recorder"].publish(sink_ack("mcap_recorder", 10))
    assert harness.spin_until(lambda: pub.runs.foreign and pub._sink_acked["mcap_recorder"] == 10)
    harness.spin_for(0.3)
    assert [m.seq for m in samples] == list(range(6))                    # the logger has acknowledged nothing
    reports["rerun_logger"].publish(sink_ack("rerun_logger", 2))
    assert harness.spin_until(lambda: len(samples) >= 9)
    harness.spin_for(0.3)
    assert [m.seq for m in samples] == list(range(9)) and not eos
    reports["rerun_logger"].publish(sink_ack("rerun_logger", 20))
    reports["mcap_recorder"].publish(sink_ack("mcap_recorder", 20))
    assert harness.spin_until(lambda: eos and len(samples) >= 21)
    assert [m.seq for m in samples] == list(range(21)) and eos[0].reason == "completed"
    assert pub.runs.foreign == {"another-run": 1}


def test_publisher_streams_the_zones_of_a_launch_plan(harness, tmp_path, monkeypatch):
    """The parameters `vrbi launch` writes for --approach wave-passage --apparent-velocity 500
    --corners --baseline-order give the publisher the scenario `vrbi simulate` builds from the
    same options (equal ScenarioConfig), and it streams every zone's motion
    (Simulation.zone_sample, exactly) beside the record's, with RunInfo naming the model."""
    import json

    from vrbi_ros.cli.launch import _plan
    from vrbi_ros.cli.main import build_parser
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_args(["launch", "resting_car", "--duration", "0.05", "--max-speed", "--no-bag",
                                      "--no-rrd", "--approach", "wave-passage", "--apparent-velocity", "500",
                                      "--corners", "0.08,0.15,20,25", "--baseline-order", "1"])
    plan = _plan(args)
    assert plan.params["ormsby_corners_hz"] == [0.08, 0.15, 20.0, 25.0] and plan.params["baseline_order"] == 1
    samples = harness.listen(GroundMotion, Q.GROUND_MOTION)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    info = harness.listen(RunInfo, Q.RUN_INFO, Q.LATCHED_QOS)
    pub = harness.add(GroundMotionPublisher, **plan.params)
    assert pub.sim.scenario == plan.scenario
    assert pub.sim.scenario.excitation.model == "wave-passage" and pub.sim.scenario.baseline_order == 1
    assert harness.spin_until(lambda: eos and info and len(samples) >= 11)
    assert [m.seq for m in samples] == list(range(11))
    assert info[0].excitation == "wave-passage 500 m/s"
    span = pub.sim.tb_cfg.bridge.span
    assert json.loads(info[0].excitation_json) == plan.scenario.excitation.describe(span)
    sim = Simulation(plan.scenario)
    for m in samples:
        assert len(m.zone_acceleration) == len(m.zone_velocity) == len(m.zone_displacement) == 4
        for a, b in zip(M.ground_motion_from_msg(m), sim.zone_sample(m.seq)):
            assert a.shape == (4, 3) and np.array_equal(a, b)
        main = (M.vector3_to_engine(m.acceleration), M.vector3_to_engine(m.velocity),
                M.vector3_to_engine(m.displacement))
        for a, b in zip(main, sim.ground_sample(m.seq)):
            assert np.array_equal(a, b)


def test_publisher_takes_the_vehicle_and_criteria_of_a_launch_plan(harness, tmp_path, monkeypatch):
    """`vrbi launch --vehicle paper --limit yq=1.2 --limit unloading=0.5` -> the parameters
    vehicle and criteria (JSON) -> the publisher's scenario is the launcher's, and its RunInfo
    names the car and carries the limits (the others at their defaults)."""
    import dataclasses
    import json

    from vrbi_ros.cli.launch import _plan
    from vrbi_ros.cli.main import build_parser
    from vrbi_ros.engine.criteria import CriteriaConfig
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_args(["launch", "resting_car", "--duration", "0.05", "--max-speed", "--no-bag",
                                      "--no-rrd", "--vehicle", "paper", "--limit", "yq=1.2", "--limit",
                                      "unloading=0.5"])
    plan = _plan(args)
    limits = CriteriaConfig(yq=1.2, unloading=0.5)
    assert plan.params["vehicle"] == "paper" and json.loads(plan.params["criteria"]) == dataclasses.asdict(limits)
    info = harness.listen(RunInfo, Q.RUN_INFO, Q.LATCHED_QOS)
    pub = harness.add(GroundMotionPublisher, **plan.params)
    assert pub.sim.scenario == plan.scenario and plan.scenario.criteria == limits
    assert pub.sim.car.config.name == "paper"
    assert harness.spin_until(lambda: info)
    assert info[0].vehicle == "paper" and M.run_info_criteria(info[0]) == limits


@pytest.mark.parametrize("params, named", [
    ({"vehicle": "no_such_car"}, "parameter vehicle: vehicle 'no_such_car'"),
    ({"criteria": '{"unloading": 3}'}, "parameter criteria: key 'unloading': value 3.0"),
    ({"criteria": '{"speed": 3}'}, "parameter criteria: key 'speed'"),
    ({"criteria": "[1]"}, "parameter criteria: expected a JSON object")])
def test_bad_vehicle_or_criteria_parameters_are_named(harness, params, named):
    from vrbi_ros.nodes.vrbi_solver import VrbiSolver

    with pytest.raises(ValueError) as info:
        harness.add(VrbiSolver, scenario="resting_car", duration_s=0.05, **params)
    assert named in str(info.value)


def test_publisher_rate_paces_the_stream(harness):
    """rate 1, no flow control: 0.3 s of samples take at least 0.3 s of wall time."""
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    arrivals = []
    harness.node.create_subscription(Q.topic_types()[Q.GROUND_MOTION], Q.GROUND_MOTION,
                                     lambda b: arrivals.extend((m.seq, time.monotonic()) for m in b.samples),
                                     Q.STREAM_QOS)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    harness.add(GroundMotionPublisher, scenario="resting_car", duration_s=0.3, rate=1.0, window=0)
    assert harness.spin_until(lambda: eos and len(arrivals) >= 61)
    assert [s for s, _ in arrivals] == list(range(61))
    span = arrivals[-1][1] - arrivals[0][1]
    assert 0.3 * 0.9 <= span < 5.0, span


def test_publisher_batches_what_it_releases(harness):
    """rate 0 (as fast as acknowledged), window 40, batch 16: the 40 samples the window releases
    at once (seq 0..39) go out as batches of 16, 16 and 8; an acknowledgement of seq 39 (a
    BridgeState batch of seq 37..39) releases 40..79 as the next three."""
    from vrbi_ros.nodes.ground_motion_publisher import GroundMotionPublisher

    samples = harness.listen(GroundMotion, Q.GROUND_MOTION)
    ack = harness.node.create_publisher(Q.topic_types()[Q.BRIDGE_STATE], Q.BRIDGE_STATE, Q.STREAM_QOS)
    harness.add(GroundMotionPublisher, scenario="resting_car", duration_s=1.0, rate=0.0, window=40, batch=16,
                run_id="batch-test")
    assert harness.spin_until(lambda: len(samples) >= 40)
    harness.spin_for(0.3)
    batches = harness.batches[Q.GROUND_MOTION]
    assert [(b.seq, b.count) for b in batches] == [(0, 16), (16, 16), (32, 8)]
    assert [m.seq for m in samples] == list(range(40))
    assert all(b.time_s == b.samples[0].time_s and b.last_time_s == b.samples[-1].time_s for b in batches)
    ack.publish(M.batch_msg([BridgeState(run_id="batch-test", seq=i) for i in (37, 38, 39)]))
    assert harness.spin_until(lambda: len(samples) >= 80)
    harness.spin_for(0.3)
    assert [(b.seq, b.count) for b in batches[3:]] == [(40, 16), (56, 16), (72, 8)]


# ----------------------------------------------------------------------------- vrbi_solver
def test_solver_answers_a_batch_with_one_batch(harness):
    """A GroundMotionBatch of samples 0..4: one ContactForcesBatch and one BridgeStateBatch of
    seq 0..4 come back; then a batch whose count disagrees with its samples stops the solver,
    the reason naming it."""
    from vrbi_ros.nodes.vrbi_solver import VrbiSolver

    forces = harness.listen(ContactForces, Q.CONTACT_FORCES)
    bridge = harness.listen(BridgeState, Q.BRIDGE_STATE)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    sc, sim = short_run()
    solver = harness.add(VrbiSolver, scenario="resting_car", duration_s=0.1)
    harness.publisher(RunInfo, Q.RUN_INFO).publish(run_info_for(sim, "batch-run"))
    gm = harness.node.create_publisher(Q.topic_types()[Q.GROUND_MOTION], Q.GROUND_MOTION, Q.STREAM_QOS)
    msgs = [M.ground_motion_to_msg(i, i * sim.dt, *sim.motion.sample(i), run_id="batch-run") for i in range(7)]
    gm.publish(M.batch_msg(msgs[:5]))
    assert harness.spin_until(lambda: len(forces) >= 5 and len(bridge) >= 5)
    assert [(b.seq, b.count) for b in harness.batches[Q.CONTACT_FORCES]] == [(0, 5)]
    assert [(b.seq, b.count) for b in harness.batches[Q.BRIDGE_STATE]] == [(0, 5)]
    bad = M.batch_msg(msgs[5:7])
    bad.count = 3
    gm.publish(bad)
    assert harness.spin_until(lambda: solver.done and len(eos_of(eos, Q.CONTACT_FORCES)))
    reason = eos_of(eos, Q.CONTACT_FORCES)[0].reason
    assert solver.exit_code == 1 and "/vrbi/ground_motion: GroundMotionBatch seq 5: count 3 but 2 sample(s)" in reason



@pytest.mark.parametrize("field, value, named", [("cars", 2, "cars 2"), ("vehicle", "paper", "vehicle 'paper'"),
                                                 ("criteria_json", '{"yq": 1.2}', "criteria_json")])
def test_solver_rejects_a_run_info_of_another_scenario(harness, field, value, named):
    """Another train, another car, other criteria limits: each is named in the reason."""
    from vrbi_ros.nodes.vrbi_solver import VrbiSolver

    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    sc, sim = short_run()
    solver = harness.add(VrbiSolver, scenario="resting_car", duration_s=0.1)
    info = run_info_for(sim, "wrong")
    assert info.vehicle == "shinkansen300" and info.criteria_json
    setattr(info, field, value)
    harness.publisher(RunInfo, Q.RUN_INFO).publish(info)
    assert harness.spin_until(lambda: len(eos) >= 2)
    assert solver.done and solver.exit_code == 1
    assert "run_info does not describe" in eos[0].reason and named in eos[0].reason
    assert {m.topic for m in eos} == {Q.CONTACT_FORCES, Q.BRIDGE_STATE}


def test_solver_process_stops_on_a_sequence_gap(harness):
    """Samples 0, 1, 3: the solver steps 0 and 1, then reports the gap and exits 1."""
    forces = harness.listen(ContactForces, Q.CONTACT_FORCES)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    diags = harness.listen(DiagnosticArray, Q.DIAGNOSTICS, Q.DIAGNOSTICS_QOS)
    sc, sim = short_run()
    harness.publisher(RunInfo, Q.RUN_INFO).publish(run_info_for(sim, "gap-test"))
    gm = harness.publisher(GroundMotion, Q.GROUND_MOTION)
    for seq in (0, 1, 3):
        gm.publish(M.ground_motion_to_msg(seq, seq * sim.dt, *sim.motion.sample(seq), run_id="gap-test"))
    proc = subprocess.Popen([sys.executable, "-m", "vrbi_ros.nodes.vrbi_solver", "--ros-args",
                             "-p", "scenario:=resting_car", "-p", "duration_s:=0.1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ok = harness.spin_until(lambda: len(eos_of(eos, Q.CONTACT_FORCES)) and proc.poll() is not None)
        out = proc.communicate(timeout=10)[0] if proc.poll() is not None else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert ok, f"solver: {proc.returncode} {out[-2000:]}"
    assert proc.returncode == 1, out[-2000:]
    assert [m.seq for m in forces] == [0, 1]
    end = eos_of(eos, Q.CONTACT_FORCES)[0]
    assert end.reason.startswith("error: vrbi_solver: sequence gap on /vrbi/ground_motion: expected seq 2, got 3")
    assert (end.last_seq, end.total_count) == (1, 2)
    assert any(s.level == DiagnosticStatus.ERROR and "sequence gap" in s.message for d in diags for s in d.status)
    assert "sequence gap" in out


def test_solver_steps_its_own_run_only(harness):
    """Another run on the domain - its RunInfo (another train: refused if it were taken), its
    samples (seq 0..2) and EndOfStream - beside the solver's own run: the solver steps its own 21
    samples only, completes, and counts the other run's 5 messages."""
    from vrbi_ros.nodes.vrbi_solver import VrbiSolver

    forces = harness.listen(ContactForces, Q.CONTACT_FORCES)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    diags = harness.listen(DiagnosticArray, Q.DIAGNOSTICS, Q.DIAGNOSTICS_QOS)
    sc, sim = short_run()
    solver = harness.add(VrbiSolver, scenario="resting_car", duration_s=0.1, run_id="mine")
    other_info = run_info_for(sim, "theirs")
    other_info.cars = 2
    info_pub, gm, end = (harness.publisher(RunInfo, Q.RUN_INFO), harness.publisher(GroundMotion, Q.GROUND_MOTION),
                         harness.publisher(EndOfStream, Q.END_OF_STREAM))
    info_pub.publish(other_info)
    for seq in range(3):
        gm.publish(M.ground_motion_to_msg(seq, seq * sim.dt, *sim.motion.sample(seq), run_id="theirs"))
    end.publish(M.end_of_stream_msg(Q.GROUND_MOTION, 2, 3, 0.01, "completed", run_id="theirs"))
    info_pub.publish(run_info_for(sim, "mine"))
    for seq in range(sim.n_steps + 1):
        gm.publish(M.ground_motion_to_msg(seq, seq * sim.dt, *sim.motion.sample(seq), run_id="mine"))
    assert harness.spin_until(lambda: len(eos_of(eos, Q.CONTACT_FORCES)) and solver.done)
    assert solver.exit_code == 0 and eos_of(eos, Q.CONTACT_FORCES)[0].reason == "completed"
    assert [m.seq for m in forces] == list(range(sim.n_steps + 1)) and {m.run_id for m in forces} == {"mine"}
    assert solver.runs.foreign == {"theirs": 5}
    assert harness.spin_until(lambda: any(kv.key == "foreign_messages" and kv.value == "5"
                                          for d in diags for s in d.status for kv in s.values))


# ----------------------------------------------------------------------------- derailment_monitor
def forces_msg(seq, h_right=0.0, run_id="monitor-test"):
    V = np.full((1, 4, 2), 7.0e4)
    H = np.zeros((1, 4, 2))
    H[0, 1, 1] = h_right                                  # car 1, wheelset 2, right wheel
    return M.contact_forces_to_msg(seq, seq * 0.005, V, H, np.zeros((1, 4)), run_id=run_id)


def run_info(run_id="monitor-test", **fields):
    return RunInfo(run_id=run_id, scenario="t", record="r", cars=1, dt_s=0.005, duration_s=0.02,
                   direction="lateral", **fields)


def test_monitor_levels_statuses_and_end(harness):
    """YQ 0, 0, 1.6, 2.5, 0: statuses at seq 0 (safe), 2 (possible), 3 (derailment) and the final one.
    Another run beside it (YQ 2.5 at every step, its own RunInfo and EndOfStream) changes nothing."""
    from vrbi_ros.nodes.derailment_monitor import DerailmentMonitor

    safety_box = harness.listen(WheelsetSafety, Q.WHEELSET_SAFETY)
    statuses = harness.listen(DerailmentStatus, Q.DERAILMENT_STATUS, Q.STREAM_QOS)   # keep every one
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    diags = harness.listen(DiagnosticArray, Q.DIAGNOSTICS, Q.DIAGNOSTICS_QOS)
    monitor = harness.add(DerailmentMonitor, yq_filter_hz=0.0, run_id="monitor-test")
    cf = harness.publisher(ContactForces, Q.CONTACT_FORCES)
    info_pub, end_pub = harness.publisher(RunInfo, Q.RUN_INFO), harness.publisher(EndOfStream, Q.END_OF_STREAM)
    info_pub.publish(run_info("another-run"))
    for seq, h in enumerate((0.0, 0.0, 1.12e5, 1.75e5, 0.0)):
        cf.publish(forces_msg(seq, 1.75e5, run_id="another-run"))
        cf.publish(forces_msg(seq, h))
    end_pub.publish(M.end_of_stream_msg(Q.CONTACT_FORCES, 1, 2, 0.005, "completed", run_id="another-run"))
    info_pub.publish(run_info())
    end_pub.publish(M.end_of_stream_msg(Q.CONTACT_FORCES, 4, 5, 0.02, "completed", run_id="monitor-test"))
    assert harness.spin_until(lambda: eos_of(eos, Q.WHEELSET_SAFETY) and len(statuses) >= 4)
    harness.spin_for(0.2)
    assert [m.seq for m in safety_box] == [0, 1, 2, 3, 4]
    yq = [M.wheelset_safety_from_msg(m)[0][0, 1] for m in safety_box]
    assert yq == pytest.approx([0.0, 0.0, 1.6, 2.5, 0.0], rel=1e-12)
    assert [m.worst_level_so_far for m in safety_box] == [0, 0, 1, 2, 2]
    assert [(s.seq, s.level) for s in statuses] == [(0, 0), (1, 1), (2, 2), (3, 2)]
    final = statuses[-1]
    # the wheelset at index [0, 1] of the forces is car 1, wheelset 2 in the status (numbers from 1)
    assert (final.car, final.wheelset, final.time_s, final.current_time_s) == (1, 2, 0.015, 0.02)
    assert final.max_yq == pytest.approx(2.5, rel=1e-12) and final.run_id == "monitor-test"
    end = eos_of(eos, Q.WHEELSET_SAFETY)[0]
    assert (end.total_count, end.last_seq, end.reason) == (5, 4, "completed")
    assert diags[-1].status[0].level == DiagnosticStatus.ERROR          # derailment -> ERROR
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert (values["car"], values["wheelset"]) == ("1", "2")
    assert "at car 1, wheelset 2, t = 0.015 s" in diags[-1].status[0].message
    assert monitor.done and monitor.exit_code == 0
    assert monitor.runs.foreign == {"another-run": 7}
    assert {m.run_id for m in safety_box} | {m.run_id for m in statuses} == {"monitor-test"}
    # the yq criterion (default limit 1.5) is first exceeded with the level, at seq 2
    assert (final.tripped_first, final.tripped_first_time_s) == ("yq", 0.01)
    report = M.criteria_report_from_msg(final)
    assert report["yq"]["peak"] == pytest.approx(2.5, rel=1e-12) and report["yq"]["peak_at"]["time_s"] == 0.015
    assert report["yq"]["first_exceedance"] == {"car": 1, "wheelset": 2, "wheel": None, "time_s": 0.01, "x_m": 0.0}
    assert not report["wheel_yq"]["applicable"]                         # RunInfo speed 0: a resting train
    assert [m.criteria_exceeded_so_far[0] for m in safety_box] == [False, False, True, True, True]


def test_monitor_judges_a_batch_as_its_samples_one_by_one(harness):
    """40 samples (filtered at 20 Hz, at 36 km/h: every criterion applies) whose YQ crosses both
    levels and several limits inside batches of 7: the WheelsetSafety and the statuses equal,
    field by field, those of a second monitor fed the same samples one per batch."""
    from vrbi_ros.nodes.derailment_monitor import DerailmentMonitor

    safety_box = harness.listen(WheelsetSafety, Q.WHEELSET_SAFETY)
    statuses = harness.listen(DerailmentStatus, Q.DERAILMENT_STATUS, Q.STREAM_QOS)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    monitors = {r: harness.add(DerailmentMonitor, yq_filter_hz=20.0, run_id=r) for r in ("block", "single")}
    cf = harness.node.create_publisher(Q.topic_types()[Q.CONTACT_FORCES], Q.CONTACT_FORCES, Q.STREAM_QOS)
    info_pub, end_pub = harness.publisher(RunInfo, Q.RUN_INFO), harness.publisher(EndOfStream, Q.END_OF_STREAM)
    rng = np.random.default_rng(5)
    h = np.concatenate([np.zeros(3), np.linspace(0.0, 2.2e5, 20), 1.2e5 * rng.random(17)])
    v = 7.0e4 * (1.0 - 0.8 * (np.arange(40) == 30))                   # one wheel unloads at seq 30
    samples = {}
    for r in monitors:
        info_pub.publish(run_info(r, speed_kmh=36.0))
        msgs = []
        for seq in range(40):
            m = forces_msg(seq, h[seq], run_id=r)
            m.vertical_force_n[2] = float(v[seq])                        # car 1, wheelset 2, left wheel
            msgs.append(m)
        samples[r] = msgs
    for k in range(0, 40, 7):
        cf.publish(M.batch_msg(samples["block"][k:k + 7]))
    for m in samples["single"]:
        cf.publish(M.batch_msg([m]))
    for r in monitors:
        end_pub.publish(M.end_of_stream_msg(Q.CONTACT_FORCES, 39, 40, 0.195, "completed", run_id=r))
    assert harness.spin_until(lambda: len(eos_of(eos, Q.WHEELSET_SAFETY)) == 2 and all(m.done for m in monitors.values()))
    harness.spin_for(0.3)
    by_run = {r: [m for m in safety_box if m.run_id == r] for r in monitors}
    assert [m.seq for m in by_run["block"]] == [m.seq for m in by_run["single"]] == list(range(40))
    assert max(b.count for b in harness.batches[Q.WHEELSET_SAFETY] if b.run_id == "block") == 7
    for a_, b_ in zip(by_run["block"], by_run["single"]):
        b_.run_id = a_.run_id
        assert a_ == b_, a_.seq
    st = {r: [m for m in statuses if m.run_id == r] for r in monitors}
    assert len(st["block"]) == len(st["single"]) >= 4
    for a_, b_ in zip(st["block"], st["single"]):
        b_.run_id = a_.run_id
        assert repr(a_) == repr(b_), a_.seq                              # repr: NaN fields compare equal
    assert {c.name for c in st["block"][-1].criteria if c.exceeded} >= {"yq", "wheel_yq", "yq_duration"}
    assert [s_.level for s_ in st["block"]][:3] == [0, 1, 2]
    assert {round(s_.current_time_s / 0.005) % 7 for s_ in st["block"][1:3]} - {0}     # inside a batch
    assert monitors["block"].criteria_report() == monitors["single"].criteria_report()


def test_monitor_criteria_from_run_info_limits(harness):
    """RunInfo at 36 km/h with an unloading limit of 0.1: the left wheel of wheelset 2 drops to
    V = 60 kN at seq 2 (unloading 1/7): a status at seq 2 with the level still safe, unloading
    tripped first at t = 0.01 s, and the final report equals a CriteriaTracker fed the same
    forces in one batch (the engine's), exactly; each WheelsetSafety carries the step's signals."""
    import dataclasses
    import json

    from vrbi_ros.engine.criteria import CRITERIA, CriteriaConfig, CriteriaTracker
    from vrbi_ros.nodes.derailment_monitor import DerailmentMonitor

    limits = CriteriaConfig(unloading=0.1)
    safety_box = harness.listen(WheelsetSafety, Q.WHEELSET_SAFETY)
    statuses = harness.listen(DerailmentStatus, Q.DERAILMENT_STATUS, Q.STREAM_QOS)
    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    diags = harness.listen(DiagnosticArray, Q.DIAGNOSTICS, Q.DIAGNOSTICS_QOS)
    harness.add(DerailmentMonitor, yq_filter_hz=0.0)
    cf = harness.publisher(ContactForces, Q.CONTACT_FORCES)
    V = np.full((5, 1, 4, 2), 7.0e4)
    H = np.zeros((5, 1, 4, 2))
    V[2:4, 0, 1, 0] = 6.0e4
    H[:, 0, 0, 1] = 1.0e4 * np.arange(5)
    x = np.arange(5)[:, None, None] * 0.05 + np.array([0.0, -2.5, -17.5, -20.0])[None, None, :]
    for seq in range(5):
        cf.publish(M.contact_forces_to_msg(seq, seq * 0.005, V[seq], H[seq], x[seq], run_id="monitor-test"))
    harness.publisher(RunInfo, Q.RUN_INFO).publish(run_info(speed_kmh=36.0, vehicle="paper",
                                                            criteria_json=json.dumps(dataclasses.asdict(limits))))
    harness.publisher(EndOfStream, Q.END_OF_STREAM).publish(
        M.end_of_stream_msg(Q.CONTACT_FORCES, 4, 5, 0.02, "completed", run_id="monitor-test"))
    assert harness.spin_until(lambda: eos_of(eos, Q.WHEELSET_SAFETY) and len(statuses) >= 3 and len(safety_box) >= 5)
    harness.spin_for(0.2)
    assert [(s.seq, s.level, s.tripped_first) for s in statuses] == [(0, 0, ""), (1, 0, "unloading"),
                                                                     (2, 0, "unloading")]
    assert statuses[1].current_time_s == 0.01 and statuses[-1].tripped_first_time_s == 0.01
    batch = CriteriaTracker(limits, dt=0.005, speed=10.0, Q0=V[0], shape=(1, 4, 2))
    batch.update_batch(np.arange(5) * 0.005, V, H, x)
    assert M.criteria_report_from_msg(statuses[-1]) == batch.report()
    assert M.criteria_report_from_msg(statuses[-1])["unloading"]["first_exceedance"] == {
        "car": 1, "wheelset": 2, "wheel": "left", "time_s": 0.01, "x_m": 0.1 - 2.5}        # index [0, 1, 0]
    signals = CriteriaTracker(limits, dt=0.005, speed=10.0, Q0=V[0], shape=(1, 4, 2)).signals(V, H)
    for k, m in enumerate(safety_box):
        got = M.wheelset_safety_criteria_from_msg(m)
        for name in ("wheel_yq", "yq_duration", "unloading", "lift_off"):
            assert np.array_equal(got[name], signals[name][k]), (k, name)
        assert got["exceeded_so_far"]["unloading"] == (k >= 2)
    assert M.wheelset_safety_criteria_from_msg(safety_box[2])["unloading"][0, 1, 0] == 1.0e4 / 7.0e4
    assert list(M.wheelset_safety_criteria_from_msg(safety_box[-1])["peak_so_far"]) == list(CRITERIA)
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert values["tripped_first"] == "unloading at t = 0.010 s" and values["vehicle"] == "paper"
    assert "unloading 0.1429/0.1 EXCEEDED" in values["criteria"]


def test_monitor_stops_on_bad_criteria_limits(harness):
    from vrbi_ros.nodes.derailment_monitor import DerailmentMonitor

    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    monitor = harness.add(DerailmentMonitor)
    harness.publisher(RunInfo, Q.RUN_INFO).publish(run_info(criteria_json='{"lift_off": -1}'))
    assert harness.spin_until(lambda: eos_of(eos, Q.WHEELSET_SAFETY))
    end = eos_of(eos, Q.WHEELSET_SAFETY)[0]
    assert end.reason.startswith("error: derailment_monitor: RunInfo criteria_json: key 'lift_off'")
    assert monitor.exit_code == 1


def test_monitor_stops_on_a_sequence_gap(harness):
    from vrbi_ros.nodes.derailment_monitor import DerailmentMonitor

    eos = harness.listen(EndOfStream, Q.END_OF_STREAM, Q.END_OF_STREAM_QOS)
    monitor = harness.add(DerailmentMonitor)
    harness.publisher(RunInfo, Q.RUN_INFO).publish(run_info())
    cf = harness.publisher(ContactForces, Q.CONTACT_FORCES)
    for seq in (0, 2):
        cf.publish(forces_msg(seq))
    assert harness.spin_until(lambda: eos_of(eos, Q.WHEELSET_SAFETY))
    end = eos_of(eos, Q.WHEELSET_SAFETY)[0]
    assert end.reason.startswith("error: derailment_monitor: sequence gap on /vrbi/contact_forces")
    assert end.total_count == 1 and monitor.exit_code == 1


# ----------------------------------------------------------------------------- middleware settings
def test_fastdds_profiles_are_written_once_and_yield_to_the_users(monkeypatch, tmp_path):
    """use_fastdds_profiles writes the XML (well-formed: writers' heartbeat 100 ms, 10 initial
    announcements, a periodic announcement every 0.5 s; Fast DDS parses it without an error: an
    element it does not know makes it ignore the whole profile, saying so only in its log) and
    names it in both of Fast DDS' variables; a profiles file the user names already is left
    alone; the streaming nodes get the events executor."""
    import xml.etree.ElementTree as ET

    from vrbi_ros.nodes import events_executor

    for v in Q.PROFILES_VARIABLES:
        monkeypatch.delenv(v, raising=False)
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    got = Q.use_fastdds_profiles()
    assert set(got) == set(Q.PROFILES_VARIABLES) and len(set(got.values())) == 1
    path = got[Q.PROFILES_VARIABLES[0]]
    assert path.startswith(str(tmp_path)) and all(os.environ[v] == path for v in Q.PROFILES_VARIABLES)
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(path).getroot()
    period = root.find("p:data_writer/p:times/p:heartbeatPeriod", ns)
    assert int(period.find("p:sec", ns).text) == 0 and int(period.find("p:nanosec", ns).text) == 100_000_000
    assert root.find(".//p:initialAnnouncements/p:count", ns).text == "10"
    lease = root.find(".//p:discovery_config/p:leaseAnnouncement", ns)
    assert int(lease.find("p:sec", ns).text) == 0 and int(lease.find("p:nanosec", ns).text) == 500_000_000
    participant = subprocess.run(
        [sys.executable, "-c", "import rclpy; rclpy.init(); n = rclpy.create_node('vrbi_profile_check'); "
                               "n.destroy_node(); rclpy.shutdown(); print('participant ok')"],
        env=dict(os.environ, RMW_IMPLEMENTATION="rmw_fastrtps_cpp"), capture_output=True, text=True, timeout=120)
    said = participant.stdout + participant.stderr                  # (Fast DDS logs to stdout)
    assert participant.returncode == 0 and "participant ok" in participant.stdout, said
    assert "XMLPARSER" not in said and "Error" not in said, said
    monkeypatch.setenv(Q.PROFILES_VARIABLES[0], "/my/own.xml")
    monkeypatch.delenv(Q.PROFILES_VARIABLES[1])
    assert Q.use_fastdds_profiles() == {} and os.environ[Q.PROFILES_VARIABLES[0]] == "/my/own.xml"
    assert Q.PROFILES_VARIABLES[1] not in os.environ
    from rclpy.experimental import EventsExecutor  # noqa: F401 - this rclpy has it
    assert type(events_executor()).__name__ == "EventsExecutor"
