"""Benchmark: the default scenario through the multi-process node graph (`vrbi launch`).

1. ``--max-speed``: the whole graph (publisher, solver, monitor, MCAP recorder, Rerun logger,
   each its own process): the launch summary's ``real_time_factor`` (target >= 10) and the
   streaming time from the first GroundMotion to the last WheelsetSafety seen by an observer
   (only when it saw every GroundMotion as it was sent: after a late match the history reaches
   it in one burst, and its time would be too short),
   and the messages lost (from the launcher's own count and the observer's seq check).  The
   first GroundMotion goes out as soon as the publisher is up, possibly while the solver is
   still building its model, so ``stepping_s`` / ``stepping_factor`` also give the time from
   the first to the last WheelsetSafety (the solver's stepping, as the launcher's
   ``real_time_factor`` counts it).
2. ``--rate 1``: latency from GroundMotion seq i to WheelsetSafety seq i, both received by the
   same observer process (so the clocks agree), p50 and p99.

The observer is an rclpy node in this process on the same ROS_DOMAIN_ID (default: a random
one in 150..199 to stay clear of other runs), started before the graph, with the middleware
profile every vrbi participant uses (as `vrbi monitor`).  It takes GroundMotion, ContactForces
and WheelsetSafety raw (seq read from the CDR bytes) on rclpy's events executor: decoding the
three streams on the Python executor made it lag behind the graph it measures (a p50 of
~100 ms that was the observer's own).  It also reports GroundMotion -> ContactForces (the
solver's step and the two hops) apart.

    .venv/bin/python benchmarks/bench_graph.py [--cars 15] [--duration 0]
"""

from __future__ import annotations

import os

import argparse  # noqa: E402
import json  # noqa: E402
import random  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from vrbi_ros.engine.threads import THREAD_VARIABLES  # noqa: E402


def observe_run(launch_args: list[str]) -> dict:
    import rclpy

    from vrbi_ros.io.messages import cdr_batch_header
    from vrbi_ros.nodes import events_executor, qos

    qos.use_fastdds_profiles()       # as `vrbi monitor` does (quick discovery and repair)
    rclpy.init()
    got = {"gm": {}, "cf": {}, "ws": {}}

    def stamp(into):
        def receive(data: bytes) -> None:  # raw: the receive time and seq only, nothing decoded (the
            now = time.monotonic()        # observer must not lag behind what it measures)
            _, seq, _, count, _ = cdr_batch_header(data)   # every sample of a batch arrives with it
            for i in range(seq, seq + count):
                into.setdefault(i, now)
        return receive

    try:
        node = rclpy.create_node("bench_observer")
        types = qos.topic_types()
        for key, topic in (("gm", qos.GROUND_MOTION), ("cf", qos.CONTACT_FORCES), ("ws", qos.WHEELSET_SAFETY)):
            node.create_subscription(types[topic], topic, stamp(got[key]), qos.STREAM_QOS, raw=True)
        ex = events_executor()
        ex.add_node(node)
        stop = threading.Event()
        spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.01) for _ in iter(stop.is_set, True)],
                                   daemon=True)
        spinner.start()
        time.sleep(1.0)
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "vrbi_ros.cli.main", "launch", "moving_train", "--json",
                   "--bag", f"{tmp}/run.mcap", "--rrd", f"{tmp}/run.rrd", *launch_args]
            t0 = time.monotonic()
            env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}   # as typed: launch sets its own
            out = subprocess.run(cmd, capture_output=True, text=True, env=env)
            wall = time.monotonic() - t0
        time.sleep(1.0)
        stop.set()
        spinner.join()
    finally:
        rclpy.try_shutdown()
    if out.returncode != 0:
        raise SystemExit(f"vrbi launch failed ({out.returncode}): {out.stderr[-2000:]}")
    summary = json.loads(out.stdout[out.stdout.index("{"):])
    gm, cf, ws = got["gm"], got["cf"], got["ws"]
    n = max(ws) + 1 if ws else 0
    # a sample whose ContactForces reached the observer before its GroundMotion was not timed: the
    # observer had not matched the publisher yet (its GroundMotion came late, from the history)
    late = {i for i in range(n) if i in gm and i in cf and cf[i] < gm[i]}
    common = [i for i in range(n) if i in gm and i in ws and i not in late]
    lat = np.array([ws[i] - gm[i] for i in common])
    # the observer's own streaming time holds only if it saw the GroundMotion as it was sent: a
    # late match hands it the history in one burst (then the launcher's real_time_factor alone)
    live = bool(gm) and not late and all(i in gm for i in range(n))
    stream = (max(ws.values()) - min(gm.values())) if ws and live else float("nan")
    stepping = (max(ws.values()) - min(ws.values())) if ws else float("nan")
    return {"launch_wall_s": wall, "streaming_s": stream, "stepping_s": stepping,
            "launch_real_time_factor": summary.get("real_time_factor"),
            "simulated_time_s": summary["simulated_time_s"],
            "samples": n, "observer_missing": {"ground_motion": n - len(gm), "wheelset_safety": n - len(ws)},
            "not_timed_observer_late": len(late),
            "messages_lost": summary["messages_lost"], "max_yq": summary["max_yq"],
            "latency_series": [(i, float(ws[i] - gm[i]), float(cf[i] - gm[i]) if i in cf else float("nan"))
                               for i in common],
            "solver_latency_ms": _percentiles([cf[i] - gm[i] for i in common if i in cf]),
            "latency_ms": {"p50": float(np.percentile(lat, 50) * 1e3), "p99": float(np.percentile(lat, 99) * 1e3),
                           "max": float(lat.max() * 1e3)} if lat.size else None}


def _percentiles(values) -> dict | None:
    v = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(v, 50) * 1e3), "p99": float(np.percentile(v, 99) * 1e3),
            "max": float(v.max() * 1e3)} if v.size else None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cars", type=int, default=15)
    p.add_argument("--duration", type=float, default=0.0, help="run length [s] (0 = the whole scenario)")
    p.add_argument("--window", type=int, help="vrbi launch --window N (default: the launcher's)")
    p.add_argument("--batch", type=int, help="vrbi launch --batch N (default: the launcher's)")
    p.add_argument("--cpu-affinity", choices=("auto", "off"), help="vrbi launch --cpu-affinity (default: the launcher's)")
    p.add_argument("--latency-csv", metavar="FILE", help="write seq, latency to WheelsetSafety and to ContactForces [s] of the rate-1 run to FILE")
    args = p.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(150, 199)))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    common = ["--cars", str(args.cars)] + (["--duration", str(args.duration)] if args.duration else [])
    common += ["--window", str(args.window)] if args.window is not None else []
    common += ["--batch", str(args.batch)] if args.batch is not None else []
    common += ["--cpu-affinity", args.cpu_affinity] if args.cpu_affinity is not None else []
    fast = observe_run(["--max-speed", *common])
    fast["realtime_factor"] = fast["simulated_time_s"] / fast["streaming_s"]
    fast["stepping_factor"] = fast["simulated_time_s"] / fast["stepping_s"]
    paced = observe_run(["--rate", "1", *common])
    seen = (f"the observer: streamed in {fast['streaming_s']:.2f} s -> {fast['realtime_factor']:.2f} x"
            if fast["streaming_s"] == fast["streaming_s"] else "the observer matched late: no streaming time of its own")
    print(f"max speed: launch summary real_time_factor {fast['launch_real_time_factor']:.2f} (target 10), "
          f"{fast['simulated_time_s']:.2f} s simulated; {seen}; launch wall {fast['launch_wall_s']:.1f} s; "
          f"messages lost {fast['messages_lost']}; first to last WheelsetSafety {fast['stepping_s']:.2f} s -> "
          f"{fast['stepping_factor']:.2f} x")
    series = paced.pop("latency_series")
    fast.pop("latency_series")
    if args.latency_csv:
        with open(args.latency_csv, "w") as f:
            f.write("seq,latency_s,solver_latency_s\n" + "".join(f"{i},{v!r},{c!r}\n" for i, v, c in series))
    la = paced["latency_ms"]
    print(f"rate 1: GroundMotion -> WheelsetSafety latency p50 {la['p50']:.2f} ms, p99 {la['p99']:.2f} ms, "
          f"max {la['max']:.2f} ms over {len(series)} of {paced['samples']} samples "
          f"({paced['not_timed_observer_late']} not timed: the observer matched late); "
          f"messages lost {paced['messages_lost']}")
    sl = paced["solver_latency_ms"]
    if sl:
        print(f"        of which GroundMotion -> ContactForces (the solver's step and hops) p50 {sl['p50']:.2f} ms, "
              f"p99 {sl['p99']:.2f} ms, max {sl['max']:.2f} ms")
    print(json.dumps({"max_speed": fast, "rate_1": paced, "cars": args.cars, "ros_domain_id": os.environ["ROS_DOMAIN_ID"]}))


if __name__ == "__main__":
    main()
