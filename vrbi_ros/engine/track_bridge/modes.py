"""Natural modes of the track-bridge system (or of the bare girder), with each mode's kind.

The generalized eigenproblem K phi = omega^2 M phi is solved by shift-invert Lanczos
(scipy.sparse.linalg.eigsh, sigma = 0) for the lowest modes.  A mode's kind is the DOF
group holding the largest share of its kinetic energy phi_j (M phi)_j: the girder's
vertical (v, psi), lateral (w, phi), torsion (theta) or axial (u) DOFs, or the tracks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .system import TrackBridgeSystem


@dataclass(frozen=True)
class Mode:
    frequency_hz: float          # [Hz]
    kind: str                    # vertical | lateral | torsion | axial | track
    energy_share: dict           # kind -> fraction of the kinetic energy [-]
    shape: np.ndarray            # mass-normalised mode shape on the free DOFs


def natural_modes(system: TrackBridgeSystem, count: int = 10) -> list[Mode]:
    """The ``count`` lowest natural modes of ``system``, by increasing frequency."""
    if count < 1:
        raise ValueError(f"mode count must be >= 1, got {count}")
    n = system.ndof
    count = min(count, n)
    if n <= 600 or count >= n - 1:
        w2, phi = sla.eigh(system.K.toarray(), system.M.toarray(), subset_by_index=(0, count - 1))
    else:
        w2, phi = spla.eigsh(system.K.tocsc(), k=count, M=system.M.tocsc(), sigma=0.0, which="LM")
        order = np.argsort(w2)
        w2, phi = w2[order], phi[:, order]
    groups = system.dof_groups()
    modes = []
    for j in range(count):
        shape = phi[:, j] / np.sqrt(phi[:, j] @ (system.M @ phi[:, j]))
        energy = shape * (system.M @ shape)
        share = {k: float(energy[idx].sum()) for k, idx in groups.items() if idx.size}
        kind = max(share, key=share.get)
        modes.append(Mode(float(np.sqrt(max(w2[j], 0.0)) / (2 * np.pi)), kind, share, shape))
    return modes


def simply_supported_frequencies(system: TrackBridgeSystem, n: int = 1) -> dict[str, float]:
    """Closed-form n-th frequencies [Hz] of the bare simply supported girder (fork bearings):

    bending  f = (n pi / L)^2 sqrt(E I / m) / (2 pi)
    torsion  f = (n / (2 L)) sqrt(G J / I*)
    axial    f = ((2 n - 1) / (4 L)) sqrt(E A / m)    (fixed-free: u held at one bearing)
    """
    b = system.cfg.bridge
    L, E, m = b.span, b.young_modulus, b.mass_per_length
    G = E / (2 * (1 + b.poisson_ratio))
    k = n * np.pi / L
    return {
        "vertical": k**2 * np.sqrt(E * b.vertical_inertia / m) / (2 * np.pi),
        "lateral": k**2 * np.sqrt(E * b.lateral_inertia / m) / (2 * np.pi),
        "torsion": n / (2 * L) * np.sqrt(G * b.torsion_constant / b.roll_inertia_per_length),
        "axial": (2 * n - 1) / (4 * L) * np.sqrt(E * b.area / m),
    }
