"""Pieces shared by the ``vrbi`` subcommands: unit conversion at the edge, ranges,
record options, JSON output and atomic file writes."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from vrbi_ros.engine.paths import atomic_path  # noqa: F401  (re-exported for the subcommands)

GAL = 0.01          # 1 gal = 1 cm/s^2 = 0.01 m/s^2
KMH = 1.0 / 3.6     # 1 km/h = 1/3.6 m/s


def gal_to_mps2(value_gal: float) -> float:
    return float(value_gal) * GAL


def parse_range(text: str, name: str, *, allow_zero: bool = True) -> np.ndarray:
    """``START:STOP:STEP`` (inclusive of STOP when it falls on the grid) or a comma list.

    Raises ValueError naming ``name`` for an empty, reversed or non-numeric range.
    """
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not all(math.isfinite(p) for p in parts):
                raise ValueError
            if step <= 0:
                raise ValueError(f"{name}: step must be positive in {text!r}")
            if stop < start:
                raise ValueError(f"{name}: range {text!r} is reversed (stop < start)")
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            values = start + step * np.arange(count)
        else:
            values = np.array([float(p) for p in text.split(",") if p.strip()])
            if not np.all(np.isfinite(values)):
                raise ValueError
    except ValueError as exc:
        if str(exc):
            raise
        raise ValueError(f"{name}: expected START:STOP:STEP or a comma-separated list of numbers, got {text!r}") from None
    if values.size == 0:
        raise ValueError(f"{name}: empty range {text!r}")
    if np.any(values < 0) or (not allow_zero and np.any(values == 0)):
        raise ValueError(f"{name}: values must be {'>= 0' if allow_zero else '> 0'}, got {text!r}")
    return values


def add_scenario_overrides(parser: argparse.ArgumentParser, *, record_help: str) -> None:
    """The scenario overrides shared by ``simulate`` and ``launch``."""
    parser.add_argument("--record", metavar="NAME_OR_PATH", help=record_help)
    parser.add_argument("--pga", type=float, metavar="GAL", help="lateral PGA [gal]")
    d = parser.add_mutually_exclusive_group()
    d.add_argument("--vertical", action="store_true", help="lateral + vertical ground motion (bi-directional)")
    d.add_argument("--lateral-only", action="store_true", help="lateral ground motion only")
    parser.add_argument("--speed", type=float, metavar="KMH", help="train speed [km/h]")
    parser.add_argument("--cars", type=int, metavar="N", help="number of cars")
    parser.add_argument("--duration", type=float, metavar="S", help="run length [s] (default: automatic)")


def add_record_options(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    """--record NAME_OR_PATH plus the options a plain-text record needs."""
    parser.add_argument("--record", required=required, metavar="NAME_OR_PATH",
                        help="bundled record name (see `vrbi record list`) or a file (AT2, CWB, text)")
    parser.add_argument("--record-dt", type=float, metavar="S", help="time step [s] of a one-column text record")
    parser.add_argument("--record-units", choices=("g", "gal", "m/s2"), help="units of a text record")
    parser.add_argument("--vertical-record", metavar="PATH", help="separate file with the vertical component")


def load_motion(record: str, args: argparse.Namespace, pga_gal: float | None, *, vertical: bool):
    """Read and process a record (engine), scaled to ``pga_gal`` lateral [gal]."""
    from vrbi_ros.engine.motion import ProcessingConfig, process_record
    from vrbi_ros.engine.records import load_record

    rec = load_record(record, dt=getattr(args, "record_dt", None), units=getattr(args, "record_units", None),
                      vertical=getattr(args, "vertical_record", None))
    if vertical and "vertical" not in rec.components:
        raise ValueError(f"record {record!r} has no vertical component; give one with --vertical-record PATH")
    dt = getattr(args, "dt", None)
    cfg = ProcessingConfig() if dt is None else ProcessingConfig(dt=dt)
    motion = process_record(rec, None if pga_gal is None else gal_to_mps2(pga_gal), cfg)
    return motion if vertical else motion.lateral_only()


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, default=_jsonable)
    sys.stdout.write("\n")


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
