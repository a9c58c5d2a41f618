"""Vehicle-structure coupling: moving contact points and the exact per-step coupled solve."""

from .contact import TrackLine
from .stepper import CoupledStepper
from .vehicle_model import VehicleModel

__all__ = ["TrackLine", "CoupledStepper", "VehicleModel"]
