"""Pieces shared by the ``vrbi`` subcommands: unit conversion at the edge, ranges,
record options, JSON output and atomic file writes."""

from __future__ import annotations

import argparse
import json
import math
import os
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
        if str(exc).startswith(f"{name}:"):
            raise
        raise ValueError(f"{name}: expected START:STOP:STEP or a comma-separated list of numbers, got {text!r}") from None
    if values.size == 0:
        raise ValueError(f"{name}: empty range {text!r}")
    if np.any(values < 0) or (not allow_zero and np.any(values == 0)):
        raise ValueError(f"{name}: values must be {'>= 0' if allow_zero else '> 0'}, got {text!r}")
    return values


class Progress:
    """A rich progress bar of ``total`` steps on a terminal (stderr); silent when stderr is not a
    terminal or with ``quiet``.  Call it as ``progress(i, n)``; ``close()`` at the end."""

    def __init__(self, total: int, label: str, quiet: bool):
        self.bar = None
        if quiet or not sys.stderr.isatty() or total < 1:
            return
        from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
        from rich.progress import Progress as RichProgress
        self.bar = RichProgress(TextColumn(label), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                            TimeRemainingColumn(), transient=True)
        self.task = self.bar.add_task(label, total=total)
        self.bar.start()

    def __call__(self, i: int, n: int) -> None:
        if self.bar is not None and (i % 50 == 0 or i == n):
            self.bar.update(self.task, completed=i)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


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


def add_excitation_options(parser: argparse.ArgumentParser, *, factor_range: bool = False) -> None:
    """The ground motion by zone (left roadbed, left bearing, right bearing, right roadbed)
    and the record processing, shared by ``simulate``, ``launch`` and ``map``."""
    g = parser.add_argument_group("ground motion by zone (non-uniform support motion)")
    g.add_argument("--approach", metavar="MODEL", choices=("uniform", "fixed-approaches", "wave-passage", "zones"),
                   help="uniform (every zone moves with the record; default), fixed-approaches (the bearings move, "
                        "the ground under the approach tracks stays at rest), wave-passage (a wave along the track at "
                        "--apparent-velocity), zones (--approach-factor/-delay/-record for both roadbeds)")
    g.add_argument("--apparent-velocity", type=float, metavar="M_S",
                   help="wave-passage: apparent velocity of the wave along the track [m/s] (> 0)")
    g.add_argument("--approach-factor", metavar="F:F:S" if factor_range else "F",
                   help="factor on the approaches' (roadbed) ground motion [-] (0 = at rest)"
                        + ("; a range START:STOP:STEP maps it as a third axis" if factor_range else ""))
    g.add_argument("--approach-delay", type=float, metavar="S", help="delay of the approaches' ground motion [s]")
    g.add_argument("--approach-record", metavar="NAME_OR_PATH",
                   help="a record of the approaches' own (same time step and processing as the scenario's)")
    g.add_argument("--corners", metavar="F1,F2,F3,F4",
                   help="Ormsby band-pass corners [Hz] (default: the record's, see `vrbi record list`)")
    g.add_argument("--baseline-order", type=int, metavar="N", help="baseline-correction order 0..3 (default: the record's)")


def excitation_overrides(args: argparse.Namespace) -> dict:
    """Scenario overrides (for ``ScenarioConfig.with_overrides``) from the options of
    :func:`add_excitation_options`; raises ValueError naming the option."""
    import dataclasses

    from vrbi_ros.engine.excitation import ExcitationConfig, approach_excitation

    out = {}
    model = getattr(args, "approach", None)
    velocity = getattr(args, "apparent_velocity", None)
    factor = getattr(args, "approach_factor", None)
    delay, record = getattr(args, "approach_delay", None), getattr(args, "approach_record", None)
    if isinstance(factor, str):
        if ":" in factor or "," in factor:
            raise ValueError(f"--approach-factor: a single factor here, got {factor!r}")
        try:
            factor = float(factor)
        except ValueError:
            raise ValueError(f"--approach-factor: expected a number, got {factor!r}") from None
    if factor is not None and not math.isfinite(factor):
        raise ValueError(f"--approach-factor: expected a finite number, got {factor!r}")
    if delay is not None and not math.isfinite(delay):
        raise ValueError(f"--approach-delay: expected a finite number of seconds, got {delay!r}")
    zone_options = [o for o, v in (("--approach-factor", factor), ("--approach-delay", delay),
                                   ("--approach-record", record)) if v is not None]
    if velocity is not None:
        if model not in (None, "wave-passage"):
            raise ValueError(f"--apparent-velocity is for --approach wave-passage, not {model}")
        if not (math.isfinite(velocity) and velocity > 0):
            raise ValueError(f"--apparent-velocity must be > 0 m/s, got {velocity}")
        model = "wave-passage"
    if zone_options:
        if model not in (None, "zones"):
            raise ValueError(f"{', '.join(zone_options)} set the approaches of --approach zones (the general form), "
                             f"not of --approach {model}")
        exc = approach_excitation(factor, delay, record)
    elif model == "wave-passage":
        if velocity is None:
            raise ValueError("--approach wave-passage needs --apparent-velocity M_S")
        exc = ExcitationConfig(model="wave-passage", apparent_velocity_m_s=velocity)
    elif model == "zones":
        raise ValueError("--approach zones needs --approach-factor, --approach-delay or --approach-record")
    elif model is not None:
        exc = ExcitationConfig(model=model)
    else:
        exc = None
    if exc is not None:
        out["excitation"] = dataclasses.asdict(exc)
    corners = getattr(args, "corners", None)
    if corners is not None:
        try:
            values = tuple(float(c) for c in corners.split(","))
        except ValueError:
            raise ValueError(f"--corners: expected four numbers F1,F2,F3,F4 [Hz], got {corners!r}") from None
        if len(values) != 4 or not all(math.isfinite(v) for v in values) or not (
                0 < values[0] < values[1] < values[2] < values[3]):
            raise ValueError(f"--corners: expected four increasing frequencies 0 < F1 < F2 < F3 < F4 [Hz], got {corners!r}")
        out["ormsby_corners_hz"] = values
    order = getattr(args, "baseline_order", None)
    if order is not None:
        if not 0 <= order <= 3:
            raise ValueError(f"--baseline-order must be 0..3, got {order}")
        out["baseline_order"] = order
    return out


IMAGE_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "tif", "tiff", "eps", "ps", "webp")


def _writable_folder(folder: Path, option: str, path: Path) -> None:
    """The nearest existing ancestor of ``folder`` must be a folder we may write into."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option} {path}: {probe} is a file, not a folder")
    import tempfile

    try:                                   # the real test (permissions, read-only file systems, root)
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot write into {probe} ({exc.strerror})") from None


def check_output_dir(path, option: str = "--out") -> Path:
    """An output folder, checked before any work: a folder (or creatable), writable.
    ValueError naming the option and the path otherwise."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: exists and is not a folder (give a folder for the outputs)")
    _writable_folder(path, option, path)
    return path


def check_output_file(path, option: str = "--out", *, formats: tuple[str, ...] = ()) -> Path:
    """An output file, checked before any work: not a folder, its folder writable, its suffix
    one of ``formats`` (lower case, without the dot) if given."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a folder; give a file name")
    if formats:
        suffix = path.suffix.lower().lstrip(".")
        if suffix not in formats:
            what = f"unknown format '.{suffix}'" if suffix else "no file extension"
            raise ValueError(f"{option} {path}: {what}; use one of " + ", ".join(f".{f}" for f in formats))
    _writable_folder(path.parent, option, path)
    return path


def add_record_file_options(parser: argparse.ArgumentParser) -> None:
    """What a record file of the user's own may need: the one definition of these options for
    every command that takes a record (simulate, launch, map, bridge, record)."""
    parser.add_argument("--record-dt", type=float, metavar="S", help="time step [s] of a one-column text record")
    parser.add_argument("--record-units", choices=("g", "gal", "cm/s2", "m/s2"),
                        help="units of a record file that declares none (text, miniSEED, SAC)")
    parser.add_argument("--vertical-record", metavar="PATH", help="separate file with the vertical component")


def record_file_overrides(args: argparse.Namespace) -> dict:
    """Scenario overrides of :func:`add_record_file_options`."""
    dt = getattr(args, "record_dt", None)
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"--record-dt must be > 0 s, got {dt}")
    vertical = getattr(args, "vertical_record", None)
    if vertical is not None and not Path(vertical).is_file():
        raise ValueError(f"--vertical-record {vertical}: no such file")
    return {"record_dt_s": dt, "record_units": getattr(args, "record_units", None), "vertical_record": vertical}


def add_vehicle_options(parser: argparse.ArgumentParser) -> None:
    """The car and the limits of the running-safety criteria, shared by ``simulate``, ``launch``
    and ``map``."""
    g = parser.add_argument_group("vehicle and running-safety criteria")
    g.add_argument("--vehicle", metavar="PRESET|YAML",
                   help="vehicle preset (shinkansen300: the car as built, the default; paper: Yang & Wu's Table 1 "
                        "only) or a vehicle YAML file")
    g.add_argument("--limit", action="append", default=None, metavar="NAME=VALUE",
                   help="limit of a criterion (yq, wheel_yq, wheel_yq_window_m, yq_duration, yq_duration_time_s, "
                        "unloading, lift_off; see docs/vehicle.md); repeatable")


def vehicle_overrides(args: argparse.Namespace, base=None) -> dict:
    """Scenario overrides from :func:`add_vehicle_options`; ValueError naming the option."""
    import dataclasses

    from vrbi_ros.engine.config import from_mapping
    from vrbi_ros.engine.criteria import CriteriaConfig
    from vrbi_ros.engine.vehicle import vehicle_path

    out = {}
    vehicle = getattr(args, "vehicle", None)
    if vehicle is not None:
        try:
            vehicle_path(vehicle)                  # a bad name fails here, naming the presets
        except ValueError as exc:                  # ConfigError
            raise ValueError(f"--vehicle: {exc}") from None
        out["vehicle"] = vehicle
    limits = getattr(args, "limit", None)
    if limits:
        fields = {f.name for f in dataclasses.fields(CriteriaConfig)}
        values = dict(dataclasses.asdict(base.criteria)) if base is not None else {}
        for item in limits:
            name, sep, value = item.partition("=")
            name = name.strip()
            if not sep or name not in fields:
                raise ValueError(f"--limit {item!r}: expected NAME=VALUE with NAME one of {', '.join(sorted(fields))}")
            try:
                values[name] = float(value)
            except ValueError:
                raise ValueError(f"--limit {item!r}: {value!r} is not a number") from None
        from_mapping(CriteriaConfig, values, source="--limit")          # range checks, named
        out["criteria"] = values
    return out


def criteria_lines(report: dict, tripped_first: dict | None) -> list[str]:
    """Human lines of a criteria report: each criterion's peak against its limit, where and
    when, its first exceedance; then which criterion tripped first (shared with ``vrbi monitor``)."""
    lines = []
    for name, e in report.items():
        unit = "" if e["unit"] == "-" else f" {e['unit']}"
        if e["peak"] is None:
            what = "not applicable" + (f" ({e['note']})" if e.get("note") else "") if not e["applicable"] else "no sample"
            lines.append(f"{name:<12} limit {e['limit']:g}{unit}: {what}")
            continue
        at = e.get("peak_at")
        where = f" at {_place(at)}" if at else ""
        state = "EXCEEDED" if e["exceeded"] else "within"
        first = e["first_exceedance"]
        since = f", first at {_place(first)}" if first else ""
        lines.append(f"{name:<12} peak {e['peak']:.4g}{unit} / limit {e['limit']:g}{unit} ({state}){where}{since}")
    lines.append("tripped first: " + (f"{tripped_first['criterion']} at t = {tripped_first['time_s']:.3f} s"
                                      if tripped_first else "none"))
    return lines


def _place(at: dict) -> str:
    wheel = f" {at['wheel']}" if at.get("wheel") else ""
    return f"car {at['car']}, wheelset {at['wheelset']}{wheel}, t = {at['time_s']:.3f} s"


def add_record_options(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    """--record NAME_OR_PATH plus the options a plain-text record needs."""
    parser.add_argument("--record", required=required, metavar="NAME_OR_PATH",
                        help="bundled record name (see `vrbi record list`) or a file (AT2, CWB, text)")
    add_record_file_options(parser)


def load_motion(record: str, args: argparse.Namespace, pga_gal: float | None, *, vertical: bool):
    """Read and process a record (engine), scaled to ``pga_gal`` lateral [gal]."""
    from vrbi_ros.engine.motion import ProcessingConfig, process_record
    from vrbi_ros.engine.records import load_record

    rec = load_record(record, dt=getattr(args, "record_dt", None), units=getattr(args, "record_units", None),
                      vertical=getattr(args, "vertical_record", None))
    if vertical and "vertical" not in rec.components:
        raise ValueError(f"record {record!r} has no vertical component; give one with --vertical-record PATH")
    from vrbi_ros.engine.records import processing_config

    dt = getattr(args, "dt", None)
    over = excitation_overrides(args)
    cfg = processing_config(record, ProcessingConfig().dt if dt is None else dt,
                            corners=over.get("ormsby_corners_hz"), baseline_order=over.get("baseline_order"))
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
