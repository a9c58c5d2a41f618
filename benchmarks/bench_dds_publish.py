"""Microbenchmark: what one rclpy ``publish`` costs with N reader processes (docs/benchmarks.md,
"Node graph", 2026-12-16).

One writer (this process) and ``--readers`` reader processes (this script with ``--role reader``)
on ``/mb`` (std_msgs/UInt8MultiArray of ``--size`` bytes, reliable); ``--durability tl|vol``,
``--history all|last --depth N``, ``--period`` [s] between publishes (0: back to back),
``--work`` [s] of busy work per message in each reader (a slow reader), ``--raw 1`` publishes
pre-serialised bytes, ``--drain 1`` makes each reader callback take the whole backlog.  The
publication mode is the environment's (``RMW_FASTRTPS_PUBLICATION_MODE``).  Prints the wall and
thread-CPU time per publish, how long the readers took to acknowledge everything after the
last one, and per reader the messages received and its CPU per message.

    ROS_DOMAIN_ID=177 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python benchmarks/bench_dds_publish.py --readers 4 --period 0.001
    RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS python benchmarks/bench_dds_publish.py --readers 4 --period 0.001
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def qos(args):
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_ALL if args.history == "all" else HistoryPolicy.KEEP_LAST,
                      depth=max(1, args.depth), reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if args.durability == "tl" else DurabilityPolicy.VOLATILE)


def reader(args):
    import rclpy
    from std_msgs.msg import UInt8MultiArray
    rclpy.init()
    node = rclpy.create_node(f"r{os.getpid()}")
    n = [0]
    def cb(m):
        n[0] += 1
        if args.work:
            t = time.perf_counter()
            while time.perf_counter() - t < args.work: pass
    sub = node.create_subscription(UInt8MultiArray, "/mb", cb, qos(args))
    if args.drain:
        def cb2(m):
            cb(m)
            while True:
                with sub.handle:
                    r = sub.handle.take_message(sub.msg_type, sub.raw)
                if r is None:
                    break
                cb(r[0])
        sub.callback = cb2
    c0 = time.process_time()
    t_end = time.monotonic() + args.timeout
    while n[0] < args.count and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps({"got": n[0], "cpu_ms_per_msg": round((time.process_time() - c0) * 1e3 / max(1, n[0]), 3)}), flush=True)
    rclpy.shutdown()


def writer(args):
    import rclpy
    import rclpy.duration
    from rclpy.serialization import serialize_message
    from std_msgs.msg import UInt8MultiArray
    rclpy.init()
    node = rclpy.create_node("w")
    pub = node.create_publisher(UInt8MultiArray, "/mb", qos(args))
    rd = [subprocess.Popen([sys.executable, __file__, "--role", "reader", *sys.argv[1:]], stdout=subprocess.PIPE, text=True)
          for _ in range(args.readers)]
    t0 = time.monotonic()
    while pub.get_subscription_count() < args.readers and time.monotonic() - t0 < 30:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    msg = UInt8MultiArray(data=bytes(args.size))
    raw = serialize_message(msg)
    wall, cpu = [], []
    for i in range(args.count):
        a, b = time.perf_counter(), time.thread_time()
        pub.publish(raw if args.raw else msg)
        cpu.append(time.thread_time() - b); wall.append(time.perf_counter() - a)
        if args.period:
            time.sleep(args.period)
    t_pub = time.monotonic()
    acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=60))
    t_ack = time.monotonic() - t_pub
    got = [json.loads(p.communicate()[0] or '{"got": -1}') for p in rd]
    got = [(g["got"], g.get("cpu_ms_per_msg")) for g in got]
    w, c = np.array(wall) * 1e3, np.array(cpu) * 1e3
    q = lambda a: f"mean {a.mean():.3f} p50 {np.percentile(a,50):.3f} p99 {np.percentile(a,99):.3f} max {a.max():.2f}"
    mode = os.environ.get("RMW_FASTRTPS_PUBLICATION_MODE", "default")
    prof = os.path.basename(os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "") or "none")
    print(f"readers {args.readers} {args.durability}/{args.history}{args.depth} mode {mode} prof {prof} raw {args.raw} "
          f"drain {args.drain} period {args.period*1e3:g}ms work {args.work*1e3:g}ms | wall ms {q(w)} | cpu ms {q(c)} | "
          f"drain {t_ack:.2f}s got {got}", flush=True)
    rclpy.shutdown()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--role", default="writer")
    p.add_argument("--readers", type=int, default=4)
    p.add_argument("--count", type=int, default=1500)
    p.add_argument("--size", type=int, default=5500)
    p.add_argument("--durability", default="tl")
    p.add_argument("--history", default="all")
    p.add_argument("--depth", type=int, default=1)
    p.add_argument("--period", type=float, default=0.0)
    p.add_argument("--work", type=float, default=0.0)
    p.add_argument("--raw", type=int, default=0)
    p.add_argument("--drain", type=int, default=0)
    p.add_argument("--timeout", type=float, default=60)
    a = p.parse_args()
    if a.role == "reader":
        reader(a)
    else:
        writer(a)


if __name__ == "__main__":
    main()
