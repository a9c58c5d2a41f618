"""vrbi_msgs over Fast DDS between two processes (publisher: dds_publisher.py subprocess,
subscriber: this test process, in a private rclpy context).

The domain is the session's own ROS_DOMAIN_ID (tests/conftest.py), discovery is limited to
localhost, every wait is bounded.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vrbi_msg_samples import MESSAGE_TYPES, assert_msg_equal, ground_motion, samples

pytestmark = pytest.mark.ros

PUBLISHER = Path(__file__).with_name("dds_publisher.py")
TIMEOUT_S = 30.0
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
STREAM = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_ALL)


class Subscriber:
    """A node in its own rclpy context, spun by hand."""

    def __init__(self, domain_id: int | None = None):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(f"vrbi_test_subscriber_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done, timeout: float = TIMEOUT_S) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def subscriber():
    sub = Subscriber()
    yield sub
    sub.close()


@pytest.fixture
def start_publisher():
    procs = []

    def start(*args, env_overrides=None):
        env = dict(os.environ, **(env_overrides or {}))
        proc = subprocess.Popen([sys.executable, str(PUBLISHER), *map(str, args)], env=env,
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        try:
            proc.stdin.close()                  # tells the publisher to exit
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def read_line(proc, timeout: float = TIMEOUT_S) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        return ""
    return proc.stdout.readline().strip()


def publisher_failure(proc) -> str:
    if proc.poll() is None:
        return "publisher still running"
    return f"publisher exited {proc.returncode}: {proc.stderr.read()[-2000:]}"


def test_env_is_isolated():
    domain = int(os.environ["ROS_DOMAIN_ID"])
    assert 1 <= domain <= 232
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_every_type_between_processes(subscriber, start_publisher):
    expected = samples()
    received = {}
    for name, msg in expected.items():
        subscriber.node.create_subscription(
            type(msg), f"/vrbi_test/{name}",
            lambda m, name=name: received.setdefault(name, m), LATCHED)
    proc = start_publisher("latched")
    ok = subscriber.spin_until(lambda: len(received) == len(expected) or proc.poll() is not None)
    assert ok and len(received) == len(expected), (
        f"received only {sorted(received)} of {sorted(expected)} ({publisher_failure(proc)})")
    for name, msg in expected.items():
        assert_msg_equal(msg, received[name], name)


def test_stream_is_complete_and_in_order(subscriber, start_publisher):
    count = 500
    seqs, eos = [], []
    subscriber.node.create_subscription(MESSAGE_TYPES["GroundMotion"], "/vrbi_test/stream",
                                        seqs.append, STREAM)
    subscriber.node.create_subscription(MESSAGE_TYPES["EndOfStream"], "/vrbi_test/stream_eos",
                                        eos.append, STREAM)
    proc = start_publisher("stream", count)
    ok = subscriber.spin_until(lambda: (eos and len(seqs) >= count) or proc.poll() is not None)
    assert ok and eos, f"no EndOfStream ({len(seqs)} samples; {publisher_failure(proc)})"
    assert [m.seq for m in seqs] == list(range(count)), "samples lost, duplicated or reordered"
    assert eos[0].last_seq == count - 1 and eos[0].total_count == count
    assert eos[0].reason == "completed"
    assert_msg_equal(ground_motion(count - 1), seqs[-1])


def test_other_domain_does_not_cross_talk(subscriber, start_publisher, other_ros_domain_id):
    """A publisher on another domain is invisible here, and visible on its own domain."""
    ours, other = int(os.environ["ROS_DOMAIN_ID"]), other_ros_domain_id
    received, control = [], []
    subscriber.node.create_subscription(MESSAGE_TYPES["RunInfo"], "/vrbi_test/RunInfo",
                                        received.append, LATCHED)
    proc = start_publisher("latched", env_overrides={"ROS_DOMAIN_ID": str(other)})
    assert read_line(proc) == "PUBLISHED", publisher_failure(proc)
    peer = Subscriber(domain_id=other)
    try:
        peer.node.create_subscription(MESSAGE_TYPES["RunInfo"], "/vrbi_test/RunInfo",
                                      control.append, LATCHED)
        assert peer.spin_until(lambda: bool(control)), "positive control: nothing on the other domain"
    finally:
        peer.close()
    subscriber.spin_until(lambda: bool(received), timeout=1.0)
    assert received == [], f"domain {ours} received a message published on domain {other}"
