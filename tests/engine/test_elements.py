"""Element matrices: closed forms of beams and of beams on Winkler foundations."""

import numpy as np
import pytest

from vrbi_ros.engine.elements import ballast, beam
from vrbi_ros.engine.elements.semi_infinite import semi_infinite_matrices
from vrbi_ros.engine.elements.shape import field_rows

RAIL = dict(mass_per_length=587.0, roll_inertia_per_length=330.0, axial_rigidity=210e9 * 1.534e-2,
            vertical_bending_rigidity=210e9 * 6.12e-5, lateral_bending_rigidity=210e9 * 1.026e-5,
            torsional_rigidity=210e9 / 2.6 * 4.3e-6, k_horizontal=22.6e6, k_vertical=92.3e6,
            c_horizontal=3.9e6, c_vertical=3.9e6, half_width=1.2)


def test_beam_element_matches_textbook_matrices():
    """Exact answer: the classical 12-DOF beam matrices, e.g. vertical bending
    EI/l^3 [[12, 6l, -12, 6l], ...] and consistent mass m l/420 [[156, 22l, 54, -13l], ...],
    with the lateral plane's slope phi = -dw/dx flipping the signs of the coupling terms."""
    l, m, EI, EIy = 1.7, 3.0, 5.0, 2.0
    M = beam.mass_matrix(l, m, 0.7)
    K = beam.stiffness_matrix(l, 11.0, EI, EIy, 4.0)
    v = [1, 5, 7, 11]
    w = [2, 4, 8, 10]
    kv = EI / l**3 * np.array([[12, 6 * l, -12, 6 * l], [6 * l, 4 * l**2, -6 * l, 2 * l**2],
                               [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l**2, -6 * l, 4 * l**2]])
    mv = m * l / 420 * np.array([[156, 22 * l, 54, -13 * l], [22 * l, 4 * l**2, 13 * l, -3 * l**2],
                                 [54, 13 * l, 156, -22 * l], [-13 * l, -3 * l**2, -22 * l, 4 * l**2]])
    flip = np.diag([1, -1, 1, -1])
    np.testing.assert_allclose(K[np.ix_(v, v)], kv, rtol=1e-12, atol=1e-12 * EI)
    np.testing.assert_allclose(M[np.ix_(v, v)], mv, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(K[np.ix_(w, w)], EIy / EI * flip @ kv @ flip, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(K[np.ix_([0, 6], [0, 6])], 11.0 / l * np.array([[1, -1], [-1, 1]]), rtol=1e-12)
    np.testing.assert_allclose(M[np.ix_([3, 9], [3, 9])], 0.7 * l / 6 * np.array([[2, 1], [1, 2]]), rtol=1e-12)


def test_slopes_follow_right_handed_rotations():
    """Exact answer: psi = dv/dx and phi = -dw/dx, so a unit psi at node 1 gives v'(0) = 1
    and a unit phi gives w'(0) = -1."""
    l = 2.0
    d = np.zeros(12)
    d[5] = 1.0
    assert field_rows(0.0, l, "v", 1) @ d == pytest.approx(1.0)
    d[:] = 0.0
    d[4] = 1.0
    assert field_rows(0.0, l, "w", 1) @ d == pytest.approx(-1.0)


@pytest.mark.parametrize("side", ["left", "right"])
def test_semi_infinite_static_stiffness_is_hetenyi(side):
    """Exact answer (Hetenyi, semi-infinite beam on a Winkler foundation, modulus k_f):
    an end force P gives deflection 2 P lambda / k_f and end slope -+ 2 P lambda^2 / k_f
    (pointing back towards the foundation); an end moment M0 gives slope 4 M0 lambda^3 / k_f.
    Axial end stiffness sqrt(E A k_f); torsional end stiffness sqrt(G J k_roll)."""
    si = semi_infinite_matrices(side, **RAIL)
    sgn = 1.0 if side == "right" else -1.0   # d/dx = sgn d/ds
    kf = 2 * 1.2 * 92.3e6
    lam = (kf / (4 * RAIL["vertical_bending_rigidity"])) ** 0.25
    Kv = si.stiffness[np.ix_([1, 5], [1, 5])]
    P = 1.0e5
    v0, psi0 = np.linalg.solve(Kv, [P, 0.0])
    assert v0 == pytest.approx(2 * P * lam / kf, rel=1e-9)
    assert psi0 == pytest.approx(-sgn * 2 * P * lam**2 / kf, rel=1e-9)
    M0 = 3.0e4
    _, psi_m = np.linalg.solve(Kv, [0.0, M0])
    assert abs(psi_m) == pytest.approx(4 * M0 * lam**3 / kf, rel=1e-9)
    kf_h = 2 * 1.2 * 22.6e6
    assert si.stiffness[0, 0] == pytest.approx(np.sqrt(RAIL["axial_rigidity"] * kf_h), rel=1e-12)
    k_roll = 2 / 3 * 1.2**3 * 92.3e6
    assert si.stiffness[3, 3] == pytest.approx(np.sqrt(RAIL["torsional_rigidity"] * k_roll), rel=1e-12)
    lam_w = (kf_h / (4 * RAIL["lateral_bending_rigidity"])) ** 0.25
    w0, _ = np.linalg.solve(si.stiffness[np.ix_([2, 4], [2, 4])], [P, 0.0])
    assert w0 == pytest.approx(2 * P * lam_w / kf_h, rel=1e-9)


def test_semi_infinite_matrices_symmetric_and_definite():
    """Exact answer: mass, stiffness and foundation damping are symmetric positive definite."""
    for side in ("left", "right"):
        si = semi_infinite_matrices(side, **RAIL)
        for A in (si.mass, si.stiffness, si.foundation_damping):
            np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-12 * np.abs(A).max())
            assert np.linalg.eigvalsh(A).min() > 0


def test_ballast_rigid_rotation_strains_nothing():
    """Exact answer: rotating girder and track rigidly by theta about the centre of
    torsion (track at z = z_t, deck h above: rail v = -z_t theta, w = +h theta,
    theta_r = theta) produces zero ballast force: K_bal d = 0."""
    z_t, h = 2.25, 1.2
    K = ballast.coupling_matrix(1.0, 22.6e6, 92.3e6, 1.2, z_t, h)
    d = np.zeros(24)
    theta = 1e-3
    for node in (0, 6):
        d[node + 1] = -z_t * theta
        d[node + 2] = h * theta
        d[node + 3] = theta
        d[12 + node + 3] = theta
    assert np.abs(K @ d).max() <= 1e-12 * np.abs(K).max() * theta
    # and translating both together strains nothing either
    for comp in (0, 1, 2):
        d[:] = 0.0
        d[[comp, 6 + comp, 12 + comp, 18 + comp]] = 1.0
        assert np.abs(K @ d).max() <= 1e-12 * np.abs(K).max()
