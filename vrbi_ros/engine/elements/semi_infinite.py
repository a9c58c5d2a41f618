"""Semi-infinite rail elements LSR / RSR closing the modelled track (Yang & Wu 2002
section 3.3-3.4, Appendix A14-A15, A22-A26).

One node; the rail beyond it lies on the roadbed ballast and its displacement
relative to the ground decays like the static solution of a semi-infinite beam
(bar, shaft) on a Winkler foundation.  With s >= 0 the distance from the node
along the element and t = lambda s:

* axial u and torsion theta:  N = exp(-t)
* bending:  N1 = exp(-t) (cos t + sin t),  N2 = exp(-t) sin t / lambda
  (N1: unit end deflection, zero end slope; N2: unit end slope d/ds)

Characteristic numbers, foundation modulus k_f = 2 l_d k* per length:

    lambda_u^2     = 2 l_d k*_bh / (E A)
    lambda_v^4     = l_d k*_bv / (2 E I_z)       (vertical bending)
    lambda_w^4     = l_d k*_bh / (2 E I_y)       (lateral bending)
    lambda_theta^2 = (2/3) l_d^3 k*_bv / (G J)

(A26 in the OCR text writes k*_bh inside lambda_v and E I_z inside lambda_theta;
derived here from the beam-on-foundation equations.)  Because the shape functions
are the exact static solutions, the element's static stiffness is exact: for a
bending end it is k_f/(2 lambda^3) [[2 lambda^2, lambda], [lambda, 1]] in (v, dv/ds),
Hetenyi's semi-infinite beam.  The matrices are integrated numerically from the
closed-form shape functions (quad on [0, inf)).

``side`` is ``"right"`` for the RSR element (rail extends to +x: d/dx = d/ds) and
``"left"`` for the LSR element (rail extends to -x: d/dx = -d/ds).  Node DOF order
(u, v, w, theta, phi, psi) with psi = dv/dx and phi = -dw/dx.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

U, V, W, THETA, PHI, PSI = range(6)


@dataclass(frozen=True)
class SemiInfiniteMatrices:
    """Matrices of one semi-infinite element, all (6, 6) on the node's DOFs, plus
    ``ground_inertia`` (6, 3): the extra inertia load per unit ground acceleration
    [kg] of the far rail, which moves with the ground."""

    mass: np.ndarray
    stiffness: np.ndarray
    foundation_damping: np.ndarray
    ground_inertia: np.ndarray
    lambdas: dict


def _integral(f) -> float:
    from scipy.integrate import quad                     # here: only an assembly needs it (not a cached set-up)
    value, _ = quad(f, 0.0, np.inf, limit=200, epsabs=0.0, epsrel=1e-13)
    return value


def _bending(lam: float):
    """Shape functions (N1, N2) and their s-derivatives up to 2, as callables of s."""
    def n(s):
        t = lam * s
        e = np.exp(-t)
        c, sn = np.cos(t), np.sin(t)
        return (np.array([e * (c + sn), e * sn / lam]),
                np.array([-2 * lam * e * sn, e * (c - sn)]),
                np.array([-2 * lam**2 * e * (c - sn), -2 * lam * e * c]))
    return n


def semi_infinite_matrices(side: str, *, mass_per_length: float, roll_inertia_per_length: float,
                           axial_rigidity: float, vertical_bending_rigidity: float,
                           lateral_bending_rigidity: float, torsional_rigidity: float,
                           k_horizontal: float, k_vertical: float, c_horizontal: float,
                           c_vertical: float, half_width: float) -> SemiInfiniteMatrices:
    """Mass, stiffness and foundation damping of an LSR (``side="left"``) or RSR
    (``side="right"``) element.

    Parameters
    ----------
    mass_per_length [kg/m], roll_inertia_per_length [kg m^2/m],
    axial_rigidity E A [N], vertical_bending_rigidity E I_z [N m^2],
    lateral_bending_rigidity E I_y [N m^2], torsional_rigidity G J [N m^2]
        The twin rail.
    k_horizontal, k_vertical [N/m/m^2], c_horizontal, c_vertical [N s/m/m^2]
        Ballast on the roadbed, per unit area.
    half_width : l_d [m]
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    sign = 1.0 if side == "right" else -1.0   # d/dx = sign * d/ds
    kf_h, kf_v = 2 * half_width * k_horizontal, 2 * half_width * k_vertical
    cf_h, cf_v = 2 * half_width * c_horizontal, 2 * half_width * c_vertical
    kf_roll, cf_roll = 2.0 / 3.0 * half_width**3 * k_vertical, 2.0 / 3.0 * half_width**3 * c_vertical
    lam_u = np.sqrt(kf_h / axial_rigidity)
    lam_v = (kf_v / (4 * vertical_bending_rigidity)) ** 0.25
    lam_w = (kf_h / (4 * lateral_bending_rigidity)) ** 0.25
    lam_t = np.sqrt(kf_roll / torsional_rigidity)

    M = np.zeros((6, 6))
    K = np.zeros((6, 6))
    C = np.zeros((6, 6))
    G = np.zeros((6, 3))
    m, I_roll = mass_per_length, roll_inertia_per_length

    # Exponential fields: integral exp(-2 lam s) = 1/(2 lam), integral of its derivative squared = lam/2.
    for dof, lam, rigidity, kf, cf, inertia in ((U, lam_u, axial_rigidity, kf_h, cf_h, m),
                                                (THETA, lam_t, torsional_rigidity, kf_roll, cf_roll, I_roll)):
        M[dof, dof] = inertia / (2 * lam)
        K[dof, dof] = rigidity * lam / 2 + kf / (2 * lam)
        C[dof, dof] = cf / (2 * lam)
        if dof == U:
            G[U, 0] = m / lam - M[U, U]        # m * (integral N - integral N^2)

    # Bending fields.  In (displacement, slope) DOFs: slope dof = sign * dv/ds for v (psi = dv/dx);
    # for w, phi = -dw/dx = -sign * dw/ds.
    for (d_disp, d_slope, slope_factor, lam, rigidity, kf, cf, gcol) in (
            (V, PSI, sign, lam_v, vertical_bending_rigidity, kf_v, cf_v, 1),
            (W, PHI, -sign, lam_w, lateral_bending_rigidity, kf_h, cf_h, 2)):
        n = _bending(lam)
        # field = N1 * disp + N2 * (d/ds at 0) = N1 * disp + N2 * slope_factor * slope_dof
        scale = np.array([1.0, slope_factor])
        nn = np.array([[_integral(lambda s, i=i, j=j: n(s)[0][i] * n(s)[0][j]) for j in range(2)] for i in range(2)])
        dd = np.array([[_integral(lambda s, i=i, j=j: n(s)[2][i] * n(s)[2][j]) for j in range(2)] for i in range(2)])
        n_int = np.array([_integral(lambda s, i=i: n(s)[0][i]) for i in range(2)])
        S = np.outer(scale, scale)
        idx = np.ix_([d_disp, d_slope], [d_disp, d_slope])
        M[idx] = m * nn * S
        K[idx] = (rigidity * dd + kf * nn) * S
        C[idx] = cf * nn * S
        G[[d_disp, d_slope], gcol] = m * n_int * scale - M[idx] @ np.array([1.0, 0.0])
    return SemiInfiniteMatrices(M, K, C, G, {"u": lam_u, "v": lam_v, "w": lam_w, "theta": lam_t})
