"""Moving contact points on a line of elements (Yang & Wu 2002 section 4).

A wheel at track coordinate x(t) = x0 + v t lies on element e at local coordinate s.
The rail's vertical displacement v, lateral displacement w and roll theta there are
interpolated from the element's 10 "contact DOFs"

    (v1, psi1, v2, psi2,  w1, phi1, w2, phi2,  theta1, theta2)

with the element shape functions N, and their time derivatives at the moving point
carry the convective terms (constant speed v):

    d/dt  [N d] = N d' + v N' d
    d2/dt2[N d] = N d'' + 2 v N' d' + v^2 N'' d
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


#: positions of the 10 contact DOFs within the 12 element DOFs (u, v, w, theta, phi, psi) x 2
CONTACT_DOFS = np.array([1, 5, 7, 11, 2, 4, 8, 10, 3, 9])
FIELDS = ("v", "w", "theta")


@dataclass(frozen=True)
class ContactRows:
    """Interpolation at the contact points of one instant.

    Attributes
    ----------
    element : (..., ) int, element index of each wheel
    dofs : (..., 10) int, free-DOF indices of each wheel's contact DOFs
    N, dN, d2N : (..., 3, 10) rows for the fields (v, w, theta) and their x-derivatives
    """

    element: np.ndarray
    dofs: np.ndarray
    N: np.ndarray
    dN: np.ndarray
    d2N: np.ndarray


class TrackLine:
    """The elements of one track (or of the girder) that wheels can run on.

    Parameters
    ----------
    system : TrackBridgeSystem
    track : str
        ``"A"`` (track A), ``"B"`` or ``"bridge"`` (the girder itself, for verification).
    """

    def __init__(self, system, track: str):
        self.system = system
        self.track = track
        self.x = np.ascontiguousarray(system.x[track], dtype=float)     # [m] (the compiled kernels take float64)
        self.h = float(system.element_length)
        n_el = self.x.size - 1
        full = np.stack([system.element_dofs(track, e) for e in range(n_el)])
        self.element_contact_dofs = full[:, CONTACT_DOFS]           # (n_el, 10), -1 where fixed

    @property
    def start(self) -> float:
        return float(self.x[0])

    @property
    def end(self) -> float:
        return float(self.x[-1])

    def locate(self, x: np.ndarray, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Element index and local coordinate s [m] of points x [m] (must lie on the line;
        ``check=False`` for points already known to)."""
        x = np.asarray(x, dtype=float)
        if check and (np.any(x < self.start - 1e-9) or np.any(x > self.end + 1e-9)):
            bad = x[(x < self.start - 1e-9) | (x > self.end + 1e-9)].ravel()[0]
            raise ValueError(f"contact point x = {bad:.3f} m is off the modelled track {self.track} "
                             f"[{self.start:.3f}, {self.end:.3f}] m")
        e = np.clip(np.floor((x - self.start) / self.h + 1e-12).astype(int), 0, self.x.size - 2)
        return e, x - self.x[e]

    def rows(self, x: np.ndarray) -> ContactRows:
        """Interpolation rows (v, w, theta and x-derivatives) at points x [m], any shape.

        Columns follow CONTACT_DOFS: v uses (v1, psi1, v2, psi2) with the Hermite functions,
        w uses (w1, phi1, w2, phi2) with the slopes' sign flipped (phi = -dw/dx), theta the
        linear functions (no second derivative)."""
        x = np.asarray(x, dtype=float)
        e, s = self.locate(x)
        out = shape_rows(s, self.h)                                  # (..., 3, 3, 10)
        dofs = self.element_contact_dofs[e]
        # a fixed DOF (-1, only at bearings of the girder) carries no displacement: zero its rows
        mask = (dofs >= 0)[..., None, None, :]
        if not mask.all():
            out = np.where(mask, out, 0.0)
        return ContactRows(e, np.where(dofs >= 0, dofs, 0), out[..., 0, :, :], out[..., 1, :, :], out[..., 2, :, :])


def shape_coefficients(h: float) -> np.ndarray:
    """Monomial coefficients P (4, 3, 3, 10) of the contact rows in xi = s / h:

        row[d, f, c](s) = sum_p P[p, d, f, c] xi**p

    for the d-th x-derivative (0, 1, 2) of field f (v, w, theta) and contact DOF column c:
    the cubic Hermite functions of :func:`~vrbi_ros.engine.elements.shape.hermite`

        H1 = 1 - 3 xi^2 + 2 xi^3      H2 = h (xi - 2 xi^2 + xi^3)
        H3 = 3 xi^2 - 2 xi^3          H4 = h (-xi^2 + xi^3)

    (each x-derivative divides by h once) for v and, with the slopes' sign flipped, for w;
    the linear functions 1 - xi, xi for theta.  One product with the powers of xi then
    evaluates every row of every contact point (:func:`shape_rows`)."""
    H = np.array([[1.0, 0.0, -3.0, 2.0], [0.0, h, -2 * h, h], [0.0, 0.0, 3.0, -2.0], [0.0, 0.0, -h, h]]).T
    Hd = np.zeros((4, 4))
    Hd[:3] = H[1:] * np.arange(1, 4)[:, None] / h                   # d/dx of each power of xi
    Hdd = np.zeros((4, 4))
    Hdd[:3] = Hd[1:] * np.arange(1, 4)[:, None] / h
    L = np.array([[1.0, 0.0], [-1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    Ld = np.zeros((4, 2))
    Ld[0] = L[1] / h
    P = np.zeros((4, 3, 3, 10))
    sign = np.array([1.0, -1.0, 1.0, -1.0])
    for d, (Hx, Lx) in enumerate(((H, L), (Hd, Ld), (Hdd, None))):
        P[:, d, 0, 0:4] = Hx
        P[:, d, 1, 4:8] = Hx * sign
        if Lx is not None:
            P[:, d, 2, 8:10] = Lx
    return P


def shape_rows(s: np.ndarray, h: float, coefficients: np.ndarray | None = None) -> np.ndarray:
    """Contact rows at local coordinates s [m] (any shape) of elements of length h:
    (..., 3, 3, 10) for (N, dN/dx, d2N/dx2) x (v, w, theta) x CONTACT_DOFS, or
    (..., *rest) for other ``coefficients`` (4, *rest) from :func:`shape_coefficients`
    (e.g. a selection of fields)."""
    P = shape_coefficients(h) if coefficients is None else coefficients
    xi = np.asarray(s, dtype=float)[..., None] / h
    powers = np.concatenate([np.ones_like(xi), xi, xi * xi, xi * xi * xi], axis=-1)
    return (powers @ P.reshape(4, -1)).reshape(xi.shape[:-1] + P.shape[1:])
