"""The moving-vehicle coupling against closed forms and an independent method:
a moving constant force (Fryba), a moving sprung mass (Yang & Yau, modal ODEs solved by
scipy), the resonance speed of equally spaced loads, and the exact per-step solve
against a monolithic sparse solve."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate import solve_ivp

from vrbi_ros.engine.coupling import CoupledStepper, TrackLine, VehicleModel
from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
from vrbi_ros.engine.track_bridge.system import GIRDER

# Yang & Yau (1997) benchmark beam and sprung mass
L, EI, MB = 25.0, 2.87e9, 2303.0
MV, KV = 5750.0, 1595e3


def beam_system(span=L, EI_=EI, m=MB, h=0.5):
    cfg = load_track_bridge_config()
    cfg = cfg.replace(bridge={"span": span, "young_modulus": 1.0, "vertical_inertia": EI_,
                              "mass_per_length": m},
                      mesh={"element_length": h})
    return TrackBridgeSystem(cfg, bridge_only=True, damping_ratio=0.0)


def moving_force(P):
    """A constant downward force P [N]: a massless, springless contact point of weight P."""
    return VehicleModel(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([-P]),
                        np.array([], dtype=int), np.array([[0]]), ("v",), np.zeros(1))


def fryba_midspan(P, c, t, n_modes=25):
    """Undamped SS beam under a constant force P moving at speed c: modal series, 0 <= t <= L/c."""
    v = np.zeros_like(t)
    for n in range(1, n_modes + 1):
        w = (n * np.pi / L) ** 2 * np.sqrt(EI / MB)
        W = n * np.pi * c / L
        q = 2 * P / (MB * L) / (w**2 - W**2) * (np.sin(W * t) - W / w * np.sin(w * t))
        v += q * np.sin(n * np.pi / 2)
    return -v  # downward force: downward deflection


def midspan_history(system, stepper, n):
    """Midspan vertical deflection over n steps of the stepper (no ground motion)."""
    mid = system.midspan_dofs()["v"]
    out = [stepper.d[mid, 0]]
    for _ in range(n):
        stepper.step(np.zeros(3), np.zeros(3), np.zeros(3))
        out.append(stepper.d[mid, 0])
    return np.array(out)


def test_moving_constant_force_matches_fryba():
    """Exact answer (Fryba): midspan deflection of an undamped simply supported beam under a
    constant force crossing at 27.78 m/s, the modal series; within 1 % of its peak."""
    s = beam_system()
    c, P, dt = 100 / 3.6, 1.0e5, 0.001
    T = L / c
    n = int(round(T / dt))
    st = CoupledStepper(s, TrackLine(s, GIRDER), moving_force(P), [0.0], c, dt, t_end=n * dt)
    fe = midspan_history(s, st, n)
    exact = fryba_midspan(P, c, np.arange(n + 1) * dt)
    assert np.abs(fe - exact).max() < 0.01 * np.abs(exact).max()
    assert np.abs(fe).max() == pytest.approx(np.abs(exact).max(), rel=5e-3)


def sprung_mass_modal(c, t_end, n_modes=10):
    """Independent method: beam modes + sprung mass, solve_ivp (rtol 1e-10), massless wheel."""
    wn = np.array([(n * np.pi / L) ** 2 * np.sqrt(EI / MB) for n in range(1, n_modes + 1)])
    k = np.arange(1, n_modes + 1) * np.pi / L
    g = 9.81

    def rhs(t, y):
        q, qd, z, zd = y[:n_modes], y[n_modes:2 * n_modes], y[-2], y[-1]
        x = c * t
        phi = np.sin(k * x)
        vc = q @ phi
        F = KV * (z - vc)                             # spring force, up on the beam
        qdd = -wn**2 * q + 2 / (MB * L) * F * phi
        zdd = -g - KV * (z - vc) / MV
        return np.concatenate([qd, qdd, [zd, zdd]])

    y0 = np.zeros(2 * n_modes + 2)
    y0[-2] = -MV * g / KV
    t = np.linspace(0, t_end, 2001)
    sol = solve_ivp(rhs, (0, t_end), y0, t_eval=t, rtol=1e-10, atol=1e-13, method="DOP853")
    mid = sol.y[:n_modes].T @ np.sin(k * L / 2)
    return t, mid, sol.y[-2] + MV * g / KV


def test_moving_sprung_mass_matches_modal_solution():
    """Established solution (Yang & Yau 1997 beam and sprung mass, L = 25 m, 100 km/h): the
    midspan deflection from the coupled FE step equals the modal ODE solution within 1 % of
    its peak, and the sprung mass's displacement within 2 % of its peak."""
    s = beam_system()
    c, dt = 100 / 3.6, 0.001
    n = int(round(L / c / dt))
    veh = VehicleModel.sprung_mass(MV, 0.0, KV, gravity=9.81)
    st = CoupledStepper(s, TrackLine(s, GIRDER), veh, [0.0], c, dt, t_end=n * dt)
    mid_dof = s.midspan_dofs()["v"]
    z0 = st.qf[0, 0, 0]
    fe_mid, fe_z = [st.d[mid_dof, 0]], [0.0]
    for _ in range(n):
        st.step(np.zeros(3), np.zeros(3), np.zeros(3))
        fe_mid.append(st.d[mid_dof, 0])
        fe_z.append(st.qf[0, 0, 0] - z0)
    t_ref, mid_ref, z_ref = sprung_mass_modal(c, n * dt)
    t = np.arange(n + 1) * dt
    mid_i = np.interp(t_ref, t, fe_mid)
    z_i = np.interp(t_ref, t, fe_z)
    assert np.abs(mid_i - mid_ref).max() < 0.01 * np.abs(mid_ref).max()
    assert np.abs(z_i - z_ref).max() < 0.02 * np.abs(z_ref).max()


def test_resonance_speed_of_equally_spaced_loads():
    """Exact answer: equally spaced loads (spacing d) excite the first mode in resonance at
    v = f1 d / i; for i = 2 the midspan response to a 10-load train peaks within 3 % of
    that speed (sweep 0.8 ... 1.2 of it)."""
    s = beam_system(h=1.0)
    f1 = np.pi / (2 * L**2) * np.sqrt(EI / MB)
    d, n_loads, dt = 10.0, 10, 0.004
    v_res = f1 * d / 2
    speeds = v_res * np.linspace(0.8, 1.2, 21)
    offsets = -np.arange(n_loads) * d
    amplitude = [np.abs(loads_train_history(s, offsets, c, dt, int(((L + (n_loads - 1) * d) / c) / dt))).max()
                 for c in speeds]
    best = speeds[int(np.argmax(amplitude))]
    assert best == pytest.approx(v_res, rel=0.03)


def loads_train_history(s, offsets, c, dt, n, P=1e5):
    """Midspan deflection while point loads P (downward) at ``offsets`` behind the first one
    cross the girder at speed c; a load acts while it is on the span."""
    from vrbi_ros.engine.integration import Newmark
    line = TrackLine(s, GIRDER)
    mid = s.midspan_dofs()["v"]
    st = Newmark(s.M, s.C, s.K, dt)
    out = []
    for i in range(1, n + 1):
        x = c * i * dt + offsets
        on = (x >= 0) & (x <= L)
        f = np.zeros(s.ndof)
        if on.any():
            rows = line.rows(x[on])
            np.add.at(f, rows.dofs.reshape(-1), (-P * rows.N[:, 0, :]).reshape(-1))
        st.step(f)
        out.append(st.d[mid])
    return np.array(out)


def test_woodbury_step_equals_monolithic_solve():
    """Exact answer: one coupled step solved by the Woodbury identity equals the solve of the
    assembled monolithic (structure + vehicle free DOFs) effective system, to 1e-10."""
    from vrbi_ros.engine.vehicle import Car, load_vehicle
    cfg = load_track_bridge_config()
    car = Car(load_vehicle(), gravity=cfg.gravity)
    veh = VehicleModel.from_car(car)
    s = TrackBridgeSystem(cfg, track_a_before=60.0, track_a_after=40.0)
    speed, dt = 50.0, 0.005
    st = CoupledStepper(s, TrackLine(s, "A"), veh, [-40.0, 15.0], speed, dt, t_end=0.2)
    rng = np.random.default_rng(3)
    for _ in range(5):                                   # some history
        st.step(*(rng.normal(size=3) * [0, 0.3, 0.5] for _ in range(3)))
    # state before the step, then the Woodbury step
    d0, v0, a0_ = st.d.copy(), st.dd.copy(), st.ddd.copy()
    qf0, qv0, qa0 = st.qf.copy(), st.qfd.copy(), st.qfdd.copy()
    g = [np.array([0.0, 0.2, -0.4]), np.array([0.0, 0.01, 0.02]), np.array([0.0, 0.001, -0.002])]
    st.step(*g)
    # monolithic: unknowns (d, q_f of both cars), Newmark-effective matrix assembled explicitly
    a0, a1, a2, a3, a4, a5 = st.coef.a
    rows = st._rows(st.t)
    Nm = st._n_matrix(rows.N, rows.dofs)
    dNm = st._n_matrix(rows.dN, rows.dofs)
    d2Nm = st._n_matrix(rows.d2N, rows.dofs)
    C2 = 2
    bd = lambda A: sp.block_diag([A] * C2)  # noqa: E731
    Mww, Cww, Kww, Cwf, Kwf = bd(st.Mww), bd(st.Cww), bd(st.Kww), bd(st.Cwf), bd(st.Kwf)
    Mff, Cff, Kff, Cfw, Kfw = bd(st.Mff), bd(st.Cff), bd(st.Kff), bd(st.Cfw), bd(st.Kfw)
    v = speed
    # q_w = N d, q_w' = N d' + v N' d, q_w'' = N d'' + 2 v N' d' + v^2 N'' d
    Ms = s.M + Nm.T @ Mww @ Nm
    Cs = s.C + Nm.T @ (Cww @ Nm + 2 * v * Mww @ dNm)
    Ks = s.K + Nm.T @ (Kww @ Nm + v * Cww @ dNm + v**2 * Mww @ d2Nm)
    A = sp.bmat([[Ks + a0 * Ms + a1 * Cs, Nm.T @ (Kwf + a1 * Cwf)],
                 [(Kfw + a1 * Cfw) @ Nm + v * Cfw @ dNm, Kff + a0 * Mff + a1 * Cff]], format="csc")
    ha, hv = a0 * d0 + a2 * v0 + a3 * a0_, a1 * d0 + a4 * v0 + a5 * a0_
    qf, qv, qa = (x[:, :, 0].reshape(-1) for x in (qf0, qv0, qa0))
    haf, hvf = a0 * qf + a2 * qv + a3 * qa, a1 * qf + a4 * qv + a5 * qa
    gw = np.tile(st.gw, C2)
    gf = np.tile(st.gf, C2)
    rs = (s.seismic_force(*g) + s.M @ ha[:, 0] + s.C @ hv[:, 0]
          + Nm.T @ (Mww @ (Nm @ ha[:, 0]) + 2 * v * Mww @ (dNm @ hv[:, 0]) + Cww @ (Nm @ hv[:, 0]) + Cwf @ hvf + gw))
    rf = gf + Mff @ haf + Cff @ hvf + Cfw @ (Nm @ hv[:, 0])
    x = spla.spsolve(A, np.concatenate([rs, rf]))
    d_mono, qf_mono = x[:s.ndof], x[s.ndof:]
    scale = np.abs(d_mono).max()
    assert np.abs(st.d[:, 0] - d_mono).max() < 1e-10 * scale
    assert np.abs(st.qf[:, :, 0].reshape(-1) - qf_mono).max() < 1e-10 * np.abs(qf_mono).max()
