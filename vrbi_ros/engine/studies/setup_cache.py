"""Disk cache of a run's structural set-up: the assembled track-bridge system, its track line,
and the structure inverse (the factorisations of K_bar and the band of element-pair blocks of
K_bar^-1 among the contact DOFs, with the windows of the Woodbury correction).

That set-up depends on the structure alone: the track-bridge configuration, the modelled
track-A extents (the mesh), the time step and Newmark's parameters (K_bar = K + a0 M + a1 C)
and the code that computes it.  It does not depend on the vehicle, the number of cars, the
speed, the record, its PGA or the excitation model (the system carries the seismic matrices of
every zone; the inverse covers the whole line), so every run on the same mesh and step shares
one entry: ``vrbi simulate`` of any train and record, every worker of a safety map, the node
graph's solver.

Key (hex SHA-256 of a JSON document, :func:`setup_key`): :data:`CACHE_FORMAT`; a digest of the
source of every module of :mod:`vrbi_ros.engine` (any change of the engine's code misses);
the versions of Python, numpy, scipy and numba and the machine type (their round-off is part
of the numbers); every field of the :class:`~vrbi_ros.engine.track_bridge.config.TrackBridgeConfig`
as loaded (not the YAML text: comments do not matter); the track-A extents before / after the
bridge [m] as given to the system (``repr``, exact); the track of the line (A); the time step
``repr(dt)`` and Newmark's beta and gamma.

Files, under :func:`cache_dir` / ``setup``: ``<key>.npz`` (a JSON manifest and every array
but the inverse blocks), ``<key>.blocks.npy`` (the blocks, about 11 MB for the default moving
train's mesh, memory-mapped when read: the pages are shared between processes) and
``<key>.windows.npz`` (the windows of the Woodbury correction,
:class:`~vrbi_ros.engine.coupling.stepper.Window`, that runs on the mesh made: a train makes
them as it moves; :meth:`SetupCache.update`, called after a run, adds those the run made, so
that the next run loads them too).  Each is written atomically
(:func:`~vrbi_ros.engine.paths.atomic_path`), the blocks before the ``.npz``; the manifest
holds the blocks file's size and CRC-32, and every member of an ``.npz`` carries its own
CRC-32 (checked by ``zipfile`` on reading).  A missing, truncated or corrupt entry, or one of
another key, is a miss: the set-up is computed and the entry written again (a warning the
first time per process); a damaged windows file only costs its windows.  Never a wrong
number: a cached set-up holds the very arrays the computation gave, so a run that loads it
gives bit-identical results.  Only what the set-up computed is written, never a system held
in memory that a caller may have changed (``Simulation._structure``).

Bounded: after each write, the oldest entries (by last use: a hit touches its files) are
removed until the ``setup`` directory holds at most ``VRBI_CACHE_MAX_MB`` megabytes (default
1024, two dozen entries of the default moving train's mesh: 11 MB of blocks, 15 MB of the
rest, 13 MB of windows); the entry just written is kept.

Beside the entries, ``small/`` holds a few small arrays computed with libraries that take long
to import (:func:`remembered`: the safety filter's Butterworth coefficients, so that a cached
run need not import scipy.signal), a few hundred bytes each.

Environment: ``VRBI_CACHE_DIR`` (the cache directory; default ``$XDG_CACHE_HOME/vrbi_ros`` or
``~/.cache/vrbi_ros``), ``VRBI_NO_CACHE`` (set and not ``0``: no disk cache, as
``vrbi simulate --no-cache``), ``VRBI_CACHE_MAX_MB``.

Arrays are stored with ``np.save`` and read with ``np.load(allow_pickle=False)``; the objects
are rebuilt from the manifest, for a fixed list of the engine's classes only (no pickle).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import platform
import sys
import time
import warnings
import zlib
from collections import OrderedDict
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse as sp

from ..paths import atomic_path

#: version of the entries' layout; bump it when what is stored or how changes
CACHE_FORMAT = 1
#: default bound of the ``setup`` directory [MB] (``VRBI_CACHE_MAX_MB``)
DEFAULT_MAX_MB = 1024
_warned: set = set()


def cache_dir() -> Path:
    """The cache directory of vrbi_ros: ``VRBI_CACHE_DIR``, else ``$XDG_CACHE_HOME/vrbi_ros``,
    else ``~/.cache/vrbi_ros``."""
    explicit = os.environ.get("VRBI_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "vrbi_ros"


def enabled(requested: bool | None = None) -> bool:
    """Whether a run uses the disk cache: ``requested`` if given, else on unless
    ``VRBI_NO_CACHE`` is set (to anything but ``0`` or empty)."""
    if requested is not None:
        return bool(requested)
    return os.environ.get("VRBI_NO_CACHE", "0") in ("", "0")


def max_bytes() -> int:
    try:
        mb = float(os.environ.get("VRBI_CACHE_MAX_MB", DEFAULT_MAX_MB))
    except ValueError:
        mb = DEFAULT_MAX_MB
    return int(max(mb, 0.0) * 1e6)


def warn_once(what: str, message: str) -> None:
    """A RuntimeWarning, the first time per process for ``what``."""
    if what not in _warned:
        _warned.add(what)
        warnings.warn(f"vrbi_ros setup cache: {message}", RuntimeWarning, stacklevel=3)


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 of the source of every module of vrbi_ros.engine (path and bytes)."""
    engine = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    files = sorted(engine.rglob("*.py"))
    for p in files:
        h.update(str(p.relative_to(engine)).encode())
        h.update(b"\0")
        h.update(p.read_bytes())
    if not files:                                         # no sources to read (a zipped install)
        from vrbi_ros import __version__
        h.update(f"vrbi_ros {__version__} {time.time()}".encode())      # never reuse an entry then
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def _libraries() -> dict:
    """The library versions every key holds (once per process).  numba's is read from its
    installed metadata unless numba is loaded already: importing it for the version alone took
    0.3 s, the metadata 0.04 s (a process that never steps, e.g. the derailment monitor, keys its
    filter design by it)."""
    loaded = sys.modules.get("numba")
    if loaded is not None:
        numba_version = loaded.__version__
    else:
        from importlib import metadata
        try:
            numba_version = metadata.version("numba")
        except metadata.PackageNotFoundError:             # pragma: no cover
            numba_version = None
    return {"python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__,
            "numba": numba_version, "machine": platform.machine()}


def setup_key(tb_cfg, track_a: tuple[float, float], dt: float, *, track: str = "A") -> str:
    """The cache key of a run's structural set-up (module docstring): hex SHA-256."""
    from ..integration import NewmarkCoefficients

    coef = NewmarkCoefficients(dt)
    payload = {
        "format": CACHE_FORMAT,
        "code": code_digest(),
        "libraries": dict(_libraries()),
        "track_bridge": dataclasses.asdict(tb_cfg),
        "track_a_m": [repr(float(x)) for x in track_a],
        "track": track,
        "dt_s": repr(float(coef.dt)),
        "newmark": {"beta": repr(float(coef.beta)), "gamma": repr(float(coef.gamma))},
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()


# ---------------------------------------------------------------------------------- encoding

def _classes() -> dict:
    """The engine classes an entry may hold (rebuilt without their constructors)."""
    from ..coupling.contact import TrackLine
    from ..coupling.stepper import StructureInverse, StructurePart, Window
    from ..integration.banded import BandedSPDSolver
    from ..integration.newmark import NewmarkCoefficients
    from ..track_bridge.system import RayleighDamping, TrackBridgeSystem
    return {c.__name__: c for c in (TrackBridgeSystem, TrackLine, StructureInverse, StructurePart, Window,
                                    BandedSPDSolver, RayleighDamping, NewmarkCoefficients)}


_SPARSE = {"csr": sp.csr_matrix, "csc": sp.csc_matrix}
_SPARSE_ARRAY = {"csr": sp.csr_array, "csc": sp.csc_array}


class _Encoder:
    """Turns an object graph into a JSON manifest and named arrays."""

    def __init__(self, refs: dict):
        self.refs = {id(v): k for k, v in refs.items()}   # objects stored by name (given back when loading)
        self.arrays: dict[str, np.ndarray] = {}
        self.classes = {c: n for n, c in _classes().items()}

    def array(self, a: np.ndarray) -> dict:
        if a.dtype.hasobject:
            raise TypeError("object arrays are not stored")
        name = f"a{len(self.arrays)}"
        self.arrays[name] = a
        return {"array": name}

    def __call__(self, x):
        if id(x) in self.refs:
            return {"ref": self.refs[id(x)]}
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, (int, float)) and type(x) in (int, float):
            return {"float": repr(x)} if isinstance(x, float) else x
        if isinstance(x, np.generic):
            v = x.item()
            if not isinstance(v, (bool, int, float)):
                raise TypeError(f"cannot store a {type(x).__name__} scalar")
            return {"scalar": x.dtype.str, "value": repr(v) if isinstance(v, float) else v}
        if isinstance(x, np.ndarray):
            if type(x) is not np.ndarray:
                x = np.asarray(x)
            return self.array(x)
        if sp.issparse(x) and x.format in _SPARSE:
            return {"sparse": x.format, "kind": "array" if isinstance(x, sp.sparray) else "matrix",
                    "shape": list(x.shape), "data": self.array(x.data),
                    "indices": self.array(x.indices), "indptr": self.array(x.indptr)}
        if isinstance(x, OrderedDict):
            return {"odict": [[self(k), self(v)] for k, v in x.items()]}
        if isinstance(x, dict):
            return {"dict": [[self(k), self(v)] for k, v in x.items()]}
        if isinstance(x, tuple):
            return {"tuple": [self(v) for v in x]}
        if isinstance(x, list):
            return {"list": [self(v) for v in x]}
        if isinstance(x, frozenset):
            return {"frozenset": [self(v) for v in sorted(x)]}
        cls = type(x)
        if cls in self.classes:
            if dataclasses.is_dataclass(x):
                return {"dataclass": self.classes[cls],
                        "fields": {f.name: self(getattr(x, f.name)) for f in dataclasses.fields(x)}}
            return {"object": self.classes[cls], "state": {k: self(v) for k, v in vars(x).items()}}
        raise TypeError(f"cannot store a {cls.__module__}.{cls.__qualname__}")


class _Decoder:
    def __init__(self, arrays, refs: dict):
        self.arrays, self.refs = arrays, refs
        self.classes = _classes()

    def __call__(self, x):
        if x is None or isinstance(x, (bool, str, int)):
            return x
        if isinstance(x, dict):
            (tag, value), *rest = x.items()
            if tag == "ref":
                return self.refs[value]
            if tag == "float":
                return float(value)
            if tag == "scalar":
                v = x["value"]
                return np.dtype(value).type(float(v) if isinstance(v, str) else v)
            if tag == "array":
                return self.arrays[value]
            if tag == "sparse":
                parts = (self(x["data"]), self(x["indices"]), self(x["indptr"]))
                cls = _SPARSE_ARRAY[value] if x.get("kind") == "array" else _SPARSE[value]
                return cls(parts, shape=tuple(x["shape"]))
            if tag == "odict":
                return OrderedDict((self(k), self(v)) for k, v in value)
            if tag == "dict":
                return {self(k): self(v) for k, v in value}
            if tag == "tuple":
                return tuple(self(v) for v in value)
            if tag == "list":
                return [self(v) for v in value]
            if tag == "frozenset":
                return frozenset(self(v) for v in value)
            if tag == "dataclass":
                return self.classes[value](**{k: self(v) for k, v in x["fields"].items()})
            if tag == "object":
                obj = object.__new__(self.classes[value])
                obj.__dict__.update({k: self(v) for k, v in x["state"].items()})
                return obj
        raise ValueError(f"unknown manifest entry {str(x)[:80]!r}")


def _crc32(a: np.ndarray) -> int:
    return zlib.crc32(memoryview(np.ascontiguousarray(a)).cast("B"))


# ---------------------------------------------------------------------------------- the cache

@dataclasses.dataclass
class SetupEntry:
    """What an entry holds: the system, its line, the structure inverse."""

    system: object
    line: object
    inverse: object


class SetupCache:
    """The ``setup`` directory of the cache (created on first write)."""

    def __init__(self, directory: str | Path | None = None):
        self.directory = Path(directory) if directory is not None else cache_dir() / "setup"
        self._windows: dict[str, dict] = {}               # key -> {(part, window key): window} in its file

    def paths(self, key: str) -> tuple[Path, Path, Path]:
        """The entry's files: the ``.npz`` (manifest and arrays), the blocks, the windows."""
        return (self.directory / f"{key}.npz", self.directory / f"{key}.blocks.npy",
                self.directory / f"{key}.windows.npz")

    def load(self, key: str, cfg) -> SetupEntry | None:
        """The entry of ``key`` (its system built on ``cfg``), or None if there is none or it
        cannot be used (a warning, once, when it exists but is damaged: it will be rewritten)."""
        main, blocks_path, windows_path = self.paths(key)
        if not main.exists():
            return None
        try:
            manifest, arrays = _read_npz(main, key)
            if blocks_path.stat().st_size != manifest["blocks"]["file_size"]:
                raise ValueError(f"{blocks_path.name} is {blocks_path.stat().st_size} bytes, "
                                 f"expected {manifest['blocks']['file_size']} (truncated?)")
            blocks = np.load(blocks_path, mmap_mode="r", allow_pickle=False)
            if (list(blocks.shape) != manifest["blocks"]["shape"] or blocks.dtype.str != manifest["blocks"]["dtype"]
                    or _crc32(blocks) != manifest["blocks"]["crc32"]):
                raise ValueError(f"{blocks_path.name}: shape, type or checksum differs from the manifest")
            arrays["blocks"] = np.asarray(blocks)                 # a plain (read-only) view of the mapping
            refs = {"cfg": cfg}
            decode = _Decoder(arrays, refs)
            refs["system"] = decode(manifest["system"])          # the system first, then what refers to it
            refs["line"] = decode(manifest["line"])
            inverse = decode(manifest["inverse"])
        except Exception as exc:                          # noqa: BLE001 - a damaged entry is a miss
            warn_once("damaged", f"entry {main.name} cannot be used ({type(exc).__name__}: {exc}); "
                                 f"computing the set-up again and rewriting it")
            return None
        windows = {}
        if windows_path.exists():
            try:
                manifest_w, arrays_w = _read_npz(windows_path, key)
                decode = _Decoder(arrays_w, {})
                windows = {(decode(c), decode(w)): decode(obj) for c, w, obj in manifest_w["windows"]}
            except Exception as exc:                      # noqa: BLE001 - the windows are made again
                warn_once("damaged", f"{windows_path.name} cannot be used ({type(exc).__name__}: {exc}); "
                                     f"its windows are made again")
                windows = {}
        for (comps, rows), window in windows.items():
            if comps in inverse._parts:
                inverse._parts[comps]._windows[rows] = window
        self._windows[key] = _windows_of(inverse)
        now = time.time()
        for p in (main, blocks_path, windows_path):
            try:
                os.utime(p, (now, now))                   # last use, for pruning
            except OSError:
                pass
        return SetupEntry(refs["system"], refs["line"], inverse)

    def store(self, key: str, entry: SetupEntry) -> bool:
        """Write ``entry`` under ``key``: the blocks, then the ``.npz`` (atomically each; its
        windows in the windows file, :meth:`update`); then prune.  False (and a warning, once)
        if it cannot."""
        main, blocks_path, _ = self.paths(key)
        inv = entry.inverse
        windows = {comps: part._windows for comps, part in inv._parts.items()}
        try:
            enc = _Encoder({"cfg": entry.system.cfg})
            manifest = {"format": CACHE_FORMAT, "key": key}
            manifest["system"] = enc(entry.system)
            enc.refs[id(entry.system)] = "system"
            manifest["line"] = enc(entry.line)
            enc.refs[id(entry.line)] = "line"
            enc.refs[id(inv.blocks)] = "blocks"
            for part in inv._parts.values():
                part._windows = OrderedDict()             # (stored apart)
            manifest["inverse"] = _replace_ref(enc(inv), "blocks", {"array": "blocks"})
            manifest["blocks"] = {"shape": list(inv.blocks.shape), "dtype": inv.blocks.dtype.str,
                                  "crc32": _crc32(inv.blocks)}
            self.directory.mkdir(parents=True, exist_ok=True)
            with atomic_path(blocks_path) as tmp:
                np.save(tmp, np.ascontiguousarray(inv.blocks), allow_pickle=False)
            manifest["blocks"]["file_size"] = blocks_path.stat().st_size
            _write_npz(main, manifest, enc.arrays)
        except Exception as exc:                          # noqa: BLE001 - a cache that cannot be written is no cache
            warn_once("store", f"cannot write an entry under {self.directory} ({type(exc).__name__}: {exc}); "
                               f"running without it")
            return False
        finally:
            for comps, w in windows.items():
                inv._parts[comps]._windows = w
        self._windows[key] = {}
        self.update(key, entry)
        self.prune(keep={p.name for p in self.paths(key)})
        return True

    def update(self, key: str, entry: SetupEntry) -> bool:
        """After a run: rewrite the entry's windows file if the run made windows it does not
        hold yet (it keeps those it held).  True if it wrote."""
        known = self._windows.get(key)
        current = {k: w for k, w in _windows_of(entry.inverse).items() if w is not None}
        if known is None or current.keys() <= known.keys():
            return False
        merged = {**known, **current}
        try:
            enc = _Encoder({})
            manifest = {"format": CACHE_FORMAT, "key": key,
                        "windows": [[enc(c), enc(w), enc(obj)] for (c, w), obj in merged.items()]}
            _write_npz(self.paths(key)[2], manifest, enc.arrays)
        except Exception as exc:                          # noqa: BLE001
            warn_once("store", f"cannot write an entry under {self.directory} ({type(exc).__name__}: {exc}); "
                               f"running without it")
            return False
        self._windows[key] = merged
        return True

    def prune(self, keep=frozenset()) -> None:
        """Remove the least recently used entries until the directory holds at most
        ``VRBI_CACHE_MAX_MB`` (the files named in ``keep`` stay)."""
        try:
            files = [p for p in self.directory.iterdir() if p.is_file()]
            stats = {p: p.stat() for p in files}
        except OSError:
            return
        limit = max_bytes()
        total = sum(s.st_size for s in stats.values())
        if total <= limit:
            return
        entries: dict[str, list[Path]] = {}
        for p in files:
            entries.setdefault(p.name.split(".", 1)[0], []).append(p)
        order = sorted(entries.items(), key=lambda kv: max(stats[p].st_mtime for p in kv[1]))
        for _, paths in order:
            if total <= limit:
                break
            if any(p.name in keep for p in paths):
                continue
            for p in paths:
                try:
                    p.unlink()
                    total -= stats[p].st_size
                except OSError:
                    pass


def _replace_ref(tree, ref: str, new):
    if isinstance(tree, dict):
        if tree.get("ref") == ref and len(tree) == 1:
            return new
        return {k: _replace_ref(v, ref, new) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_replace_ref(v, ref, new) for v in tree]
    return tree


class _RecordingWindows(OrderedDict):
    """A structure part's windows (most recently used last, as the part keeps them) that also
    remembers every window put in (``made``), those the part has let go since included: a run
    makes more windows than a part keeps, and the next run on the mesh needs them all."""

    def __init__(self, *args):
        self.made = {}
        super().__init__(*args)                           # (through __setitem__: made holds them too)

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        self.made[key] = value


def record_windows(inverse) -> None:
    """Make every structure part of ``inverse`` remember the windows it makes (for
    :meth:`SetupCache.update`)."""
    for part in inverse._parts.values():
        if not isinstance(part._windows, _RecordingWindows):
            part._windows = _RecordingWindows(part._windows)


def _windows_of(inverse) -> dict:
    """{(part components, window rows): window} of every structure part of ``inverse`` (and
    the windows they made and let go, :func:`record_windows`)."""
    out = {}
    for comps, part in inverse._parts.items():
        out.update({(comps, wk): w for wk, w in getattr(part._windows, "made", part._windows).items()})
    return out


def _read_npz(path: Path, key: str) -> tuple[dict, dict]:
    """The manifest and arrays of an ``.npz`` of the cache (every member's CRC-32 checked)."""
    with np.load(path, allow_pickle=False) as z:
        manifest = json.loads(bytes(z["manifest"]).decode())
        if manifest.get("key") != key or manifest.get("format") != CACHE_FORMAT:
            raise ValueError("the file holds another key or format")
        return manifest, {name: z[name] for name in z.files if name != "manifest"}


def _write_npz(path: Path, manifest: dict, arrays: dict) -> None:
    text = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
    with atomic_path(path) as tmp:
        np.savez(tmp, manifest=text, **arrays)


def prepare() -> None:
    """Read now what the first :func:`remembered` call would otherwise read (the library versions
    of its key): for a node that must answer its first sample without that pause."""
    _libraries()


def remembered(name: str, arguments: list, compute, *, disk: bool | None = None) -> np.ndarray:
    """A small float array ``compute()`` of JSON-able ``arguments``, remembered in this process
    and in the cache directory (``small/<name>-<key>.json``, the numbers as ``repr``: exact), keyed
    by ``name``, the arguments, :data:`CACHE_FORMAT` and the library versions.  The disk is used
    only when the cache is on (:func:`enabled` of ``disk``); a missing or unreadable file is
    computed again."""
    key = hashlib.sha256(json.dumps([CACHE_FORMAT, name, arguments, dict(_libraries())], default=repr).encode()).hexdigest()
    if key in _remembered:
        return _remembered[key].copy()
    path = cache_dir() / "small" / f"{name}-{key[:32]}.json"
    value = None
    disk = enabled(disk)
    if disk:
        try:
            data = json.loads(path.read_text())
            if data.get("key") == key:
                value = np.array([float(x) for x in data["values"]], dtype=float).reshape(data["shape"])
        except (OSError, ValueError, KeyError, TypeError):
            value = None
    if value is None:
        value = np.asarray(compute(), dtype=float)
        if disk:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(path) as tmp:
                    tmp.write_text(json.dumps({"key": key, "name": name, "arguments": arguments,
                                               "shape": list(value.shape),
                                               "values": [repr(float(x)) for x in value.ravel()]}))
            except OSError:
                pass
    _remembered[key] = value
    return value.copy()


_remembered: dict = {}


def load_or_build(key: str, cfg, build, *, cache: SetupCache | None = None) -> tuple[SetupEntry, str]:
    """The set-up of ``key``: loaded (``"hit"``) or built by ``build()`` and stored
    (``"miss"``)."""
    cache = cache or SetupCache()
    entry = cache.load(key, cfg)
    if entry is not None:
        return entry, "hit"
    entry = build()
    cache.store(key, entry)
    return entry, "miss"
