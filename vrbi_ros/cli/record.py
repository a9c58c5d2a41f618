"""``vrbi record``: list the bundled records, plot or export a processed ground motion.

- ``vrbi record list [--json]``
- ``vrbi record show NAME_OR_PATH --pga GAL --out FIG.png [--json] ...``: rows acceleration,
  velocity, displacement, one column per component, peaks marked (Yang & Wu 2002, Fig. 3-6).
- ``vrbi record export NAME_OR_PATH --pga GAL --out FILE.csv [--json] ...``: the processed
  motion in SI, engine frame (x along the track, y up, z lateral).

PGA is given in gal here (the edge); the engine works in m/s^2.  Output files are written to a
temporary file beside the target and renamed over it, so none is ever left half-written.

Processing (Ormsby corners, baseline order; Yang & Wu 2002 section 5), per key:
``--corners`` / ``--baseline-order`` > ``--processing`` YAML > the record's registry entry >
the ProcessingConfig defaults (:func:`vrbi_ros.engine.records.resolve_processing`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from vrbi_ros.cli.common import (GAL, IMAGE_FORMATS, add_record_file_options, atomic_path, check_output_file,
                                 print_json)
from vrbi_ros.engine import config as cfg
from typing import TYPE_CHECKING

if TYPE_CHECKING:                        # engine.motion (scipy.signal, ...) is imported where it is used:
    from vrbi_ros.engine.motion import GroundMotion, ProcessingConfig   # every ``vrbi`` command builds this parser
from vrbi_ros.engine.records import FORMATS, PROCESSING_KEYS, load_record, registry, resolve_processing

CSV_HEADER = ",".join(["time_s"] + [f"{q}_{axis}_{unit}" for q, unit in (("acc", "mps2"), ("vel", "mps"), ("disp", "m"))
                                    for axis in ("longitudinal", "vertical", "lateral")])
PRECEDENCE = ("precedence, key by key: --corners / --baseline-order > --processing YAML > "
              "the record's registry entry > defaults")


def add_parser(subparsers) -> None:
    """Register ``record`` and its actions ``list``, ``show``, ``export``."""
    parser = subparsers.add_parser("record", help="ground-motion records: list, plot, export",
                                   description="List the bundled ground-motion records; plot or export a processed motion.")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    listing = actions.add_parser("list", help="list the bundled records")
    listing.add_argument("--json", action="store_true", help="machine-readable output")
    listing.set_defaults(func=run_list)
    for name, func, text in (("show", run_show, "plot acceleration, velocity, displacement (PNG, PDF, SVG)"),
                             ("export", run_export, "write the processed motion as CSV (SI, engine frame)")):
        p = actions.add_parser(name, help=text, description=text)
        p.add_argument("record", metavar="NAME_OR_PATH", help="a bundled record name (see 'vrbi record list') or a file")
        p.add_argument("--out", required=True, type=Path, help="output file")
        p.add_argument("--pga", type=float, help="lateral peak ground acceleration [gal] (default: unscaled)")
        add_record_file_options(p)
        p.add_argument("--format", choices=FORMATS, dest="fmt", help="file format (default: detected)")
        p.add_argument("--horizontal", choices=("E", "N"), help="CWB column used as lateral (default E)")
        p.add_argument("--processing", type=Path, help="YAML file of processing settings (ProcessingConfig keys: "
                       "dt, baseline_order, f1, f2, f3, f4, pad); overrides the registry's, key by key")
        p.add_argument("--corners", type=_corners, metavar="F1,F2,F3,F4",
                       help="Ormsby band-pass corners [Hz], 0 < F1 < F2 < F3 < F4 (default 0.05,0.1,25,30); "
                            f"{PRECEDENCE}")
        p.add_argument("--baseline-order", type=_baseline_order, metavar="N",
                       help="degree of the polynomial removed from the acceleration, 0..3 (default 1); "
                            "precedence as for --corners")
        p.add_argument("--json", action="store_true", help="print a machine-readable summary")
        p.set_defaults(func=func)


def run_list(args: argparse.Namespace) -> int:
    entries = registry()
    if args.json:  # processing: the settings the record is processed with (registry, else defaults)
        print_json({name: {**cfg.to_mapping(e), "processing": _processing_keys(resolve_processing(name))}
                    for name, e in entries.items()})
        return 0
    for name, entry in entries.items():
        print(f"{name:12s} {entry.description}")
        if entry.substitute_for:
            print(f"{'':12s} substitute for {entry.substitute_for}: {entry.note}")
        if entry.processing.given():
            print(f"{'':12s} processing: {_processing_text(resolve_processing(name))}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    check_output_file(args.out, formats=IMAGE_FORMATS)
    motion, record, processing = _motion(args)
    figure = _figure(motion, record, processing)
    with atomic_path(args.out) as tmp:
        figure.savefig(tmp, dpi=120)
    _report(args, motion, record, processing)
    return 0


def run_export(args: argparse.Namespace) -> int:
    check_output_file(args.out, formats=("csv", "txt"))
    motion, record, processing = _motion(args)
    table = np.column_stack([motion.time, motion.acc, motion.vel, motion.disp])
    with atomic_path(args.out) as tmp:
        np.savetxt(tmp, table, fmt="%.10g", delimiter=",", header=CSV_HEADER, comments="")
    _report(args, motion, record, processing)
    return 0


def summary(motion: GroundMotion, record, outputs: list[Path], processing: ProcessingConfig | None = None) -> dict:
    """The machine-readable summary printed by ``--json`` (SI with unit suffixes, PGA also in
    gal); peaks by component present, of the processed (and scaled) motion."""
    peaks = motion.peaks()
    return {
        "record": motion.record,
        "source": str(record.source),
        "note": motion.note,
        "dt_s": motion.dt,
        "npts": motion.npts,
        "duration_s": motion.duration,
        "record_start_s": motion.record_start,
        "arias_onset_s": motion.arias_onset(),
        "scale_factor": motion.scale_factor,
        "filter_corners_hz": list(motion.corners),
        "baseline_order": None if processing is None else processing.baseline_order,
        "pga_mps2": {c: p["pga"] for c, p in peaks.items()},
        "pga_gal": {c: p["pga"] / GAL for c, p in peaks.items()},
        "pgv_mps": {c: p["pgv"] for c, p in peaks.items()},
        "pgd_m": {c: p["pgd"] for c, p in peaks.items()},
        "outputs": [str(p) for p in outputs],
    }


# --- helpers

def _motion(args: argparse.Namespace):
    if args.pga is not None and not (math.isfinite(args.pga) and args.pga >= 0):
        raise ValueError(f"--pga must be a PGA >= 0 gal, got {args.pga:g} gal")
    # the processing first: a bad combination of settings is reported before the record is read
    processing = resolve_processing(args.record, args.processing, corners=args.corners,
                                    baseline_order=args.baseline_order,
                                    names={"corners": "--corners", "baseline_order": "--baseline-order"})
    record = load_record(args.record, fmt=args.fmt, dt=args.record_dt, units=args.record_units,
                         vertical=args.vertical_record, horizontal=args.horizontal)
    pga = None if args.pga is None else args.pga * GAL
    from vrbi_ros.engine.motion import process_record
    return process_record(record, pga=pga, config=processing), record, processing


def _corners(text: str) -> tuple[float, float, float, float]:
    """``--corners F1,F2,F3,F4``: four increasing positive numbers [Hz] (argparse type)."""
    try:
        values = tuple(float(p) for p in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or values[0] <= 0 or not all(
            a < b for a, b in zip(values, values[1:])):
        raise argparse.ArgumentTypeError(f"expected 4 comma-separated numbers F1,F2,F3,F4 [Hz] with "
                                         f"0 < F1 < F2 < F3 < F4, got {text!r}")
    return values


def _baseline_order(text: str) -> int:
    """``--baseline-order N``: an integer 0..3 (argparse type)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 3:
        raise argparse.ArgumentTypeError(f"expected an integer 0..3, got {text!r}")
    return value


def _processing_keys(processing: ProcessingConfig) -> dict:
    return {k: getattr(processing, k) for k in PROCESSING_KEYS}


def _processing_text(processing: ProcessingConfig) -> str:
    return (f"Ormsby corners {', '.join(f'{f:g}' for f in processing.corners)} Hz, "
            f"baseline order {processing.baseline_order}")


def train_window(motion: GroundMotion, record_name: str, scenario: str = "moving_train") -> dict | None:
    """The window of ``motion`` that the train of ``scenario`` sees (from the run's start to its
    end, aligned as the scenario aligns the record) and the PGA [m/s^2, gal], PGV [m/s], PGD [m]
    within it, per component; None for a record the scenario cannot name (a file that needs
    --record-dt or --record-units)."""
    from vrbi_ros.engine.motion import AXIS
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation

    try:
        sc = load_scenario(scenario).with_overrides(record=record_name, direction="lateral")
        sim = Simulation(sc, build=False)
    except (ValueError, OSError):
        return None
    t0 = sim.start_record_time_s
    i0 = int(round(t0 / motion.dt))
    sl = slice(i0, min(motion.npts, i0 + sim.n_steps + 1))
    out = {"scenario": sc.name, "start_s": t0, "end_s": t0 + sim.t_end,
           "start_from_record_start_s": t0 - motion.record_start}
    for key, series in (("pga_mps2", motion.acc), ("pgv_mps", motion.vel), ("pgd_m", motion.disp)):
        out[key] = {c: float(np.abs(series[sl, AXIS[c]]).max()) for c in motion.components}
    out["pga_gal"] = {c: v / GAL for c, v in out["pga_mps2"].items()}
    return out


def _report(args, motion: GroundMotion, record, processing: ProcessingConfig) -> None:
    info = summary(motion, record, [args.out], processing)
    info["train_window"] = train_window(motion, args.record)
    if args.json:
        print_json(info)
        return
    description = record.metadata.get("description", str(record.source))
    print(f"{motion.record}: {description}")
    if motion.note:
        print(f"  note: {motion.note}")
    print(f"  dt {motion.dt:g} s, {motion.npts} points, {motion.duration:g} s "
          f"(record starts at {motion.record_start:g} s), scale factor {motion.scale_factor:.6g}")
    print(f"  processing: {_processing_text(processing)}")
    for c in motion.components:
        print(f"  {c}: PGA {info['pga_gal'][c]:.2f} gal, PGV {100 * info['pgv_mps'][c]:.2f} cm/s, "
              f"PGD {100 * info['pgd_m'][c]:.2f} cm")
    w = info["train_window"]
    if w:
        print(f"  the window the {w['scenario']} train sees ({w['start_from_record_start_s']:.2f} to "
              f"{w['end_s'] - motion.record_start:.2f} s of the record):")
        for c in motion.components:
            print(f"    {c}: PGA {w['pga_gal'][c]:.2f} gal, PGV {100 * w['pgv_mps'][c]:.2f} cm/s, "
                  f"PGD {100 * w['pgd_m'][c]:.2f} cm")
    print(f"  wrote {args.out}")


def _figure(motion: GroundMotion, record=None, processing: ProcessingConfig | None = None):
    """Rows a [gal], v [cm/s], d [cm]; one column per component; against record time (0 = the
    record's first sample), over the record and wherever the processed motion is not quiet
    outside it; each peak marked and in the legend; the record's start and end and the
    filter's pads marked.  The caption says the motion is processed (Ormsby corners, baseline
    order when ``processing`` is given, scale) and, given the ``record``, names its source
    and any substitute caveat."""
    from vrbi_ros.engine.motion import AXIS
    from vrbi_ros.io.figures import mark_record, new_figure, record_end_s, record_legend, record_view, wrap_title

    ncol = len(motion.components)
    width = max(9.0, 6.5 * ncol)
    fig = new_figure(figsize=(width, 8.5))
    axes = fig.subplots(3, ncol, sharex=True, squeeze=False)
    rows = (("acceleration", "PGA", motion.acc, 100.0, "gal"),
            ("velocity", "PGV", motion.vel, 100.0, "cm/s"),
            ("displacement", "PGD", motion.disp, 100.0, "cm"))
    t = motion.time - motion.record_start
    end = record.duration if record is not None else record_end_s(motion)
    view = record_view(t, end, [data[:, AXIS[c]] for c in motion.components for _, _, data, _, _ in rows])
    for j, comp in enumerate(motion.components):
        for i, (label, peak_name, data, to_unit, unit) in enumerate(rows):
            ax, y = axes[i, j], data[:, AXIS[comp]] * to_unit
            k = int(np.argmax(np.abs(y)))
            ax.plot(t, y, lw=0.7, color="C0", label=f"processed {comp} {label}")
            ax.plot(t[k], y[k], "o", color="C3", ms=5,
                    label=f"{peak_name} = {abs(y[k]):.3g} {unit} at t = {t[k]:.2f} s")
            traces = list(ax.get_lines())
            marks = mark_record(ax, end, motion.record_start, view)
            ax.set_ylabel(f"{label} [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(handles=traces, loc="upper right", fontsize=8)
        axes[0, j].set_title(f"{motion.record}: {comp}", fontsize=10)
        axes[-1, j].set_xlabel("record time [s] (0 = the record's first sample)")
    corners = ", ".join(f"{f:g}" for f in motion.corners)
    order = f", baseline order {processing.baseline_order}" if processing is not None else ""
    scale = ("unscaled" if motion.scale_factor == 1 else
             f"scaled by {motion.scale_factor:.4g} to lateral PGA {motion.pga[2] / GAL:.1f} gal")
    caption = [f"{motion.record}: processed ground motion — Ormsby band-pass corners {corners} Hz{order}; {scale}"]
    if record is not None:
        caption.append(f"source: {record.metadata.get('description', record.source)}")
        if record.metadata.get("substitute_for") and motion.note:
            caption.append(motion.note)
    fig.suptitle("\n".join(wrap_title(c, int(12 * width)) for c in caption), fontsize=9)
    record_legend(fig, marks)
    return fig
