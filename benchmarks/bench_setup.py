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
3. ``--imports``: the ``vrbi simulate`` process up to its engine's imports (``python -X
   importtime``): its time, the heavy modules it imports and the cumulative time of its
   top-level imports.

Sets no thread variables (the command sets its own).  Uses a temporary cache
directory (``VRBI_CACHE_DIR``), never the user's.

    .venv/bin/python benchmarks/bench_setup.py [--repeats 5] [--stages] [--process] [--imports] [--compare OLD]

``--compare OLD`` measures the checkout OLD too (e.g. ``git archive <commit> | tar -x -C OLD``),
in turns with this one, and gives the paired process-time ratios.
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
    "compiled kernels (first cholesky_solve)": ("vrbi_ros.engine.integration.banded", None, "cholesky_solve"),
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
        once = stage.startswith("compiled kernels")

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


def _modes(roots: dict) -> list[tuple[str, Path, str]]:
    """(label, checkout, mode) of every measurement of a repeat: a checkout without the disk
    cache once ("legacy"), one with it off, missed and hit."""
    out = []
    for label, root in roots.items():
        if (root / "vrbi_ros/engine/studies/setup_cache.py").exists():
            out += [(f"{label}:{m}", root, m) for m in ("off", "miss", "hit")]
        else:
            out.append((f"{label}:legacy", root, "legacy"))
    return out


def _clear(tmp: str) -> None:
    for p in Path(tmp).rglob("*"):
        if p.is_file():
            p.unlink()


def stages(repeats: int, roots: dict) -> dict:
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for label, root, m in _modes(roots):
                if m == "miss":
                    _clear(tmp)
                env = {**os.environ, "VRBI_CACHE_DIR": tmp, "PYTHONPATH": str(root)}
                code = (f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import bench_setup; "
                        f"print(json.dumps(bench_setup._stage_child({m!r}, {tmp!r})))")
                r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                                   cwd=str(root))
                runs.setdefault(label, []).append(json.loads(r.stdout.strip().splitlines()[-1]))
    out = {}
    for m, rs in runs.items():
        keys = sorted({k for r in rs for k in r["stages"]}, key=list(STAGES).index)
        out[m] = {"setup_s": _stats([r["setup_s"] for r in rs]),
                  "first_step_s": _stats([r["first_step_s"] for r in rs]),
                  "imports_s": _stats([r["imports_s"] for r in rs]),
                  "cache": [r["cache"] for r in rs],
                  "stages": {k: _stats([r["stages"].get(k, 0.0) for r in rs]) for k in keys}}
    return out


def process(repeats: int, roots: dict) -> dict:
    """Whole ``vrbi simulate`` processes, every code version and cache mode in turns."""
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        env0 = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                                   "MKL_NUM_THREADS", "VRBI_NO_CACHE")}
        for _ in range(repeats):
            for label, root, m in _modes(roots):
                if m == "miss":
                    _clear(tmp)
                env = {**env0, "VRBI_CACHE_DIR": tmp, "PYTHONPATH": str(root)}
                cmd = [sys.executable, "-m", "vrbi_ros.cli.main", *COMMAND] + (["--no-cache"] if m == "off" else [])
                t0 = time.perf_counter()
                r = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=str(root))
                wall = time.perf_counter() - t0
                s = json.loads(r.stdout)
                runs.setdefault(label, []).append(
                    {"process_s": wall, **{k: s.get(k) for k in ("wall_time_s", "setup_s", "stepping_s", "post_s",
                                                                  "simulated_time_s", "cache", "max_yq")}})
    out = {m: {"process_s": _stats([r["process_s"] for r in rs]),
               "wall_time_s": _stats([r["wall_time_s"] for r in rs]),
               "setup_s": _stats([r["setup_s"] for r in rs if r["setup_s"] is not None]),
               "stepping_s": _stats([r["stepping_s"] for r in rs if r["stepping_s"] is not None]),
               "post_s": _stats([r["post_s"] for r in rs if r["post_s"] is not None]),
               "real_time_factor": _stats([r["simulated_time_s"] / r["wall_time_s"] for r in rs]),
               "real_time_factor_of_process": _stats([r["simulated_time_s"] / r["process_s"] for r in rs]),
               "cache": sorted({str(r["cache"]) for r in rs}),
               "max_yq": sorted({r["max_yq"] for r in rs})} for m, rs in runs.items()}
    labels = list(runs)
    if len(labels) > 1:                                  # paired ratios, repeat by repeat, against the first
        ref = runs[labels[0]]
        out["ratios_to_" + labels[0]] = {m: {q: _stats([r[q] / a[q] for r, a in zip(runs[m], ref)])
                                             for q in ("process_s",)} for m in labels[1:]}
    return out


def imports(repeats: int, roots: dict) -> dict:
    """The ``vrbi simulate`` process's imports up to its first step (``-X importtime``): the
    process time of ``build_parser(); parse_args(); import ...simulate`` and the cumulative
    time of its top-level imports, per code version, in turns."""
    code = ("import sys; from vrbi_ros.cli.main import build_parser; p = build_parser(); "
            "a = p.parse_args(sys.argv[1:]); import vrbi_ros.engine.studies.simulate; "
            "from vrbi_ros.engine.studies.scenario import load_scenario; "
            "s = load_scenario('moving_train'); import vrbi_ros.engine.coupling.stepper")
    runs = {}
    for _ in range(repeats):
        for label, root in roots.items():
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-X", "importtime", "-c", code, *COMMAND],
                               env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True, text=True,
                               check=True, cwd=str(root))
            wall = time.perf_counter() - t0
            top = {}
            for line in r.stderr.splitlines():
                if not line.startswith("import time:") or "cumulative" in line:
                    continue
                _, cum_us, name = line[len("import time:"):].split("|")
                if len(name) - len(name.lstrip()) == 1:          # a top-level import of the script
                    top[name.strip()] = top.get(name.strip(), 0.0) + int(cum_us) / 1e6
            heavy = sorted(n.strip() for n in (ln.split("|")[-1] for ln in r.stderr.splitlines()
                                                if ln.startswith("import time:"))
                           if n.strip() in ("scipy.signal", "scipy.stats", "scipy.interpolate", "scipy.integrate",
                                            "scipy.optimize", "numba", "xarray", "matplotlib", "obspy", "rerun"))
            runs.setdefault(label, []).append({"process_s": wall, "top": top, "heavy": heavy})
    out = {}
    for label, rs in runs.items():
        names = sorted({k for r in rs for k in r["top"]})
        tops = {k: statistics.median([r["top"].get(k, 0.0) for r in rs]) for k in names}
        out[label] = {"process_s": _stats([r["process_s"] for r in rs]), "heavy_modules": rs[0]["heavy"],
                      "top_level_cumulative_s": dict(sorted(tops.items(), key=lambda kv: -kv[1])[:10])}
    return out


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
    ap.add_argument("--root", help="the checkout whose code is measured (default: this one)")
    ap.add_argument("--compare", metavar="DIR", help="also measure this checkout (e.g. an older commit extracted "
                                                     "with git archive), in turns with the other, as 'before'")
    args = ap.parse_args()
    roots = {"this": ROOT}
    if args.root:
        roots = {"this": Path(args.root).resolve()}
    if args.compare:
        roots = {"before": Path(args.compare).resolve(), **roots}
    if not (args.stages or args.process or args.imports):
        args.stages = args.process = args.imports = True
    report = {"date": time.strftime("%Y-%m-%d %H:%M"), "nproc": os.cpu_count(), "roots": {k: str(v) for k, v in roots.items()},
              "load_start": os.getloadavg()[0]}
    if args.imports:
        report["imports"] = imports(args.repeats, roots)
        for m, s in report["imports"].items():
            print(f"imports {m}: {s['process_s']['median']:.2f} s; heavy: {', '.join(s['heavy_modules'])}")
    if args.stages:
        report["stages"] = stages(args.repeats, roots)
        for m, s in report["stages"].items():
            print(f"{m}: setup {s['setup_s']['median']:.3f} s (first step {s['first_step_s']['median']:.3f} s, "
                  f"engine imports {s['imports_s']['median']:.3f} s)")
            for k, v in s["stages"].items():
                print(f"    {k:<30} {v['median']:.3f} s  ({v['min']:.3f}-{v['max']:.3f})")
    if args.process:
        report["process"] = process(args.repeats, roots)
        for m, s in report["process"].items():
            if m.startswith("ratios"):
                print(m, json.dumps(s))
                continue
            print(f"{m}: process {s['process_s']['median']:.2f} s, wall_time_s {s['wall_time_s']['median']:.2f} s"
                  + (f", setup {s['setup_s']['median']:.2f} s, stepping {s['stepping_s']['median']:.2f} s"
                     if s["setup_s"] else "") + f", {s['real_time_factor']['median']:.2f} x real time "
                  f"({s['real_time_factor_of_process']['median']:.2f} x counting the process)")
    report["load_end"] = os.getloadavg()[0]
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
