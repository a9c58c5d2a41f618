"""`vrbi replay`: a recorded bag republished as if live, and rebuilt as Rerun views.

A synthetic bag (hand-built messages, recorded receive times 20 ms apart) is replayed by the
CLI in a subprocess; this process subscribes raw to every topic and checks payload bytes,
order, timing, filters, offsets and loops.  Bad bags fail with one line naming the file.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402

from vrbi_ros.io.mcap_io import BagWriter  # noqa: E402
from vrbi_ros.nodes import qos  # noqa: E402

pytestmark = pytest.mark.ros
VRBI = [sys.executable, "-m", "vrbi_ros.cli.main"]
SPACING_S = 0.02
N = 50


def make_bag(path: Path) -> list[tuple[str, bytes, float]]:
    """GroundMotion and ContactForces alternating, 20 ms apart, seq 0..N-1 each."""
    from vrbi_msgs.msg import ContactForces, GroundMotion
    t0 = 1_700_000_000_000_000_000
    written = []
    with BagWriter(path) as bag:
        bag.add_topic(qos.GROUND_MOTION, "vrbi_msgs/msg/GroundMotion")
        bag.add_topic(qos.CONTACT_FORCES, "vrbi_msgs/msg/ContactForces")
        for i in range(N):
            for j, (topic, msg) in enumerate(((qos.GROUND_MOTION, GroundMotion()), (qos.CONTACT_FORCES, ContactForces()))):
                msg.seq = i
                msg.time_s = 0.005 * i
                msg.stamp.nanosec = 5_000_000 * i
                if topic == qos.CONTACT_FORCES:
                    msg.cars, msg.wheelsets_per_car = 1, 4
                    msg.vertical_force_n = [67e3 + i + k for k in range(8)]
                    msg.lateral_force_n = [float(i - k) for k in range(8)]
                    msg.wheelset_position_m = [float(i)] * 4
                else:
                    msg.acceleration.z = 0.01 * i
                data = bytes(serialize_message(msg))
                data += b"\0" * (-len(data) % 4)
                rel = (2 * i + j) * SPACING_S
                bag.write(topic, data, log_time_ns=t0 + int(rel * 1e9))
                written.append((topic, data, rel))
    return written


LISTENER = Path(__file__).with_name("replay_listener.py")


def received_after(proc_args, expect, idle=8.0):
    """Start a fresh listener process, then the replay; the listener's (topic, bytes, time)."""
    lst = subprocess.Popen([sys.executable, str(LISTENER), str(expect), str(idle)], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    assert lst.stdout.readline().strip() == "ready"
    time.sleep(0.5)
    out = replay(*proc_args)
    lines, err = lst.communicate(timeout=120)
    got = [(t, bytes.fromhex(h), a) for t, h, a in (json.loads(x) for x in lines.splitlines() if x.startswith("["))]
    return out, got


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / "synthetic.mcap"
    return path, make_bag(path)


def replay(path, *extra, timeout=60):
    return subprocess.run(VRBI + ["replay", str(path), "--json", "--wait-subscribers", "20", *extra],
                          capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("rate", [1.0, 10.0])
def test_replay_reproduces_bytes_order_and_timing(bag, rate):
    """Exact answer: every message arrives with the recorded payload bytes, in recording
    order on each topic, and at the recorded time / rate (relative to the median offset):
    90 % within 0.1 s (scheduling of two Python processes on a shared 2-core machine), and
    the whole playback lasts the recorded span / rate (1.98 s / rate) within 25 %."""
    path, written = bag
    out, got = received_after((path, "--rate", str(rate)), len(written))
    assert out.returncode == 0, out.stderr
    assert len(got) == len(written)
    for topic in (qos.GROUND_MOTION, qos.CONTACT_FORCES):
        assert [d for t, d, _ in got if t == topic] == [d for t, d, _ in written if t == topic]
    arrival = {d: t for _, d, t in got}
    tol = 0.1
    offsets = sorted(arrival[d] - rel / rate for _, d, rel in written)
    median = offsets[len(offsets) // 2]
    # 90 % of the messages within tol of the recorded timing (the first may wait for matching)
    late = [abs(o - median) for o in offsets]
    assert sorted(late)[int(0.9 * len(late)) - 1] < tol
    span = max(arrival.values()) - min(arrival.values())
    assert span == pytest.approx(written[-1][2] / rate, rel=0.25)
    lines = [json.loads(x) for x in out.stdout.splitlines() if x.startswith("{")]
    assert lines[0]["bag"]["messages"] == len(written) and lines[0]["bag"]["messages_lost"] == 0
    assert lines[-1]["played"]["per_topic"] == {qos.GROUND_MOTION: N, qos.CONTACT_FORCES: N}


def test_replay_filters_offsets_and_loops(bag):
    """Exact answer: --topics plays only the matching topic; --start-offset 1.0 skips the
    messages recorded in the first second (50 of 100); --loop 3 plays everything 3 times."""
    path, written = bag
    out, got = received_after((path, "--rate", "20", "--topics", "contact"), N)
    assert out.returncode == 0 and {t for t, _, _ in got} == {qos.CONTACT_FORCES} and len(got) == N
    out, got = received_after((path, "--rate", "20", "--exclude", "contact", "--start-offset", "1.0"), N // 2)
    kept = [d for t, d, rel in written if t == qos.GROUND_MOTION and rel >= 1.0]
    assert out.returncode == 0 and [d for _, d, _ in got] == kept
    out, got = received_after((path, "--rate", "50", "--loop", "3"), 3 * len(written))
    assert out.returncode == 0
    assert json.loads(out.stdout.splitlines()[-1])["played"]["loops"] == 3 and len(got) == 3 * len(written)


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
