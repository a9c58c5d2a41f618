"""`vrbi replay`: a recorded bag republished as if live, and rebuilt as Rerun views.

Synthetic bags (hand-built GroundMotion and ContactForces, alternating, seq 0..N-1 each) are
replayed by the CLI in a subprocess; a listener process (replay_listener.py) subscribes raw and
reports payload bytes and arrival times (the replay sends each recorded sample as a batch of one,
the type the live streams carry: :func:`as_recorded` checks that and maps it back to the sample's
recorded bytes).  Both processes read CLOCK_MONOTONIC, so the replay's
reported start and the listener's arrival times share one clock.

Waiting is event-driven, with generous deadlines only as a safety net: the listener subscribes
once it sees the replay's publishers in the graph (so it has the publisher before the replay sees
it), the replay plays once every topic has its subscriber, and the listener ends when it holds
every expected message (or the test closes its stdin after the replay has ended).  Timing is
checked with bounds that hold on a loaded machine: no message can arrive before its due time
(exact lower bound), and each arrives within a generous margin after it.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402

from vrbi_ros.cli.replay import playback_schedule  # noqa: E402
from vrbi_ros.io.mcap_io import BagReader, BagWriter, RecordedQos, check_time_order  # noqa: E402
from vrbi_ros.nodes import qos  # noqa: E402

pytestmark = pytest.mark.ros
VRBI = [sys.executable, "-m", "vrbi_ros.cli.main"]
N = 50                      # steps; one GroundMotion and one ContactForces per step
SIM_STEP_S = 0.04           # [s] simulated time per step: 1.96 s in all
WALL_STEP_S = 0.005         # [s] recording clock per message: 0.495 s in all (4x faster than real time)
WAIT_S = 240.0              # [s] safety-net deadline of every wait (never reached when things work)
LATE_S = 10.0               # [s] generous upper margin of an arrival after its due time
T0_NS = 1_700_000_000_000_000_000
LISTENER = Path(__file__).with_name("replay_listener.py")
BOTH = (qos.GROUND_MOTION, qos.CONTACT_FORCES)
#: (topic, seq, time_s) -> (the bytes a bag holds, the message): what make_bag wrote
RECORDED: dict[tuple, tuple[bytes, object]] = {}


def as_recorded(topic: str, data: bytes) -> bytes:
    """What the listener received on a stream - a batch of one sample (the replay republishes each
    recorded sample so) - as the bag's bytes of that sample, if the batch holds one sample equal
    field by field to the recorded one; else a marker that equals no recorded payload."""
    from rclpy.serialization import deserialize_message

    batch = deserialize_message(data, qos.topic_types()[topic])
    if batch.count != 1 or len(batch.samples) != 1:
        return b"not a batch of one: " + data
    m = batch.samples[0]
    data0, msg0 = RECORDED.get((topic, m.seq, m.time_s), (None, None))
    return data0 if msg0 == m else b"differs from the recorded sample: " + data


def make_bag(path: Path, sim_step: float = SIM_STEP_S, wall_step: float = WALL_STEP_S,
             qos_of: dict | None = None) -> list[tuple[str, bytes, float, float]]:
    """(topic, bytes, recording time [s], simulation time [s]) of every message written: step i has
    stamp i * sim_step; message k (GroundMotion, ContactForces alternating) log time k * wall_step.
    Each topic records the graph's QoS unless ``qos_of`` gives another (None: none recorded)."""
    from vrbi_msgs.msg import ContactForces, GroundMotion
    qos_of = qos_of or {}
    written = []
    with BagWriter(path) as bag:
        for topic, type_name in ((qos.GROUND_MOTION, "GroundMotion"), (qos.CONTACT_FORCES, "ContactForces")):
            bag.add_topic(topic, f"vrbi_msgs/msg/{type_name}", qos=qos_of.get(topic, qos.qos_for(topic)))
        for i in range(N):
            for j, (topic, msg) in enumerate(((qos.GROUND_MOTION, GroundMotion()), (qos.CONTACT_FORCES, ContactForces()))):
                msg.seq = i
                msg.time_s = sim_step * i
                msg.stamp.sec, msg.stamp.nanosec = divmod(round(sim_step * i * 1e9), 1_000_000_000)
                if topic == qos.CONTACT_FORCES:
                    msg.cars, msg.wheelsets_per_car = 1, 4
                    msg.vertical_force_n = [67e3 + i + k for k in range(8)]
                    msg.lateral_force_n = [float(i - k) for k in range(8)]
                    msg.wheelset_position_m = [float(i)] * 4
                else:
                    msg.acceleration.z = 0.01 * i
                data = bytes(serialize_message(msg))
                data += b"\0" * (-len(data) % 4)
                RECORDED[(topic, msg.seq, msg.time_s)] = (data, msg)
                rel = (2 * i + j) * wall_step
                bag.write(topic, data, log_time_ns=T0_NS + round(rel * 1e9))
                written.append((topic, data, rel, sim_step * i))
    return written


@pytest.fixture
def bag(tmp_path):
    """Recorded at maximum speed: 1.96 s of simulated time in 0.495 s of recording."""
    path = tmp_path / "synthetic.mcap"
    return path, make_bag(path)


def replay(path, *extra, timeout=WAIT_S + 120):
    return subprocess.run(VRBI + ["replay", str(path), "--json", "--wait-subscribers", str(WAIT_S), *extra],
                          capture_output=True, text=True, timeout=timeout)


def played_to_listener(replay_args, expect: int, topics=BOTH):
    """Start a listener on ``topics`` and the replay side by side; (replay process, its 'played'
    record, [(topic, bytes, arrival monotonic s)] the listener received)."""
    listener = subprocess.Popen([sys.executable, str(LISTENER), str(expect), *topics], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out = replay(*replay_args)
        lines, err = listener.communicate(input="", timeout=WAIT_S + 60)   # closes its stdin: the replay is over
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.communicate()
    assert out.returncode == 0, out.stderr[-3000:]
    assert listener.returncode == 0, err[-3000:]
    got = [(t, as_recorded(t, bytes.fromhex(h)), a) for t, h, a in
           (json.loads(x) for x in lines.splitlines() if x.startswith("["))]
    records = [json.loads(x) for x in out.stdout.splitlines() if x.startswith("{")]
    played = records[-1]["played"]
    assert played["subscribers"] == {t: 1 for t in played["per_topic"]}, played   # played to a matched listener
    return out, records, played, got


def check_timing(played, got, due_of: dict[bytes, float]) -> None:
    """Exact lower bound: nothing arrives before the replay's start + its due time (one clock,
    CLOCK_MONOTONIC, in both processes); generous upper bound: each within LATE_S after it."""
    start = played["start_monotonic_s"]
    early = [(round(arrival - start, 4), round(due_of[d], 4)) for _, d, arrival in got
             if arrival - start < due_of[d] - 1e-6]
    assert not early, f"arrived before their due time (arrival, due) [s]: {early[:5]}"
    late = [(round(arrival - start, 4), round(due_of[d], 4)) for _, d, arrival in got
            if arrival - start > due_of[d] + LATE_S]
    assert not late, f"arrived more than {LATE_S} s late (arrival, due) [s]: {late[:5]}"


# --- pacing, without ROS ----------------------------------------------------------------------------

def test_schedule_follows_simulation_time_or_the_recording_clock():
    """Exact answer: sim pace -> due = (latest stamp so far - first stamp) / rate; a message with no
    stamp (None) or a stamp behind follows the one before it at once; wall pace -> recording
    time / rate (never going back); a selection without stamps falls back to wall."""
    times = [(0.0, None), (0.1, 0.0), (0.2, 1.0), (0.25, None), (0.3, 0.5), (0.4, 3.0)]
    due, pace = playback_schedule(times, "sim", 2.0)
    assert pace == "sim" and due == [0.0, 0.0, 0.5, 0.5, 0.5, 1.5]
    due, pace = playback_schedule([(0.0, 1.0), (0.5, 2.0), (0.4, 2.5), (1.0, 3.0)], "wall", 0.5)
    assert pace == "wall" and due == [0.0, 1.0, 1.0, 2.0]
    due, pace = playback_schedule([(0.0, None), (0.3, None)], "sim", 1.0)
    assert pace == "wall" and due == [0.0, 0.3]


# --- playback ------------------------------------------------------------------------------------

@pytest.mark.parametrize("rate", [1.0, 10.0])
def test_replay_reproduces_bytes_order_and_timing(bag, rate):
    """Exact answer: every message arrives with the recorded payload bytes, in recording order
    on each topic, never before its stamp / rate after the playback's start (paced by simulated
    time: 1.96 s / rate, not the 0.495 s the maximum-speed recording took) and within 10 s after."""
    path, written = bag
    out, records, played, got = played_to_listener((path, "--rate", str(rate)), len(written))
    assert len(got) == len(written)
    for topic in BOTH:
        assert [d for t, d, _ in got if t == topic] == [d for t, d, _, _ in written if t == topic]
    assert played["pace"] == "sim" and played["scheduled_s"] == pytest.approx((N - 1) * SIM_STEP_S / rate)
    check_timing(played, got, {d: sim / rate for _, d, _, sim in written})
    assert max(a for _, _, a in got) - played["start_monotonic_s"] >= (N - 1) * SIM_STEP_S / rate - 1e-6
    assert records[0]["bag"]["messages"] == len(written) and records[0]["bag"]["messages_lost"] == 0
    assert played["per_topic"] == {qos.GROUND_MOTION: N, qos.CONTACT_FORCES: N}


def test_rate_5_plays_five_times_simulated_time(tmp_path):
    """Exact answer: a bag recorded at maximum speed (19.6 s simulated in 0.495 s) at --rate 5
    plays at 5x its simulated time: message i not before i * 0.4 s / 5 (3.92 s in all) -- its
    recording clock would allow 0.1 s -- and all of it within 3.92 + 5 s (2x would take 9.8 s)."""
    path = tmp_path / "long.mcap"
    written = make_bag(path, sim_step=0.4)
    out, _, played, got = played_to_listener((path, "--rate", "5"), len(written))
    assert len(got) == len(written) and played["pace"] == "sim"
    span = (N - 1) * 0.4 / 5
    assert played["scheduled_s"] == pytest.approx(span)
    check_timing(played, got, {d: sim / 5 for _, d, _, sim in written})
    last = max(a for _, _, a in got) - played["start_monotonic_s"]
    assert span - 1e-6 <= last <= span + 5.0


def test_wall_clock_pace_follows_the_recording(tmp_path):
    """Exact answer: --pace wall plays a bag recorded slower than real time (0.245 s simulated
    in 1.98 s) at its recording clock: message k not before k * 20 ms (sim pace: 0.245 s)."""
    path = tmp_path / "slow.mcap"
    written = make_bag(path, sim_step=0.005, wall_step=0.02)
    out, _, played, got = played_to_listener((path, "--pace", "wall"), len(written))
    assert len(got) == len(written) and played["pace"] == "wall"
    assert played["scheduled_s"] == pytest.approx((2 * N - 1) * 0.02)
    check_timing(played, got, {d: rel for _, d, rel, _ in written})


def test_replay_plays_only_the_selected_topics(bag):
    """Exact answer: --topics plays only the matching topic (all 50 of its messages, in order)."""
    path, written = bag
    _, _, played, got = played_to_listener((path, "--rate", "20", "--topics", "contact"), N, (qos.CONTACT_FORCES,))
    assert played["per_topic"] == {qos.CONTACT_FORCES: N}
    assert [d for _, d, _ in got] == [d for t, d, _, _ in written if t == qos.CONTACT_FORCES]


@pytest.mark.parametrize("option", ["--start-offset", "--start-time"])
def test_replay_starts_later(bag, option):
    """Exact answer: --start-offset 0.25 (with --exclude contact) skips the messages recorded in
    the first 0.25 s (steps 0..24) and plays ground motion's steps 25..49; --start-time 1.0
    starts at the stamps from 1.0 s (steps 25..49 of both topics)."""
    path, written = bag
    if option == "--start-offset":
        _, _, played, got = played_to_listener((path, "--rate", "20", "--exclude", "contact", "--start-offset", "0.25"),
                                               N // 2, (qos.GROUND_MOTION,))
        assert played["per_topic"] == {qos.GROUND_MOTION: N // 2}
        assert [d for _, d, _ in got] == [d for t, d, rel, _ in written if t == qos.GROUND_MOTION and rel >= 0.25]
    else:
        _, _, played, got = played_to_listener((path, "--rate", "20", "--start-time", "1.0"), N)
        assert played["per_topic"] == {qos.GROUND_MOTION: N // 2, qos.CONTACT_FORCES: N // 2}
        assert sorted(d for _, d, _ in got) == sorted(d for _, d, _, sim in written if sim >= 1.0 - 1e-9)


def test_replay_loops(bag):
    """Exact answer: --loop 3 plays everything 3 times."""
    path, written = bag
    _, _, played, got = played_to_listener((path, "--rate", "50", "--loop", "3"), 3 * len(written))
    assert played["loops"] == 3 and len(got) == 3 * len(written)
    assert played["per_topic"] == {qos.GROUND_MOTION: 3 * N, qos.CONTACT_FORCES: 3 * N}


# --- QoS ---------------------------------------------------------------------------------------

def _graph_offers(topics, timeout=WAIT_S) -> dict:
    """topic -> QoS profile of the publishers the graph shows on it, once every topic has one."""
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("qos_probe", context=context)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            infos = {t: node.get_publishers_info_by_topic(t) for t in topics}
            if all(infos.values()):
                return {t: i[0].qos_profile for t, i in infos.items()}
            ex.spin_once(timeout_sec=0.05)
        raise AssertionError(f"no publisher on every one of {topics} within {timeout} s")
    finally:
        context.try_shutdown()


@pytest.mark.parametrize("case", ["recorded", "unreadable"])
def test_replay_offers_the_recorded_qos(tmp_path, case):
    """Exact answer: each topic is offered with the QoS its bag records (here ground motion as
    best effort, volatile, keep_last 7 -- not the graph's) and --qos-overrides changes a
    recorded one; a topic whose recorded QoS cannot be read (the old colliding form) is offered
    with the graph's, and replay says why; seen from the graph and in the replay's report."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    path = tmp_path / "qos.mcap"
    if case == "recorded":
        make_bag(path, qos_of={qos.GROUND_MOTION: {"history": "keep_last", "depth": 7, "reliability": "best_effort",
                                                   "durability": "volatile"}})
        overrides = tmp_path / "over.yaml"
        overrides.write_text(f"{qos.CONTACT_FORCES}: {{durability: volatile}}\n")
        extra = ["--qos-overrides", str(overrides)]
        expected = {qos.GROUND_MOTION: ("keep_last", 7, "best_effort", "volatile", "recorded"),
                    qos.CONTACT_FORCES: ("keep_all", 1, "reliable", "volatile", "recorded+override")}
    else:
        from vrbi_msgs.msg import RunInfo
        with BagWriter(path) as b:      # what vrbi_ros wrote before: IntEnum names collided
            b.add_topic(qos.RUN_INFO, "vrbi_msgs/msg/RunInfo", metadata={"offered_qos_profiles": (
                "- history: volatile\n  depth: 1\n  reliability: transient_local\n  durability: transient_local\n")})
            b.write(qos.RUN_INFO, bytes(serialize_message(RunInfo())))
        extra = []
        expected = {qos.RUN_INFO: ("keep_last", 1, "reliable", "transient_local", "graph")}
    proc = subprocess.Popen(VRBI + ["replay", str(path), "--json", "--wait-subscribers", str(WAIT_S), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        offers = _graph_offers(list(expected))     # the replay waits for subscribers meanwhile
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    reported = json.loads(out.splitlines()[-1])["played"]["qos"]
    for topic, (history, depth, reliability, durability, source) in expected.items():
        assert reported[topic] == {"history": history, "depth": depth, "reliability": reliability,
                                   "durability": durability, "source": source}, (topic, reported[topic])
        assert offers[topic].reliability == ReliabilityPolicy[reliability.upper()], topic
        assert offers[topic].durability == DurabilityPolicy[durability.upper()], topic
    if case == "unreadable":
        assert "history 'volatile' is not a history policy" in err


def test_recorded_run_holds_the_graphs_qos_in_time_order(tmp_path):
    """Exact answer: a bag recorded by `vrbi launch` records, for every topic of the graph, one
    offered profile equal to the graph's (vrbi_ros.nodes.qos: history, depth, reliability,
    durability; liveliness automatic, durations infinite, as ros2 bag writes an offer), every
    channel is in time order (rerun mcap check's test), and replay offers the recorded QoS."""
    bag_path = tmp_path / "run.mcap"
    run = subprocess.run(VRBI + ["launch", "resting_car", "--duration", "2", "--max-speed", "--no-rrd",
                                 "--bag", str(bag_path), "--json"],
                         capture_output=True, text=True, timeout=280, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    reader = BagReader(bag_path)
    assert set(qos.STREAMS) | {qos.RUN_INFO, qos.END_OF_STREAM, qos.DERAILMENT_STATUS, qos.DIAGNOSTICS} <= set(
        reader.topics) <= set(qos.TOPICS)
    for topic in reader.topics:
        profile = qos.qos_for(topic)
        (offer,) = reader.offered_qos(topic)
        assert offer == RecordedQos.from_profile(profile), topic
        assert (offer.history, offer.depth, offer.reliability, offer.durability) == (
            profile.history.name.lower(), profile.depth, profile.reliability.name.lower(),
            profile.durability.name.lower()), topic
        assert (offer.liveliness, offer.deadline_ns, offer.lifespan_ns, offer.liveliness_lease_duration_ns) == (
            "automatic", None, None, None), topic
    assert check_time_order(bag_path) == []
    out = replay(bag_path, "--wait-subscribers", "0")
    assert out.returncode == 0, out.stderr[-2000:]
    reported = json.loads(out.stdout.splitlines()[-1])["played"]["qos"]
    assert {t: r["source"] for t, r in reported.items()} == {t: "recorded" for t in reader.topics}


# --- bad bags, Rerun -------------------------------------------------------------------------------

def test_bad_bags_fail_with_one_line(tmp_path, bag):
    """Exact answer: a truncated bag, a file that is not MCAP and a bag of an unknown message
    type each exit 2 with one line naming the file and the problem."""
    path, _ = bag
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    text = tmp_path / "notes.mcap"
    text.write_text("this is not a bag\n")
    unknown = tmp_path / "unknown.mcap"
    with BagWriter(unknown) as b:
        b.add_topic("/foo", "foo_msgs/msg/Bar", definition="int32 x\n")
        b.write("/foo", b"\0\1\0\0\0\0\0\0")
    for p, word in ((cut, "truncated"), (text, "MCAP"), (unknown, "foo_msgs")):
        out = replay(p)
        assert out.returncode == 2, (p, out.stdout, out.stderr)
        err = out.stderr.strip()
        assert str(p) in err and word.lower() in err.lower() and len(err.splitlines()) == 1, err


def test_replay_to_rerun_without_ros(tmp_path, bag):
    """Exact answer: --rerun writes an .rrd holding the prepared views' entities (forces of
    every wheel of the bag), without any ROS graph."""
    path, _ = bag
    rrd = tmp_path / "out.rrd"
    out = replay(path, "--rerun", str(rrd))
    assert out.returncode == 0, out.stderr
    assert rrd.stat().st_size > 0
    result = json.loads(out.stdout.splitlines()[-1])
    assert result["logged"].get("ContactForces", result["logged"].get("vrbi_msgs/msg/ContactForces")) == N
