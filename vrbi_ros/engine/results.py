"""What a run carries at each step, as plain data (numpy only): the ground zones of a sample, the
ballast regions of the outputs, one step's results.  The message conversions and the nodes that
only carry results (the sinks) import this, not the engine's solvers;
:class:`~vrbi_ros.engine.studies.simulate.Simulation` makes the results."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ZONES", "REGIONS", "BridgeSample", "StepResult"]

#: the ground zones, left to right, in the order of the zoned inputs of the track-bridge system
#: (:mod:`vrbi_ros.engine.excitation` gives each its motion)
ZONES = ("left_roadbed", "left_bearing", "right_bearing", "right_roadbed")
#: regions of the ballast for the DS-804 check per zone: on the span, within the abutment
#: transitions (:data:`~vrbi_ros.engine.track_bridge.system.TRANSITION_HALF_WIDTH_M` either side),
#: on the roadbed
REGIONS = ("span", "transitions", "roadbed")


@dataclass(frozen=True)
class BridgeSample:
    """Bridge state of one step (engine frame)."""

    midspan_displacement: np.ndarray    # (3,) girder natural deformation u, v, w [m]
    midspan_acceleration: np.ndarray    # (3,) absolute acceleration x, y, z [m/s^2]
    midspan_torsion: float              # [rad]
    midspan_torsion_acceleration: float  # [rad/s^2]
    ballast_lateral: float              # max |rail - support| lateral over all rail nodes [m]
    ballast_vertical: float             # max |rail - support| vertical [m]
    abutment_kink: np.ndarray = None    # (2, 2) [left, right] x [lateral, vertical] rail kink of track A [m]
    ballast_by_region: np.ndarray = None  # (3, 2) REGIONS x [lateral, vertical] max |rail - support| [m]


@dataclass(frozen=True)
class StepResult:
    """One time step of a run: what the solver node publishes."""

    step: int
    time_s: float
    vertical_force: np.ndarray     # (cars, 4, 2) V of every wheel [N], (left, right); compression > 0
    lateral_force: np.ndarray      # (cars, 4, 2) H [N], + along engine z (to the right)
    wheelset_x: np.ndarray         # (cars, 4) position along the track [m]
    yq: np.ndarray                 # (cars, 4) [-]
    syq: np.ndarray                # (cars, 4, 2) [-]
    level: np.ndarray              # (cars, 4) 0 safe, 1 possible derailment, 2 derailment
    bridge: BridgeSample
    filtered_vertical_force: np.ndarray = None   # (cars, 4, 2) the forces the indices use [N]
    filtered_lateral_force: np.ndarray = None
