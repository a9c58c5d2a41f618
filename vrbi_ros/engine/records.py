"""Ground-motion records: file readers and the registry of bundled records.

:func:`load_record` takes a registry name (``elcentro``, ``northridge``, ``tcu068``,
``tap012``; see ``config/ground_motions/registry.yaml``) or a path, and returns a
:class:`Record` whose components are ground accelerations in SI [m/s^2].  Formats,
detected from the content unless ``fmt`` is given:

``at2``
    PEER AT2: a few header lines, the last of them giving the point count and the step,
    either ``NPTS=  4000, DT= .01000 SEC`` (old PEER, Peknold, NGA-West2) or the free
    form ``4000    0.01000    NPTS, DT``; then the values, any number per line, in g.
``cwb``
    Taiwan CWB free-field ASCII: ``#Key: value`` header lines (``#AmplitudeUnit``,
    ``#DataSequence: Time U(+); N(+); E(+)``, ...), then rows ``time U N E`` in gal.
    E is the lateral component and U the vertical one, unless ``horizontal="N"``.
``text``
    One column (acceleration; the caller gives ``dt``) or two (time, acceleration; the
    step is read from the uniform time column), separated by blanks, commas or
    semicolons; lines starting with ``#`` are comments.  The caller gives the units.

A malformed file raises :class:`RecordError` naming the file, the line and what was
expected; nothing half-read is ever returned.

:func:`processing_config` gives the :class:`~vrbi_ros.engine.motion.ProcessingConfig` a
record is processed with: a registry entry may state its own Ormsby corners and baseline
order (``processing:``, Yang & Wu 2002 section 5), explicit arguments override them, and
everything left unstated keeps the ProcessingConfig defaults.  :func:`resolve_processing`
adds a layer of settings (a YAML file) between the registry and the explicit arguments.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np
import yaml

from vrbi_ros.engine.config import ConfigError, from_mapping, param, parse_yaml, read_yaml
from vrbi_ros.engine.paths import config_dir

if TYPE_CHECKING:  # motion imports this module; ProcessingConfig is imported where it is used
    from vrbi_ros.engine.motion import ProcessingConfig

__all__ = ["G", "UNITS", "FORMATS", "PROCESSING_KEYS", "RecordError", "Record", "RecordProcessing",
           "RegistryEntry", "load_record", "registry", "ground_motions_dir", "detect_format",
           "processing_config", "resolve_processing"]

#: standard gravity [m/s^2]
G = 9.80665
#: accepted unit names -> factor to m/s^2
UNITS = {"g": G, "gal": 0.01, "cm/s2": 0.01, "cm/s^2": 0.01, "m/s2": 1.0, "m/s^2": 1.0}
FORMATS = ("at2", "cwb", "text", "seismic")
#: readers of binary seismic formats (miniSEED, SAC, ...) registered by an I/O adapter
#: (vrbi_ros.io.seismic registers the ObsPy reader): fmt -> reader(path, horizontal) returning
#: (dt [s], {"lateral": a, "vertical": a}, metadata) in the file's (undeclared) units
EXTERNAL_READERS: dict = {}
#: file suffixes read as binary seismic formats
SEISMIC_SUFFIXES = (".mseed", ".miniseed", ".msd", ".sac", ".seed", ".gse2", ".segy", ".sgy", ".su", ".y")
#: relative tolerance on the regularity of a time column and on agreeing time steps [-]
DT_RTOL = 1e-2
#: the ProcessingConfig keys a registry entry may set under ``processing:``
PROCESSING_KEYS = ("f1", "f2", "f3", "f4", "baseline_order")
_CORNERS = ("f1", "f2", "f3", "f4")


class RecordError(ValueError):
    """A record cannot be read; the message names the file, the line and what was expected."""


@dataclasses.dataclass(frozen=True)
class Record:
    """An acceleration record, in SI.

    Attributes
    ----------
    name : str
        Registry name, or the file's stem.
    source : Path or None
        The file read (the lateral component's file).
    dt : float
        Time step [s].
    components : mapping of str to ndarray, shape (n,)
        Ground acceleration [m/s^2] by direction: ``"lateral"`` (always) and
        ``"vertical"`` (where present); read-only arrays of equal length.
    units : str
        Units of the values in the file (``g``, ``gal``, ``m/s2``).
    metadata : mapping of str to str
        Station, event, header lines, ... as found in the file.
    note : str
        Caveat shown to users, e.g. that a bundled record stands in for another.
    """

    name: str
    source: Path | None
    dt: float
    components: Mapping[str, np.ndarray]
    units: str
    metadata: Mapping[str, str] = dataclasses.field(default_factory=dict)
    note: str = ""

    def __post_init__(self):
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise RecordError(f"{self.source}: time step {self.dt!r} s: expected a positive number")
        if "lateral" not in self.components:
            raise RecordError(f"{self.source}: a record needs a 'lateral' component")
        arrays = {}
        for key, value in self.components.items():
            a = np.array(value, dtype=float)
            if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
                raise RecordError(f"{self.source}: component {key!r}: expected a non-empty finite 1-D series")
            a.setflags(write=False)
            arrays[key] = a
        if len({a.size for a in arrays.values()}) != 1:
            raise RecordError(f"{self.source}: components have different lengths")
        object.__setattr__(self, "components", types.MappingProxyType(arrays))
        object.__setattr__(self, "metadata", types.MappingProxyType(dict(self.metadata)))

    @property
    def npts(self) -> int:
        """Number of samples."""
        return self.components["lateral"].size

    @property
    def duration(self) -> float:
        """Length npts * dt [s]."""
        return self.npts * self.dt

    def pga(self, component: str = "lateral") -> float:
        """Peak absolute acceleration of one component [m/s^2]."""
        return float(np.max(np.abs(self.components[component])))


@dataclasses.dataclass(frozen=True)
class RecordProcessing:
    """A bundled record's own processing settings (its registry ``processing:`` mapping).

    ``None`` means "not stated": the :class:`~vrbi_ros.engine.motion.ProcessingConfig`
    default applies (f1..f4 = 0.05, 0.1, 25, 30 Hz, baseline order 1).  The bounds are those
    of ProcessingConfig; the order f1 < f2 < f3 < f4 and f4 below the Nyquist frequency of
    the default solver step are checked when the registry is read.
    """

    f1: float | None = param(None, unit="Hz", gt=0.0, doc="Ormsby corner: gain 0 below")
    f2: float | None = param(None, unit="Hz", gt=0.0, doc="Ormsby corner: gain rises linearly from f1 to 1 at f2")
    f3: float | None = param(None, unit="Hz", gt=0.0, doc="Ormsby corner: gain 1 up to f3")
    f4: float | None = param(None, unit="Hz", gt=0.0, doc="Ormsby corner: gain falls linearly to 0 at f4")
    baseline_order: int | None = param(None, ge=0, le=3,
                                       doc="order of the least-squares polynomial removed from the acceleration")

    def given(self) -> dict[str, float | int]:
        """The settings the registry states, by key (the others are None)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclasses.dataclass(frozen=True)
class RegistryEntry:
    """One bundled record, as listed in ``config/ground_motions/registry.yaml``."""

    file: str = param(doc="record file, relative to config/ground_motions/")
    description: str = param(doc="event, station and component, one line")
    format: str = param("auto", choices=("auto",) + FORMATS, doc="file format")
    horizontal: str = param("E", choices=("E", "N"), doc="CWB column used as the lateral component")
    vertical_file: str = param("", doc="separate vertical record, relative to config/ground_motions/ ('' = none)")
    substitute_for: str = param("", doc="the record of the paper this one stands in for ('' = none)")
    note: str = param("", doc="caveat shown with the record")
    processing: RecordProcessing = param(RecordProcessing(), doc="Ormsby corners [Hz] and baseline order "
                                         "of this record (unstated keys: the ProcessingConfig defaults)")


def ground_motions_dir() -> Path:
    """The directory of the bundled records, ``config/ground_motions``."""
    return config_dir() / "ground_motions"


def registry() -> dict[str, RegistryEntry]:
    """The bundled records by name, read from ``config/ground_motions/registry.yaml``."""
    return dict(_registry_at(ground_motions_dir() / "registry.yaml"))


def load_record(name_or_path: str | Path, *, fmt: str | None = None, dt: float | None = None,
                units: str | None = None, vertical: str | Path | None = None,
                horizontal: str | None = None) -> Record:
    """Read a record by registry name or from a file.

    Parameters
    ----------
    name_or_path : str or Path
        A file (read if it exists) or a registry name.
    fmt : {"at2", "cwb", "text"}, optional
        File format; detected from the content by default (:func:`detect_format`).
    dt : float, optional
        Time step [s]; required for one-column text, checked against the file otherwise.
    units : {"g", "gal", "m/s2"}, optional
        Units of plain-text values (required for text; AT2 and CWB files declare theirs).
    vertical : str or Path, optional
        A separate file with the vertical component (same options; a CWB file gives its
        U column).  It replaces any vertical component of the main file.  Its step must
        equal the main record's; the shorter series is padded with zeros at its end.
    horizontal : {"E", "N"}, optional
        CWB column used as the lateral component (default E, or the registry's choice).

    Raises
    ------
    RecordError
        Unknown name, unreadable or malformed file.
    """
    path, name, note, extra = Path(name_or_path), Path(name_or_path).stem, "", {}
    if not path.is_file():
        key = _bundled_name(name_or_path)
        entry = registry()[key]
        path, name, note = ground_motions_dir() / entry.file, key, entry.note
        fmt = fmt or (None if entry.format == "auto" else entry.format)
        horizontal = horizontal or entry.horizontal
        if vertical is None and entry.vertical_file:
            vertical = ground_motions_dir() / entry.vertical_file
        extra = {"description": entry.description, "substitute_for": entry.substitute_for}
    step, channels, file_units, meta = _read(path, fmt, dt, units, horizontal or "E")
    if vertical is not None:
        vpath = Path(vertical)
        vstep, vchannels, _, _ = _read(vpath, None, dt, units, horizontal or "E")
        if abs(vstep - step) > 1e-6 * step:
            raise RecordError(f"{vpath}: time step {vstep:g} s differs from the lateral record's "
                              f"{step:g} s ({path})")
        channels = {"lateral": channels["lateral"], "vertical": vchannels.get("vertical", vchannels["lateral"])}
        n = max(c.size for c in channels.values())
        channels = {k: np.pad(c, (0, n - c.size)) for k, c in channels.items()}
        meta["vertical_source"] = str(vpath)
    meta.update({k: v for k, v in extra.items() if v})
    note = meta.pop("_note", note)
    return Record(name=name, source=path, dt=step, components=channels, units=file_units,
                  metadata=meta, note=note)


def processing_config(record: str, dt: float = 0.005, *, corners=None,
                      baseline_order=None) -> ProcessingConfig:
    """The :class:`~vrbi_ros.engine.motion.ProcessingConfig` for a record.

    Precedence, per key: ``corners`` and ``baseline_order`` > the record's registry entry
    (``processing:`` in ``config/ground_motions/registry.yaml``) > the ProcessingConfig
    defaults (f1..f4 = 0.05, 0.1, 25, 30 Hz, baseline order 1, pad 60 s).

    Parameters
    ----------
    record : str
        A bundled record name (case-insensitive; its registry settings apply) or an existing
        file (the defaults apply); an existing file wins, as in :func:`load_record`.
    dt : float
        Solver time step the record is resampled to [s].
    corners : sequence of 4 floats, optional
        Ormsby corners (f1, f2, f3, f4) [Hz], 0 < f1 < f2 < f3 < f4 <= 0.5 / dt.
    baseline_order : int, optional
        Order of the least-squares polynomial removed from the acceleration (0..3).

    Raises
    ------
    RecordError
        Unknown record name.
    ValueError
        A bad argument, or a combination of settings that is not a valid ProcessingConfig
        (corners out of order, f4 above the Nyquist frequency); the message names the
        argument or the registry file and key each offending value came from.
    """
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a positive time step [s], got {dt!r}")
    return _resolve(record, [({"dt": float(dt)}, lambda key: "dt")], corners, baseline_order,
                    {"corners": "corners", "baseline_order": "baseline_order"})


def resolve_processing(record: str | Path, settings: str | Path | Mapping | None = None, *, corners=None,
                       baseline_order=None, names: Mapping[str, str] | None = None) -> ProcessingConfig:
    """Like :func:`processing_config`, with a layer of ProcessingConfig settings between the
    registry and the explicit arguments.

    Precedence, per key: ``corners`` / ``baseline_order`` > ``settings`` > the record's
    registry entry > the ProcessingConfig defaults.

    Parameters
    ----------
    record : str or Path
        A bundled record name or an existing file.
    settings : path or mapping, optional
        A YAML file (or a mapping) of ProcessingConfig keys (``dt``, ``baseline_order``,
        ``f1``..``f4``, ``pad``); the keys it states override the registry's.
    corners, baseline_order
        As in :func:`processing_config`.
    names : mapping, optional
        How errors name ``corners`` and ``baseline_order`` (e.g. ``{"corners": "--corners"}``).

    Raises
    ------
    RecordError, ConfigError, ValueError
        As in :func:`processing_config`; an unknown or bad key of ``settings`` names the file
        and the key.
    """
    names = {"corners": "corners", "baseline_order": "baseline_order", **(names or {})}
    layers = []
    if settings is not None:
        source = "<settings>" if isinstance(settings, Mapping) else str(settings)
        data = settings if isinstance(settings, Mapping) else _read_settings(Path(settings))
        given = from_mapping(_settings_class(), data, source=source)
        for key, value in data.items():  # an explicit null is an error, not "unstated"
            if value is None:
                raise ConfigError(f"{source}: key '{key}': expected a number, got None")
        layers.append(({k: v for k, v in dataclasses.asdict(given).items() if v is not None},
                       lambda key, source=source: f"{source}: key '{key}'"))
    return _resolve(record, layers, corners, baseline_order, names)


def detect_format(path: str | Path, lines: list[str] | None = None) -> str:
    """``"at2"`` if the first lines mention NPTS or start with PEER, ``"cwb"`` if the file
    starts with ``#`` lines holding CWB keys, else ``"text"``."""
    lines = _read_lines(Path(path)) if lines is None else lines
    head = [ln.strip() for ln in lines[:12]]
    if any("NPTS" in ln.upper() for ln in head) or (head and head[0].upper().startswith("PEER")):
        return "at2"
    comments = [ln for ln in head if ln.startswith("#")]
    if any(re.match(r"#\s*(StationCode|DataSequence|AmplitudeUnit|SampleRate)", ln, re.I) for ln in comments):
        return "cwb"
    return "text"


# --- readers: each returns (dt [s], {"lateral": a, "vertical": a}, units, metadata), a in m/s^2

def _is_binary(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise RecordError(f"{path}: cannot read: {exc.strerror}") from None
    return b"\0" in head


def _read(path: Path, fmt: str | None, dt: float | None, units: str | None, horizontal: str):
    if fmt == "seismic" or (fmt is None and (path.suffix.lower() in SEISMIC_SUFFIXES or _is_binary(path))):
        fmt, lines = "seismic", []
    else:
        lines = _read_lines(path)
    fmt = fmt or detect_format(path, lines)
    if fmt not in FORMATS:
        raise RecordError(f"{path}: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise RecordError(f"{path}: time step dt={dt!r} s given: expected a positive number")
    if horizontal not in ("E", "N"):
        raise RecordError(f"{path}: horizontal component {horizontal!r}: expected 'E' or 'N'")
    if fmt == "at2":
        step, values, file_units, meta = _read_at2(path, lines)
        channels = {"lateral": values}
    elif fmt == "cwb":
        step, columns, file_units, meta = _read_cwb(path, lines)
        channels = {"lateral": columns[horizontal], "vertical": columns["U"]}
    elif fmt == "seismic":
        reader = EXTERNAL_READERS.get("seismic")
        if reader is None:
            raise RecordError(f"{path}: a binary seismic file (miniSEED, SAC, ...) needs the ObsPy reader "
                              f"(import vrbi_ros.io.seismic)")
        step, channels, meta = reader(path, horizontal)
        file_units = None
    else:
        step, values, meta = _read_text(path, lines, dt)
        channels, file_units = {"lateral": values}, None
    if dt is not None and abs(dt - step) > DT_RTOL * step:
        raise RecordError(f"{path}: time step dt={dt:g} s given, but the file has {step:g} s")
    if file_units is None and units is None and fmt == "seismic":
        # miniSEED, SAC, ... declare no units; a run scales the record to its PGA, which needs none
        units = "m/s2"
        meta["_note"] = ("the file declares no units: its samples are taken as m/s^2; only a record scaled "
                         "to a PGA (--pga) is meaningful, or give --record-units")
    if file_units is None:  # plain text: the caller's units
        if units is None:
            what = "a seismic file's samples carry" if fmt == "seismic" else "plain text gives"
            raise RecordError(f"{path}: {what} no units: give them (--record-units, or record_units in a scenario), one of {', '.join(UNITS)}")
        where, chosen = f"{path}", units.strip().lower()
    else:  # AT2 and CWB files declare their own units
        where, chosen = f"{path}:{file_units[1]}", file_units[0].strip().lower()
    if chosen not in UNITS:
        raise RecordError(f"{where}: unknown units {chosen!r}; expected one of {', '.join(UNITS)}")
    return step, {k: v * UNITS[chosen] for k, v in channels.items()}, chosen, meta


_NPTS_DT = (re.compile(r"NPTS\s*=\s*(?P<npts>\S+?)\s*,\s*DT\s*=\s*(?P<dt>[^\s,]+)", re.I),
            re.compile(r"^\s*(?P<npts>\S+)\s+(?P<dt>\S+)\s+NPTS\s*,\s*DT", re.I))
_AT2_UNITS = re.compile(r"units\s+(?:of|are|in)\s*[:(]?\s*([a-z][a-z0-9/^]*)", re.I)


def _read_at2(path: Path, lines: list[str]):
    """PEER AT2 (old PEER, Peknold, NGA-West2 headers), values in g."""
    header_end = next((i for i, ln in enumerate(lines[:12]) if "NPTS" in ln.upper()), None)
    if header_end is None:
        raise RecordError(f"{path}:{min(len(lines), 4) or 1}: expected a PEER AT2 header line "
                          f"'NPTS= <n>, DT= <s> SEC' or '<n> <s> NPTS, DT'")
    line_no, text = header_end + 1, lines[header_end]
    match = next((m for m in (p.search(text) for p in _NPTS_DT) if m), None)
    if match is None:
        raise RecordError(f"{path}:{line_no}: expected 'NPTS= <n>, DT= <s> SEC' or '<n> <s> NPTS, DT', got {text.strip()!r}")
    try:
        npts = int(match["npts"])
    except ValueError:
        raise RecordError(f"{path}:{line_no}: expected an integer NPTS, got {match['npts']!r}") from None
    step = _number(path, line_no, match["dt"], "the time step DT [s]")
    if npts <= 0 or step <= 0:
        raise RecordError(f"{path}:{line_no}: expected NPTS > 0 and DT > 0 s, got NPTS={npts}, DT={step:g}")
    header = lines[:header_end + 1]
    units = ("g", line_no)
    for i, ln in enumerate(header):
        if m := _AT2_UNITS.search(ln):
            units = (m[1].lower(), i + 1)
    values = _at2_values_fast(lines[header_end + 1:], npts)
    if values is None:                                   # line by line, naming the line that is wrong
        values, last = [], line_no
        for i in range(header_end + 1, len(lines)):
            tokens = lines[i].split()
            if not tokens:
                continue
            if len(values) + len(tokens) > npts:
                raise RecordError(f"{path}:{i + 1}: expected {npts} values (NPTS on line {line_no}), "
                                  f"this line brings the count to {len(values) + len(tokens)}")
            values += [_number(path, i + 1, t, "an acceleration value [g]") for t in tokens]
            last = i + 1
        if len(values) < npts:
            raise RecordError(f"{path}:{last}: expected {npts} values (NPTS on line {line_no}), "
                              f"the file ends after {len(values)} (truncated?)")
    meta = {"header": "\n".join(ln.strip() for ln in header), "title": header[0].strip()}
    parts = [p.strip() for p in header[1].split(",")] if len(header) > 1 else []
    if header[0].strip().upper().startswith("PEER") and len(parts) >= 3:
        meta.update(event=", ".join(parts[:-2]), station=parts[-2], component=parts[-1])
    return step, np.array(values), units, meta


def _at2_values_fast(lines: list[str], npts: int) -> np.ndarray | None:
    """The ``npts`` values of an AT2 file's data lines in one pass (each token read by
    ``float``, as the line-by-line reading does), or None if they are not exactly ``npts``
    plain finite numbers (the line-by-line reading then names what is wrong)."""
    tokens = " ".join(lines).split()
    if len(tokens) != npts:
        return None
    try:
        values = np.array(list(map(float, tokens)), dtype=float)
    except ValueError:
        return None
    return values if np.isfinite(values).all() else None


def _read_cwb(path: Path, lines: list[str]):
    """Taiwan CWB free-field ASCII: '#Key: value' header, columns Time U N E in gal."""
    meta, keys, n_header = {}, {}, 0  # keys: lower-case key prefix -> (value, line number)
    for i, ln in enumerate(lines):
        if not ln.strip().startswith("#"):
            break
        n_header = i + 1
        key, _, value = ln.strip().lstrip("#").partition(":")
        meta[key.strip()] = value.strip()
        keys[key.strip().lower()] = (value.strip(), i + 1)

    def header(prefix):
        return next((v for k, v in keys.items() if k.startswith(prefix)), (None, None))

    names = ["Time", "U", "N", "E"]
    sequence, line_no = header("datasequence")
    if sequence is not None:
        names = re.findall(r"[A-Za-z]+", sequence)
        if names[:1] != ["Time"] or not {"U", "N", "E"} <= set(names):
            raise RecordError(f"{path}:{line_no}: expected columns 'Time U N E', got {' '.join(names)!r}")
    rows, row_lines = _table(path, lines, n_header, len(names), f"{len(names)} columns ({' '.join(names)})")
    step = _uniform_step(path, rows[:, 0], row_lines)
    rate, line_no = header("samplerate")
    if rate is not None:
        rate = _number(path, line_no, (rate.split() or [rate])[0], "a sample rate [Hz]")
        if rate <= 0 or abs(1.0 / rate - step) > DT_RTOL * step:
            raise RecordError(f"{path}:{line_no}: expected a sample rate of {1 / step:g} Hz "
                              f"(time column step {step:g} s), got {rate:g} Hz")
    unit, line_no = header("amplitudeunit")
    units = ("gal", 1) if unit is None else (re.split(r"[\s.,;]+", unit)[0], line_no)
    if "StationCode" in meta:
        meta["station"] = meta["StationCode"]
    return step, {name: rows[:, j] for j, name in enumerate(names)}, units, meta


def _read_text(path: Path, lines: list[str], dt: float | None):
    """One column (acceleration, dt given) or two (time, acceleration)."""
    comments = [ln.strip() for ln in lines if ln.strip().startswith("#")]
    first = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.strip().startswith("#")), None)
    if first is None:
        raise RecordError(f"{path}:{max(len(lines), 1)}: expected acceleration values, found "
                          f"{'only comments' if lines else 'an empty file'}")
    ncols = len(_split(lines[first]))
    if ncols not in (1, 2):
        raise RecordError(f"{path}:{first + 1}: expected one column (acceleration) or two "
                          f"(time, acceleration), got {ncols}")
    what = "one value (acceleration)" if ncols == 1 else "two values (time [s], acceleration)"
    rows, row_lines = _table(path, lines, 0, ncols, what)
    if ncols == 2:
        step = _uniform_step(path, rows[:, 0], row_lines)
    elif dt is None:
        raise RecordError(f"{path}:{first + 1}: one column of accelerations and no time step: give the time step (--record-dt S, or record_dt_s in a scenario)")
    else:
        step = float(dt)
    return step, rows[:, -1], {"comments": "\n".join(comments)} if comments else {}


# --- helpers

def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_bytes().decode("latin-1").splitlines()  # CRLF and LF alike
    except OSError as exc:
        raise RecordError(f"{path}: cannot read: {exc.strerror}") from None


def _split(line: str) -> list[str]:
    return [t for t in re.split(r"[\s,;]+", line.strip()) if t]


def _number(path: Path, line_no: int, token: str, expected: str) -> float:
    try:
        value = float(token)
    except ValueError:
        try:
            value = float(token.upper().replace("D", "E"))  # Fortran double exponent 1.0D-03
        except ValueError:
            raise RecordError(f"{path}:{line_no}: expected {expected}, got {token!r}") from None
    if not math.isfinite(value):
        raise RecordError(f"{path}:{line_no}: expected {expected} (a finite number), got {token!r}")
    return value


def _table_fast(lines: list[str], start: int, ncols: int):
    """:func:`_table` for a well-formed table (every row ``ncols`` plain finite numbers), in a
    few vectorised passes; None if any row is not, and :func:`_table` then reads it line by
    line (and names the line that is wrong).  The same numbers: the tokens are those of
    :func:`_split` (whitespace, commas and semicolons; ``str.split`` and the regular
    expression's ``\\s`` are the same Unicode whitespace) and each is read by ``float``."""
    index = [i for i in range(start, len(lines)) if (s := lines[i].lstrip()) and not s.startswith("#")]
    if not index:
        return None
    text = "\n".join([lines[i] for i in index]).replace(",", " ").replace(";", " ")
    counts = [len(ln.split()) for ln in text.split("\n")]
    if len(counts) != len(index) or min(counts) != ncols or max(counts) != ncols:
        return None
    try:
        values = np.array(list(map(float, text.split())), dtype=float)
    except ValueError:                                   # e.g. a Fortran exponent 1.0D-03
        return None
    if values.size != ncols * len(index) or not np.isfinite(values).all():
        return None
    return values.reshape(len(index), ncols), [i + 1 for i in index]


def _table(path: Path, lines: list[str], start: int, ncols: int, what: str):
    """Rows of ``ncols`` numbers from line index ``start`` on (blank and '#' lines skipped)."""
    fast = _table_fast(lines, start, ncols)
    if fast is not None:
        return fast
    rows, row_lines = [], []
    for i in range(start, len(lines)):
        stripped = lines[i].strip()
        if not stripped or stripped.startswith("#"):
            continue
        tokens = _split(stripped)
        if len(tokens) != ncols:
            raise RecordError(f"{path}:{i + 1}: expected {what}, got {len(tokens)} value(s)")
        rows.append([_number(path, i + 1, t, what) for t in tokens])
        row_lines.append(i + 1)
    if not rows:
        raise RecordError(f"{path}:{max(len(lines), 1)}: expected rows of {what}, found none")
    return np.array(rows), row_lines


def _uniform_step(path: Path, t: np.ndarray, row_lines: list[int]) -> float:
    """The step of a uniform, increasing time column [s], rounded to 10 significant digits."""
    if t.size < 2:
        raise RecordError(f"{path}:{row_lines[0]}: expected at least two samples to read the time step")
    diffs = np.diff(t)
    step = float(np.median(diffs[diffs > 0])) if np.any(diffs > 0) else 0.0
    bad = np.flatnonzero((diffs <= 0) | (np.abs(diffs - step) > DT_RTOL * step))
    if len(bad):
        k = bad[0] + 1
        raise RecordError(f"{path}:{row_lines[k]}: expected a uniform increasing time column "
                          f"(step {step:g} s), got t={t[k]:g} s after t={t[k - 1]:g} s")
    return float(f"{(t[-1] - t[0]) / (t.size - 1):.10g}")


@functools.lru_cache(maxsize=4)
def _registry_at(path: Path) -> types.MappingProxyType:
    try:
        data = parse_yaml(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the record registry: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("records"), dict) or set(data) != {"records"}:
        raise ConfigError(f"{path}: expected a single top-level mapping 'records: {{name: entry}}'")
    entries = {}
    for name, entry in data["records"].items():
        entries[str(name).lower()] = parsed = from_mapping(RegistryEntry, entry, source=str(path),
                                                           prefix=f"records.{name}.")
        # the order of the corners and f4 against the Nyquist frequency of the default solver step
        _merge_processing([_registry_layer(path, name, parsed)])
    return types.MappingProxyType(entries)


# --- processing settings: defaults < registry < settings file < explicit arguments

def _bundled_name(name: str | Path) -> str:
    """The registry key of a bundled record name; RecordError listing the known ones if none."""
    entries = registry()
    key = str(name).lower()
    if key not in entries:
        raise RecordError(f"unknown record {str(name)!r}: no such file and not a bundled record "
                          f"(known records: {', '.join(sorted(entries))})")
    return key


def _registry_layer(path: Path, name: str, entry: RegistryEntry):
    return entry.processing.given(), lambda key: f"{path}: key 'records.{name}.processing.{key}'"


def _resolve(record, layers: list, corners, baseline_order, names: Mapping[str, str]) -> ProcessingConfig:
    """The registry layer of ``record`` (if bundled), then ``layers``, then the arguments."""
    if not Path(record).is_file():
        key = _bundled_name(record)
        layers = [_registry_layer(ground_motions_dir() / "registry.yaml", key, registry()[key])] + layers
    if corners is not None:
        layers.append((dict(zip(_CORNERS, _check_corners(corners, names["corners"]))),
                       lambda key: f"{names['corners']} ({key})"))
    if baseline_order is not None:
        layers.append(({"baseline_order": _check_order(baseline_order, names["baseline_order"])},
                       lambda key: names["baseline_order"]))
    return _merge_processing(layers)


def _merge_processing(layers: list) -> ProcessingConfig:
    """ProcessingConfig from its defaults overlaid, key by key, by ``layers``: pairs
    ``(values, where)``, lowest precedence first, each value already checked on its own;
    ``where(key)`` says where a value came from.  The cross-key rules (f1 < f2 < f3 < f4,
    f4 <= 0.5 / dt) are checked on the result; an error starts with where the offending
    value came from (the higher-precedence one of a pair) and names the other's origin."""
    processing_class = _processing_class()
    values = dataclasses.asdict(processing_class())
    origin = {key: "ProcessingConfig default" for key in values}
    rank = {key: -1 for key in values}
    for i, (mapping, where) in enumerate(layers):
        for key, value in mapping.items():
            values[key], origin[key], rank[key] = value, where(key), i
    for low, high in zip(_CORNERS, _CORNERS[1:]):
        if not values[low] < values[high]:
            bad, other, side = (low, high, "below") if rank[low] > rank[high] else (high, low, "above")
            raise ConfigError(f"{origin[bad]}: Ormsby corner {bad} = {values[bad]:g} Hz is not {side} "
                              f"{other} = {values[other]:g} Hz ({origin[other]}); the corners must satisfy "
                              "f1 < f2 < f3 < f4")
    nyquist = 0.5 / values["dt"]
    if values["f4"] > nyquist:
        if rank["dt"] > rank["f4"]:
            raise ConfigError(f"{origin['dt']}: dt = {values['dt']:g} s puts the Nyquist frequency at "
                              f"{nyquist:g} Hz, below the Ormsby corner f4 = {values['f4']:g} Hz ({origin['f4']})")
        raise ConfigError(f"{origin['f4']}: Ormsby corner f4 = {values['f4']:g} Hz exceeds the Nyquist "
                          f"frequency {nyquist:g} Hz of the solver step dt = {values['dt']:g} s ({origin['dt']})")
    return processing_class(**values)


def _check_corners(corners, name: str) -> tuple[float, float, float, float]:
    expected = f"{name}: expected 4 numbers f1 < f2 < f3 < f4 [Hz], f1 > 0"
    if isinstance(corners, (str, bytes)) or not isinstance(corners, (Sequence, np.ndarray)):
        raise ValueError(f"{expected}, got {corners!r}")
    if len(corners) != 4:
        raise ValueError(f"{expected}, got {len(corners)} value(s): {list(corners)!r}")
    if any(isinstance(c, bool) or not isinstance(c, numbers.Real) for c in corners):
        raise ValueError(f"{expected}, got {list(corners)!r}")
    values = tuple(float(c) for c in corners)
    if not all(math.isfinite(c) for c in values) or values[0] <= 0 or not all(
            a < b for a, b in zip(values, values[1:])):
        raise ValueError(f"{expected}, got {list(values)!r}")
    return values


def _check_order(order, name: str) -> int:
    field = {f.name: f for f in dataclasses.fields(_processing_class())}["baseline_order"]
    low, high = field.metadata["ge"], field.metadata["le"]
    if isinstance(order, bool) or not isinstance(order, numbers.Integral) or not low <= order <= high:
        raise ValueError(f"{name}: expected an integer baseline order {low}..{high}, got {order!r}")
    return int(order)


def _read_settings(path: Path):
    """The YAML mapping of a settings file (``None`` -> empty), as config.load reads it."""
    return read_yaml(path)


def _processing_class():
    from vrbi_ros.engine.motion import ProcessingConfig  # motion imports this module
    return ProcessingConfig


@functools.cache
def _settings_class() -> type:
    """ProcessingConfig with every field optional (None = not stated), same units and bounds:
    reads a partial settings file key by key, leaving the cross-key rules to the merge."""
    processing_class = _processing_class()
    hints = typing.get_type_hints(processing_class)
    return dataclasses.make_dataclass(
        "ProcessingSettings",
        [(f.name, hints[f.name] | None, dataclasses.field(default=None, metadata=f.metadata))
         for f in dataclasses.fields(processing_class)],
        frozen=True)
