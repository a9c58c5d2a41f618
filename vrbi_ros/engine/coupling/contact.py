"""Moving contact points on a line of elements (MODEL.md §5; Yang & Wu 2002 section 4).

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

from ..elements.shape import hermite, linear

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
        self.x = np.asarray(system.x[track])
        self.h = system.element_length
        n_el = self.x.size - 1
        full = np.stack([system.element_dofs(track, e) for e in range(n_el)])
        self.element_contact_dofs = full[:, CONTACT_DOFS]           # (n_el, 10), -1 where fixed

    @property
    def start(self) -> float:
        return float(self.x[0])

    @property
    def end(self) -> float:
        return float(self.x[-1])

    def locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Element index and local coordinate s [m] of points x [m] (must lie on the line)."""
        x = np.asarray(x, dtype=float)
        if np.any(x < self.start - 1e-9) or np.any(x > self.end + 1e-9):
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
        flat = s.ravel()
        n, h = flat.size, self.h
        out = np.zeros((3, n, 3, 10))
        sign = np.array([1.0, -1.0, 1.0, -1.0])
        for deriv in (0, 1, 2):
            H = hermite(flat, h, deriv)
            out[deriv, :, 0, 0:4] = H
            out[deriv, :, 1, 4:8] = H * sign
            if deriv < 2:
                out[deriv, :, 2, 8:10] = linear(flat, h, deriv)
        out = out.reshape((3,) + x.shape + (3, 10))
        dofs = self.element_contact_dofs[e]
        # a fixed DOF (-1, only at bearings of the girder) carries no displacement: zero its rows
        mask = (dofs >= 0)[..., None, :]
        if not mask.all():
            out = np.where(mask, out, 0.0)
        return ContactRows(e, np.where(dofs >= 0, dofs, 0), out[0], out[1], out[2])
