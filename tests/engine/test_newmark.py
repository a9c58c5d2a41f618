"""The Newmark stepper: order of accuracy, energy conservation, and an SDOF oscillator
under a bundled record against the exact piecewise-linear solution (Nigam & Jennings)."""

import numpy as np
import pytest
import scipy.sparse as sp

from vrbi_ros.engine.integration import BandedSPDSolver, Newmark, NewmarkCoefficients
from vrbi_ros.engine.motion import ProcessingConfig, process_record
from vrbi_ros.engine.records import load_record
from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config


def sdof(omega, zeta=0.0, m=1.0):
    return (sp.csr_matrix([[m]]), sp.csr_matrix([[2 * zeta * omega * m]]), sp.csr_matrix([[omega**2 * m]]))


def test_second_order_convergence():
    """Exact answer: free vibration u = cos(w t) of an undamped oscillator; the error at
    t = 1 s falls as dt^2 (fitted log-log slope 2 +- 0.1)."""
    w = 2 * np.pi * 1.3
    dts = np.array([0.02, 0.01, 0.005, 0.0025])
    errors = []
    for dt in dts:
        st = Newmark(*sdof(w), dt, d0=[1.0])
        for _ in range(int(round(1.0 / dt))):
            st.step(np.zeros(1))
        errors.append(abs(st.d[0] - np.cos(w * st.t)))
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.1)


def test_energy_conserved_without_damping():
    """Exact answer: the average-acceleration rule conserves v'Mv/2 + d'Kd/2 exactly for
    undamped free vibration; over 2000 steps of the bare girder it stays within 1e-10."""
    cfg = load_track_bridge_config()
    s = TrackBridgeSystem(cfg, bridge_only=True, damping_ratio=0.0)
    f = np.zeros(s.ndof)
    f[s.midspan_dofs()["v"]] = -1e6
    f[s.midspan_dofs()["w"]] = 5e5
    d0 = BandedSPDSolver(s.K).solve(f)
    st = Newmark(s.M, sp.csr_matrix(s.M.shape), s.K, 0.005, d0=d0)
    e0 = st.energy()
    for _ in range(2000):
        st.step(np.zeros(s.ndof))
    assert st.energy() == pytest.approx(e0, rel=1e-10)


def test_multiple_right_hand_sides_equal_separate_runs():
    """Exact answer: stepping an (n, 2) state equals two separate (n,) runs (linearity)."""
    M, C, K = sdof(7.0, 0.05)
    loads = np.array([[1.0, -2.0]])
    both = Newmark(M, C, K, 0.01, shape=(1, 2))
    one = Newmark(M, C, K, 0.01)
    two = Newmark(M, C, K, 0.01)
    for k in range(50):
        both.step(loads * np.sin(0.1 * k))
        one.step(loads[:, 0] * np.sin(0.1 * k))
        two.step(loads[:, 1] * np.sin(0.1 * k))
    np.testing.assert_allclose(both.d[:, 0], one.d, rtol=1e-13)
    np.testing.assert_allclose(both.d[:, 1], two.d, rtol=1e-13)


def nigam_jennings(ag, dt, omega, zeta):
    """Exact response of u'' + 2 zeta w u' + w^2 u = -ag(t), ag linear between samples
    (Nigam & Jennings 1969), starting at rest."""
    wd = omega * np.sqrt(1 - zeta**2)
    e = np.exp(-zeta * omega * dt)
    s, c = np.sin(wd * dt), np.cos(wd * dt)
    z = zeta / np.sqrt(1 - zeta**2)
    a11 = e * (z * s + c)
    a12 = e * s / wd
    a21 = -omega / np.sqrt(1 - zeta**2) * e * s
    a22 = e * (c - z * s)
    t1 = (2 * zeta**2 - 1) / (omega**2 * dt)
    t2 = 2 * zeta / (omega**3 * dt)
    b11 = e * ((t1 + zeta / omega) * s / wd + (t2 + 1 / omega**2) * c) - t2
    b12 = -e * (t1 * s / wd + t2 * c) - 1 / omega**2 + t2
    b21 = e * ((t1 + zeta / omega) * (c - z * s) - (t2 + 1 / omega**2) * (wd * s + zeta * omega * c)) + 1 / (omega**2 * dt)
    b22 = -e * (t1 * (c - z * s) - t2 * (wd * s + zeta * omega * c)) - 1 / (omega**2 * dt)
    u = np.zeros(ag.size)
    v = np.zeros(ag.size)
    for i in range(ag.size - 1):
        u[i + 1] = a11 * u[i] + a12 * v[i] + b11 * ag[i] + b12 * ag[i + 1]
        v[i + 1] = a21 * u[i] + a22 * v[i] + b21 * ag[i] + b22 * ag[i + 1]
    return u


@pytest.mark.parametrize("record, freq", [("elcentro", 2.0), ("tcu068", 0.8)])
def test_sdof_under_record_matches_exact_piecewise_linear(record, freq):
    """Independent method: an SDOF oscillator (5 % damping) under a bundled record by the
    Newmark stepper against the exact piecewise-linear solution of the same samples
    (Nigam-Jennings).  Peak displacement within 0.5 %, history within 2 % of the peak."""
    motion = process_record(load_record(record), None, ProcessingConfig())
    ag = motion.acc[:, 2]
    omega, zeta = 2 * np.pi * freq, 0.05
    exact = nigam_jennings(ag, motion.dt, omega, zeta)
    st = Newmark(*sdof(omega, zeta), motion.dt, f0=[-ag[0]])
    u = np.zeros(ag.size)
    for i in range(1, ag.size):
        u[i] = st.step(np.array([-ag[i]]))[0]
    peak = np.abs(exact).max()
    assert np.abs(u).max() == pytest.approx(peak, rel=5e-3)
    assert np.abs(u - exact).max() < 0.02 * peak


def test_bad_parameters_rejected():
    """Exact answer: a non-positive step or a conditionally stable (beta, gamma) is an error."""
    with pytest.raises(ValueError, match="time step"):
        NewmarkCoefficients(0.0)
    with pytest.raises(ValueError, match="unconditionally stable"):
        NewmarkCoefficients(0.01, beta=0.0, gamma=0.5)
    with pytest.raises(ValueError, match="positive definite"):
        BandedSPDSolver(sp.csr_matrix(np.array([[1.0, 2.0], [2.0, 1.0]])))
