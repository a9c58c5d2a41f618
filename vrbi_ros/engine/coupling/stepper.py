"""The coupled structure-vehicle system, solved exactly at every Newmark step (MODEL.md §6).

Unknowns: the structure's DOFs d (rails absolute, girder natural deformation) and each
vehicle's free DOFs q_f; the contact DOFs follow the rail, q_w = N d, with the convective
velocity and acceleration of :mod:`.contact`.  With Newmark's relations
d'' = a0 d - h_a, d' = a1 d - h_v (and alike for q_f), one step is the linear system

    [K_bar + N^T G(t)] d + N^T B q_f = r_s + N^T p_hist        (structure; G, B from the vehicle)
    D(t) d + V_bar q_f              = r_f                       (each vehicle's free DOFs)

where K_bar = K + a0 M + a1 C is the structure's constant effective stiffness.  Eliminating
q_f (V_bar is constant) leaves K_bar + U W^T with U = N^T and W^T = G - B V_bar^-1 D, a
low-rank update of rank (contact DOFs).  The Woodbury identity solves it exactly with the
fixed banded factorisation of K_bar:

    z = K_bar^-1 r,   (I + W^T K_bar^-1 U) y = W^T z,   d = z - K_bar^-1 U y

W^T K_bar^-1 U needs K_bar^-1 only among the contact DOFs; that block of the inverse is
computed once for the rail elements the wheels will cover (``prepare``) and gathered
whenever the wheels move onto other elements.  The result equals the monolithic solution
to round-off (tests compare both).

States may carry several right-hand sides (columns): gravity and ground motions in
separate columns superpose exactly, which the safety maps use.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..integration import BandedSPDSolver, NewmarkCoefficients
from .contact import TrackLine
from .vehicle_model import VehicleModel


class StructureInverse:
    """The structure's effective stiffness K_bar = K + a0 M + a1 C, factored, and its inverse
    restricted to the contact DOFs of the elements of ``line`` between x_range [m].

    Also :attr:`significant`, the element pairs whose inverse blocks exceed 1e-16 of the
    largest entry (pairs below it contribute nothing at double precision)."""

    def __init__(self, system, line: TrackLine, dt: float, x_range: tuple[float, float]):
        self.system, self.line, self.dt = system, line, float(dt)
        a0, a1 = NewmarkCoefficients(dt).a[:2]
        self.kbar = BandedSPDSolver(system.K + a0 * system.M + a1 * system.C)
        e_lo, _ = line.locate(min(x_range))
        e_hi, _ = line.locate(max(x_range))
        self.elements = (int(e_lo), int(e_hi))
        dofs = np.unique(line.element_contact_dofs[int(e_lo):int(e_hi) + 1])
        dofs = dofs[dofs >= 0]
        self.gmap = np.full(system.ndof, -1, dtype=int)
        self.gmap[dofs] = np.arange(dofs.size)
        G = np.empty((dofs.size, dofs.size))
        for start in range(0, dofs.size, 512):
            cols = dofs[start:start + 512]
            E = np.zeros((system.ndof, cols.size))
            E[cols, np.arange(cols.size)] = 1.0
            G[:, start:start + cols.size] = self.kbar.solve(E)[dofs]
        self.G = G
        self.significant = self._significant_pairs()

    def covers(self, x_lo: float, x_hi: float) -> bool:
        e_lo, _ = self.line.locate(x_lo)
        e_hi, _ = self.line.locate(x_hi)
        return self.elements[0] <= int(e_lo) and int(e_hi) <= self.elements[1]

    def _significant_pairs(self) -> np.ndarray:
        el = self.line.element_contact_dofs
        gi = np.where(el >= 0, self.gmap[np.where(el >= 0, el, 0)], -1)
        A = np.abs(self.G)
        n_el = el.shape[0]
        sig = np.zeros((n_el, n_el), dtype=bool)
        covered = np.flatnonzero((gi >= 0).any(axis=1))
        col_max = np.zeros((covered.size, A.shape[0]))
        for r, e in enumerate(covered):
            col_max[r] = A[gi[e][gi[e] >= 0]].max(axis=0)
        tol = 1e-16 * A.max()
        for e in covered:
            sig[covered, e] = col_max[:, gi[e][gi[e] >= 0]].max(axis=1) > tol
        return sig


class CoupledStepper:
    """Vehicles moving at constant speed on a track line of a track-bridge system.

    Parameters
    ----------
    system : TrackBridgeSystem
    line : TrackLine
        The elements the wheels run on (track A for trains).
    vehicle : VehicleModel
        One vehicle; ``reference_x0`` places ``len(reference_x0)`` identical copies.
    reference_x0 : (C,) float
        Reference point of each vehicle at t = 0 [m] along the track.
    speed : float
        Constant speed [m/s] (0: vehicles at rest).
    dt : float
        Time step [s].
    gravity : (k,) float
        Weight factor of gravity in each of the k state columns (e.g. [1] for one run,
        [1, 0, 0] for gravity / lateral / vertical superposition).
    t_end : float
        Last time [s] the stepper will reach (wheels must stay on the line up to then).
    inverse : StructureInverse, optional
        A factorisation and inverse block computed once and shared by runs on the same
        system and time step (the safety maps run many speeds on one system).
    """

    def __init__(self, system, line: TrackLine, vehicle: VehicleModel, reference_x0, speed: float, dt: float,
                 *, gravity=(1.0,), t_end: float, inverse: "StructureInverse | None" = None):
        self.system, self.line, self.vehicle = system, line, vehicle
        self.x0 = np.atleast_1d(np.asarray(reference_x0, dtype=float))
        if not (np.isfinite(speed) and speed >= 0):
            raise ValueError(f"speed must be >= 0 m/s, got {speed!r}")
        self.speed = float(speed)
        self.coef = NewmarkCoefficients(dt)
        self.gravity = np.atleast_1d(np.asarray(gravity, dtype=float))
        self.k = self.gravity.size
        self.n_vehicles = self.x0.size
        if not (np.isfinite(t_end) and t_end >= 0):
            raise ValueError(f"t_end must be a time >= 0 s, got {t_end!r}")
        self.t_end = float(t_end)
        # every wheel must stay on the modelled line for the whole run (checked before stepping)
        for t in (0.0, self.t_end):
            line.locate(self.wheel_x(t))
        self._split_vehicle()
        xs = np.concatenate([self.wheel_x(0.0).ravel(), self.wheel_x(self.t_end).ravel()])
        if inverse is None:
            inverse = StructureInverse(system, line, dt, (xs.min(), xs.max()))
        elif inverse.dt != dt or inverse.system is not system or not inverse.covers(xs.min(), xs.max()):
            raise ValueError("the shared structure inverse does not match this system, step or track range")
        self.inverse = inverse
        self._kbar, self._G, self._gmap, self._significant = inverse.kbar, inverse.G, inverse.gmap, inverse.significant
        self.t = 0.0
        self.n_steps = 0
        n, k, C = system.ndof, self.k, self.n_vehicles
        self.d, self.dd, self.ddd = np.zeros((n, k)), np.zeros((n, k)), np.zeros((n, k))
        nf = self.free.size
        self.qf, self.qfd, self.qfdd = np.zeros((C, nf, k)), np.zeros((C, nf, k)), np.zeros((C, nf, k))
        self._static_equilibrium()
        self._cache_key = None

    # ------------------------------------------------------------------ set-up
    def wheel_x(self, t: float) -> np.ndarray:
        """(C, nw) track coordinate [m] of every wheel at time t [s]."""
        return self.x0[:, None] + self.speed * t + self.vehicle.wheel_offsets[None, :]

    def _split_vehicle(self) -> None:
        v = self.vehicle
        f, c = v.free, v.contact.ravel()
        self.free, self.cdofs = f, c
        M, Cm, K = v.mass, v.damping, v.stiffness
        self.Mff, self.Cff, self.Kff = M[np.ix_(f, f)], Cm[np.ix_(f, f)], K[np.ix_(f, f)]
        self.Cfw, self.Kfw = Cm[np.ix_(f, c)], K[np.ix_(f, c)]
        self.Cwf, self.Kwf = Cm[np.ix_(c, f)], K[np.ix_(c, f)]
        self.Mww, self.Cww, self.Kww = M[np.ix_(c, c)], Cm[np.ix_(c, c)], K[np.ix_(c, c)]
        self.gf, self.gw = v.gravity_load[f], v.gravity_load[c]
        a0, a1 = self.coef.a[:2]
        s = self.speed
        self.Vbar_inv = np.linalg.inv(self.Kff + a0 * self.Mff + a1 * self.Cff)
        B = self.Kwf + a1 * self.Cwf
        BV = B @ self.Vbar_inv
        self.BV = BV
        self.A0 = a0 * self.Mww + a1 * self.Cww + self.Kww - BV @ (self.Kfw + a1 * self.Cfw)
        self.A1 = s * (2 * a1 * self.Mww + self.Cww) - s * BV @ self.Cfw
        self.A2 = s**2 * self.Mww
        nc_, nw_, nk_ = c.size, v.contact.shape[0], v.contact.shape[1]
        self._A_stack = np.concatenate([A.reshape(nc_, nw_, nk_) for A in (self.A0, self.A1, self.A2)],
                                       axis=2).transpose(1, 0, 2)          # (nw, nc, 3 nk)
        self._Kfw_eff = self.Kfw + a1 * self.Cfw
        self.nw, self.nk = v.contact.shape
        self.field_index = v.field_index

    def _static_equilibrium(self) -> None:
        """Coupled static state under gravity at t = 0 (monolithic sparse solve)."""
        if not np.any(self.gravity):
            return
        rows = self._rows(0.0)
        Nmat = self._n_matrix(rows.N, rows.dofs)           # (C*nc, ndof)
        C, nf = self.n_vehicles, self.free.size
        Kww = sp.block_diag([self.Kww] * C)
        Kwf = sp.block_diag([self.Kwf] * C)
        Kff = sp.block_diag([self.Kff] * C)
        A = sp.bmat([[self.system.K + Nmat.T @ Kww @ Nmat, Nmat.T @ Kwf],
                     [Kwf.T @ Nmat, Kff]], format="csc")
        rhs = np.concatenate([Nmat.T @ np.tile(self.gw, C), np.tile(self.gf, C)])
        x = spla.spsolve(A, rhs)
        d, qf = x[:self.system.ndof], x[self.system.ndof:].reshape(C, nf)
        self.d += d[:, None] * self.gravity[None, :]
        self.qf += qf[:, :, None] * self.gravity[None, None, :]

    # ------------------------------------------------------------------ kinematics
    def _rows(self, t: float):
        rows = self.line.rows(self.wheel_x(t))
        fi = self.field_index
        return type(rows)(rows.element, rows.dofs, rows.N[..., fi, :], rows.dN[..., fi, :], rows.d2N[..., fi, :])

    def _n_matrix(self, N: np.ndarray, dofs: np.ndarray) -> sp.csr_matrix:
        """Sparse (C*nc, ndof) interpolation matrix of the contact DOFs at one instant."""
        C, nw, nk, _ = N.shape
        r = np.repeat(np.arange(C * nw * nk), 10)
        c = np.repeat(dofs.reshape(C, nw, 1, 10), nk, axis=2).ravel()
        return sp.csr_matrix((N.ravel(), (r, c)), shape=(C * nw * nk, self.system.ndof))

    def _interp(self, N: np.ndarray, dofs: np.ndarray, x: np.ndarray) -> np.ndarray:
        """N x at the contact points: (C, nc, k) from structure state x (ndof, k)."""
        return np.matmul(N, x[dofs]).reshape(self.n_vehicles, -1, x.shape[1])   # (C, nw, nk, 10) @ (C, nw, 10, k)

    def _scatter(self, N: np.ndarray, dofs: np.ndarray, y: np.ndarray) -> np.ndarray:
        """N^T y: nodal forces (ndof, k) of generalized contact-DOF forces y (C, nc, k)."""
        C, nw, nk, _ = N.shape
        k = y.shape[-1]
        contrib = np.matmul(N.swapaxes(-1, -2), y.reshape(C, nw, nk, k)).reshape(-1, k)
        idx = dofs.reshape(-1)
        n = self.system.ndof
        return np.stack([np.bincount(idx, weights=contrib[:, j], minlength=n) for j in range(k)], axis=1)

    # ------------------------------------------------------------------ stepping
    def step(self, acc: np.ndarray, vel: np.ndarray, disp: np.ndarray) -> None:
        """Advance one step; ``acc``, ``vel``, ``disp`` [m/s^2, m/s, m] of the ground at t + dt,
        each (3, k) (or (3,) for one column), engine frame."""
        a0, a1, a2, a3, a4, a5 = self.coef.a
        dt, s, k = self.coef.dt, self.speed, self.k
        acc, vel, disp = (np.asarray(g, dtype=float).reshape(3, -1) for g in (acc, vel, disp))
        if acc.shape[1] != k:
            acc, vel, disp = (np.broadcast_to(g, (3, k)) for g in (acc, vel, disp))
        t1 = self.t + dt
        if t1 > self.t_end + 1e-9:
            raise RuntimeError(f"step to t = {t1:.6g} s is past the prepared end t_end = {self.t_end:.6g} s")
        rows = self._rows(t1)
        N, dN, d2N, dofs = rows.N, rows.dN, rows.d2N, rows.dofs
        self._rows_now_elements = rows.element
        sysm = self.system
        h_a = a0 * self.d + a2 * self.dd + a3 * self.ddd
        h_v = a1 * self.d + a4 * self.dd + a5 * self.ddd
        r_s = sysm.seismic_force(acc, vel, disp) + sysm.M @ h_a + sysm.C @ h_v
        haf = a0 * self.qf + a2 * self.qfd + a3 * self.qfdd
        hvf = a1 * self.qf + a4 * self.qfd + a5 * self.qfdd
        N_ha, N_hv, dN_hv = self._interp(N, dofs, h_a), self._interp(N, dofs, h_v), self._interp(dN, dofs, h_v)
        g = self.gravity[None, None, :]
        r_f = self.gf[None, :, None] * g + self.Mff @ haf + self.Cff @ hvf + self.Cfw @ N_hv
        p_hist = (self.Mww @ (N_ha + 2 * s * dN_hv) + self.Cww @ N_hv + self.Cwf @ hvf
                  + self.gw[None, :, None] * g)
        y_rhs = p_hist - self.BV @ r_f
        z = self._kbar.solve(r_s + self._scatter(N, dofs, y_rhs))
        W = self._w_rows(N, dN, d2N)                                  # (C, nc, nw, 10)
        C_, nw_ = self.n_vehicles, self.nw
        Wz = np.matmul(W.reshape(C_, -1, nw_ * 10), z[dofs].reshape(C_, nw_ * 10, k)).reshape(-1, k)
        S = self._interface_matrix(W, N, dofs)
        y = np.linalg.solve(S, Wz).reshape(self.n_vehicles, -1, k)
        d1 = z - self._kbar.solve(self._scatter(N, dofs, y))
        N_d1, dN_d1 = self._interp(N, dofs, d1), self._interp(dN, dofs, d1)
        D_d1 = self._Kfw_eff @ N_d1 + s * (self.Cfw @ dN_d1)
        qf1 = self.Vbar_inv @ (r_f - D_d1)
        # Newmark updates (structure and vehicles alike)
        gam = self.coef.gamma
        d_acc = a0 * (d1 - self.d) - a2 * self.dd - a3 * self.ddd
        self.dd = self.dd + dt * ((1 - gam) * self.ddd + gam * d_acc)
        self.ddd, self.d = d_acc, d1
        q_acc = a0 * (qf1 - self.qf) - a2 * self.qfd - a3 * self.qfdd
        self.qfd = self.qfd + dt * ((1 - gam) * self.qfdd + gam * q_acc)
        self.qfdd, self.qf = q_acc, qf1
        self.t = t1
        self.n_steps += 1
        self._rows_now = rows

    def _w_rows(self, N, dN, d2N) -> np.ndarray:
        """W^T rows per vehicle: (C, nc, nw, 10) = A0 N + A1 N' + A2 N'' (block structure of N)."""
        R = np.concatenate([N, dN, d2N], axis=2).swapaxes(0, 1)            # (nw, C, 3nk, 10)
        out = np.matmul(self._A_stack[:, None], R)                          # (nw, C, nc, 10)
        return out.transpose(1, 2, 0, 3)

    def _interface_matrix(self, W, N, dofs) -> np.ndarray:
        """I + W^T K_bar^-1 U for the current contact elements (C*nc square).

        Only wheel pairs whose elements are coupled in K_bar^-1 above round-off
        (:attr:`_significant`) contribute; the others' blocks are below 1e-16 of the
        largest entry (the rails' dynamic influence dies out within tens of metres on the
        roadbed), so leaving them out changes nothing at double precision.
        """
        C, nw, nk = self.n_vehicles, self.nw, self.nk
        elements = self._rows_now_elements
        key = elements.tobytes()
        if key != self._cache_key:
            e = elements.reshape(-1)
            pi, pj = np.nonzero(self._significant[np.ix_(e, e)])
            gi = self._gmap[dofs.reshape(-1, 10)]
            car_i = pi // nw
            order = np.lexsort((pj, car_i))                  # group pairs by (row car, column wheel)
            pi, pj, car_i = pi[order], pj[order], car_i[order]
            new = np.ones(pi.size, dtype=bool)
            new[1:] = (car_i[1:] != car_i[:-1]) | (pj[1:] != pj[:-1])
            starts = np.flatnonzero(new)
            self._pairs = (pj, car_i, pi % nw, starts, car_i[starts], pj[starts])
            self._Gblocks = self._G[gi[pi][:, :, None], gi[pj][:, None, :]]      # (P, 10, 10)
            self._cache_key = key
        pj, car_i, wheel_i, starts, u_car, u_wheel = self._pairs
        Nw = N.reshape(C * nw, nk, 10)
        T = np.matmul(self._Gblocks, Nw[pj].swapaxes(1, 2))                      # (P, 10, nk)
        Wi = W.transpose(0, 2, 1, 3)[car_i, wheel_i]                             # (P, nc, 10)
        blocks = np.add.reduceat(np.matmul(Wi, T), starts, axis=0)               # (U, nc, nk)
        S4 = np.zeros((C, nw * nk, C * nw, nk))
        S4[u_car, :, u_wheel, :] = blocks
        S = S4.reshape(C * nw * nk, C * nw * nk)
        S[np.diag_indices_from(S)] += 1.0
        return S

    # ------------------------------------------------------------------ outputs
    def vehicle_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full vehicle states (k, C, n): displacement, velocity, acceleration of every DOF,
        the contact DOFs from the rail at the current contact points."""
        rows = getattr(self, "_rows_now", None) or self._rows(self.t)
        N, dN, d2N, dofs = rows.N, rows.dN, rows.d2N, rows.dofs
        s = self.speed
        qw = self._interp(N, dofs, self.d)
        qwd = self._interp(N, dofs, self.dd) + s * self._interp(dN, dofs, self.d)
        qwdd = (self._interp(N, dofs, self.ddd) + 2 * s * self._interp(dN, dofs, self.dd)
                + s**2 * self._interp(d2N, dofs, self.d))
        n = self.vehicle.mass.shape[0]
        out = []
        for qf, qw_ in ((self.qf, qw), (self.qfd, qwd), (self.qfdd, qwdd)):
            q = np.zeros((self.n_vehicles, n, self.k))
            q[:, self.free] = qf
            q[:, self.cdofs] = qw_
            out.append(np.moveaxis(q, 2, 0))
        return tuple(out)
