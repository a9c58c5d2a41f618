"""The assembled track-bridge system: closed-form frequencies and convergence, a point
load against Hetenyi, matrix properties, and rigid motion under uniform ground motion."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from vrbi_ros.engine.elements import ballast, beam
from vrbi_ros.engine.integration import Newmark
from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
from vrbi_ros.engine.track_bridge.modes import natural_modes, simply_supported_frequencies
from vrbi_ros.engine.track_bridge.system import GIRDER, TRACK_A, TRACK_B


@pytest.fixture(scope="module")
def cfg():
    return load_track_bridge_config()


@pytest.fixture(scope="module")
def system(cfg):
    return TrackBridgeSystem(cfg)


def first_of_kind(modes, kind):
    return next(m.frequency_hz for m in modes if m.kind == kind)


def test_bare_girder_frequencies_match_closed_form(cfg):
    """Exact answer: simply supported Bernoulli-Euler beam, f1 = (pi/L)^2 sqrt(EI/m) / (2 pi)
    for vertical (I_z) and lateral (I_y) bending, f1 = sqrt(GJ/I*) / (2L) in torsion;
    within 0.5 % on the default mesh."""
    sb = TrackBridgeSystem(cfg, bridge_only=True)
    modes = natural_modes(sb, 8)
    exact = simply_supported_frequencies(sb)
    for kind in ("vertical", "lateral", "torsion", "axial"):
        assert first_of_kind(modes, kind) == pytest.approx(exact[kind], rel=5e-3), kind


@pytest.mark.parametrize("kind, order", [("vertical", 4), ("lateral", 4), ("torsion", 2)])
def test_girder_frequency_convergence_order(cfg, kind, order):
    """Exact answer: the consistent-mass Hermite (bending) elements converge in frequency
    as h^4, the linear (torsion) elements as h^2; the fitted log-log slope of the error
    against the element length is within 0.3 of that order."""
    lengths = np.array([15.0, 10.0, 7.5, 6.0])
    errors = []
    for h in lengths:
        sb = TrackBridgeSystem(cfg.replace(mesh={"element_length": h}), bridge_only=True)
        f = first_of_kind(natural_modes(sb, 8), kind)
        errors.append(abs(f / simply_supported_frequencies(sb)[kind] - 1))
    slope = np.polyfit(np.log(lengths), np.log(errors), 1)[0]
    assert slope == pytest.approx(order, abs=0.3)


def test_matrices_symmetric_and_definite(system):
    """Exact answer: M, C, K symmetric; M and K positive definite (the bearings and the
    ballast to the ground remove every rigid mode); C and the ballast matrices positive
    semi-definite."""
    for name, A in [("M", system.M), ("C", system.C), ("K", system.K), *system.parts.items()]:
        assert abs(A - A.T).max() <= 1e-12 * abs(A).max(), name
    dense = {k: v.toarray() for k, v in (("M", system.M), ("K", system.K), ("C", system.C))}
    assert sla.eigvalsh(dense["M"]).min() > 0
    assert sla.eigvalsh(dense["K"], dense["M"]).min() > 0
    for name in ("C", ):
        lam = sla.eigvalsh(dense[name])
        assert lam.min() >= -1e-9 * lam.max(), name
    lam = sla.eigvalsh(system.parts["stiffness_ballast"].toarray())
    assert lam.min() >= -1e-9 * lam.max()


def test_bandwidth_is_narrow(system):
    """Exact answer: nodes ordered along x couple only neighbours: half-bandwidth < 6 nodes x 6 DOFs."""
    coo = system.K.tocoo()
    assert np.abs(coo.row - coo.col).max() < 36


def hetenyi_infinite(P, lam, kf, x):
    """Infinite beam on Winkler foundation, point load P at x = 0: deflection and moment."""
    ax = lam * np.abs(x)
    v = P * lam / (2 * kf) * np.exp(-ax) * (np.cos(ax) + np.sin(ax))
    moment = P / (4 * lam) * np.exp(-ax) * (np.cos(ax) - np.sin(ax))
    return v, moment


@pytest.mark.parametrize("distance_from_end", [40.0, 3.0])
def test_point_load_on_rail_matches_hetenyi(cfg, distance_from_end):
    """Exact answer (Hetenyi): a point load P on an infinite rail on the roadbed ballast
    deflects it by P lambda / (2 k_f) with bending moment P / (4 lambda) under the load,
    lambda^4 = k_f / (4 E I_z), k_f = 2 l_d k*_bv.  Within 0.5 % on 0.5 m elements, both
    far from the modelled end and 3 m from it, where only an exact semi-infinite end
    element keeps the rail behaving as infinite.  The moment is the end moment of the
    element beside the load from its own equilibrium (bending plus foundation)."""
    h = 0.5
    c = cfg.replace(mesh={"element_length": h, "track_a_before": distance_from_end + 10.0})
    s = TrackBridgeSystem(c, damping_ratio=0.0)
    i = int(round(distance_from_end / h))
    assert s.x[TRACK_A][i] == pytest.approx(-c.mesh.track_a_before + distance_from_end)
    P = 1.0e5
    f = np.zeros(s.ndof)
    f[s.dof(TRACK_A, i, "v")] = -P
    d = spla.spsolve(s.K.tocsc(), f)
    r, b = c.rail, c.ballast_roadbed
    kf = 2 * r.sleeper_half_length * b.vertical_stiffness
    EI = r.young_modulus * r.vertical_inertia
    lam = (kf / (4 * EI)) ** 0.25
    v_exact, m_exact = hetenyi_infinite(P, lam, kf, 0.0)
    assert -d[s.dof(TRACK_A, i, "v")] == pytest.approx(v_exact, rel=5e-3)
    k_elem = (beam.stiffness_matrix(h, r.young_modulus * r.area, EI, r.young_modulus * r.lateral_inertia, 1.0)
              + ballast.ground_matrix(h, b.horizontal_stiffness, b.vertical_stiffness, r.sleeper_half_length))
    end_moment = (k_elem @ d[s.element_dofs(TRACK_A, i)])[5]   # psi DOF of the element's first node
    assert abs(end_moment) == pytest.approx(m_exact, rel=5e-3)


def rigid_rotation(system, theta):
    """Free-DOF vector of a rigid rotation theta of girder and tracks about the centre of torsion."""
    b = system.cfg.bridge
    d = np.zeros(system.ndof)
    for track, z_t in ((TRACK_A, b.track_offset), (TRACK_B, -b.track_offset)):
        for i in range(len(system.x[track])):
            dofs = system.dofs(track, i)
            d[dofs[1]], d[dofs[2]], d[dofs[3]] = -z_t * theta, b.deck_height * theta, theta
    for i in range(len(system.x[GIRDER])):
        t = system.dof(GIRDER, i, "theta")
        if t >= 0:
            d[t] = theta
    return d


def test_rigid_rotation_strains_no_ballast(system):
    """Exact answer: rotating girder and both tracks rigidly about the centre of torsion
    leaves the ballast on the deck unstrained: zero relative displacement at every rail
    node strictly inside the span (the bearings hold the girder's twist at the ends, and
    the ground on the approaches does not rotate)."""
    d = rigid_rotation(system, 1e-3)
    lat, ver = system.ballast_relative_displacement(d, np.zeros(3))
    span = system.cfg.bridge.span
    inside = np.array([0 < system.x[t][i] < span for t, i, _ in system.ballast_nodes])
    assert inside.sum() == 2 * (len(system.x[GIRDER]) - 2)
    assert np.abs(lat[inside]).max() < 1e-15
    assert np.abs(ver[inside]).max() < 1e-15
    assert np.abs(lat[~inside]).max() > 1e-4      # the check can fail: the ends are strained


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_slow_uniform_ground_motion_moves_everything_rigidly(system, axis):
    """Exact answer: under a slow uniform ground displacement the rails move with the
    ground (absolute displacement = u_g), the girder's natural deformation is 0 and no
    ballast is strained.  Statically to round-off; dynamically, for a 1 cm half-cosine
    ramp over 20 s (quasi-static), to 1e-4 of the ground displacement."""
    ug = np.zeros(3)
    ug[axis] = 0.01
    d = spla.spsolve(system.K.tocsc(), system.F_d @ ug)
    np.testing.assert_allclose(d, system.T_rail @ ug, atol=1e-12 * 0.01)
    dt, T = 0.01, 20.0
    t = np.arange(0.0, T + dt / 2, dt)
    shape = 0.5 * (1 - np.cos(np.pi * t / T))
    rate = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    accel = 0.5 * (np.pi / T) ** 2 * np.cos(np.pi * t / T)
    stepper = Newmark(system.M, system.C, system.K, dt)
    worst_rel, worst_ballast = 0.0, 0.0
    for k in range(1, t.size):
        g = np.zeros((3, 3))
        g[:, axis] = 0.01 * np.array([accel[k], rate[k], shape[k]])
        stepper.step(system.seismic_force(g[0], g[1], g[2]))
        ug_k = g[2]
        worst_rel = max(worst_rel, np.abs(stepper.d - system.T_rail @ ug_k).max())
        lat, ver = system.ballast_relative_displacement(stepper.d, ug_k)
        worst_ballast = max(worst_ballast, np.abs(lat).max(), np.abs(ver).max())
    assert worst_rel < 1e-4 * 0.01
    assert worst_ballast < 1e-4 * 0.01


def test_seismic_force_linear_and_zero_at_rest(system):
    """Exact answer: the equivalent forces are linear in (a, v, d) of the ground and zero at rest."""
    rng = np.random.default_rng(1)
    a, v, d = rng.normal(size=(3, 3))
    f1 = system.seismic_force(a, v, d)
    f2 = system.seismic_force(2 * a, 2 * v, 2 * d)
    np.testing.assert_allclose(f2, 2 * f1, rtol=1e-13, atol=1e-9)
    assert not np.any(system.seismic_force(np.zeros(3), np.zeros(3), np.zeros(3)))


def test_rayleigh_damping_hits_ratio_at_both_frequencies(system):
    """Exact answer: alpha/(2 w) + beta w/2 = 0.025 at both calibration frequencies."""
    r = system.rayleigh
    for f in r.frequencies_hz:
        assert r.ratio_at(f) == pytest.approx(0.025, rel=1e-12)


def test_bad_mesh_is_rejected(cfg):
    """Exact answer: an element length that does not divide the span is an error naming it."""
    with pytest.raises(ValueError, match="element_length"):
        cfg.replace(mesh={"element_length": 0.7})
