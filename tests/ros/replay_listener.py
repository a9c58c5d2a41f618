"""Test helper process: subscribe raw to the given topics and print one JSON line per message
(topic, hex payload, arrival time) until ``expect`` messages arrived or ``idle`` s pass quietly."""

import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

from vrbi_ros.nodes import qos


def main() -> int:
    expect, idle = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    try:
        node = rclpy.create_node("replay_listener")
        types = qos.topic_types()
        got = []
        for topic in (qos.GROUND_MOTION, qos.CONTACT_FORCES):
            node.create_subscription(types[topic], topic,
                                     lambda data, t=topic: got.append((t, bytes(data).hex(), time.monotonic())),
                                     qos.STREAM_QOS, raw=True)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        print("ready", flush=True)
        last = time.monotonic()
        n = 0
        while len(got) < expect and time.monotonic() - last < idle:
            ex.spin_once(timeout_sec=0.01)
            if len(got) != n:
                n, last = len(got), time.monotonic()
        for t, h, a in got:
            print(json.dumps([t, h, a]))
        return 0
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
