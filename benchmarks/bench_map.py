"""Benchmark: the safety map of issue 5 (`vrbi map`), and the per-run costs behind it.

    .venv/bin/python benchmarks/bench_map.py                      # per-run costs, then the full map
    .venv/bin/python benchmarks/bench_map.py --per-run            # per-run costs only, ~3 min
    .venv/bin/python benchmarks/bench_map.py --speeds 100:300:100 # a subset of the map
    .venv/bin/python benchmarks/bench_map.py --no-per-run --approach fixed-approaches   # a non-uniform model

Two parts:

1. ``--per-run`` (also run before the map unless ``--no-per-run``): the map's engine run
   (one per speed: every record's ground motion in its own state columns, 15 cars, the
   map's mesh) at 20, 100, 200 and 300 km/h, timed in this process (single-thread BLAS, set
   as the command sets it: :func:`~vrbi_ros.engine.threads.engine_threads`),
   and one single-column run (one PGA level, what brute force would do per cell) at
   200 km/h.  From these: the engine cost per step, the post-processing cost (filter and
   max YQ at 81 PGA levels of every map) and what brute force (one run per cell) would
   cost for the full map.
2. The map: ``vrbi map --records elcentro,northridge,tcu068,tap012 --speeds 20:300:5 --pga
   0:80:1 --workers 2 --out DIR --json`` from an empty cache, wall time measured around it,
   run as a user types it: with no OMP/OPENBLAS/MKL_NUM_THREADS in its environment (the
   command sets its own threads).

Prints a table, then one JSON line (date, machine, every figure).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vrbi_ros.engine.threads import THREAD_VARIABLES, blas_threads, engine_threads

ROOT = Path(__file__).resolve().parents[1]
RECORDS = "elcentro,northridge,tcu068,tap012"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def per_run(records, speeds, pgas) -> dict:
    from vrbi_ros.engine.studies.maps import batch_runs, map_grid, plan_map, run_map_batch
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation

    base = load_scenario("moving_train")
    plan = plan_map(base, map_grid(records, speeds, pgas))
    batches = {b.speed_kmh: b for b in batch_runs(plan.runs)}
    track_a = plan.track_a
    cache: dict = {}
    out = {"track_a_m": list(track_a), "engine_runs": []}
    t0 = time.perf_counter()
    Simulation(plan.runs[0].scenario, columns="superposition", track_a=track_a, cache=cache)
    out["setup_s"] = time.perf_counter() - t0          # system + structure inverse, once per worker
    picks = sorted({speeds[-1], speeds[int(np.argmin(np.abs(speeds - 200.0)))],
                    speeds[int(np.argmin(np.abs(speeds - 100.0)))], speeds[0]}, reverse=True)
    for v in picks:
        batch = batches[float(v)]
        info = run_map_batch(batch, cache=cache)[0]
        b = info["batch"]
        steps = info["steps"]
        out["engine_runs"].append({"speed_kmh": float(v), "steps": steps, "runs": b["runs"], "columns": b["columns"],
                                   "build_s": b["build_s"], "steps_s": b["steps_s"], "post_s": b["post_s"],
                                   "ms_per_step": 1e3 * b["steps_s"] / steps,
                                   "post_ms_per_step": 1e3 * b["post_s"] / steps})
        print(f"  engine run {v:5.0f} km/h ({b['runs']} runs, {b['columns']} columns): {steps:6d} steps, "
              f"{b['steps_s']:7.2f} s ({1e3 * b['steps_s'] / steps:.2f} ms/step), post {b['post_s']:5.2f} s "
              f"({1e3 * b['post_s'] / steps:.3f} ms/step), build {b['build_s']:.2f} s", flush=True)
    sc = plan.runs[0].scenario.with_overrides(speed_kmh=200.0, pga_lateral_gal=80.0)
    sim = Simulation(sc, track_a=track_a, cache=cache)
    t0 = time.perf_counter()
    sim.run()
    t1 = time.perf_counter()
    out["single"] = {"speed_kmh": 200.0, "steps": sim.n_steps, "run_s": t1 - t0,
                     "ms_per_step": 1e3 * (t1 - t0) / sim.n_steps}
    print(f"  single column   200 km/h: {sim.n_steps:6d} steps, run {t1 - t0:7.2f} s "
          f"({1e3 * (t1 - t0) / sim.n_steps:.2f} ms/step)", flush=True)
    # steps of one run per speed (n(v) = a / v + b is exact up to rounding for a moving train)
    out["map_steps_per_record"] = int(sum(b.estimated_steps for b in batches.values()))
    out["engine_runs_in_map"] = len(batches)
    return out


def run_map(args, out_dir: Path) -> dict:
    cmd = [sys.executable, "-m", "vrbi_ros.cli.main", "map", "--records", args.records, "--speeds", args.speeds,
           "--pga", args.pga, "--workers", str(args.workers), "--out", str(out_dir), "--json"]
    if args.directions:
        cmd[7:7] = ["--directions", args.directions]
    for opt, value in (("--approach", args.approach), ("--apparent-velocity", args.apparent_velocity)):
        if value is not None:
            cmd += [opt, str(value)]
    print("  " + " ".join(cmd[2:]), flush=True)
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}   # as typed: no thread settings
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"vrbi map failed with status {proc.returncode}")
    summary = json.loads(proc.stdout)
    summary["measured_wall_time_s"] = wall
    summary["command"] = "vrbi " + " ".join(cmd[3:])
    return summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--records", default=RECORDS)
    ap.add_argument("--speeds", default="20:300:5")
    ap.add_argument("--pga", default="0:80:1")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--directions", help="passed to vrbi map (default: its own, lateral,bidirectional)")
    ap.add_argument("--approach", help="excitation model passed to vrbi map (default: uniform)")
    ap.add_argument("--apparent-velocity", type=float, help="wave-passage apparent velocity [m/s], passed to vrbi map")
    ap.add_argument("--out", help="map output directory (default: a temporary one, removed; an existing cache "
                                  "there is cleared first)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--per-run", action="store_true", help="per-run costs only, no map")
    g.add_argument("--no-per-run", action="store_true", help="the map only")
    args = ap.parse_args()
    from vrbi_ros.cli.common import parse_range

    user = {v: os.environ[v] for v in THREAD_VARIABLES if os.environ.get(v)}
    engine_threads(1)                      # the per-run part in this process, as the command does
    from vrbi_ros.engine.integration import kernels
    kernels_s = kernels.compile_all()      # built ahead of time (make), or Numba's JIT at first use
    speeds = parse_range(args.speeds, "--speeds", allow_zero=False)
    pgas = parse_range(args.pga, "--pga")
    n_rec = len([r for r in args.records.split(",") if r.strip()])
    import numpy
    import scipy
    report = {"date": datetime.date.today().isoformat(), "nproc": os.cpu_count(), "cpu": cpu_model(),
              "python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__,
              "loadavg_start": os.getloadavg(),
              "thread_variables_set_by_user": user, "blas_threads": blas_threads(),
              "kernels_compile_or_load_s": kernels_s, "records": args.records, "speeds": args.speeds, "pga": args.pga, "workers": args.workers}
    if not args.no_per_run:
        print("per-run costs (15 cars, the map's engine runs at four speeds, this process):", flush=True)
        report["per_run"] = pr = per_run([r.strip() for r in args.records.split(",") if r.strip()], speeds, pgas)
        cells = n_rec * 2 * speeds.size * pgas.size
        steps_per_cell = pr["map_steps_per_record"] / speeds.size
        brute = cells * steps_per_cell * pr["single"]["ms_per_step"] / 1e3
        report["brute_force"] = {"cells": cells, "cpu_s": brute, "wall_s_on_workers": brute / args.workers}
        print(f"  brute force: {cells} cells x {steps_per_cell:.0f} steps (mean) x "
              f"{pr['single']['ms_per_step']:.2f} ms = {brute / 3600:.1f} CPU hours "
              f"({brute / args.workers / 3600:.1f} h on {args.workers} workers)", flush=True)
    if not args.per_run:
        tmp = None
        out_dir = Path(args.out) if args.out else Path(tmp := tempfile.mkdtemp(prefix="vrbi_bench_map_"))
        shutil.rmtree(out_dir / "cache", ignore_errors=True)
        try:
            print("the map:", flush=True)
            s = run_map(args, out_dir)
        finally:
            if tmp:
                shutil.rmtree(tmp, ignore_errors=True)
        report["map"] = {k: s.get(k) for k in ("command", "measured_wall_time_s", "wall_time_s", "runs",
                                               "engine_runs_computed", "steps",
                                           "run_wall_time_s", "run_cpu_time_s", "workers", "maps", "skipped")}
        print(f"  {s['runs']} runs in {s['engine_runs_computed']} engine runs, {s['steps']} steps, "
              f"wall {s['measured_wall_time_s']:.0f} s "
              f"(sum of run times {s['run_wall_time_s']:.0f} s on {s['workers']} workers)")
        print(f"  {'record':<12} {'direction':<14} {'max YQ':>8}  allowable speed [km/h] at PGA [gal]")
        for m in s["maps"]:
            print(f"  {m['record']:<12} {m['direction']:<14} {m['max_yq']:>8.4f}  " +
                  ", ".join(f"{p}: {'-' if v is None else f'{v:g}'}" for p, v in m["allowable_speed_kmh"].items()))
    report["loadavg_end"] = os.getloadavg()     # the machine may be shared: other work slows the map
    print(json.dumps(report, default=lambda x: x.item() if isinstance(x, np.generic) else str(x)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
