"""The exact shortcuts of the coupled step against their definitions: the structure stepped on
its loaded components only, the interface matrix from the banded inverse blocks, the contact
rows from monomial coefficients, the weight factor of the contact forces and the buffered
forces of a superposition run."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vrbi_ros.engine.coupling import CoupledStepper, TrackLine, VehicleModel
from vrbi_ros.engine.coupling.contact import shape_rows
from vrbi_ros.engine.elements.shape import hermite, linear
from vrbi_ros.engine.studies.scenario import load_scenario
from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
from vrbi_ros.engine.vehicle import Car, load_vehicle


@pytest.fixture(scope="module")
def car():
    return Car(load_vehicle(), gravity=load_track_bridge_config().gravity)


@pytest.fixture(scope="module")
def system():
    return TrackBridgeSystem(load_track_bridge_config(), track_a_before=70.0, track_a_after=40.0)


def train_stepper(system, car, k=3, x0=(-45.0, -20.0, 5.0), speed=40.0):
    """Three neighbouring cars (coupled through the track) entering the span, k columns."""
    return CoupledStepper(system, TrackLine(system, "A"), VehicleModel.from_car(car), list(x0), speed, 0.005,
                          gravity=np.eye(k)[0], t_end=0.4)


def ground(rng, k, x=0.0):
    """A random ground sample (acc, vel, disp), each (3, k); longitudinal component ``x``."""
    return [rng.normal(size=(3, k)) * np.array([[x], [0.3], [0.5]]) for _ in range(3)]


def test_only_loaded_components_are_stepped(system, car):
    """Exact answer: K, M and C do not couple the axial DOFs (one connected component no wheel
    touches) to the rest, so without longitudinal ground motion the stepper leaves them out
    and they stay exactly zero; stepping the whole system from the start gives the same
    states to round-off, also after a longitudinal ground motion arrives and brings them in."""
    rng = np.random.default_rng(7)
    reduced, full = train_stepper(system, car), train_stepper(system, car)
    full._use_part(full.inverse.part((0, 1, 2)))
    assert reduced._part.n < full._part.n == system.ndof
    dropped = np.setdiff1d(np.arange(system.ndof), reduced._part.dofs)
    for i in range(12):
        g = ground(rng, 3, x=0.2 if i >= 6 else 0.0)
        reduced.step(*g)
        full.step(*g)
        if i < 5:
            assert not reduced.d[dropped].any() and not reduced.ddd[dropped].any()
        for a, b in ((reduced.d, full.d), (reduced.dd, full.dd), (reduced.ddd, full.ddd), (reduced.qf, full.qf)):
            assert np.abs(a - b).max() <= 1e-11 * np.abs(b).max()
    assert reduced._part.n == system.ndof
    assert np.abs(reduced.d[dropped]).max() > 0


def test_static_state_of_the_part_equals_the_monolithic_solve(system, car):
    """Exact answer: the static equilibrium solved on the loaded components equals the
    monolithic static solve of the whole structure with the vehicles' free DOFs, to 1e-12."""
    st = train_stepper(system, car, k=1)
    rows = st._rows(0.0)
    N = st._n_matrix(rows.N, rows.dofs)
    C = st.n_vehicles
    bd = lambda A: sp.block_diag([A] * C)  # noqa: E731
    A = sp.bmat([[system.K + N.T @ bd(st.Kww) @ N, N.T @ bd(st.Kwf)], [bd(st.Kwf).T @ N, bd(st.Kff)]], format="csc")
    x = spla.spsolve(A, np.concatenate([N.T @ np.tile(st.gw, C), np.tile(st.gf, C)]))
    assert np.abs(st.d[:, 0] - x[:system.ndof]).max() <= 1e-12 * np.abs(x[:system.ndof]).max()
    assert np.abs(st.qf[:, :, 0].ravel() - x[system.ndof:]).max() <= 1e-12 * np.abs(x[system.ndof:]).max()


def test_interface_matrix_equals_its_definition(system, car):
    """Exact answer: the interface matrix assembled from the banded blocks of K_bar^-1 equals
    I + W^T K_bar^-1 U computed from its definition with sparse matrices and a direct solve
    of K_bar (W^T = A0 N + A1 N' + A2 N'' per vehicle, U = N^T), to round-off."""
    rng = np.random.default_rng(1)
    st = train_stepper(system, car)
    for _ in range(7):
        st.step(*ground(rng, 3))
    rows = st._rows(st.t)
    N, dN, d2N = (st._n_matrix(x, rows.dofs) for x in (rows.N, rows.dN, rows.d2N))
    C = st.n_vehicles
    bd = lambda A: sp.block_diag([A] * C)  # noqa: E731
    W = bd(st.A0) @ N + bd(st.A1) @ dN + bd(st.A2) @ d2N
    a0, a1 = st.coef.a[:2]
    kbar = (system.K + a0 * system.M + a1 * system.C).tocsc()
    S_ref = np.eye(N.shape[0]) + W @ spla.spsolve(kbar, N.T.toarray())
    S = st.interface_matrix()
    assert np.abs(S - S_ref).max() <= 1e-12 * np.abs(S_ref - np.eye(N.shape[0])).max()


def test_shared_inverse_blocks_equal_their_definition(car):
    """Exact answer: every element's stored blocks (the set ``rep`` names, shared by the
    elements whose blocks are bit for bit the same) equal K_bar^-1 among its contact DOFs and
    those of its partners within the band, from a direct sparse solve of K_bar with unit
    vectors, to 1e-12 of the largest entry (entries below the negligible size are stored as
    zeros); and the uniform stretch of an approach of 150 m does share sets."""
    system = TrackBridgeSystem(load_track_bridge_config(), track_a_before=150.0, track_a_after=40.0)
    st = train_stepper(system, car, k=1, x0=(-125.0, -100.0, -75.0))
    inv, part = st.inverse, st.inverse.part(())
    e0, e1 = inv.elements
    el = st.line.element_contact_dofs[e0:e1 + 1]
    n_el, band = el.shape[0], inv.band
    assert inv.rep.shape == (n_el,) and inv.blocks.shape[:2] == (2 * band + 2, np.unique(inv.rep).size)
    assert inv.blocks.shape[1] < n_el - 20
    dofs = np.unique(el[el >= 0])
    cols = part.index[dofs]
    E = sp.csc_matrix((np.ones(dofs.size), (cols, np.arange(dofs.size))), shape=(part.n, dofs.size))
    G = spla.spsolve(part._A.tocsc(), E).toarray()[cols]
    scale = np.abs(G).max()
    loc = np.searchsorted(dofs, np.where(el >= 0, el, dofs[0]))
    for e in range(n_el):
        for delta in range(-band, band + 1):
            expected = np.zeros((10, 10))
            if 0 <= e + delta < n_el:
                live = (el[e] >= 0)[:, None] & (el[e + delta] >= 0)[None, :]
                expected = np.where(live, G[loc[e][:, None], loc[e + delta][None, :]], 0.0)
            stored = inv.blocks[band + delta, inv.rep[e]]
            assert np.abs(stored - expected).max() <= 1e-12 * scale, (e, delta)
        assert not inv.blocks[2 * band + 1, inv.rep[e]].any()           # the zero blocks of pairs out of the band


def test_window_correction_equals_a_full_solve(system, car):
    """Exact answer (block elimination): K_bar^-1 of a load on a window of rows, from the Schur
    complement on the window and the coupling Phi to the rows outside, equals a solve with
    the whole K_bar, to round-off (the dropped rows of Phi below NEGLIGIBLE)."""
    from vrbi_ros.engine.coupling.stepper import Window
    part = train_stepper(system, car).inverse.part(())
    rng = np.random.default_rng(11)
    for t0, t1 in ((128, 512), (0, 384), (640, part.n)):
        b = rng.normal(size=(t1 - t0, 3))
        full = np.zeros((part.n, 3))
        full[t0:t1] = b
        expected = -part.solve(full)
        d = np.zeros((part.n, 3))
        Window(part._A, t0, t1).correct(d, b)
        assert np.abs(d - expected).max() <= 1e-13 * np.abs(expected).max()


def test_contact_rows_equal_the_element_functions():
    """Exact answer: the rows from monomial coefficients equal the Hermite and linear functions
    of the element (v; w with flipped slopes; theta) and their derivatives, to round-off."""
    sign = np.array([1.0, -1.0, 1.0, -1.0])
    for h in (1.0, 0.5, 0.37):
        s = np.linspace(0.0, h, 11)
        R = shape_rows(s, h)
        for d in range(3):
            ref = np.zeros((s.size, 3, 10))
            ref[:, 0, 0:4] = hermite(s, h, d)
            ref[:, 1, 4:8] = hermite(s, h, d) * sign
            ref[:, 2, 8:10] = linear(s, h, d)
            assert np.abs(R[:, d] - ref).max() <= 1e-14 * np.abs(ref).max()


def test_contact_forces_weight_factor(car):
    """Exact answer (linearity): forces with weight factor g equal those of the loaded car minus
    (1 - g) times those of the weight alone, to round-off."""
    rng = np.random.default_rng(5)
    q, qd, qdd = rng.normal(size=(3, 4, 2, 27)) * 1e-3
    g = np.array([1.0, 0.0, 0.5, 0.0])[:, None]
    V, H = car.contact_forces(q, qd, qdd, gravity=g)
    V1, H1 = car.contact_forces(q, qd, qdd)
    V0, H0 = car.contact_forces(np.zeros(27), np.zeros(27), np.zeros(27))
    w = (1 - g)[..., None, None]
    np.testing.assert_allclose(V, V1 - w * V0, rtol=0, atol=1e-9 * np.abs(V0).max())
    np.testing.assert_allclose(H, H1 - w * H0, rtol=0, atol=1e-9 * np.abs(V0).max())


def test_superposition_run_equals_its_steps():
    """Exact answer: run_superposition (vehicle states buffered, forces computed for many steps
    at once) equals stepping the same run and taking the contact forces at every step, across
    a buffer boundary (300 steps), to round-off."""
    sc = load_scenario("resting_car").with_overrides(direction="bidirectional", arrival="onset", duration_s=1.5)
    _, V, H = Simulation(sc, columns="superposition").run_superposition()
    sim = Simulation(sc, columns="superposition")
    assert sim.n_steps == 300 and V.shape == (301, 3, 1, 4, 2)
    steps = [sim.contact_forces()]
    for _ in range(sim.n_steps):
        sim._advance()
        steps.append(sim.contact_forces())
    Vs, Hs = (np.array([f[i] for f in steps]) for i in (0, 1))
    scale = np.abs(V).max()
    assert np.abs(V - Vs).max() <= 1e-12 * scale
    assert np.abs(H - Hs).max() <= 1e-12 * scale


def test_compiled_step_equals_the_numpy_step(system, car):
    """Exact answer: the compiled step (kernels for the wheel rows, the vehicles' right-hand
    side, the scatters, the window correction and the state update) gives the states of the
    numpy step to round-off, for one column and for three."""
    rng = np.random.default_rng(3)
    for k in (1, 3):
        fast, ref = train_stepper(system, car, k=k), train_stepper(system, car, k=k)
        for _ in range(15):
            g = ground(rng, k)
            fast.step(*g)
            ref._step_numpy(*g)
            for a, b in ((fast.d, ref.d), (fast.dd, ref.dd), (fast.ddd, ref.ddd), (fast.qf, ref.qf),
                         (fast.qfdd, ref.qfdd)):
                assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()
            for a, b in zip(fast.vehicle_state(), ref.vehicle_state()):
                assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()


def test_compiled_filter_and_yq_equal_the_numpy_ones():
    """Exact answer: the compiled step of the 20 Hz force filter with the YQ indices of the
    filtered forces (``Simulation._filtered_yq``) equals ``ContactForceFilter.step`` and
    ``safety.wheelset_yq`` bit for bit, unloaded wheels (V <= 0) included; non-finite forces
    raise as wheelset_yq does."""
    from types import SimpleNamespace

    from vrbi_ros.engine import safety
    rng = np.random.default_rng(11)
    V0, H0 = 60e3 + 5e3 * rng.random((3, 4, 2)), 1e3 * rng.normal(size=(3, 4, 2))
    fast = SimpleNamespace(force_filter=safety.ContactForceFilter(0.005, 20.0, V0, H0))
    ref = safety.ContactForceFilter(0.005, 20.0, V0, H0)
    jumps = 0
    for i in range(200):
        V = V0 + 4e4 * rng.normal(size=V0.shape) * (1 + (i % 40 == 0) * 4)      # now and then wheels unload
        H = H0 + 3e4 * rng.normal(size=H0.shape)
        Vf, Hf, res = Simulation._filtered_yq(fast, V, H)
        jumps += int(res.jump.sum())
        rVf, rHf = ref.step(V, H)
        want = safety.wheelset_yq(rVf, rHf)
        for a, b in ((Vf, rVf), (Hf, rHf), *zip(res, want)):
            assert a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b)
    assert jumps > 0
    with pytest.raises(ValueError, match="NaN or infinite"):
        Simulation._filtered_yq(fast, np.full(V0.shape, np.nan), H0)


@pytest.mark.parametrize("direction", ["lateral", "bidirectional"])
def test_compiled_bridge_outputs_equal_the_full_size_formulas(direction):
    """Exact answer: a step's bridge outputs from the stepped part's rows (the compiled
    ``_OutputRows.outputs``) equal the system's midspan_response, ballast_relative_displacement
    and abutment_kink on the full-size state bit for bit, over 40 steps of a record."""
    sc = load_scenario("resting_car").with_overrides(direction=direction, duration_s=0.5)
    sim = Simulation(sc)
    assert sim._output_rows() is not None
    sys_ = sim.system
    for _ in range(40):
        b = sim.step().bridge
        acc, _, disp = sim.zone_sample(sim.step_index)
        st = sim.stepper
        d0 = st.d[:, 0]
        md, ma = sys_.midspan_response(d0, st.ddd[:, 0])
        lat, ver = np.abs(sys_.ballast_relative_displacement(d0, np.asarray(disp, dtype=float)))
        regions = np.array([[lat[m].max(initial=0.0), ver[m].max(initial=0.0)] for m in sim._region_masks])
        want = (md[:3], ma[:3] + sys_.midspan_quasi_static(acc), md[3], ma[3], lat.max(), ver.max(),
                sys_.abutment_kink(d0), regions)
        got = (b.midspan_displacement, b.midspan_acceleration, b.midspan_torsion, b.midspan_torsion_acceleration,
               b.ballast_lateral, b.ballast_vertical, b.abutment_kink, b.ballast_by_region)
        for x, y in zip(got, want):
            assert np.array_equal(np.asarray(x), np.asarray(y))
    assert np.abs(sim.stepper.d).max() > 0
