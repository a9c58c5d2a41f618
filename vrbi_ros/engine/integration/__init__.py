"""Time integration: the Newmark-beta stepper and the banded solver it factorises once."""

from .banded import BandedSPDSolver
from .newmark import Newmark, NewmarkCoefficients

__all__ = ["BandedSPDSolver", "Newmark", "NewmarkCoefficients"]
