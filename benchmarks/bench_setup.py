"""Benchmark: the set-up of a run (everything before its first step) and the whole command.

Two measurements, each repeated (medians, with min and max):

1. ``--stages``: in a fresh process per repeat, the construction of the default moving
   train's :class:`~vrbi_ros.engine.studies.simulate.Simulation` split by stage (inclusive
   wall times of the functions named in :data:`STAGES`; a stage nested in another is also
   counted in its parent), with the disk cache off, missed (empty cache directory) and hit.
2. ``--process``: the wall time of the whole ``vrbi simulate moving_train --record tcu068
   --pga 80 --json --quiet`` process as a user types it, and its summary's ``wall_time_s``,
   ``setup_s`` and ``stepping_s``: cache off (``--no-cache``), miss (empty cache directory)
   and hit, in turns, so that all three see the same load.

Also the import time of the ``vrbi`` command (``python -X importtime``, summed per top-level
package).  Sets no thread variables (the command sets its own).  Uses a temporary cache
directory (``VRBI_CACHE_DIR``), never the user's.

    .venv/bin/python benchmarks/bench_setup.py [--repeats 5] [--stages] [--process] [--imports]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(os.environ.get("VRBI_BENCH_ROOT", Path(__file__).resolve().parents[1]))  # the code measured
COMMAND = ["simulate", "moving_train", "--record", "tcu068", "--pga", "80", "--json", "--quiet"]

#: stage -> (module, owner, attribute) wrapped to time it (inclusive)
STAGES = {
    "simulation_total": ("vrbi_ros.engine.studies.simulate", "Simulation", "__init__"),
    "record_processing": ("vrbi_ros.engine.studies.simulate", "Simulation", "_aligned_motion"),
    "assembly": ("vrbi_ros.engine.track_bridge.system", "TrackBridgeSystem", "__init__"),
    "track_line": ("vrbi_ros.engine.coupling.contact", "TrackLine", "__init__"),
    "structure_inverse": ("vrbi_ros.engine.coupling.stepper", "StructureInverse", "__init__"),
    "  part (K_bar, factor)": ("vrbi_ros.engine.coupling.stepper", "StructurePart", "__init__"),
    "    cholesky_banded": ("vrbi_ros.engine.integration.banded", "BandedSPDSolver", "__init__"),
    "  inverse blocks": ("vrbi_ros.engine.coupling.stepper", "StructureInverse", "_invert"),
    "  sparse factor": ("vrbi_ros.engine.integration.banded", "BandedSPDSolver", "_sparse_factor"),
    "numba (first cholesky_solve)": ("vrbi_ros.engine.integration.banded", None, "cholesky_solve"),
    "stepper": ("vrbi_ros.engine.coupling.stepper", "CoupledStepper", "__init__"),
    "  split vehicle": ("vrbi_ros.engine.coupling.stepper", "CoupledStepper", "_split_vehicle"),
    "  static equilibrium": ("vrbi_ros.engine.coupling.stepper", "CoupledStepper", "_static_equilibrium"),
    "  windows": ("vrbi_ros.engine.coupling.stepper", "Window", "__init__"),
    "disk cache load": ("vrbi_ros.engine.studies.setup_cache", "SetupCache", "load"),
    "disk cache store": ("vrbi_ros.engine.studies.setup_cache", "SetupCache", "store"),
    "vehicle model": ("vrbi_ros.engine.coupling.vehicle_model", "VehicleModel", "from_car"),
    "ground table": ("vrbi_ros.engine.studies.simulate", "Simulation", "_padded_arrays"),
}


def _stage_child(mode: str, cache_dir: str) -> dict:
    """Runs in a fresh process: one Simulation of the default moving train, timed by stage."""
    import importlib

    t_imp = time.perf_counter()
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation
    from vrbi_ros.engine.threads import engine_threads
    imports = time.perf_counter() - t_imp
    engine_threads(1)
    totals, first = {}, {}
    for stage, (mod, owner, name) in STAGES.items():
        try:
            m = importlib.import_module(mod)
        except ImportError:
            continue
        holder = m if owner is None else getattr(m, owner, None)
        if holder is None or not hasattr(holder, name):
            continue
        fn = getattr(holder, name)
        once = stage.startswith("numba")

        def wrapped(*a, __fn=fn, __stage=stage, __once=once, **k):
            if __once and __stage in first:
                return __fn(*a, **k)
            t = time.perf_counter()
            try:
                return __fn(*a, **k)
            finally:
                totals[__stage] = totals.get(__stage, 0.0) + time.perf_counter() - t
                first[__stage] = True
        setattr(holder, name, wrapped)
    sc = load_scenario("moving_train").with_overrides(record="tcu068", pga_lateral_gal=80.0)
    kw = {} if mode == "legacy" else {"disk_cache": mode != "off"}
    t0 = time.perf_counter()
    sim = Simulation(sc, **kw)
    total = time.perf_counter() - t0
    t1 = time.perf_counter()
    sim.step()                                 # the first step (windows, patterns made on demand)
    first_step = time.perf_counter() - t1
    return {"mode": mode, "imports_s": imports, "setup_s": total, "first_step_s": first_step,
            "cache": getattr(sim, "cache_status", None), "stages": totals}


def stages(repeats: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "VRBI_CACHE_DIR": tmp, "PYTHONPATH": str(ROOT)}
        modes = ["off", "miss", "hit"]
        if not (ROOT / "vrbi_ros/engine/studies/setup_cache.py").exists():      # code before the disk cache
            modes = ["legacy"]
        runs = {m: [] for m in modes}
        for _ in range(repeats):
            for m in modes:
                if m == "miss":
                    for p in Path(tmp).rglob("*"):
                        if p.is_file():
                            p.unlink()
                code = (f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import bench_setup; "
                        f"print(json.dumps(bench_setup._stage_child({m!r}, {tmp!r})))")
                r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, cwd=str(ROOT))
                runs[m].append(json.loads(r.stdout.strip().splitlines()[-1]))
        for m, rs in runs.items():
            keys = sorted({k for r in rs for k in r["stages"]}, key=list(STAGES).index)
            out[m] = {"setup_s": _stats([r["setup_s"] for r in rs]),
                      "first_step_s": _stats([r["first_step_s"] for r in rs]),
                      "imports_s": _stats([r["imports_s"] for r in rs]),
                      "cache": [r["cache"] for r in rs],
                      "stages": {k: _stats([r["stages"].get(k, 0.0) for r in rs]) for k in keys}}
    return out


def process(repeats: int) -> dict:
    """Whole ``vrbi simulate`` processes: off / miss / hit in turns."""
    legacy = not (ROOT / "vrbi_ros/engine/studies/setup_cache.py").exists()
    out = {m: [] for m in (("legacy",) if legacy else ("off", "miss", "hit"))}
    with tempfile.TemporaryDirectory() as tmp:
        env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                                  "MKL_NUM_THREADS")}
        env.update(VRBI_CACHE_DIR=tmp, PYTHONPATH=str(ROOT))
        for _ in range(repeats):
            for m in out:
                if m == "miss":
                    for p in Path(tmp).rglob("*"):
                        if p.is_file():
                            p.unlink()
                cmd = [sys.executable, "-m", "vrbi_ros.cli.main", *COMMAND] + (["--no-cache"] if m == "off" else [])
                t0 = time.perf_counter()
                r = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=str(ROOT))
                wall = time.perf_counter() - t0
                s = json.loads(r.stdout)
                out[m].append({"process_s": wall, **{k: s.get(k) for k in ("wall_time_s", "setup_s", "stepping_s",
                                                                           "simulated_time_s", "cache", "max_yq")}})
    return {m: {"process_s": _stats([r["process_s"] for r in rs]),
                "wall_time_s": _stats([r["wall_time_s"] for r in rs]),
                "setup_s": _stats([r["setup_s"] for r in rs if r["setup_s"] is not None]),
                "stepping_s": _stats([r["stepping_s"] for r in rs if r["stepping_s"] is not None]),
                "real_time_factor": _stats([r["simulated_time_s"] / r["wall_time_s"] for r in rs]),
                "real_time_factor_of_process": _stats([r["simulated_time_s"] / r["process_s"] for r in rs]),
                "cache": sorted({str(r["cache"]) for r in rs}),
                "max_yq": sorted({r["max_yq"] for r in rs})} for m, rs in out.items()}


def imports(repeats: int, argv=None) -> dict:
    """``python -X importtime -m vrbi_ros.cli.main simulate --help``-like start: the modules
    the ``vrbi simulate`` process imports before its first step (cumulative us per top package)."""
    code = ("import sys; from vrbi_ros.cli.main import build_parser; p = build_parser(); "
            "a = p.parse_args(sys.argv[1:]); import vrbi_ros.engine.studies.simulate")
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-X", "importtime", "-c", code, *COMMAND],
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, check=True, cwd=str(ROOT))
        wall = time.perf_counter() - t0
        top = {}
        for line in r.stderr.splitlines():
            if not line.startswith("import time:") or "cumulative" in line:
                continue
            _, self_us, cum_us, name = (x.strip() for x in line.split("|"))
            if not name.startswith(" ") or name.startswith("  "):
                pass
            indent = len(name) - len(name.lstrip())
            if indent == 1:                                   # a top-level import of the script
                top[name.strip()] = int(cum_us) / 1e6
        runs.append({"process_s": wall, "top": top})
    names = sorted({k for r in runs for k in r["top"]})
    tops = {k: statistics.median([r["top"].get(k, 0.0) for r in runs]) for k in names}
    return {"process_s": _stats([r["process_s"] for r in runs]),
            "top_level_cumulative_s": dict(sorted(tops.items(), key=lambda kv: -kv[1])[:15])}


def _stats(v):
    if not v:
        return None
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "n": len(v)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--stages", action="store_true")
    ap.add_argument("--process", action="store_true")
    ap.add_argument("--imports", action="store_true")
    ap.add_argument("--root", help="the checkout whose code is measured (default: this one; e.g. an older commit "
                                   "extracted with git archive)")
    args = ap.parse_args()
    if args.root:
        global ROOT
        ROOT = Path(args.root).resolve()
    if not (args.stages or args.process or args.imports):
        args.stages = args.process = args.imports = True
    report = {"date": time.strftime("%Y-%m-%d %H:%M"), "nproc": os.cpu_count(),
              "load_start": os.getloadavg()[0]}
    if args.imports:
        report["imports"] = imports(args.repeats)
        print("imports:", json.dumps(report["imports"], indent=1))
    if args.stages:
        report["stages"] = stages(args.repeats)
        for m, s in report["stages"].items():
            print(f"{m}: setup {s['setup_s']['median']:.3f} s (first step {s['first_step_s']['median']:.3f} s, "
                  f"engine imports {s['imports_s']['median']:.3f} s)")
            for k, v in s["stages"].items():
                print(f"    {k:<30} {v['median']:.3f} s  ({v['min']:.3f}-{v['max']:.3f})")
    if args.process:
        report["process"] = process(args.repeats)
        for m, s in report["process"].items():
            print(f"{m}: process {s['process_s']['median']:.2f} s, wall_time_s {s['wall_time_s']['median']:.2f} s"
                  + (f", setup {s['setup_s']['median']:.2f} s, stepping {s['stepping_s']['median']:.2f} s"
                     if s["setup_s"] else "") + f", {s['real_time_factor']['median']:.2f} x real time")
    report["load_end"] = os.getloadavg()[0]
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
