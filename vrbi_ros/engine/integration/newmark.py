"""Newmark-beta stepper for M a + C v + K d = f(t) (Yang & Wu 2002 section 4).

Average acceleration (gamma = 1/2, beta = 1/4) by default: unconditionally stable,
second-order accurate, and energy-conserving for undamped linear systems.  The
effective stiffness K + a0 M + a1 C is factored once; each :meth:`Newmark.step`
costs one banded back-substitution and two sparse products.  States may carry
several right-hand sides at once (arrays of shape (n, k)), as the maps use by
superposition of gravity, lateral and vertical ground motion.

Interface after scipy.integrate's OdeSolver: the stepper keeps ``t``, ``n_steps``,
``status`` ("running" / "failed") and ``message``; :meth:`step` returns the new state.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .banded import BandedSPDSolver


@dataclass(frozen=True)
class NewmarkCoefficients:
    """The integration constants a0..a5 of Newmark's method for step ``dt`` [s]."""

    dt: float
    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self):
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"time step must be a positive finite number of seconds, got {self.dt!r}")
        if not (self.gamma >= 0.5 and self.beta >= 0.25 * (0.5 + self.gamma) ** 2):
            raise ValueError(f"Newmark parameters beta={self.beta}, gamma={self.gamma} are not "
                             "unconditionally stable (need gamma >= 1/2, beta >= (1/2 + gamma)^2 / 4)")

    @functools.cached_property
    def a(self) -> tuple[float, ...]:
        b, g, dt = self.beta, self.gamma, self.dt
        return (1 / (b * dt**2), g / (b * dt), 1 / (b * dt), 1 / (2 * b) - 1, g / b - 1, dt / 2 * (g / b - 2))


class Newmark:
    """Step M a + C v + K d = f forward in time with Newmark's method.

    Parameters
    ----------
    M, C, K : sparse or dense (n, n)
        Mass, damping and stiffness; K + a0 M + a1 C must be symmetric positive definite.
    dt : float
        Time step [s].
    d0, v0 : array (n,) or (n, k), optional
        Initial displacement and velocity (zero by default).
    f0 : array, optional
        Load at t0; the initial acceleration solves M a0 = f0 - C v0 - K d0.
    t0 : float
        Initial time [s].
    beta, gamma : float
        Newmark parameters (average acceleration by default).
    """

    def __init__(self, M, C, K, dt: float, *, d0=None, v0=None, f0=None, t0: float = 0.0,
                 beta: float = 0.25, gamma: float = 0.5, shape: tuple | None = None):
        self.coef = NewmarkCoefficients(dt, beta, gamma)
        self.M, self.C, self.K = (sp.csr_matrix(A) for A in (M, C, K))
        n = self.M.shape[0]
        if not (self.C.shape == self.K.shape == (n, n)):
            raise ValueError(f"M, C, K must have the same square shape, got {self.M.shape}, {self.C.shape}, {self.K.shape}")
        shape = shape or (np.shape(d0) if d0 is not None else np.shape(f0) if f0 is not None else (n,))
        self.d = np.zeros(shape) if d0 is None else np.array(d0, dtype=float)
        self.v = np.zeros(shape) if v0 is None else np.array(v0, dtype=float)
        for name, x in (("d0", self.d), ("v0", self.v)):
            if x.shape[0] != n or not np.all(np.isfinite(x)):
                raise ValueError(f"{name} must be finite with {n} rows, got shape {x.shape}")
        if f0 is None:
            f0 = np.zeros(shape)
        a0 = self.coef.a[0]
        a1 = self.coef.a[1]
        self._solver = BandedSPDSolver(self.K + a0 * self.M + a1 * self.C)
        rhs = np.asarray(f0, dtype=float) - self.C @ self.v - self.K @ self.d
        self.a = BandedSPDSolver(self.M).solve(rhs) if np.any(rhs) else np.zeros(shape)
        self.t = float(t0)
        self.n_steps = 0
        self.status = "running"
        self.message = ""

    @property
    def dt(self) -> float:
        return self.coef.dt

    def effective_rhs(self, f_next: np.ndarray) -> np.ndarray:
        """Right-hand side of K_eff d_{n+1} = f_{n+1} + M(...) + C(...)."""
        a0, a1, a2, a3, a4, a5 = self.coef.a
        return (f_next + self.M @ (a0 * self.d + a2 * self.v + a3 * self.a)
                + self.C @ (a1 * self.d + a4 * self.v + a5 * self.a))

    def advance(self, d_next: np.ndarray) -> None:
        """Accept d_{n+1} and update acceleration, velocity and time (Newmark's formulas)."""
        a0, _, a2, a3, _, _ = self.coef.a
        a_next = a0 * (d_next - self.d) - a2 * self.v - a3 * self.a
        self.v = self.v + self.dt * ((1 - self.coef.gamma) * self.a + self.coef.gamma * a_next)
        self.a = a_next
        self.d = d_next
        self.t += self.dt
        self.n_steps += 1

    def solve_effective(self, rhs: np.ndarray) -> np.ndarray:
        """Apply K_eff^-1 (the fixed factorisation) to ``rhs``."""
        return self._solver.solve(rhs)

    def step(self, f_next: np.ndarray) -> np.ndarray:
        """Advance one step under the load ``f_next`` at t + dt; returns the new displacement."""
        if self.status != "running":
            raise RuntimeError(f"stepper is {self.status}: {self.message}")
        f_next = np.asarray(f_next, dtype=float)
        d_next = self.solve_effective(self.effective_rhs(f_next))
        if not np.all(np.isfinite(d_next)):
            self.status, self.message = "failed", f"non-finite displacement at t = {self.t + self.dt:.6g} s"
            raise FloatingPointError(self.message)
        self.advance(d_next)
        return self.d

    def energy(self) -> np.ndarray:
        """Kinetic plus strain energy [J]: v^T M v / 2 + d^T K d / 2 (per right-hand side)."""
        return 0.5 * np.sum(self.v * (self.M @ self.v), axis=0) + 0.5 * np.sum(self.d * (self.K @ self.d), axis=0)
