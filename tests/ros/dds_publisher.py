"""Test helper run as a separate process: publishes vrbi_msgs messages over Fast DDS.

    python dds_publisher.py latched         every sample type once on /vrbi_test/<Type>,
                                            reliable + transient_local (late subscribers get it)
    python dds_publisher.py stream N        waits for a subscriber, then N GroundMotion with
                                            seq 0..N-1 on /vrbi_test/stream and an EndOfStream
                                            on /vrbi_test/stream_eos (reliable, keep all)

Prints "PUBLISHED" when done, then keeps the node alive (so reliable delivery can finish and
transient_local history stays available) until stdin is closed or --linger seconds pass.
Uses ROS_DOMAIN_ID etc. from the environment (set by tests/conftest.py).
"""

from __future__ import annotations

import argparse
import select
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

import vrbi_msg_samples as S  # noqa: E402

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
STREAM = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_ALL)


def linger(node, seconds: float) -> None:
    """Spin until stdin reaches EOF (the test is done) or ``seconds`` pass."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        ready, _, _ = select.select([sys.stdin], [], [], 0)
        if ready and not sys.stdin.read(1):
            return


def wait_for_subscribers(node, publishers, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() > 0 for p in publishers):
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return False


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=["latched", "stream"])
    parser.add_argument("count", nargs="?", type=int, default=100)
    parser.add_argument("--linger", type=float, default=60.0)
    parser.add_argument("--match-timeout", type=float, default=30.0)
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("vrbi_test_publisher")
    try:
        if args.mode == "latched":
            pubs = []
            for name, msg in S.samples().items():
                pub = node.create_publisher(type(msg), f"/vrbi_test/{name}", LATCHED)
                pub.publish(msg)
                pubs.append(pub)
        else:
            pub = node.create_publisher(S.MESSAGE_TYPES["GroundMotion"], "/vrbi_test/stream", STREAM)
            eos = node.create_publisher(S.MESSAGE_TYPES["EndOfStream"], "/vrbi_test/stream_eos", STREAM)
            if not wait_for_subscribers(node, [pub, eos], args.match_timeout):
                print("NO SUBSCRIBER", flush=True)
                return 2
            for seq in range(args.count):
                pub.publish(S.ground_motion(seq))
            last = S.ground_motion(args.count - 1)
            eos.publish(S.MESSAGE_TYPES["EndOfStream"](
                stamp=last.stamp, time_s=last.time_s, last_seq=args.count - 1,
                total_count=args.count, topic="/vrbi_test/stream", reason="completed"))
        print("PUBLISHED", flush=True)
        linger(node, args.linger)
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
