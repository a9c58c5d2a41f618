"""``vrbi simulate``: a train (or resting cars) on the bridge under an earthquake.

Everything is read and checked before the first step.  ``--out DIR`` writes the time
histories (NetCDF: ``xarray.open_dataset``) and the figures; ``--pga-sweep`` plots the
maximum YQ against the lateral PGA for each record given (the paper's Figure 10), from one
superposition run per record (gravity, lateral and vertical columns).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from .common import (add_excitation_options, add_record_file_options, add_scenario_overrides, add_vehicle_options, atomic_path, excitation_overrides,
                     Progress, check_output_dir, parse_range, print_json, record_file_overrides, vehicle_overrides)


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="a train on the shaking bridge: contact forces, YQ, safety level",
                       description="Run a scenario (config/scenarios/*.yaml or a path) of the coupled "
                                   "train-track-bridge system under an earthquake record.")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML, or a bundled name (resting_car, moving_train)")
    add_scenario_overrides(p, record_help="record (bundled name or file); comma list with --pga-sweep")
    add_record_file_options(p)
    add_excitation_options(p)
    add_vehicle_options(p)
    p.add_argument("--pga-sweep", metavar="A:B:S", help="maximum YQ against lateral PGA [gal] (Figure 10)")
    p.add_argument("--out", metavar="DIR", help="write time histories (NetCDF) and figures here")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-cache", action="store_true",
                   help="compute the structural set-up (system, factorisations, inverse blocks) without the disk "
                        "cache (default: read it from, or write it to, $VRBI_CACHE_DIR or ~/.cache/vrbi_ros; "
                        "VRBI_NO_CACHE=1 does the same as this option)")
    p.add_argument("--energy", action="store_true",
                   help="energy balance of the coupled system per step (summary key 'energy'; histories in the "
                        "NetCDF with --out): kinetic, strain, dissipated, work of the ground and of the contact")
    p.set_defaults(func=run)


def _scenario(args):
    from vrbi_ros.engine.studies.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.pga is not None and not (np.isfinite(args.pga) and args.pga >= 0):
        raise ValueError(f"--pga must be >= 0 gal, got {args.pga}")
    if args.cars is not None and args.cars < 1:
        raise ValueError(f"--cars must be >= 1, got {args.cars}")
    if args.speed is not None and sc.kind == "moving" and not args.speed > 0:
        raise ValueError(f"--speed must be > 0 km/h for a moving train, got {args.speed}")
    if args.speed is not None and sc.kind == "resting" and args.speed != 0:
        raise ValueError(f"--speed: scenario {sc.name!r} is of resting cars (speed 0); use a moving-train scenario")
    direction = "bidirectional" if args.vertical else "lateral" if args.lateral_only else None
    return sc.with_overrides(pga_lateral_gal=args.pga, direction=direction, speed_kmh=args.speed,
                             cars=args.cars, duration_s=args.duration,
                             record=None if args.pga_sweep else args.record, **excitation_overrides(args),
                             **vehicle_overrides(args, sc), **record_file_overrides(args))


def run(args: argparse.Namespace) -> int:
    from vrbi_ros.engine.studies.simulate import Simulation

    if args.out:
        check_output_dir(args.out)                # before any work: a run is not lost to a bad --out
    sc = _scenario(args)
    if args.pga_sweep:
        return _sweep(args, sc)
    if args.energy and args.pga_sweep:
        raise ValueError("--energy follows one run; it cannot be combined with --pga-sweep")
    sim = Simulation(sc, energy=args.energy, disk_cache=_disk_cache(args))
    progress = Progress(sim.n_steps, f"{sc.name} ({sc.record})", args.quiet)
    try:
        result = sim.run(progress=progress)
    finally:
        progress.close()
    summary = result.summary
    if args.out:
        t0 = time.perf_counter()
        summary["outputs"] = _write_outputs(Path(args.out), sim, result)
        summary["outputs_s"] = time.perf_counter() - t0
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0


def _disk_cache(args) -> bool | None:
    """``Simulation(disk_cache=...)``: False with --no-cache, else as the environment says."""
    return False if getattr(args, "no_cache", False) else None


def _title(s: dict) -> str:
    what = f"{s['cars']} car{'s' if s['cars'] > 1 else ''}"
    speed = f" at {s['speed_kmh']:.0f} km/h" if s["speed_kmh"] else " at rest"
    return (f"{what}{speed}, {s['record']} {s['pga_lateral_gal']:.0f} gal "
            f"({'lateral + vertical' if s['direction'] == 'bidirectional' else 'lateral'}; {s['excitation']['label']})")


def _write_outputs(out: Path, sim, result) -> list[str]:
    from vrbi_ros.engine.excitation import file_tag

    from vrbi_ros.io import figures
    from vrbi_ros.io.netcdf import write_run

    s = result.summary
    stem = f"{s['scenario']}_{s['record']}_{s['pga_lateral_gal']:.0f}gal_{s['direction']}"
    stem += file_tag(sim.excitation)
    stem = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in stem)
    title, timing = figures.run_title(s), figures.RunTiming.of(sim)
    paths = [str(write_run(out / f"{stem}.nc", result, {"summary": s}))]
    paths.append(figures.contact_forces(result, title, out / f"{stem}_contact_forces.png", timing=timing))
    paths.append(figures.yq_histories(result, title, out / f"{stem}_yq.png", timing=timing))
    if s["cars"] > 1 or s["speed_kmh"] > 0:
        paths.append(figures.yq_per_wheelset(np.array(s["max_yq_per_wheelset"]), title,
                                             out / f"{stem}_max_yq_per_wheelset.png"))
    return paths


def _print_summary(s: dict) -> None:
    print(f"{s['scenario']}: {_title(s)}")
    print(f"  {s['steps']} steps of {s['dt_s']} s ({s['simulated_time_s']:.2f} s simulated) "
          f"in {s['wall_time_s']:.2f} s: set-up {s['setup_s']:.2f} s (cache {s['cache']}), "
          f"stepping {s['stepping_s']:.2f} s, summary {s['post_s']:.2f} s")
    w = s["worst"]
    where = f"car {w['car']}, wheelset {w['wheelset']}, t = {w['time_s']:.3f} s" if w["car"] is not None else "-"
    print(f"  max YQ {s['max_yq']:.4f} ({s['level']}) at {where}")
    print(f"  vertical contact force: static {s['static_wheel_load_n'] / 1e3:.2f} kN, "
          f"min {s['min_vertical_contact_force_n'] / 1e3:.2f} kN, max {s['max_vertical_contact_force_n'] / 1e3:.2f} kN")
    crit = s.get("criteria") or {}
    if crit:
        print(f"  running-safety criteria ({s.get('vehicle')} car):")
        for name, c in crit.items():
            if not c["applicable"]:
                print(f"    {name:<12} not applicable ({c.get('note', '')})")
                continue
            at = c.get("peak_at")
            where = (f" at car {at['car']}, wheelset {at['wheelset']}"
                     + (f" {at['wheel']}" if at.get("wheel") else "") + f", t = {at['time_s']:.3f} s") if at else ""
            state = "EXCEEDED" if c["exceeded"] else "within"
            unit = f" {c['unit']}" if c["unit"] != "-" else ""
            print(f"    {name:<12} peak {c['peak']:.4g}{unit} (limit {c['limit']:g}{unit}) {state}{where}")
        first = s.get("tripped_first")
        print("    tripped first: " + (f"{first['criterion']} at t = {first['time_s']:.3f} s" if first else "none"))
    e = s.get("energy")
    if e:
        print(f"  energy balance: contact work {e['final_j']['work_contact']:.4g} J, moving-contact work "
              f"{e['final_j']['work_moving_contact']:.4g} J, left over {e['final_j']['left_over']:.4g} J "
              f"(relative to the balance's size {e['scale_j']:.4g} J: {e['relative_residual']:.3g})")
    valid = "within" if s["linear_validity"] else "EXCEEDS"
    print(f"  max ballast relative displacement {1e3 * s['max_ballast_relative_displacement_m']:.4f} mm "
          f"({valid} the 2 mm linearity limit)")
    print(f"  excitation: {s['excitation']['label']}"
          + (f"; worst wheelset at x = {w['x_m']:.1f} m from the left abutment" if w.get("x_m") is not None else ""))
    k = s.get("abutment_kink_m")
    if k:
        print(f"  rail kink across the abutments (lateral / vertical): left {1e3 * k['left']['lateral']:.2f} / "
              f"{1e3 * k['left']['vertical']:.2f} mm, right {1e3 * k['right']['lateral']:.2f} / "
              f"{1e3 * k['right']['vertical']:.2f} mm")
    z = s.get("ballast_by_zone")
    if z:
        print("  ballast lateral by zone: " + ", ".join(
            f"{name} {1e3 * v['max_lateral_m']:.3f} mm{'' if v['linear_validity'] else ' (> 2 mm)'}"
            for name, v in z.items()))
    for o in s["outputs"]:
        print(f"  wrote {o}")


def _sweep(args, sc) -> int:
    from vrbi_ros.engine.studies.simulate import Simulation
    from vrbi_ros.engine.studies.superposition import filter_columns, max_yq_against_pga

    pgas = parse_range(args.pga_sweep, "--pga-sweep")
    records = [r.strip() for r in (args.record or sc.record).split(",") if r.strip()]
    bidir = sc.direction == "bidirectional"
    shared = {}                                   # one system and inverse for every record (same mesh and step)
    sims = {r: Simulation(sc.with_overrides(record=r), columns="superposition", cache=shared,
                          disk_cache=_disk_cache(args)) for r in records}
    curves, rows = {}, []
    for r, sim in sims.items():
        progress = Progress(sim.n_steps, f"{r}", args.quiet)
        try:
            _, V, H = sim.run_superposition(progress=progress)
        finally:
            progress.close()
        V, H = filter_columns(V, H, sim.dt, sc.yq_filter_hz)
        curves[r] = max_yq_against_pga(V, H, pgas, bidir)
        rows += [{"record": r, "pga_gal": float(p), "max_yq": float(y)} for p, y in zip(pgas, curves[r])]
    label = sc.excitation.label()
    summary = {"scenario": sc.name, "direction": sc.direction, "excitation": label, "records": records,
               "pga_gal": pgas.tolist(),
               "max_yq": {r: c.tolist() for r, c in curves.items()}, "outputs": []}
    if args.out:
        import csv

        from vrbi_ros.engine.excitation import file_tag
        from vrbi_ros.io import figures
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        tag = file_tag(sc.excitation)
        csv_path = out / f"{sc.name}_max_yq_vs_pga_{sc.direction}{tag}.csv"
        with atomic_path(csv_path) as tmp:
            with open(tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=["record", "pga_gal", "max_yq"])
                w.writeheader()
                w.writerows(rows)
        title = (f"Maximum YQ against lateral PGA — {sc.name}, records {', '.join(records)}, "
                 f"{'lateral + vertical (vertical scaled alike)' if bidir else 'lateral only'}; "
                 f"excitation model: {label} (cf. Yang & Wu 2002 Fig. 10)")
        png = figures.yq_against_pga(pgas, curves, title, out / f"{sc.name}_max_yq_vs_pga_{sc.direction}{tag}.png")
        summary["outputs"] = [str(csv_path), png]
    if args.json:
        print_json(summary)
    else:
        print(f"{'record':>12} " + " ".join(f"{p:>7.1f}" for p in pgas))
        for r, c in curves.items():
            print(f"{r:>12} " + " ".join(f"{y:>7.4f}" for y in c))
        for o in summary["outputs"]:
            print(f"wrote {o}")
    return 0
