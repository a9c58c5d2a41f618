"""Cache of the runs of a safety map: one small JSON file per (record, speed, arrival offset).

A map that is interrupted resumes where it stopped: every finished run is written at once
(atomically: a temporary file renamed over the target, so a killed process never leaves a
half-written file) as ``DIR/cache/<record>_<speed>kmh_<offset>s_<key>.json``.  The key is
a SHA-256 over everything the run's numbers depend on: the run's scenario (all fields: the
vehicle and the limits of the running-safety criteria among them), the criterion mapped, the
track-A extents of the map's mesh, the PGA levels, the contents of the track-bridge and
vehicle config files, the record's samples and the engine's source code.  A changed
configuration therefore never reuses a stale result; its files are simply not found.
Floats are written with ``repr`` precision (JSON round-trips them exactly).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..paths import atomic_path
from ..records import load_record
from ..vehicle import vehicle_path
from .scenario import ScenarioConfig, resolve_config_path, scenario_record
from .setup_cache import code_digest

CACHE_FORMAT = 1


def fingerprint(base: ScenarioConfig, records) -> dict:
    """Digests of the inputs a map's runs share: config files, records, engine code."""
    return {
        "format": CACHE_FORMAT,
        "engine": code_digest(),
        "track_bridge": _file_digest(resolve_config_path(base.track_bridge)),
        "vehicle": _file_digest(vehicle_path(base.vehicle)),
        "records": {r: record_digest(r, base) for r in records},
        # the zones' own records (non-uniform support motion), if any
        "zone_records": {z.record: record_digest(z.record, base) for z in base.excitation.resolve(1.0) if z.record},
    }


def record_digest(name_or_path: str, scenario: ScenarioConfig | None = None) -> str:
    """SHA-256 of a record's time step and samples, component by component (read with the
    scenario's record options: time step, units, vertical file)."""
    rec = load_record(name_or_path) if scenario is None else scenario_record(
        scenario.with_overrides(record=str(name_or_path)))
    h = hashlib.sha256(repr(float(rec.dt)).encode())
    for comp in sorted(rec.components):
        h.update(comp.encode())
        h.update(np.ascontiguousarray(rec.components[comp], dtype=float).tobytes())
    return h.hexdigest()


def run_key(run, prints: dict) -> str:
    """Cache key of one :class:`~.maps.MapRun` (hex SHA-256)."""
    payload = {
        "scenario": dataclasses.asdict(run.scenario),
        "track_a": [repr(float(x)) for x in run.track_a],
        "pga_gal": [repr(float(p)) for p in run.pga_gal],
        "directions": list(run.directions),
        "approach_factors": None if run.approach_factors is None else [repr(float(f)) for f in run.approach_factors],
        "criterion": run.criterion,
        "configs": {k: prints[k] for k in ("format", "engine", "track_bridge", "vehicle")},
        "record": prints["records"][run.scenario.record],
        "zone_records": prints.get("zone_records", {}),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


class MapCache:
    """The run results of maps under ``directory`` (created on first write)."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)

    def path(self, run) -> Path:
        stem = f"{_safe(Path(run.record).stem if os.sep in run.record else run.record)}_" \
               f"{run.speed_kmh:g}kmh_{run.arrival_offset_s:+g}s_{run.key[:16]}"
        return self.directory / f"{stem}.json"

    def load(self, run) -> dict | None:
        """The cached result of ``run``, or None (missing, unreadable or of another key)."""
        p = self.path(run)
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError):
            return None
        if data.get("key") != run.key or list(data.get("pga_gal", ())) != list(run.pga_gal):
            return None
        if data.get("criterion", "yq") != run.criterion:
            return None
        if run.approach_factors is None:
            if set(data.get(run.result_field, {})) != set(run.directions):
                return None
        else:
            by = data.get(run.result_field, {})
            if set(by) != {repr(float(f)) for f in run.approach_factors} or any(
                    set(v) != set(run.directions) for v in by.values()):
                return None
        return data

    def store(self, run, result: dict) -> Path:
        """Write ``result`` for ``run`` atomically; returns the path."""
        p = self.path(run)
        with atomic_path(p) as tmp:
            with open(tmp, "w") as fh:
                json.dump(result, fh, indent=1)
                fh.flush()
                os.fsync(fh.fileno())
        return p


def _file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _safe(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in text)
