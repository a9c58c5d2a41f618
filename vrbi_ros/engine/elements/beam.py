"""3-D Bernoulli-Euler beam element (12 DOF), used for the twin rails and the girder.

Yang & Wu (2002) eq. (1) and Appendix A10, A16: consistent mass and material
stiffness from the virtual work of axial, bending, torsion and inertia terms.
Rotary inertia of the bending rotations is neglected (Bernoulli-Euler); the roll
(torsional) inertia per length is kept.
"""

from __future__ import annotations

import numpy as np

from .shape import field_rows, gauss, integrate_products


def mass_matrix(length: float, mass_per_length: float, roll_inertia_per_length: float) -> np.ndarray:
    """Consistent mass matrix (12, 12) [kg, kg m, kg m^2].

    Parameters
    ----------
    length : element length l [m]
    mass_per_length : m [kg/m] (translations u, v, w)
    roll_inertia_per_length : I* [kg m^2 / m] (rotation theta about x)
    """
    s, wt = gauss(length)
    rows = {f: field_rows(s, length, f) for f in ("u", "v", "w", "theta")}
    return integrate_products(length, [
        (mass_per_length, rows["u"], rows["u"]),
        (mass_per_length, rows["v"], rows["v"]),
        (mass_per_length, rows["w"], rows["w"]),
        (roll_inertia_per_length, rows["theta"], rows["theta"]),
    ], s, wt)


def stiffness_matrix(length: float, axial_rigidity: float, vertical_bending_rigidity: float,
                     lateral_bending_rigidity: float, torsional_rigidity: float) -> np.ndarray:
    """Material stiffness matrix (12, 12).

    Parameters
    ----------
    length : l [m]
    axial_rigidity : E A [N]
    vertical_bending_rigidity : E I_z [N m^2] (bending in the x-y plane, deflection v)
    lateral_bending_rigidity : E I_y [N m^2] (bending in the x-z plane, deflection w)
    torsional_rigidity : G J [N m^2 / rad] (twist theta); 0 for none
    """
    s, wt = gauss(length)
    du = field_rows(s, length, "u", 1)
    dth = field_rows(s, length, "theta", 1)
    d2v = field_rows(s, length, "v", 2)
    d2w = field_rows(s, length, "w", 2)
    return integrate_products(length, [
        (axial_rigidity, du, du),                 # EA u'^2
        (vertical_bending_rigidity, d2v, d2v),    # E I_z v''^2
        (lateral_bending_rigidity, d2w, d2w),     # E I_y w''^2
        (torsional_rigidity, dth, dth),           # G J theta'^2
    ], s, wt)
