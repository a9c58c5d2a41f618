"""Run time histories as NetCDF (classic format, written with scipy.io.netcdf_file).

Self-describing: named dimensions (time, car, wheelset, side, axis), a ``units`` and a
``long_name`` attribute on every variable, run metadata and the JSON summary as global
attributes.  xarray opens it directly (``xarray.open_dataset(path)``, scipy engine); the file is
written to a temporary name and renamed, so no half-written file remains.

The coordinates ``car`` and ``wheelset`` hold the numbers every output names them by, from 1
(car 1 leads, wheelsets 1-4 front to rear; :mod:`vrbi_ros.engine.numbering`):
``ds.yq.sel(car=3, wheelset=2)`` is what the summary calls car 3, wheelset 2.  A position along
a dimension (``isel``, ``data[:, 2, 1]``) is the 0-based array index.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.io import netcdf_file

from vrbi_ros import __version__
from vrbi_ros.engine.numbering import number
from vrbi_ros.engine.paths import atomic_path

#: name -> (dimensions, units, long name, attribute of RunResult, transform)
VARIABLES = {
    "vertical_force": (("time", "car", "wheelset", "side"), "N",
                       "vertical wheel-rail contact force V (compression > 0)", "vertical_force"),
    "lateral_force": (("time", "car", "wheelset", "side"), "N",
                      "lateral wheel-rail contact force H (+ to the right of the direction of travel)", "lateral_force"),
    "yq": (("time", "car", "wheelset"), "1", "derailment index YQ = |H_L/V_L| + |H_R/V_R|", "yq"),
    "syq": (("time", "car", "wheelset", "side"), "1", "single-wheel ratio |H/V| (NaN where V <= 0)", "syq"),
    "level": (("time", "car", "wheelset"), "1", "safety level: 0 safe, 1 possible derailment, 2 derailment", "level"),
    "wheelset_x": (("time", "car", "wheelset"), "m", "wheelset position along the track from the left support",
                   "wheelset_x"),
    "midspan_displacement": (("time", "dof"), "m", "girder midspan natural deformation u, v, w [m], theta [rad]",
                             "midspan_displacement"),
    "midspan_acceleration": (("time", "dof"), "m s-2", "girder midspan absolute acceleration x, y, z [m/s2], "
                             "theta [rad/s2]", "midspan_acceleration"),
    "ballast_lateral_relative_displacement": (("time",), "m", "max |rail - support| lateral through the ballast",
                                              "ballast_lateral"),
    "ballast_vertical_relative_displacement": (("time",), "m", "max |rail - support| vertical through the ballast",
                                               "ballast_vertical"),
    "ground_acceleration": (("time", "axis"), "m s-2", "ground acceleration (engine frame x, y up, z lateral)", None),
    "ground_velocity": (("time", "axis"), "m s-1", "ground velocity", None),
    "ground_displacement": (("time", "axis"), "m", "ground displacement (re-based to start at rest)", None),
}


def write_run(path: str | Path, result, attributes: dict) -> Path:
    """Write a :class:`~vrbi_ros.engine.studies.simulate.RunResult` to ``path`` (.nc)."""
    path = Path(path)
    n, cars = result.vertical_force.shape[:2]
    with atomic_path(path) as tmp:
        with netcdf_file(tmp, "w", version=2) as f:
            f.title = "vrbi_ros run: train on a bridge shaken by an earthquake"
            f.software = f"vrbi_ros {__version__}"
            f.frame = "engine frame: x along the track (direction of travel), y up, z lateral (right)"
            f.index_order = ("car and wheelset coordinates: numbers from 1 (car 1 at the head, wheelsets 1..4 "
                             "front to rear); side 0 left / 1 right")
            for key, value in attributes.items():
                setattr(f, key, json.dumps(value) if isinstance(value, (dict, list)) else value)
            for dim, size in (("time", n), ("car", cars), ("wheelset", 4), ("side", 2), ("dof", 4), ("axis", 3)):
                f.createDimension(dim, size)
            for dim, size, long_name in (("car", cars, "car number, 1 at the head of the train"),
                                         ("wheelset", 4, "wheelset number within its car, 1 at the front")):
                coord = f.createVariable(dim, "i", (dim,))
                coord[:] = np.array([number(i) for i in range(size)], dtype=np.int32)
                coord.units, coord.long_name = "1", long_name
            from vrbi_ros.engine.criteria import STANDARDS, UNITS
            for name, sig in (getattr(result, "criteria_signals", None) or {}).items():
                if sig is None:
                    continue
                dims = ("time", "car", "wheelset", "side")[:sig.ndim]
                var = f.createVariable(f"criterion_{name}", "d", dims)
                var[:] = sig
                var.units = "s" if UNITS[name] == "s" else "1"
                var.long_name = f"running-safety criterion {name}: {STANDARDS[name]}"
            if getattr(result, "energy", None) is not None:            # vrbi simulate --energy
                from vrbi_ros.engine.coupling.energy import ENERGY_TERMS
                for k, name in enumerate(ENERGY_TERMS):
                    var = f.createVariable(f"energy_{name}", "d", ("time",))
                    var[:] = result.energy[:, k]
                    var.units = "J"
                    var.long_name = f"energy balance: {name.replace('_', ' ')} (cumulative from t = 0)"
            t = f.createVariable("time", "d", ("time",))
            t[:] = result.time
            t.units, t.long_name = "s", "simulation time from the static start"
            for name, (dims, units, long_name, attr) in VARIABLES.items():
                if attr is None:
                    k = ("ground_acceleration", "ground_velocity", "ground_displacement").index(name)
                    data = result.ground[:, k, :]
                else:
                    data = getattr(result, attr)
                typecode = "b" if name == "level" else "d"
                var = f.createVariable(name, typecode, dims)
                var[:] = np.asarray(data, dtype=np.int8 if typecode == "b" else float)
                var.units, var.long_name = units, long_name
    return path


def read_run(path: str | Path) -> dict:
    """The variables (numpy arrays) and global attributes of a run file, without xarray."""
    with netcdf_file(path, "r", mmap=False) as f:
        data = {name: np.array(var.data) for name, var in f.variables.items()}
        data["attributes"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f._attributes.items()}
        data["units"] = {name: var.units.decode() if isinstance(var.units, bytes) else var.units
                         for name, var in f.variables.items()}
    return data
