"""The coupled structure-vehicle system, solved exactly at every Newmark step (Yang & Wu 2002 section 4).

Unknowns: the structure's DOFs d (rails absolute, girder natural deformation) and each
vehicle's free DOFs q_f; the contact DOFs follow the rail, q_w = N d, with the convective
velocity and acceleration of :mod:`.contact`.  With Newmark's relations
d'' = a0 d - h_a, d' = a1 d - h_v (and alike for q_f), one step is the linear system

    [K_bar + N^T G(t)] d + N^T B q_f = r_s + N^T p_hist        (structure; G, B from the vehicle)
    D(t) d + V_bar q_f              = r_f                       (each vehicle's free DOFs)

where K_bar = K + a0 M + a1 C is the structure's constant effective stiffness and
r_s = M h_a + C h_v + F_a u_g'' + F_v u_g' + F_d u_g.  Eliminating q_f (V_bar is
constant) leaves K_bar + U W^T with U = N^T and W^T = G - B V_bar^-1 D, a low-rank update
of rank (contact DOFs), and the right-hand side r_s + N^T y_rhs with
y_rhs = p_hist - B V_bar^-1 r_f.  The Woodbury identity solves it exactly with the fixed
factorisation of K_bar:

    z = K_bar^-1 (r_s + N^T y_rhs),   (I + W^T K_bar^-1 U) y = W^T z,
    d = K_bar^-1 (r_s + N^T (y_rhs - y))          (= z - K_bar^-1 U y)

W^T K_bar^-1 U needs K_bar^-1 only among the contact DOFs; its blocks between the rail
elements the wheels cover are computed once (:class:`StructureInverse`) and gathered
whenever the wheels move onto other elements, and the interface matrix, block-banded
(vehicles couple to their neighbours only), is solved by a banded LU.  The correction
K_bar^-1 U y of a load on the wheels' DOFs is solved on a window of rows around the train
only (:class:`Window`, block elimination of the rows outside).  The result equals the
monolithic solution to round-off (tests compare both).

Only the structure's connected components that carry load are stepped
(:class:`StructurePart`): K, M and C couple no two components, so a component that no
wheel touches and no ground-motion direction of the run loads stays exactly at rest (the
rails' and girder's axial DOFs under a ground motion without a longitudinal component).
A ground sample that moves such a component brings it in (its state is zero until then).

The state is kept as (d, h_a, h_v): the displacement and the history terms of the step
that produced it, from which d'' = a0 d - h_a and d' = a1 d - h_v (Newmark's relations).
The next step's history follows from it in one product,

    h_a+ = a0 d + a2 d' + a3 d'' = (a0 + a1 a2 + a0 a3) d - a3 h_a - a2 h_v
    h_v+ = a1 d + a4 d' + a5 d'' = (a1 + a1 a4 + a0 a5) d - a5 h_a - a4 h_v

and its right-hand side r_s = [M | C | F] [h_a+; h_v+; u_g''; u_g'; u_g] in one sparse
product; the same holds for the vehicles' free DOFs.

States may carry several right-hand sides (columns): gravity and ground motions in
separate columns superpose exactly, which the safety maps use.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
from scipy.linalg.lapack import dgbsv

from ..integration import BandedSPDSolver, NewmarkCoefficients
from ..integration import kernels
from ..integration.banded import MULTI_RHS
from .contact import TrackLine, shape_coefficients, shape_rows
from .vehicle_model import VehicleModel

#: entries of K_bar^-1 below this fraction of its largest one contribute nothing at double precision
NEGLIGIBLE = 1e-16
#: windows of the Woodbury correction (:class:`Window`) start and end on multiples of this many rows
WINDOW_GRID = 128
#: windows kept per structure part (the most recently used; a train moves on, the next run comes back)
WINDOWS_KEPT = 8


def seismic_matrices(system) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The seismic load matrices a coupled run steps with: the zoned ones (n, G) of a
    track-bridge system (non-uniform support motion, every zone its own ground), or the
    uniform (n, 3) ones of a system without zones."""
    if hasattr(system, "F_a_zones"):
        return system.F_a_zones, system.F_v_zones, system.F_d_zones
    return system.F_a, system.F_v, system.F_d


def _solve(solver: BandedSPDSolver, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """A^-1 b for b (n, k), by the substitution that is faster for k columns (into ``out``
    (n, k) C-ordered if given)."""
    if b.shape[1] >= MULTI_RHS:
        return solver.solve_multi(b, out=out)
    x = solver.solve(b)
    if out is None:
        return x
    out[...] = x
    return out


class StructurePart:
    """The structure restricted to a union of its connected components.

    Attributes
    ----------
    components : frozenset of the component labels kept
    dofs : (n,) int, the structure DOFs kept, ascending (the banded order is kept)
    index : (ndof,) int, position of each structure DOF in the part (-1 if not kept)
    K : sparse (n, n), the stiffness among the kept DOFs
    kbar : BandedSPDSolver of K_bar = K + a0 M + a1 C among the kept DOFs (:meth:`solve`)
    history : sparse (n, 2 n + 3 G) CSC, [M | C | F_a F_v F_d] with the zoned seismic
        matrices (G ground inputs: 3 components of each zone of
        :data:`~vrbi_ros.engine.track_bridge.system.ZONES`): one product with the stacked
        [h_a; h_v; u_g''; u_g'; u_g] gives a step's right-hand side r_s
    """

    def __init__(self, system, components: frozenset, labels: np.ndarray, coef: NewmarkCoefficients):
        self.components = components
        self.dofs = np.flatnonzero(np.isin(labels, list(components)))
        self.n = self.dofs.size
        self.index = np.full(system.ndof, -1, dtype=int)
        self.index[self.dofs] = np.arange(self.n)
        a0, a1 = coef.a[:2]
        M, C, K = (sp.csr_matrix(A)[self.dofs][:, self.dofs] for A in (system.M, system.C, system.K))
        self.K = K
        self._A = (K + a0 * M + a1 * C).tocsr()
        self.kbar = BandedSPDSolver(self._A)
        F = np.hstack(seismic_matrices(system))[self.dofs]
        self.history = sp.hstack([M, C, sp.csr_matrix(F)], format="csc")          # CSC: the faster product here
        self._windows = OrderedDict()

    def solve(self, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """K_bar^-1 b for b (n, k) (into ``out`` if given)."""
        return _solve(self.kbar, b, out)

    def window(self, first: int, last: int) -> "Window | None":
        """A :class:`Window` holding rows first..last (on the ``WINDOW_GRID``; the last
        ``WINDOWS_KEPT`` are kept), or None if it would hold most of the part (it would save
        little over a solve on all rows)."""
        t0 = WINDOW_GRID * (first // WINDOW_GRID)
        t1 = min(self.n, WINDOW_GRID * (last // WINDOW_GRID + 2))
        if t1 - t0 > 0.75 * self.n:
            return None
        key = (t0, t1)
        if key in self._windows:
            self._windows.move_to_end(key)
        else:
            self._windows[key] = Window(self._A, t0, t1)
            if len(self._windows) > WINDOWS_KEPT:
                self._windows.popitem(last=False)
        return self._windows[key]


class Window:
    """K_bar^-1 of a load on the rows T = t0:t1 only, by block elimination of the rows O
    outside (exact): with A = K_bar,

        K_bar^-1 [0; b] = [-Phi c_e; c],   c = S^-1 b,   S = A_TT - A_TO A_OO^-1 A_OT,

    S being the Schur complement of A_OO (the TT block of K_bar^-1 is S^-1) and
    Phi = A_OO^-1 A_Oe.  A (symmetric, banded) couples O only to the few rows e of T next to
    its ends, and A_OO is two independent bands (before and after T), so S is A_TT changed
    in its corner blocks only (banded, SPD) and Phi has as many columns as e has rows.
    Phi decays away from the window; its rows whose entries are all below NEGLIGIBLE / m
    (m: rows of e) of its largest are dropped: each changes the result by less than
    NEGLIGIBLE max|Phi| max|c|.  The Woodbury correction K_bar^-1 U y of a step, whose load
    lies on the wheels' DOFs, then costs a solve on the window's rows instead of all rows.

    Attributes
    ----------
    t0, t1 : the window's rows
    edge : (m,) rows of T (counted from t0) coupled to O
    rows : (p,) rows of O where Phi is not negligible; phi (p, m) those rows of Phi
    """

    def __init__(self, A: sp.csr_matrix, t0: int, t1: int):
        self.t0, self.t1 = t0, t1
        n = A.shape[0]
        T = slice(t0, t1)
        sides = [s for s in (slice(0, t0), slice(t1, n)) if s.stop > s.start]
        # (unsigned: the compiled correction indexes with it without checks for negative wrap-around)
        self.edge = np.unique(np.concatenate([sp.find(A[s, T])[1] for s in sides])).astype(np.uint32)
        phi, rows = [], []
        correction = np.zeros((self.edge.size, self.edge.size))
        for s in sides:
            coupling = A[s, T][:, self.edge]                                   # A_Oe of this side
            phi_s = _solve(BandedSPDSolver(A[s, s]), coupling.toarray())
            correction += coupling.T @ phi_s
            phi.append(phi_s)
            rows.append(np.arange(s.start, s.stop))
        e = np.repeat(self.edge, self.edge.size), np.tile(self.edge, self.edge.size)
        self.schur = BandedSPDSolver(A[T, T] - sp.csr_matrix((correction.ravel(), e), shape=(t1 - t0, t1 - t0)))
        phi, rows = np.vstack(phi), np.concatenate(rows)
        keep = np.abs(phi).max(axis=1) > NEGLIGIBLE / self.edge.size * np.abs(phi).max()
        self.rows, self.phi = rows[keep], phi[keep]

    def correct(self, d: np.ndarray, b: np.ndarray) -> None:
        """d -= K_bar^-1 [0; b] for a load b (t1 - t0, k) on the window's rows."""
        c = _solve(self.schur, b)
        d[self.t0:self.t1] -= c
        d[self.rows] += self.phi @ c[self.edge]


class StructureInverse:
    """The structure's effective stiffness K_bar = K + a0 M + a1 C, factored on the parts
    a run needs (:meth:`part`), and its inverse among the contact DOFs of the elements of
    ``line`` between x_range [m].

    The inverse is kept in a band of element pairs up to :attr:`band` elements apart:
    ``blocks[band + delta, rep[e]] = K_bar^-1[dofs(e), dofs(e + delta)]`` (10 x 10, elements
    e counted from the first covered one), with extra zero blocks at ``delta = band + 1``
    for the pairs out of the band.  Elements whose blocks are bit for bit the same share
    one stored set (:attr:`rep`: which one holds each element's): on a uniform stretch of
    track far from its ends and from the bridge every element sees the same K_bar^-1 to the
    last bit (the factor of a banded Toeplitz stretch repeats itself, and the entries the
    ends would change are below the negligible size), so the 890 elements of the default
    moving train's line store 170 sets (10.9 MB instead of 57 MB), and a train on such a
    stretch reads the same few blocks however far it moves.  :attr:`band` is the largest
    distance of an element pair with an entry above ``NEGLIGIBLE`` times the largest
    entry (:attr:`significant`): farther pairs contribute nothing at double precision
    (the rails' dynamic influence dies out within tens of metres on the roadbed and across
    the span).  For the same reason the negligible entries within the band are stored as
    exact zeros (they would only carry the solve's round-off noise, down to subnormal
    numbers that slow every product they enter).
    """

    def __init__(self, system, line: TrackLine, dt: float, x_range: tuple[float, float]):
        self.system, self.line, self.dt = system, line, float(dt)
        self.coef = NewmarkCoefficients(dt)
        e_lo, _ = line.locate(min(x_range))
        e_hi, _ = line.locate(max(x_range))
        self.elements = (int(e_lo), int(e_hi))
        pattern = abs(system.K) + abs(system.M) + abs(system.C)
        _, self._labels = csgraph.connected_components(pattern, directed=False)
        el = line.element_contact_dofs[int(e_lo):int(e_hi) + 1]
        self._contact = frozenset(self._labels[el[el >= 0]].tolist())
        # components loaded by each ground direction (x, y, z) of any zone through F_a, F_v, F_d
        F_a, F_v, F_d = seismic_matrices(system)
        loaded = ((F_a != 0) | (F_v != 0) | (F_d != 0)).reshape(system.ndof, -1, 3).any(axis=1)
        self.n_inputs = F_a.shape[1]
        self.loads = tuple(frozenset(self._labels[loaded[:, j]].tolist()) for j in range(3))
        self._parts = {}
        self.band, self.rep, self.blocks, self.significant = self._invert(self.part(()), el)

    def covers(self, x_lo: float, x_hi: float) -> bool:
        e_lo, _ = self.line.locate(x_lo)
        e_hi, _ = self.line.locate(x_hi)
        return self.elements[0] <= int(e_lo) and int(e_hi) <= self.elements[1]

    def part(self, directions) -> StructurePart:
        """The part holding every contact DOF and the components loaded by the ground
        directions ``directions`` (indices 0, 1, 2 for x, y, z); built once per set."""
        comps = self._contact.union(*(self.loads[j] for j in directions))
        if comps not in self._parts:
            self._parts[comps] = StructurePart(self.system, comps, self._labels, self.coef)
        return self._parts[comps]

    def _invert(self, part: StructurePart, el: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """K_bar^-1 among the contact DOFs of the covered elements ``el`` (n_el, 10), then
        the band of element-pair blocks that holds every non-negligible entry.  Returns the
        band, the stored set of each element (n_el,) int64, the distinct sets of blocks
        (2 band + 2, n_rep, 10, 10) and which of them hold an entry above the negligible
        size (2 band + 2, n_rep)."""
        dofs = np.unique(el[el >= 0])
        cols = part.index[dofs]
        G = np.empty((dofs.size, dofs.size))
        for start in range(0, dofs.size, 512):
            c = cols[start:start + 512]
            E = np.zeros((part.n, c.size))
            E[c, np.arange(c.size)] = 1.0
            G[:, start:start + c.size] = part.solve(E)[cols]
        live = el >= 0
        loc = np.where(live, np.searchsorted(dofs, el), 0)           # position of each element DOF in G
        n_el = el.shape[0]
        tol = NEGLIGIBLE * max(G.max(), -G.min())
        band = 0
        for e in range(n_el):
            col_max = np.abs(G[loc[e][live[e]]]).max(axis=0)            # largest entry per column in e's rows
            significant = np.flatnonzero(np.where(live, col_max[loc], 0.0).max(axis=1) > tol)
            band = max(band, int(np.abs(significant - e).max(initial=0)))
        blocks = np.zeros((2 * band + 2, n_el, 10, 10))
        for delta in range(-band, band + 1):
            e = np.arange(max(0, -delta), min(n_el, n_el - delta))      # partner e + delta on the line
            blk = G[loc[e][:, :, None], loc[e + delta][:, None, :]]
            blocks[band + delta, e] = blk * (live[e][:, :, None] & live[e + delta][:, None, :])
        blocks[np.abs(blocks) <= tol] = 0.0              # negligible entries (and the solve's round-off noise)
        # elements with bit-identical blocks share one stored set (the first of them)
        first, rep = {}, np.empty(n_el, dtype=np.int64)
        for e in range(n_el):
            rep[e] = first.setdefault(blocks[:, e].tobytes(), len(first))
        keep = np.unique(rep, return_index=True)[1]
        blocks = np.ascontiguousarray(blocks[:, keep])
        return band, rep, blocks, blocks.any(axis=(2, 3))


@dataclass
class _Coupling:
    """Which vehicles and wheels the interface matrix couples (for one set of significant pairs).

    pair_wheel : (C, P2) for each vehicle c, the wheels j it couples to (padding, for a vehicle
        coupling to fewer wheels: any, its blocks go to the trash entry)
    kl, ku, positions, diagonal : banded storage of the interface matrix (LAPACK dgbsv):
        flat positions of its blocks (C, P2, nk, nc) and of its diagonal in a Fortran-ordered
        (2 kl + ku + 1, C nc) array plus one trash entry (for the padding pairs)
    """

    pair_wheel: np.ndarray
    kl: int
    ku: int
    positions: np.ndarray
    diagonal: np.ndarray


@dataclass
class _Pattern:
    """What one set of wheel elements fixes (rebuilt when a wheel moves onto another element).

    rows : (C nw 10,) positions in the part of every wheel's contact DOFs (wheel-major)
    rows_h : (2 C nw 10,) their rows in the buffer [d; h_a; h_v; ...] for h_a and h_v
    unique : the wheels share no DOF (scatters may use plain fancy indexing)
    mask : (C, nw, 1, 10) 1 / 0 for free / fixed contact DOFs, or None if all are free
    coupling : the vehicles and wheels the interface matrix couples
    block : (C P2, nw) for each vehicle c and each of the P2 wheels j it couples to, the blocks
        K_bar^-1[DOFs of j, DOFs of c's wheels] (flat index into the inverse's blocks: a zero block
        for a pair out of the band; any for a padding pair, whose entries go to the trash entry)
    window : the :class:`Window` holding the wheels' DOFs (None: solve on all rows)
    window_rows : (C nw 10,) the rows of the wheels' contact DOFs in the window
    columns : (C P2, 10, nw 10) those blocks gathered (built on first use: :meth:`CoupledStepper._interface_blocks`)
    """

    rows: np.ndarray
    rows_h: np.ndarray
    unique: bool
    mask: np.ndarray | None
    coupling: _Coupling
    block: np.ndarray
    window: Window | None
    window_rows: np.ndarray | None
    columns: np.ndarray | None = None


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
        self.x0 = np.ascontiguousarray(np.atleast_1d(np.asarray(reference_x0, dtype=float)))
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
        self.t = 0.0
        self.n_steps = 0
        a = self.coef.a
        self._next_history = np.array([[a[0] + a[1] * a[2] + a[0] * a[3], -a[3], -a[2]],
                                       [a[1] + a[1] * a[4] + a[0] * a[5], -a[5], -a[4]]])   # from [d; h_a; h_v]
        self._shape = shape_coefficients(line.h)[:, :, self.field_index, :]          # (4, 3, nk, 10)
        self._Q = np.zeros((3, self.n_vehicles, self.free.size, self.k))           # q_f, h_af, h_vf
        self._part = None
        self._work = None
        self._use_part(inverse.part(()))
        self._static_equilibrium()
        self._qw = self._contact_state()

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
        BV = (self.Kwf + a1 * self.Cwf) @ self.Vbar_inv
        self.A0 = a0 * self.Mww + a1 * self.Cww + self.Kww - BV @ (self.Kfw + a1 * self.Cfw)
        self.A1 = s * (2 * a1 * self.Mww + self.Cww) - s * BV @ self.Cfw
        self.A2 = s**2 * self.Mww
        self.nw, self.nk = v.contact.shape
        nc, nf = c.size, f.size
        # [A0 A1 A2] split by wheel: W^T of wheel w = [A0 A1 A2]_w [N; N'; N''] (kept transposed)
        self._A_stack = np.concatenate([A.reshape(nc, self.nw, self.nk) for A in (self.A0, self.A1, self.A2)],
                                       axis=2).transpose(1, 2, 0).copy()             # (nw, 3 nk, nc)
        # [r_f; y_rhs] = R_hist @ [N h_a; N h_v; N' h_v; h_af; h_vf] + g_hist * gravity, with
        #   r_f   = M_ff h_af + C_ff h_vf + C_fw N h_v + g_f
        #   y_rhs = M_ww (N h_a + 2 v N' h_v) + C_ww N h_v + C_wf h_vf + g_w - B V_bar^-1 r_f
        Z = np.zeros
        rf = np.hstack([Z((nf, nc)), self.Cfw, Z((nf, nc)), self.Mff, self.Cff])
        p = np.hstack([self.Mww, self.Cww, 2 * s * self.Mww, Z((nc, nf)), self.Cwf])
        self._R_hist = np.vstack([rf, p - BV @ rf])
        self._R_hist_T = np.ascontiguousarray(self._R_hist.T)                      # (as the step's kernel takes it)
        self._g_hist = np.concatenate([self.gf, self.gw - BV @ self.gf])[:, None] * self.gravity[None, :]
        # q_f = V_bar^-1 (r_f - D d) with D d = (K_fw + a1 C_fw) N d + v C_fw N' d
        self._VD = self.Vbar_inv @ np.hstack([self.Kfw + a1 * self.Cfw, s * self.Cfw])
        self.field_index = v.field_index

    def _static_equilibrium(self) -> None:
        """Coupled static state under gravity at t = 0 (monolithic sparse solve on the part)."""
        if not np.any(self.gravity):
            return
        rows = self._rows(0.0)
        Nmat = self._n_matrix(rows.N, rows.dofs)[:, self._part.dofs]       # (C*nc, n)
        C, nf = self.n_vehicles, self.free.size
        Kww = sp.block_diag([self.Kww] * C)
        Kwf = sp.block_diag([self.Kwf] * C)
        Kff = sp.block_diag([self.Kff] * C)
        A = sp.bmat([[self._part.K + Nmat.T @ Kww @ Nmat, Nmat.T @ Kwf],
                     [Kwf.T @ Nmat, Kff]], format="csc")
        rhs = np.concatenate([Nmat.T @ np.tile(self.gw, C), np.tile(self.gf, C)])
        x = spla.spsolve(A, rhs)
        n, (a0, a1) = self._part.n, self.coef.a[:2]
        d = x[:n, None] * self.gravity[None, :]
        qf = x[n:].reshape(C, nf)[:, :, None] * self.gravity[None, None, :]
        for X, q in ((self._state().reshape(3, n, -1), d), (self._Q, qf)):
            X[0], X[1], X[2] = q, a0 * q, a1 * q                       # at rest: d' = d'' = 0

    def _use_part(self, part: StructurePart) -> None:
        """Step on ``part`` from now on, carrying the state over (zero on DOFs it adds).

        Two buffers [d; h_a; h_v; u_g''; u_g'; u_g] (3 n + 3 G, k) alternate: the current
        state in one, the next step's history and state written into the other."""
        buffers = np.zeros((2, 3 * part.n + 3 * self.inverse.n_inputs, self.k))
        if self._part is not None:
            full = np.zeros((3, self.system.ndof, self.k))
            full[:, self._part.dofs] = self._state().reshape(3, self._part.n, -1)
            buffers[0, :3 * part.n] = full[:, part.dofs].reshape(3 * part.n, -1)
        self._part, self._buffers, self._current = part, buffers, 0
        self._lacking = [j for j in range(3) if not self.inverse.loads[j] <= part.components]
        self._pattern_key = self._coupling_key = None

    def _state(self) -> np.ndarray:
        """The current [d; h_a; h_v] (3 n, k) (a view)."""
        return self._buffers[self._current, :3 * self._part.n]

    # ------------------------------------------------------------------ state
    def _full(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((self.system.ndof, self.k))
        out[self._part.dofs] = x
        return out

    @property
    def d(self) -> np.ndarray:
        """Structure displacement (ndof, k) (a copy)."""
        return self._full(self._state()[:self._part.n])

    @property
    def dd(self) -> np.ndarray:
        """Structure velocity d' = a1 d - h_v (ndof, k)."""
        d, _, h_v = self._state().reshape(3, self._part.n, -1)
        return self._full(self.coef.a[1] * d - h_v)

    @property
    def ddd(self) -> np.ndarray:
        """Structure acceleration d'' = a0 d - h_a (ndof, k)."""
        d, h_a, _ = self._state().reshape(3, self._part.n, -1)
        return self._full(self.coef.a[0] * d - h_a)

    @property
    def qf(self) -> np.ndarray:
        """Vehicles' free-DOF displacements (C, nf, k)."""
        return self._Q[0]

    @property
    def qfd(self) -> np.ndarray:
        """Vehicles' free-DOF velocities (C, nf, k)."""
        return self.coef.a[1] * self._Q[0] - self._Q[2]

    @property
    def qfdd(self) -> np.ndarray:
        """Vehicles' free-DOF accelerations (C, nf, k)."""
        return self.coef.a[0] * self._Q[0] - self._Q[1]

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

    def _kinematics(self, t: float) -> tuple[np.ndarray, np.ndarray, _Pattern]:
        """Elements (C, nw) of the wheels at time t, their rows R (C, nw, 3 nk, 10) =
        [N; N'; N''] (the fields of the vehicle) and the element pattern."""
        e, s = self.line.locate(self.wheel_x(t), check=False)             # on the line: checked for the run
        R = shape_rows(s, self.line.h, self._shape).reshape(e.shape + (3 * self.nk, 10))
        pattern = self._pattern(e)
        if pattern.mask is not None:
            R = R * pattern.mask
        return e, R, pattern

    def _pattern(self, e: np.ndarray) -> _Pattern:
        """The element pattern of wheel elements ``e`` (C, nw), cached until a wheel moves on.

        Interface matrix S = I + W^T K_bar^-1 U: rows per vehicle (its nc = nw nk contact
        DOFs), columns per wheel (nk).  Vehicle c and wheel j couple if K_bar^-1 between j's
        element and that of some wheel of c holds a non-negligible entry
        (:attr:`StructureInverse.significant`); then the whole block
        W_c^T K_bar^-1[wheels of c, j] N_j^T enters (every stored entry of it)."""
        key = e.tobytes()
        if key == self._pattern_key:
            return self._pattern_cache
        inv, part = self.inverse, self._part
        C, nw = self.n_vehicles, self.nw
        nW = C * nw
        if getattr(self, "_ecd", None) is None:
            self._ecd = np.ascontiguousarray(self.line.element_contact_dofs, dtype=np.int64)   # (n_el, 10), -1 fixed
        e = np.ascontiguousarray(e, dtype=np.int64)
        rows, live = np.empty(nW * 10, dtype=np.int64), np.empty(nW * 10, dtype=bool)
        slot, coupled = np.empty((nW, nW), dtype=np.int64), np.empty((nW, C), dtype=bool)
        # K_bar^-1[DOFs of wheel j, DOFs of wheel i] = blocks[band + e_i - e_j, rep[e_j]] (slot: band + e_i - e_j)
        all_live, unique = kernels.pattern_rows(e, self._ecd, part.index, int(inv.elements[0]), int(inv.band),
                                                inv.rep, inv.significant, rows, live, slot, coupled)
        mask = None if all_live else live.reshape(C, nw, 1, 10).astype(float)
        ckey = coupled.tobytes()
        if ckey != self._coupling_key:
            self._coupling, self._coupling_key = self._couple(coupled), ckey
        cp = self._coupling
        block = np.empty((cp.pair_wheel.size, nw), dtype=np.int64)             # (c P2 + s, w) into the blocks
        kernels.pattern_blocks(e, int(inv.elements[0]), inv.rep, inv.significant.shape[1], slot, cp.pair_wheel, block)
        window = self._pattern_cache.window if self._pattern_key is not None else None
        first, last = (rows.min(), rows.max()) if mask is None else (rows[live].min(), rows[live].max())
        if window is None or not window.t0 <= first <= last < window.t1:
            window = part.window(first, last)
        window_rows = None if window is None else np.where(live, rows - window.t0, 0)
        self._pattern_cache = _Pattern(rows, np.concatenate([rows + part.n, rows + 2 * part.n]), unique, mask,
                                       cp, block, window, window_rows)
        self._pattern_key = key
        return self._pattern_cache

    def _couple(self, coupled: np.ndarray) -> _Coupling:
        """The coupling structure of the interface matrix from ``coupled`` (C nw, C): which
        vehicles each wheel couples to, and the banded storage it gives."""
        C, nw, nk = self.n_vehicles, self.nw, self.nk
        nc, nW = nw * nk, C * nw
        count = coupled.sum(axis=1)
        P1 = int(count.max())
        cars = np.argsort(~coupled, axis=1, kind="stable")[:, :P1]            # coupled vehicles first
        real1 = np.arange(P1)[None, :] < count[:, None]                       # (j, P1)
        # for each vehicle c: the wheels j it couples to
        jj, ss = np.nonzero(real1)
        pairs = np.zeros((C, nW), dtype=bool)
        pairs[cars[jj, ss], jj] = True
        count2 = pairs.sum(axis=1)
        P2 = int(count2.max())
        pair_wheel = np.ascontiguousarray(np.argsort(~pairs, axis=1, kind="stable")[:, :P2])   # (as kernels take it)
        real2 = np.arange(P2)[None, :] < count2[:, None]
        # banded storage: S[r, c] at ab[kl + ku + r - c, c] (Fortran order, leading dimension 2 kl + ku + 1)
        n = C * nc
        row = (np.arange(C)[:, None] * nc + np.arange(nc))[:, None, None, :]     # (C, 1, 1, nc)
        col = (pair_wheel * nk)[:, :, None, None] + np.arange(nk)[:, None]      # (C, P2, nk, 1)
        real4 = np.broadcast_to(real2[:, :, None, None], (C, P2, nk, nc))
        offset = np.broadcast_to(row - col, real4.shape)[real4]
        kl, ku = int(max(0, offset.max())), int(max(0, -offset.min()))
        ld = 2 * kl + ku + 1
        positions = np.where(real4, col * ld + kl + ku + row - col, ld * n).ravel()
        return _Coupling(pair_wheel, kl, ku, positions, np.arange(n) * ld + kl + ku)

    def _admit(self, ground: np.ndarray) -> None:
        """Bring in the components a ground sample (3, G, k) loads that the part lacks."""
        if not any(ground[:, j::3].any() for j in self._lacking):           # (input g of a zone: direction g % 3)
            return
        moving = np.flatnonzero(ground.reshape(3, -1, 3, ground.shape[-1]).any(axis=(0, 1, 3)))   # x, y, z
        self._use_part(self.inverse.part(np.union1d(np.setdiff1d(np.arange(3), self._lacking), moving)))

    # ------------------------------------------------------------------ stepping
    def _ground(self, acc, vel, disp) -> np.ndarray:
        """The ground sample (3, G, k) of a step from its three quantities."""
        G, k = self.inverse.n_inputs, self.k
        if np.shape(acc) == np.shape(vel) == np.shape(disp) and np.shape(acc) in ((G,), (G, k)):
            return np.array((acc, vel, disp), dtype=float).reshape(3, G, k)
        ground = np.empty((3, G, k))
        for q, g in enumerate((acc, vel, disp)):
            g = np.asarray(g, dtype=float)
            if g.shape[0] == 3 and G != 3:
                g = np.concatenate([g] * (G // 3), axis=0)
            ground[q] = g.reshape(G, -1)
        return ground

    def step(self, acc: np.ndarray, vel: np.ndarray, disp: np.ndarray) -> None:
        """Advance one step; ``acc``, ``vel``, ``disp`` [m/s^2, m/s, m] of the ground at t + dt,
        engine frame: each the zones' (G, k) inputs (or (G,) for one column; G = 3 per zone of
        :data:`~vrbi_ros.engine.track_bridge.system.ZONES`), or a uniform (3, k) / (3,)
        motion of every zone alike.

        The compiled sequence (:mod:`~vrbi_ros.engine.integration.kernels`) of the numpy
        step :meth:`_step_numpy` (the same sums; they differ by round-off only)."""
        ground = self._ground(acc, vel, disp)
        t1 = self.t + self.coef.dt
        if t1 > self.t_end + 1e-9:
            raise RuntimeError(f"step to t = {t1:.6g} s is past the prepared end t_end = {self.t_end:.6g} s")
        self._admit(ground)
        a0, a1 = self.coef.a[:2]
        s, k = self.speed, self.k
        C, nw, nk, nf = self.n_vehicles, self.nw, self.nk, self.free.size
        nc = nw * nk
        ws = self._work
        if ws is None or ws["k"] != k:
            ws = self._work = {"k": k, "e": np.zeros((C, nw), dtype=np.int64),
                               "R": np.empty((C, nw, 3 * nk, 10)), "hQ": np.empty((2, C, nf, k)),
                               "Nh": np.empty((C, 3 * nc, k)), "rf": np.empty((C, nf, k)),
                               "P": np.ascontiguousarray(self._shape.reshape(4, -1)),
                               "offsets": np.ascontiguousarray(self.vehicle.wheel_offsets, dtype=float)}
        line = self.line
        e, R = ws["e"], ws["R"]
        kernels.wheel_rows(self.x0, ws["offsets"], s * t1, line.start, line.h, line.x, ws["P"], e,
                           R.reshape(C, nw, -1))
        pat = self._pattern(e)
        if pat.mask is not None:
            R = R * pat.mask
        part, Q = self._part, self._Q
        n = part.n
        # this step's history from the current state; B = [d (written at the end); h_a; h_v; ground]
        B = self._buffers[1 - self._current]
        np.matmul(self._next_history, self._state().reshape(3, -1), out=B[n:3 * n].reshape(2, -1))
        B[3 * n:] = ground.reshape(-1, k)
        r = part.history @ B[n:]                                             # r_s (n, k)
        hQ, Nh, rf = ws["hQ"], ws["Nh"], ws["rf"]
        kernels.vehicle_rhs(self._next_history, Q, hQ, B, n, pat.rows, R, nk, self._R_hist_T, self._g_hist, r, Nh, rf)
        z = part.solve(r, out=B[:n])                                         # written as the new state d
        W = self._w_rows(R)                                                   # (C, nw 10, nc)
        Wz = W.swapaxes(1, 2) @ z[pat.rows].reshape(C, nw * 10, k)           # W^T z
        y = np.ascontiguousarray(self._solve_interface(pat, self._interface_matrix(pat, W, R[:, :, :nk]), Wz)
                                 .reshape(C * nc, k))                         # (LAPACK's is Fortran-ordered)
        if pat.window is None:
            kernels.scatter_wheels(r, pat.rows, R, nk, y, -1.0)              # r_s + N^T (y_rhs - y)
            d1 = part.solve(r, out=B[:n])
        else:                                                                 # z - K_bar^-1 U y
            w = pat.window
            load = np.zeros((w.t1 - w.t0, k))
            kernels.scatter_wheels(load, pat.window_rows, R, nk, y, 1.0)
            kernels.window_correct(z, w.t0, _solve(w.schur, load), w.rows, w.phi, w.edge)
            d1 = z
        qw = np.empty((3, C, nc, k))
        kernels.finish_step(d1, pat.rows, R, nk, self.Vbar_inv, self._VD, rf, hQ, Nh, a0, a1, s, Q, qw)
        self._current = 1 - self._current
        self._qw = (qw[0], qw[1], qw[2])
        self.t = t1
        self.n_steps += 1

    def _step_numpy(self, acc: np.ndarray, vel: np.ndarray, disp: np.ndarray) -> None:
        """:meth:`step` in numpy / scipy operations (the reference the compiled step is checked against)."""
        a0, a1 = self.coef.a[:2]
        s, k = self.speed, self.k
        G = self.inverse.n_inputs
        ground = self._ground(acc, vel, disp)
        t1 = self.t + self.coef.dt
        if t1 > self.t_end + 1e-9:
            raise RuntimeError(f"step to t = {t1:.6g} s is past the prepared end t_end = {self.t_end:.6g} s")
        self._admit(ground)
        _, R, pat = self._kinematics(t1)
        part, Q = self._part, self._Q
        n = part.n
        C, nw, nk, nf = self.n_vehicles, self.nw, self.nk, self.free.size
        nc = nw * nk
        # this step's history from the current state; B = [d (written at the end); h_a; h_v; ground]
        B = self._buffers[1 - self._current]
        np.matmul(self._next_history, self._state().reshape(3, -1), out=B[n:3 * n].reshape(2, -1))
        B[3 * n:] = ground.reshape(3 * G, k)
        r = part.history @ B[n:]                                             # r_s (n, k)
        h_af, h_vf = (self._next_history @ Q.reshape(3, -1)).reshape(2, C, nf, k)
        # history at the contact points: N h_a, N h_v, N' h_v
        hc = B[pat.rows_h].reshape(2, C, nw, 10, k)
        I = R[:, :, :2 * nk] @ np.concatenate([hc[0], hc[1]], axis=-1)       # (C, nw, [N; N'], [h_a h_v])
        N_ha = I[:, :, :nk, :k].reshape(C, nc, k)
        N_hv = I[:, :, :nk, k:].reshape(C, nc, k)
        dN_hv = I[:, :, nk:, k:].reshape(C, nc, k)
        rv = self._R_hist @ np.concatenate([N_ha, N_hv, dN_hv, h_af, h_vf], axis=1) + self._g_hist
        r_f, y_rhs = rv[:, :nf], rv[:, nf:]
        Nt = R[:, :, :nk].swapaxes(-1, -2)                                    # (C, nw, 10, nk): N^T per wheel
        self._scatter(r, pat.rows, pat, Nt @ y_rhs.reshape(C, nw, nk, k))     # r_s + N^T y_rhs
        z = part.solve(r, out=B[:n])                                         # written as the new state d
        W = self._w_rows(R)                                                   # (C, nw 10, nc)
        Wz = W.swapaxes(1, 2) @ z[pat.rows].reshape(C, nw * 10, k)           # W^T z
        y = self._solve_interface(pat, self._interface_matrix(pat, W, R[:, :, :nk]), Wz)
        Ny = Nt @ y.reshape(C, nw, nk, k)                                     # U y
        if pat.window is None:
            self._scatter(r, pat.rows, pat, -Ny)                              # r_s + N^T (y_rhs - y)
            d1 = part.solve(r, out=B[:n])                                     # (z is used no more)
        else:                                                                 # z - K_bar^-1 U y
            load = np.zeros((pat.window.t1 - pat.window.t0, k))
            self._scatter(load, pat.window_rows, pat, Ny)
            d1 = z
            pat.window.correct(d1, load)
        I = (R @ d1[pat.rows].reshape(C, nw, 10, k)).reshape(C, nw, 3, nk, k)   # N d, N' d, N'' d
        N_d, dN_d, d2N_d = (I[:, :, i].reshape(C, nc, k) for i in range(3))
        qf1 = self.Vbar_inv @ r_f - self._VD @ np.concatenate([N_d, dN_d], axis=1)
        # the new state (d, h_a, h_v), structure (d1 is B[:n]) and vehicles
        self._current = 1 - self._current
        Q[0], Q[1], Q[2] = qf1, h_af, h_vf
        # contact DOFs from the same rows: N d'' = a0 N d - N h_a, N d' = a1 N d - N h_v, N' d' alike
        self._qw = (N_d, a1 * N_d - N_hv + s * dN_d,
                    a0 * N_d - N_ha + 2 * s * (a1 * dN_d - dN_hv) + s**2 * d2N_d)
        self.t = t1
        self.n_steps += 1

    def _w_rows(self, R: np.ndarray) -> np.ndarray:
        """The W^T rows of every vehicle from the wheels' rows R, transposed: (C, nw 10, nc),
        W^T = A0 N + A1 N' + A2 N'' wheel by wheel (the block structure of N)."""
        C, nw = R.shape[:2]
        return np.matmul(R.swapaxes(-1, -2), self._A_stack).reshape(C, nw * 10, -1)

    def _scatter(self, r: np.ndarray, rows: np.ndarray, pat: _Pattern, f: np.ndarray) -> None:
        """r[rows] += f: the nodal forces of wheel forces f (C, nw, 10, k) on the wheels'
        contact DOFs at ``rows`` of r."""
        f = f.reshape(-1, r.shape[1])
        if pat.unique:
            r[rows] += f
        else:
            np.add.at(r, rows, f)

    def _interface_blocks(self, pat: _Pattern, W: np.ndarray, N: np.ndarray) -> np.ndarray:
        """The coupled (vehicle c, wheel j) blocks of W^T K_bar^-1 U, transposed:
        (C, P2 nk, nc) = N_j K_bar^-1[j, wheels of c] W_c for c's P2 wheels j: the inverse's
        blocks gathered by vehicle and coupled wheel (:attr:`_Pattern.block`), times the wheel's
        N, then the rows of each vehicle times its W (one product per vehicle)."""
        C, nk, cp = W.shape[0], self.nk, pat.coupling
        if pat.columns is None:
            pat.columns = self._gather_columns(pat)
        Nj = N.reshape(-1, nk, 10)[cp.pair_wheel.ravel()]                   # (C P2, nk, 10)
        Y = Nj @ pat.columns                                                  # (C P2, nk, nw 10)
        return Y.reshape(C, -1, W.shape[1]) @ W

    def _gather_columns(self, pat: _Pattern) -> np.ndarray:
        """The inverse blocks ``pat.block`` (C P2, nw) of a pattern gathered (its
        :attr:`_Pattern.columns`, (C P2, 10, nw 10)).  The pattern takes over the array of
        the pattern gathered before when the shapes fit (that one gives it up), and only the
        blocks that changed are written into it (the pairs of wheels that stayed on their
        elements keep theirs; :func:`~.kernels.gather_blocks`): the same values as a full gather."""
        inv, block = self.inverse, pat.block
        prev = getattr(self, "_gathered", None)
        if prev is None or prev[0].block.shape != block.shape or prev[1] is not inv or prev[0].columns is None:
            columns, prev_block, fresh = np.empty((block.shape[0], 10, block.shape[1] * 10)), block, True
        else:
            owner = prev[0]
            columns, prev_block, fresh = owner.columns, owner.block, False
            owner.columns = None
        kernels.gather_blocks(inv.blocks.reshape(-1, 10, 10), inv.significant.reshape(-1), block, prev_block,
                              columns, fresh)
        self._gathered = (pat, inv)
        return columns

    def _interface_matrix(self, pat: _Pattern, W: np.ndarray, N: np.ndarray) -> np.ndarray:
        """I + W^T K_bar^-1 U in LAPACK's banded storage for dgbsv: ab[kl + ku + r - c, c]
        = S[r, c], a Fortran-ordered (2 kl + ku + 1, C nc) array (its first kl rows are
        dgbsv's workspace)."""
        cp, n = pat.coupling, W.shape[0] * W.shape[2]
        ld = 2 * cp.kl + cp.ku + 1
        ab = np.empty(ld * n + 1)                                            # + the padding pairs' trash entry
        kernels.banded_assemble(self._interface_blocks(pat, W, N).reshape(-1), cp.positions, cp.diagonal, ab)
        return ab[:-1].reshape(n, ld).T

    def _solve_interface(self, pat: _Pattern, ab: np.ndarray, Wz: np.ndarray) -> np.ndarray:
        """y = (I + W^T K_bar^-1 U)^-1 W^T z by a banded LU with partial pivoting (dgbsv)."""
        n, k = Wz.shape[0] * Wz.shape[1], Wz.shape[2]
        _, _, y, info = dgbsv(pat.coupling.kl, pat.coupling.ku, ab, Wz.reshape(n, k), overwrite_ab=True)
        if info != 0:
            raise np.linalg.LinAlgError(f"interface matrix is singular (LAPACK dgbsv info {info})")
        return y.reshape(Wz.shape)

    def interface_matrix(self) -> np.ndarray:
        """The interface matrix I + W^T K_bar^-1 U (C nc square, dense) at the current contact
        points, as the step solves it (for checks against its definition)."""
        _, R, pat = self._kinematics(self.t)
        n, cp = self.n_vehicles * self.nw * self.nk, pat.coupling
        ld = 2 * cp.kl + cp.ku + 1
        col, rest = np.divmod(cp.positions, ld)
        real = cp.positions < ld * n
        S = np.zeros((n + 1, n))
        S[np.where(real, rest - cp.kl - cp.ku + col, n), np.where(real, col, 0)] = \
            self._interface_blocks(pat, self._w_rows(R), R[:, :, :self.nk]).ravel()
        return S[:n] + np.eye(n)

    # ------------------------------------------------------------------ outputs
    def _contact_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contact DOFs (C, nc, k) of the current structure state: q_w = N d,
        q_w' = N d' + v N' d, q_w'' = N d'' + 2 v N' d' + v^2 N'' d."""
        C, nw, nk, k, s = self.n_vehicles, self.nw, self.nk, self.k, self.speed
        a0, a1 = self.coef.a[:2]
        _, R, pat = self._kinematics(self.t)
        d, h_a, h_v = self._state().reshape(3, self._part.n, k)[:, pat.rows].reshape(3, C, nw, 10, k)
        I = (R @ np.stack([d, a1 * d - h_v, a0 * d - h_a])).reshape(3, C, nw, 3, nk, k)
        (N_d, dN_d, d2N_d), (N_v, dN_v, _), (N_a, _, _) = (
            [I[q, :, :, i].reshape(C, -1, k) for i in range(3)] for q in range(3))
        return N_d, N_v + s * dN_d, N_a + 2 * s * dN_v + s**2 * d2N_d

    def vehicle_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full vehicle states (k, C, n): displacement, velocity, acceleration of every DOF,
        the contact DOFs from the rail at the current contact points."""
        n = self.vehicle.mass.shape[0]
        out = []
        for qf, qw in zip((self.qf, self.qfd, self.qfdd), self._qw):
            q = np.empty((self.n_vehicles, n, self.k))
            q[:, self.free] = qf
            q[:, self.cdofs] = qw
            out.append(np.moveaxis(q, 2, 0))
        return tuple(out)
