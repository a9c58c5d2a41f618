"""Compiled kernels (Numba) of the per-step work on small or sparse arrays.

Each kernel does the arithmetic of the numpy / scipy expression it replaces, in the order
stated in its docstring; they differ from those only by round-off.  Two ways to run them
(:data:`BACKEND`):

- ``"aot"``: the module :mod:`.aot` built ahead of time from this source (``make`` builds it
  when it sets up ``.venv``), imported in under a millisecond, without Numba;
- ``"jit"``: Numba's just-in-time compiler, when no built module matches this source (or
  ``VRBI_KERNELS=jit``): compiled on first use (``cache=True``: once per machine, then loaded
  from Numba's cache; ``import numba`` and its compiler's set-up cost a process ~0.45 s).

:func:`compile_all` calls every kernel once and returns the time it took (the benchmarks
report it); its argument types are the ones the engine passes, and the ones the built module
is compiled for.
"""

from __future__ import annotations

import time

import numpy as np

from . import aot as _aot

_BUILT = _aot.load()
_CHECK = _aot.setting("VRBI_KERNEL_CHECK", ("1", "0"), "1") == "1"   # calls of a built module checked (aot.checked)
if _BUILT is None:
    from numba import njit
    #: which compiled code runs the kernels: "aot" (the built module) or "jit" (Numba at first use)
    BACKEND = "jit"
else:
    def njit(*_args, **_options):
        """The kernels below stay plain Python functions: the built module's replace them."""
        return lambda f: f
    BACKEND = "aot"


@njit(cache=True, boundscheck=False, nogil=True)
def _sub4(lp, li, lv, up, ui, uv, dinv, b, x, c0):
    """Columns c0..c0+3 of :func:`cholesky_solve`: row i of the forward pass is
    (b[i] - sum_p lv[p] x[li[p]]) dinv[i], summed in the order of the stored entries, the backward
    pass alike with the upper part."""
    n = b.shape[0]
    for i in range(n):
        a0 = b[i, c0]; a1 = b[i, c0 + 1]; a2 = b[i, c0 + 2]; a3 = b[i, c0 + 3]
        for p in range(lp[i], lp[i + 1]):
            v = lv[p]; j = li[p]
            a0 -= v * x[j, c0]; a1 -= v * x[j, c0 + 1]; a2 -= v * x[j, c0 + 2]; a3 -= v * x[j, c0 + 3]
        d = dinv[i]
        x[i, c0] = a0 * d; x[i, c0 + 1] = a1 * d; x[i, c0 + 2] = a2 * d; x[i, c0 + 3] = a3 * d
    for i in range(n - 1, -1, -1):
        a0 = x[i, c0]; a1 = x[i, c0 + 1]; a2 = x[i, c0 + 2]; a3 = x[i, c0 + 3]
        for p in range(up[i], up[i + 1]):
            v = uv[p]; j = ui[p]
            a0 -= v * x[j, c0]; a1 -= v * x[j, c0 + 1]; a2 -= v * x[j, c0 + 2]; a3 -= v * x[j, c0 + 3]
        d = dinv[i]
        x[i, c0] = a0 * d; x[i, c0 + 1] = a1 * d; x[i, c0 + 2] = a2 * d; x[i, c0 + 3] = a3 * d

@njit(cache=True, boundscheck=False, nogil=True)
def _sub2(lp, li, lv, up, ui, uv, dinv, b, x, c0):
    n = b.shape[0]
    for i in range(n):
        a0 = b[i, c0]; a1 = b[i, c0 + 1]
        for p in range(lp[i], lp[i + 1]):
            v = lv[p]; j = li[p]
            a0 -= v * x[j, c0]; a1 -= v * x[j, c0 + 1]
        d = dinv[i]
        x[i, c0] = a0 * d; x[i, c0 + 1] = a1 * d
    for i in range(n - 1, -1, -1):
        a0 = x[i, c0]; a1 = x[i, c0 + 1]
        for p in range(up[i], up[i + 1]):
            v = uv[p]; j = ui[p]
            a0 -= v * x[j, c0]; a1 -= v * x[j, c0 + 1]
        d = dinv[i]
        x[i, c0] = a0 * d; x[i, c0 + 1] = a1 * d

@njit(cache=True, boundscheck=False, nogil=True)
def _sub1(lp, li, lv, up, ui, uv, dinv, b, x, c0):
    n = b.shape[0]
    for i in range(n):
        a0 = b[i, c0]
        for p in range(lp[i], lp[i + 1]):
            a0 -= lv[p] * x[li[p], c0]
        x[i, c0] = a0 * dinv[i]
    for i in range(n - 1, -1, -1):
        a0 = x[i, c0]
        for p in range(up[i], up[i + 1]):
            a0 -= uv[p] * x[ui[p], c0]
        x[i, c0] = a0 * dinv[i]

@njit(cache=True, boundscheck=False, nogil=True)
def cholesky_solve(lp, li, lv, up, ui, uv, dinv, b, x):
    """x = A^-1 b for A = U^T U by forward then backward substitution, U given as its
    strictly lower transpose (CSR lp, li, lv: row i holds U[j, i], j < i), its strictly
    upper part (CSR up, ui, uv: row i holds U[i, j], j > i) and 1 / diag(U) (dinv);
    b, x (n, k) C-ordered (x may not be b).  The columns go in groups of 4, then 2, then 1
    (:func:`_sub4`, ...: each column's arithmetic is the same whatever its group; the
    accumulators of a group stay in registers).  Returns x."""
    k = b.shape[1]
    c0 = 0
    while k - c0 >= 4:
        _sub4(lp, li, lv, up, ui, uv, dinv, b, x, c0); c0 += 4
    while k - c0 >= 2:
        _sub2(lp, li, lv, up, ui, uv, dinv, b, x, c0); c0 += 2
    if k - c0 == 1:
        _sub1(lp, li, lv, up, ui, uv, dinv, b, x, c0)
    return x

# ---------------------------------------------------------------- the coupled step (coupling.stepper)
#
# The per-step sequence of small operations of :meth:`~vrbi_ros.engine.coupling.stepper.CoupledStepper.step`
# (wheel rows, history, vehicle right-hand side, interface matrix and its banded LU, scatter,
# window correction, contact kinematics, state update), each a loop over the same sums as the
# numpy expression it replaces.  Index conventions: C vehicles, nw wheels each, nk contact
# fields per wheel, nc = nw nk, nf free DOFs per vehicle, k state columns; a wheel's 10 contact
# DOFs are at ``rows[(c nw + w) 10 + b]`` of the part.


@njit(cache=True, boundscheck=False, nogil=True)
def wheel_rows(x0, offsets, st, start, h, xnodes, P, e, R):
    """Elements e (C, nw) and rows R (C, nw, m) = sum_p xi^p P[p] (xi = s / h) of every wheel at
    x = x0[c] + st + offsets[w] (st = speed t): the arithmetic of ``TrackLine.locate`` and
    ``contact.shape_rows``."""
    C, nw, m = R.shape
    last = xnodes.shape[0] - 2
    for c in range(C):
        for w in range(nw):
            x = x0[c] + st + offsets[w]
            el = int(np.floor((x - start) / h + 1e-12))
            if el < 0:
                el = 0
            elif el > last:
                el = last
            e[c, w] = el
            xi = (x - xnodes[el]) / h
            p2 = xi * xi
            p3 = p2 * xi
            for j in range(m):
                R[c, w, j] = P[0, j] + xi * P[1, j] + p2 * P[2, j] + p3 * P[3, j]


@njit(cache=True, boundscheck=False, nogil=True)
def vehicle_rhs(nh, Q, hQ, B, n, rows, R, nk, R_hist_T, g_hist, r, Nh, rf):
    """The vehicles' part of a step's right-hand side.  hQ (2, C, nf, k) = nh Q (the free DOFs'
    next history); Nh (C, 3 nc, k) = [N h_a; N h_v; N' h_v] at the contact points (h_a, h_v at
    B[n:2 n], B[2 n:3 n]); [r_f; y_rhs] = R_hist [Nh; h_af; h_vf] + g_hist (R_hist given
    transposed; each row's sum in ascending order of its terms, all rows at once), r_f into rf
    (C, nf, k); r[rows] += N^T y_rhs (the wheels' nodal forces, added wheel by wheel)."""
    C, nw = R.shape[0], R.shape[1]
    nf, k = Q.shape[2], Q.shape[3]
    nc = nw * nk
    X = np.empty(3 * nc + 2 * nf)
    y = np.empty(nc)
    acc = np.empty(nf + nc)
    for c in range(C):
        for col in range(k):
            for f in range(nf):
                for q in range(2):
                    hQ[q, c, f, col] = nh[q, 0] * Q[0, c, f, col] + nh[q, 1] * Q[1, c, f, col] \
                        + nh[q, 2] * Q[2, c, f, col]
            for w in range(nw):
                base = (c * nw + w) * 10
                for q in range(nk):
                    a = 0.0
                    v = 0.0
                    dv = 0.0
                    for b in range(10):
                        i = rows[base + b]
                        a += R[c, w, q, b] * B[n + i, col]
                        hv = B[2 * n + i, col]
                        v += R[c, w, q, b] * hv
                        dv += R[c, w, nk + q, b] * hv
                    Nh[c, w * nk + q, col] = a
                    Nh[c, nc + w * nk + q, col] = v
                    Nh[c, 2 * nc + w * nk + q, col] = dv
            for i in range(3 * nc):
                X[i] = Nh[c, i, col]
            for f in range(nf):
                X[3 * nc + f] = hQ[0, c, f, col]
                X[3 * nc + nf + f] = hQ[1, c, f, col]
            for i in range(nf + nc):
                acc[i] = 0.0
            for j in range(X.shape[0]):
                x = X[j]
                for i in range(nf + nc):
                    acc[i] += R_hist_T[j, i] * x
            for i in range(nf):
                rf[c, i, col] = acc[i] + g_hist[i, col]
            for i in range(nc):
                y[i] = acc[nf + i] + g_hist[nf + i, col]
            for w in range(nw):
                base = (c * nw + w) * 10
                for b in range(10):
                    a = 0.0
                    for q in range(nk):
                        a += R[c, w, q, b] * y[w * nk + q]
                    r[rows[base + b], col] += a


@njit(cache=True, boundscheck=False, nogil=True)
def scatter_wheels(target, rows, R, nk, y, sign):
    """target[rows] += sign N^T y: the nodal forces of the wheel forces y (C nc, k), wheel by wheel."""
    C, nw = R.shape[0], R.shape[1]
    k = y.shape[1]
    for c in range(C):
        for w in range(nw):
            base = (c * nw + w) * 10
            for b in range(10):
                i = rows[base + b]
                for col in range(k):
                    a = 0.0
                    for q in range(nk):
                        a += R[c, w, q, b] * y[(c * nw + w) * nk + q, col]
                    if sign < 0:
                        target[i, col] -= a
                    else:
                        target[i, col] += a


@njit(cache=True, boundscheck=False, nogil=True)
def window_correct(d, t0, c, wrows, phi, edge):
    """d[t0:t0 + len(c)] -= c; d[wrows] += phi c[edge] (the block elimination of :class:`Window`)."""
    k = d.shape[1]
    for i in range(c.shape[0]):
        for col in range(k):
            d[t0 + i, col] -= c[i, col]
    for p in range(wrows.shape[0]):
        i = wrows[p]
        for col in range(k):
            a = 0.0
            for e in range(edge.shape[0]):
                a += phi[p, e] * c[edge[e], col]
            d[i, col] += a


@njit(cache=True, boundscheck=False, nogil=True)
def finish_step(d, rows, R, nk, Vbar_inv, VD, rf, hQ, Nh, a0, a1, s, Q, qw):
    """The vehicles' new state: N d, N' d, N'' d at the contact points; q_f = V_bar^-1 r_f -
    VD [N d; N' d]; Q = (q_f, h_af, h_vf); the contact DOFs qw (3, C, nc, k) = (N d,
    N d' + v N' d, N d'' + 2 v N' d' + v^2 N'' d) from N d'' = a0 N d - N h_a, N d' = a1 N d - N h_v."""
    C, nw = R.shape[0], R.shape[1]
    nf, k = Q.shape[2], Q.shape[3]
    nc = nw * nk
    I = np.empty((3, nc))
    X = np.empty(2 * nc)
    for c in range(C):
        for col in range(k):
            for w in range(nw):
                base = (c * nw + w) * 10
                for o in range(3):
                    for q in range(nk):
                        a = 0.0
                        for b in range(10):
                            a += R[c, w, o * nk + q, b] * d[rows[base + b], col]
                        I[o, w * nk + q] = a
            for i in range(nc):
                X[i] = I[0, i]
                X[nc + i] = I[1, i]
            for f in range(nf):
                a = 0.0
                for j in range(nf):
                    a += Vbar_inv[f, j] * rf[c, j, col]
                b = 0.0
                for j in range(2 * nc):
                    b += VD[f, j] * X[j]
                Q[0, c, f, col] = a - b
                Q[1, c, f, col] = hQ[0, c, f, col]
                Q[2, c, f, col] = hQ[1, c, f, col]
            for i in range(nc):
                Nd, dNd, d2Nd = I[0, i], I[1, i], I[2, i]
                Nha, Nhv, dNhv = Nh[c, i, col], Nh[c, nc + i, col], Nh[c, 2 * nc + i, col]
                qw[0, c, i, col] = Nd
                qw[1, c, i, col] = a1 * Nd - Nhv + s * dNd
                qw[2, c, i, col] = a0 * Nd - Nha + 2 * s * (a1 * dNd - dNhv) + s**2 * d2Nd


@njit(cache=True, boundscheck=False, nogil=True)
def pattern_rows(e, ecd, index, e0, band, rep, significant, rows, live, slot, coupled):
    """The element pattern of wheel elements e (C, nw) (``CoupledStepper._pattern``): rows
    (C nw 10,) the part's rows ``index[ecd[e]]`` of every wheel's contact DOFs (0 where fixed,
    live False); slot (C nw, C nw) = e_i - e_j + band for the wheel pairs (j, i) within the
    inverse's band, else 2 band + 1 (the zero blocks); coupled (C nw, C) whether a wheel of
    vehicle v holds a significant block with wheel j (significant[slot, rep[e_j - e0]], rep: the
    element whose stored blocks are those of each element).  Returns
    (every DOF free, no two wheels share a node: their elements differ by 2 or more)."""
    C, nw = e.shape
    nW = C * nw
    all_live = True
    for c in range(C):
        for w in range(nw):
            j = c * nw + w
            for b in range(10):
                dof = ecd[e[c, w], b]
                if dof >= 0:
                    rows[j * 10 + b] = index[dof]
                    live[j * 10 + b] = True
                else:
                    rows[j * 10 + b] = 0
                    live[j * 10 + b] = False
                    all_live = False
    unique = False
    if all_live:
        ordered = np.sort(e.ravel())
        unique = True
        for i in range(nW - 1):
            if ordered[i + 1] - ordered[i] < 2:
                unique = False
    zero = 2 * band + 1
    for j in range(nW):
        ej = e[j // nw, j % nw] - e0
        rj = rep[ej]
        for v in range(C):
            any_ = False
            for w in range(nw):
                i = v * nw + w
                delta = e[v, w] - e0 - ej
                sl = delta + band if -band <= delta <= band else zero
                slot[j, i] = sl
                if significant[sl, rj]:
                    any_ = True
            coupled[j, v] = any_
    return all_live, unique


@njit(cache=True, boundscheck=False, nogil=True)
def pattern_blocks(e, e0, rep, n_rep, slot, pair_wheel, block):
    """block (C P2, nw) = slot[j, c nw + w] n_rep + rep[e_j - e0] for each vehicle c, each wheel
    j = pair_wheel[c, s] it couples to and each wheel w of c: the inverse's (flat) block
    K_bar^-1[DOFs of j, DOFs of wheel w of c] (``CoupledStepper._pattern``; rep: which of the
    n_rep stored elements holds each element's blocks)."""
    nw = e.shape[1]
    C, P2 = pair_wheel.shape
    for c in range(C):
        for s in range(P2):
            j = pair_wheel[c, s]
            rj = rep[e[j // nw, j % nw] - e0]
            for w in range(nw):
                block[c * P2 + s, w] = slot[j, c * nw + w] * n_rep + rj


@njit(cache=True, boundscheck=False, nogil=True)
def gather_blocks(blocks, significant, block, prev, columns, fresh):
    """columns[j, :, 10 s:10 s + 10] = blocks[block[j, s]] (blocks (n, 10, 10), columns (C nw,
    10, P 10)): the inverse blocks of a new element pattern.  Unless ``fresh``, ``columns``
    holds those of the pattern ``prev`` (same shape as ``block``), and only the blocks whose
    index changed are written; a block that is not ``significant`` (flat) is all zero and
    written as zeros (and not at all if it replaces another zero block)."""
    for j in range(block.shape[0]):
        for s in range(block.shape[1]):
            b = block[j, s]
            if not fresh and b == prev[j, s]:
                continue
            if significant[b]:
                for a in range(10):
                    for c in range(10):
                        columns[j, a, 10 * s + c] = blocks[b, a, c]
            elif fresh or significant[prev[j, s]]:
                for a in range(10):
                    for c in range(10):
                        columns[j, a, 10 * s + c] = 0.0


@njit(cache=True, boundscheck=False, nogil=True)
def banded_assemble(values, positions, diagonal, ab):
    """ab = 0; ab[positions] = values (flat; later positions win, as numpy's assignment);
    ab[diagonal] += 1: the interface matrix in LAPACK's banded storage."""
    for i in range(ab.shape[0]):
        ab[i] = 0.0
    for i in range(positions.shape[0]):
        ab[positions[i]] = values[i]
    for i in range(diagonal.shape[0]):
        ab[diagonal[i]] += 1.0


# ---------------------------------------------------------------- a step's safety indices (studies.simulate)


@njit(cache=True, boundscheck=False, nogil=True)
def filter_yq(sos, V, H, V0, H0, zv, zh, Vf, Hf, yq, level, syq, jump, limit_safe, limit_derail):
    """One step of :meth:`~vrbi_ros.engine.safety.ContactForceFilter.step` and
    :func:`~vrbi_ros.engine.safety.wheelset_yq` of the filtered forces, wheel pairs (left,
    right) flat: V, H, V0, H0, Vf, Hf, syq (2 m,), zv, zh (sections, 2, 2 m), yq, level, jump
    (m,).  The same operations in the same order as those (bit-identical results): per
    section y = b0 x + z0, z0 = b1 x - a1 y + z1, z1 = b2 x - a2 y on x = V - V0, then V0 + x;
    syq = |H| / V where V > 0 (else inf), yq = syq_L + syq_R over the loaded wheels (2 where a
    wheel is unloaded: a jump), level 2 / 1 / 0 above limit_derail / limit_safe.  Returns
    False (leaving the indices unset) if a filtered force is not finite."""
    ns = sos.shape[0]
    finite = True
    for q in range(2):
        X, X0, Z, F = (V, V0, zv, Vf) if q == 0 else (H, H0, zh, Hf)
        for e in range(X.shape[0]):
            x = X[e] - X0[e]
            for i in range(ns):
                y = sos[i, 0] * x + Z[i, 0, e]
                Z[i, 0, e] = sos[i, 1] * x - sos[i, 4] * y + Z[i, 1, e]
                Z[i, 1, e] = sos[i, 2] * x - sos[i, 5] * y
                x = y
            f = x + X0[e]
            F[e] = f
            if not np.isfinite(f):
                finite = False
    if not finite:
        return False
    for w in range(yq.shape[0]):
        total = 0.0
        unloaded = False
        for side in range(2):
            e = 2 * w + side
            v = Vf[e]
            if v > 0.0:
                r = np.abs(Hf[e]) / v
                syq[e] = r
                total = r if side == 0 else total + r
            else:
                syq[e] = np.inf
                unloaded = True
                if side == 1:
                    total = total + 0.0
        jump[w] = unloaded
        yq[w] = limit_derail if unloaded else total
        if unloaded or total > limit_derail:
            level[w] = 2
        elif total > limit_safe:
            level[w] = 1
        else:
            level[w] = 0
    return True


@njit(cache=True, boundscheck=False, nogil=True)
def contact_forces(Q, qw0, qw1, qw2, free, cdofs, a0, a1, Lq, Lv, La, wf, gravity, F):
    """The wheel forces F (k, C, m) = q Lq + q' Lv + q'' La + gravity[col] wf of every vehicle
    (``Car.contact_forces`` of ``CoupledStepper.vehicle_state``): the vehicle's state q
    (n,) from its free DOFs, q = Q[0], q' = a1 Q[0] - Q[2], q'' = a0 Q[0] - Q[1] (Q (3, C, nf,
    k)) and its contact DOFs qw0, qw1, qw2 (C, nc, k); each product summed over the DOFs in
    ascending order."""
    C, nf, k = Q.shape[1], Q.shape[2], Q.shape[3]
    n, m = Lq.shape[0], Lq.shape[1]
    q = np.empty(n)
    qd = np.empty(n)
    qdd = np.empty(n)
    sq = np.empty(m)
    sv = np.empty(m)
    sa = np.empty(m)
    for col in range(k):
        for c in range(C):
            for f in range(nf):
                x = Q[0, c, f, col]
                d = free[f]
                q[d] = x
                qd[d] = a1 * x - Q[2, c, f, col]
                qdd[d] = a0 * x - Q[1, c, f, col]
            for i in range(cdofs.shape[0]):
                d = cdofs[i]
                q[d] = qw0[c, i, col]
                qd[d] = qw1[c, i, col]
                qdd[d] = qw2[c, i, col]
            for o in range(m):                      # each sum over d in ascending order, all outputs at once
                sq[o] = 0.0
                sv[o] = 0.0
                sa[o] = 0.0
            for d in range(n):
                x, xd, xdd = q[d], qd[d], qdd[d]
                for o in range(m):
                    sq[o] += x * Lq[d, o]
                    sv[o] += xd * Lv[d, o]
                    sa[o] += xdd * La[d, o]
            for o in range(m):
                F[col, c, o] = sq[o] + sv[o] + sa[o] + gravity[col] * wf[o]



@njit(cache=True, boundscheck=False, nogil=True)
def bridge_outputs(state, n, a0, mid_pos, mid_rows, kink_rows, indptr, indices, data, sub, nb, bounds,
                   md, ma, kink, regions):
    """The bridge outputs of state column 0 (``_OutputRows.outputs``), the same operations in
    the same order (bit-identical): d = state[:n, 0] with d[n] = 0 (a DOF outside the part),
    md[mid_pos] = d[mid_rows], ma[mid_pos] = a0 d - h_a (0 outside), the kink (2, 2) as the
    differences of the kink rows' pairs, and the ballast's |B d - sub| (B CSR (2 nb, n), each
    row summed in the stored order from 0, as scipy's product does; sub (2 nb,)) maximised
    over each region's rows [bounds[r, 0], bounds[r, 1]) (lateral, vertical; 0 if empty)."""
    for i in range(md.shape[0]):
        md[i] = 0.0
        ma[i] = 0.0
    for p in range(mid_pos.shape[0]):
        r = mid_rows[p]
        if r < n:
            x = state[r, 0]
            md[mid_pos[p]] = x
            ma[mid_pos[p]] = a0 * x - state[n + r, 0]
    for p in range(kink.shape[0]):
        for q in range(kink.shape[1]):
            i = 4 * p + 2 * q
            r0, r1 = kink_rows[i], kink_rows[i + 1]
            x0 = state[r0, 0] if r0 < n else 0.0
            x1 = state[r1, 0] if r1 < n else 0.0
            kink[p, q] = x0 - x1
    for r in range(bounds.shape[0]):
        for side in range(2):
            m = 0.0
            for i in range(side * nb + bounds[r, 0], side * nb + bounds[r, 1]):
                acc = 0.0
                for jj in range(indptr[i], indptr[i + 1]):
                    acc += data[jj] * state[indices[jj], 0]
                v = np.abs(acc - sub[i])
                if v > m or v != v:                  # NaN propagates as in numpy's max
                    m = v
            regions[r, side] = m


def compile_all() -> float:
    """Compile (or load from the cache) every kernel on tiny inputs; returns the seconds taken."""
    t0 = time.perf_counter()
    ptr, idx, val = np.zeros(2, dtype=np.uint32), np.zeros(0, dtype=np.uint32), np.zeros(0)
    cholesky_solve(ptr, idx, val, ptr, idx, val, np.ones(1), np.ones((1, 1)), np.empty((1, 1)))
    # the coupled step's kernels, with the argument types the step passes (one vehicle, one wheel)
    i64 = np.zeros(1, dtype=np.int64)
    R = np.zeros((1, 1, 3, 10))
    wheel_rows(np.zeros(1), np.zeros(1), 0.0, 0.0, 1.0, np.arange(2.0), np.zeros((4, 30)),
               np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1, 30)))
    Q, hQ, Nh, rf = np.zeros((3, 1, 1, 1)), np.zeros((2, 1, 1, 1)), np.zeros((1, 3, 1)), np.zeros((1, 1, 1))
    rows = np.zeros(10, dtype=np.int64)
    vehicle_rhs(np.zeros((2, 3)), Q, hQ, np.zeros((3, 1)), 1, rows, R, 1, np.zeros((5, 2)), np.zeros((2, 1)),
                np.zeros((1, 1)), Nh, rf)
    scatter_wheels(np.zeros((1, 1)), rows, R, 1, np.zeros((1, 1)), 1.0)
    window_correct(np.zeros((1, 1)), 0, np.zeros((1, 1)), i64, np.zeros((1, 1)), np.zeros(1, dtype=np.uint32))
    finish_step(np.zeros((1, 1)), rows, R, 1, np.zeros((1, 1)), np.zeros((1, 2)), rf, hQ, Nh, 1.0, 1.0, 0.0, Q,
                np.zeros((3, 1, 1, 1)))
    z, f2 = np.zeros((1, 2, 2)), np.zeros(2)
    filter_yq(np.zeros((1, 6)), f2, f2, f2, f2, z, z.copy(), np.zeros(2), np.zeros(2), np.zeros(1),
              np.zeros(1, dtype=np.int64), np.zeros(2), np.zeros(1, dtype=np.bool_), 1.5, 2.0)
    ix = np.zeros(1, dtype=np.int64)
    contact_forces(Q, np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), ix, ix, 1.0, 1.0,
                   np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(1), np.ones(1), np.zeros((1, 1, 1)))
    e2 = np.zeros((1, 1), dtype=np.int64)
    pattern_rows(e2, np.zeros((1, 10), dtype=np.int64), np.zeros(1, dtype=np.int64), 0, 0, i64,
                 np.zeros((2, 1), dtype=np.bool_),
                 np.zeros(10, dtype=np.int64), np.zeros(10, dtype=np.bool_), np.zeros((1, 1), dtype=np.int64),
                 np.zeros((1, 1), dtype=np.bool_))
    pattern_blocks(e2, 0, i64, 1, np.zeros((1, 1), dtype=np.int64), e2, e2.copy())
    gather_blocks(np.zeros((1, 10, 10)), np.zeros(1, dtype=np.bool_), e2, e2, np.zeros((1, 10, 10)), True)
    u32 = np.zeros(2, dtype=np.uint32)
    bridge_outputs(np.zeros((3, 1)), 1, 1.0, i64, i64, np.zeros(8, dtype=np.int64), u32, u32[:1], np.zeros(1),
                   np.zeros(2), 1, np.zeros((1, 2), dtype=np.int64), np.zeros(4), np.zeros(4), np.zeros((2, 2)),
                   np.zeros((1, 2)))
    banded_assemble(np.zeros(1), i64, i64, np.zeros(2))
    return time.perf_counter() - t0


if _BUILT is not None:                      # the built module's kernels replace the Python functions
    _module, _specs = _BUILT
    for _name in _specs:                    # every public kernel (the build takes them all)
        globals()[_name] = (_aot.checked(_name, getattr(_module, _name), _specs[_name]) if _CHECK
                            else getattr(_module, _name))
