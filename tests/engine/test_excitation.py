"""Non-uniform support motion: the zoned seismic loads, the girder's quasi-static motion, the
abutment transition against Hetenyi's closed form, the start from rest, the special cases
(uniform, infinite apparent velocity), superposition, and bad input."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from vrbi_ros.cli.main import main
from vrbi_ros.engine.config import ConfigError, from_mapping
from vrbi_ros.engine.integration import Newmark
from vrbi_ros.engine.excitation import (ZONES, ExcitationConfig, SupportMotion, approach_excitation, delayed,
                                        start_from_rest, support_motion)
from vrbi_ros.engine.motion import GroundMotion
from vrbi_ros.engine.studies.bridge_response import bridge_response
from vrbi_ros.engine.studies.scenario import load_scenario
from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.engine.studies.superposition import combine
from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
from vrbi_ros.engine.track_bridge.system import GIRDER, TRACK_A, TRACK_B

LR, LB, RB, RR = range(4)
FIXED = ExcitationConfig(model="fixed-approaches")


@pytest.fixture(scope="module")
def cfg():
    return load_track_bridge_config()


@pytest.fixture(scope="module")
def system(cfg):
    return TrackBridgeSystem(cfg)


def zone_vector(values: dict) -> np.ndarray:
    """(12,) zoned inputs from {(zone, component): value}."""
    g = np.zeros(12)
    for (z, c), v in values.items():
        g[3 * z + c] = v
    return g


def test_zoned_loads_of_uniform_motion_are_the_synchronous_ones(system):
    """Exact answer: every zone moving alike gives back F_d = K T_r, F_v = C T_r and
    F_a = -M T_b - G of the synchronous formulation (to the round-off of the solve for the
    girder's quasi-static motion, 1e-12 of the entries)."""
    S = np.tile(np.eye(3), (4, 1))
    for uniform, zoned in ((system.F_a, system.F_a_zones), (system.F_v, system.F_v_zones),
                           (system.F_d, system.F_d_zones)):
        assert np.abs(zoned @ S - uniform).max() <= 1e-10 * np.abs(uniform).max()


def test_girder_quasi_static_motion_interpolates_between_the_bearings(system, cfg):
    """Exact answer (multi-support analysis, -K_ff^-1 K_fs u_s): for the simply supported span
    the girder follows the bearings linearly, v(x) = v_L (1 - x/L) + v_R x/L (w alike), with
    the bending rotations of that line (psi = dv/dx, phi = -dw/dx), no torsion, and moves
    longitudinally with the left bearing (u fixed there only)."""
    L = cfg.bridge.span
    R = system.girder_quasi_static
    for i, x in enumerate(system.x[GIRDER]):
        d = system.dofs(GIRDER, i)
        expect = {(1, 3 * LB + 1): 1 - x / L, (1, 3 * RB + 1): x / L, (2, 3 * LB + 2): 1 - x / L,
                  (2, 3 * RB + 2): x / L, (0, 3 * LB + 0): 1.0, (5, 3 * LB + 1): -1 / L, (5, 3 * RB + 1): 1 / L,
                  (4, 3 * LB + 2): 1 / L, (4, 3 * RB + 2): -1 / L}
        for comp in range(6):
            if d[comp] < 0:
                continue
            want = np.zeros(12)
            for (c, col), v in expect.items():
                if c == comp:
                    want[col] = v
            np.testing.assert_allclose(R[d[comp]], want, atol=1e-12)


def test_uniform_offset_strains_nothing(system):
    """Exact answer: a constant offset of every zone alike moves the rails rigidly with the
    ground and leaves the girder undeformed (static solve K d = F_d g)."""
    ug = np.array([0.0, 0.02, 0.05])
    g = np.tile(ug, 4)
    d = spla.spsolve(system.K.tocsc(), system.F_d_zones @ g)
    np.testing.assert_allclose(d[system.T_rail[:, 2] == 1], ug[2], rtol=1e-9)
    np.testing.assert_allclose(d[system.T_rail[:, 1] == 1], ug[1], rtol=1e-9)
    assert np.abs(d[system.T_girder.any(axis=1)]).max() < 1e-9 * ug.max()
    lat, ver = system.ballast_relative_displacement(d, g)
    assert max(np.abs(lat).max(), np.abs(ver).max()) < 1e-9 * ug.max()


@pytest.mark.parametrize("direction", ["lateral", "vertical"])
def test_fixed_approaches_offset_follows_hetenyi_at_the_abutment(cfg, direction):
    """Exact answer (Hetenyi, beam on an elastic foundation whose base steps by D at the
    abutment): w(x) = D - (D/2) e^{-lam x} cos(lam x) on the bridge side, (D/2) e^{lam x}
    cos(lam x) on the roadbed side, lam^4 = k_f / (4 E I), k_f = 2 l_d k*.  A constant offset D of
    the bearings (roadbed ground at rest) displaces the bridge rails by D and the far roadbed
    rails not at all.  Refined mesh (0.25 m, lam h = 0.4) so that the cubic elements resolve the
    0.63 m decay length; tolerance 0.5 % of D."""
    fine = dataclasses.replace(cfg, mesh=dataclasses.replace(cfg.mesh, element_length=0.25))
    s = TrackBridgeSystem(fine)
    r, b = fine.rail, fine.ballast_roadbed
    comp, c, E_I, k = ((2, "w", r.young_modulus * r.lateral_inertia, b.horizontal_stiffness) if direction == "lateral"
                       else (1, "v", r.young_modulus * r.vertical_inertia, b.vertical_stiffness))
    lam = (2 * r.sleeper_half_length * k / (4 * E_I)) ** 0.25
    D = 0.01
    g = zone_vector({(LB, comp): D, (RB, comp): D})
    d = spla.spsolve(s.K.tocsc(), s.F_d_zones @ g)
    xs = s.x[TRACK_A]
    w = np.array([d[s.dof(TRACK_A, i, c)] for i in range(xs.size)])
    near = np.abs(xs) <= 6.0
    x = xs[near]
    exact = np.where(x >= 0, D - 0.5 * D * np.exp(-lam * x) * np.cos(lam * x), 0.5 * D * np.exp(lam * x) * np.cos(lam * x))
    assert np.abs(w[near] - exact).max() < 5e-3 * D
    assert abs(w[np.argmin(np.abs(xs - fine.bridge.span / 2))] - D) < 1e-4 * D        # bridge rails: D
    assert np.abs(w[xs < -15.0]).max() < 1e-6 * D                                       # far roadbed: at rest
    kink = s.abutment_kink(d)                      # w(+2 m) - w(-2 m) = D (1 - e^{-2 lam} cos 2 lam)
    a = 2.0 * lam
    assert kink[0, 0 if direction == "lateral" else 1] == pytest.approx(D * (1 - np.exp(-a) * np.cos(a)), rel=2e-3)


def test_delay_is_exact_for_whole_steps_and_keeps_a_v_d_consistent():
    """Exact answer: a delay of 7 steps shifts every series by 7 samples (to round-off of the
    FFT); a zero delay returns the motion itself."""
    t = np.arange(4000) * 0.005
    a = np.exp(-((t - 10) / 0.7) ** 2)[:, None] * np.array([0.0, 0.3, 1.0])
    m = GroundMotion("synthetic", 0.005, t, a, np.cumsum(a, axis=0) * 0.005, np.zeros_like(a), 1.0,
                     (0.05, 0.1, 25, 30), 5.0, ("lateral", "vertical"))
    assert delayed(m, 0.0) is m
    late = delayed(m, 7 * 0.005)
    np.testing.assert_allclose(late.acc[7:], m.acc[:-7], atol=1e-12)
    np.testing.assert_allclose(late.vel[7:], m.vel[:-7], atol=1e-11)


def _ramp_motion(D: float, t1: float, t2: float, n: int = 6000, dt: float = 0.005) -> GroundMotion:
    """A lateral ground displacement rising smoothly from 0 to D between t1 and t2 [s] (a
    raised cosine), with its exact velocity and acceleration; at rest before and after."""
    t = np.arange(n) * dt
    s = np.clip((t - t1) / (t2 - t1), 0, 1)
    k = np.pi / (t2 - t1)
    inside = (t > t1) & (t < t2)
    disp = np.zeros((n, 3))
    vel, acc = np.zeros((n, 3)), np.zeros((n, 3))
    disp[:, 2] = 0.5 * D * (1 - np.cos(np.pi * s))
    vel[:, 2] = np.where(inside, 0.5 * D * k * np.sin(np.pi * s), 0.0)
    acc[:, 2] = np.where(inside, 0.5 * D * k * k * np.cos(np.pi * s), 0.0)
    return GroundMotion("ramp", dt, t, acc, vel, disp, 1.0, (0.05, 0.1, 25, 30), 0.0, ("lateral",))


def test_start_from_rest_leaves_the_true_relative_motion_and_no_drift(system, cfg):
    """Exact answers, the run starting in the middle of a ground ramp (moving and displaced):
    every zone starts at rest; from the end of the fade on, the zones' relative motion is the
    true one (bearings minus roadbed = the record's motion), and the only other change is the
    re-basing r(t) = d0 + v0 (t - t0), the same for every zone (a rigid translation).  Under
    fixed-approaches the track-bridge system then settles at the explained state: bridge rails
    at D - r, far roadbed rails at -r, rail-deck ballast strain zero on the span away from the
    abutments, and no drift of the relative displacement."""
    D, t0, fade = 0.02, 5.0, 2.0
    m = _ramp_motion(D, 3.0, 8.0)
    sm = start_from_rest(support_motion(m, FIXED, cfg.bridge.span), t0, fade)
    acc, vel, disp = sm.arrays()
    for q in (vel, disp):
        assert np.abs(q[0]).max() == 0.0                                     # at rest at the start
    i0 = int(round(t0 / m.dt))
    t = m.time[i0:] - m.time[i0]
    r = m.disp[i0, 2] + m.vel[i0, 2] * t                                     # the rigid re-basing
    after = t >= fade
    np.testing.assert_allclose(disp[after, LB, 2] - disp[after, LR, 2], m.disp[i0:][after, 2], atol=1e-15)
    np.testing.assert_allclose(disp[after, LR, 2], -r[after], atol=1e-15)
    np.testing.assert_allclose(disp[after, RR, 2], -r[after], atol=1e-15)
    # the track-bridge system (no train) under it, 25 s: the ramp is over 3 s after the start
    stepper = Newmark(system.M, system.C, system.K, m.dt, f0=system.seismic_force(acc[0], vel[0], disp[0]))
    for i in range(1, acc.shape[0]):
        stepper.step(system.seismic_force(acc[i], vel[i], disp[i]))
    static = spla.spsolve(system.K.tocsc(), system.F_d_zones @ zone_vector({(LB, 2): D, (RB, 2): D}))
    explained = static - system.T_rail[:, 2] * r[-1]                # + the rigid re-basing of the rails
    assert np.abs(stepper.d - explained).max() < 1e-6 * D
    assert np.abs(stepper.v - system.T_rail[:, 2] * (-m.vel[i0, 2])).max() < 1e-6 * D   # no drift between zones


def test_start_from_rest_is_bit_for_bit_todays_under_uniform_motion():
    """Exact answer: with every zone alike the zones' differences are zero and the start is
    the re-basing of the common motion, GroundMotion.from_time, bit for bit."""
    m = _ramp_motion(0.02, 3.0, 8.0)
    sm = start_from_rest(support_motion(m, ExcitationConfig(), 30.0), 5.0, 1.0)
    ref = m.from_time(5.0)
    for z in sm.zones:
        assert z is sm.common
        assert np.array_equal(z.disp, ref.disp) and np.array_equal(z.acc, ref.acc)


def moving(**kw):
    return load_scenario("moving_train").with_overrides(**{"cars": 1, "record": "tcu068", **kw})


def with_excitation(sc, exc: ExcitationConfig):
    return sc.with_overrides(excitation=dataclasses.asdict(exc))


def test_uniform_zones_equal_the_synchronous_formulation():
    """Exact answer: a run with every zone moving alike through the zoned loads equals the
    same run through the synchronous loads F_a, F_v, F_d of the uniform formulation (put in one
    zone's columns, the others zero) to round-off: forces, YQ and bridge state."""
    sc = moving(pga_lateral_gal=80.0, direction="bidirectional")
    assert sc.excitation.is_uniform
    r_zoned = Simulation(sc).run()
    # the synchronous formulation: the system's zoned loads replaced by F_a, F_v, F_d in the
    # left bearing's columns (the others zero); every zone carries the record's motion
    cache = {}
    system = Simulation(sc, cache=cache, build=True).system
    for k, F in (("F_a_zones", system.F_a), ("F_v_zones", system.F_v), ("F_d_zones", system.F_d)):
        Z = np.zeros_like(getattr(system, k))
        Z[:, 3:6] = F
        setattr(system, k, Z)
    del cache["inverse"], cache["inverse_dt"]           # factorised again, on the patched loads
    sync = Simulation(sc, cache=cache)
    assert sync.system is system
    r_sync = sync.run()
    scale = np.abs(r_zoned.lateral_force).max()
    assert np.abs(r_zoned.lateral_force - r_sync.lateral_force).max() < 1e-9 * scale
    assert np.abs(r_zoned.vertical_force - r_sync.vertical_force).max() < 1e-9 * np.abs(r_zoned.vertical_force).max()
    np.testing.assert_allclose(r_zoned.yq, r_sync.yq, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(r_zoned.midspan_displacement, r_sync.midspan_displacement, rtol=0,
                               atol=1e-9 * np.abs(r_zoned.midspan_displacement).max())


def test_wave_passage_at_infinite_velocity_is_uniform():
    """Exact answer: an apparent velocity of 1e12 m/s delays the right zones by 3e-11 s, so
    the run equals the uniform one (to 1e-9 of the forces)."""
    sc = moving(pga_lateral_gal=80.0)
    a = Simulation(sc).run()
    b = Simulation(with_excitation(sc, ExcitationConfig(model="wave-passage", apparent_velocity_m_s=1e12))).run()
    assert np.abs(a.lateral_force - b.lateral_force).max() < 1e-9 * np.abs(a.lateral_force).max()
    assert b.summary["excitation"]["zones"]["right_bearing"]["delay_s"] == pytest.approx(30.0 / 1e12)


@pytest.mark.parametrize("exc", [FIXED, ExcitationConfig(model="wave-passage", apparent_velocity_m_s=500.0),
                                 approach_excitation(0.4, 0.3)], ids=["fixed", "wave500", "zones"])
def test_superposition_equals_a_direct_run_under_differential_motion(exc):
    """Exact answer (linearity): the forces of a direct run at 40 gal lateral + vertical equal
    gravity + 40 x the unit-PGA columns of one superposition run, to 1e-9 relative."""
    sc = with_excitation(moving(pga_lateral_gal=40.0, direction="bidirectional"), exc)
    direct = Simulation(sc).run()
    _, V, H = Simulation(sc, columns="superposition").run_superposition()
    Vc, Hc = combine(V, H, 40.0, True)
    assert np.abs(Hc - direct.lateral_force).max() < 1e-9 * np.abs(direct.lateral_force).max()
    assert np.abs(Vc - direct.vertical_force).max() < 1e-9 * np.abs(direct.vertical_force).max()


def test_resting_car_on_the_span_feels_no_difference_from_fixed_approaches():
    """Exact answer: with every wheel on the span (5 to 25 m from the left support, farther
    than the 2 m transitions from both abutments), holding the approaches' ground at rest
    changes nothing the car feels but the rail's transition tails: the maximum YQ changes by
    less than 1 % (the strong motion of TCU068, 30 s)."""
    sc = load_scenario("resting_car").with_overrides(record="tcu068", pga_lateral_gal=80.0, duration_s=30.0,
                                                     arrival="time", arrival_time_s=25.0)
    u = Simulation(sc).run().summary
    f = Simulation(with_excitation(sc, FIXED)).run().summary
    assert f["abutment_kink_m"]["left"]["lateral"] > 0.05                  # the approaches do differ
    assert f["max_yq"] == pytest.approx(u["max_yq"], rel=0.01)


@pytest.mark.parametrize("mapping, message", [
    ({"model": "wave-passage", "apparent_velocity_m_s": 0.0}, "apparent_velocity_m_s > 0"),
    ({"model": "wave-passage", "apparent_velocity_m_s": -300.0}, "apparent_velocity_m_s"),
    ({"model": "zones", "middle_roadbed": {"factor": 0.0}}, "unknown key"),
    ({"model": "uniform", "left_roadbed": {"factor": 0.0}}, "are for model zones"),
    ({"model": "zones", "left_roadbed": {"factr": 0.0}}, "excitation.left_roadbed.factr"),
])
def test_bad_excitation_is_named(mapping, message):
    with pytest.raises(ConfigError, match=message):
        moving().with_overrides(excitation=mapping)


def test_delay_longer_than_the_record_is_refused_before_any_work():
    sc = moving().with_overrides(excitation={"model": "zones", "right_bearing": {"delay_s": 500.0}})
    with pytest.raises(ConfigError, match="right_bearing: delay 500 s is longer than the record"):
        Simulation(sc, build=False)


def test_zone_record_with_another_time_step_is_refused():
    sc = moving(record="elcentro").with_overrides(excitation={"model": "zones", "left_roadbed": {"record": "northridge"}})
    with pytest.raises(ConfigError, match="zone record 'northridge' has time step 0.02 s.*0.01 s"):
        Simulation(sc, build=False)


def test_a_uniform_sample_is_refused_under_differential_motion():
    sim = Simulation(with_excitation(moving(duration_s=0.05), FIXED))
    with pytest.raises(ValueError, match="give the zones' \\(4, 3\\) samples"):
        sim.step((np.zeros(3), np.zeros(3), np.zeros(3)))


@pytest.mark.parametrize("argv, message", [
    (["--approach", "wave-passage"], "needs --apparent-velocity"),
    (["--apparent-velocity", "-5"], "--apparent-velocity must be > 0"),
    (["--approach", "fixed-approaches", "--approach-factor", "0.5"], "not of --approach fixed-approaches"),
    (["--approach-factor", "abc"], "--approach-factor: expected a number"),
    (["--corners", "0.1,0.05,25,30"], "--corners: expected four increasing"),
])
def test_simulate_bad_excitation_options_one_line(capsys, argv, message):
    assert main(["simulate", "moving_train", "--cars", "1", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_simulate_json_reports_the_excitation_and_where(capsys):
    """The summary's new keys: the model, the worst wheelset's position from the left
    abutment, the rail kink at each abutment and the ballast by zone."""
    assert main(["simulate", "moving_train", "--cars", "1", "--pga", "25", "--approach", "fixed-approaches",
                 "--json", "--quiet"]) == 0
    import json
    s = json.loads(capsys.readouterr().out)
    assert s["excitation"]["model"] == "fixed-approaches"
    assert s["excitation"]["zones"]["left_roadbed"]["factor"] == 0.0
    assert set(s["abutment_kink_m"]) == {"left", "right"} and set(s["abutment_kink_m"]["left"]) == {"lateral", "vertical"}
    assert set(s["ballast_by_zone"]) == {"span", "transitions", "roadbed"}
    assert s["ballast_by_zone"]["transitions"]["linear_validity"] is False       # the kink strains the ballast
    assert -30.0 < s["worst"]["x_m"] < 100.0
    assert s["ground_peaks"]["run_window"]["lateral"]["pgd"] <= s["ground_peaks"]["processed"]["lateral"]["pgd"]


# ------------------------------------------------------------------------- safety maps

def _plan(base, factors=None, records=("tcu068", "elcentro"), speeds=(200.0,), pgas=(0.0, 8.0, 25.0)):
    from vrbi_ros.engine.studies.map_cache import fingerprint, run_key
    from vrbi_ros.engine.studies.maps import map_grid, plan_map
    grid = map_grid(list(records), speeds, pgas, approach_factors=factors)
    prints = fingerprint(base, grid.records)
    return plan_map(base, grid, key=lambda r: run_key(r, prints))


def test_map_cell_under_fixed_approaches_equals_a_direct_run():
    """Exact answer (linearity): the map's value at (record, speed, PGA) under fixed-approaches,
    from one engine run for both records, equals a direct run at that PGA, to 1e-9 relative."""
    from vrbi_ros.engine.studies.maps import batch_runs, run_map_batch
    base = with_excitation(moving(), FIXED)
    plan = _plan(base)
    (batch,) = batch_runs(plan.runs)
    rows = {r["record"]: r for r in run_map_batch(batch)}
    for run in plan.runs:
        for j, p in enumerate(run.pga_gal[1:], start=1):
            direct = Simulation(run.scenario.with_overrides(pga_lateral_gal=p, direction="lateral"),
                                track_a=plan.track_a).run().summary["max_yq"]
            assert rows[run.record]["max_yq"]["lateral"][j] == pytest.approx(direct, rel=1e-9), (run.record, p)


def test_approach_factor_axis_ends_are_fixed_approaches_and_uniform():
    """Exact answer (linearity in the approaches' factor f): the third axis at f = 0 equals
    the fixed-approaches map and at f = 1 the uniform map, at f = 0.5 a direct run with the
    approaches' ground at half the record, to 1e-9 relative."""
    from vrbi_ros.engine.studies.maps import batch_runs, run_map_batch
    plan = _plan(moving(), factors=(0.0, 0.5, 1.0), records=("tcu068",))
    (batch,) = batch_runs(plan.runs)
    assert batch.columns == 5
    (row,) = run_map_batch(batch)
    by = row["max_yq_by_approach_factor"]
    for f, exc in ((0.0, FIXED), (1.0, ExcitationConfig()), (0.5, approach_excitation(0.5))):
        ref_plan = _plan(with_excitation(moving(), exc), records=("tcu068",))
        (ref,) = run_map_batch(batch_runs(ref_plan.runs)[0])
        for d in ("lateral", "bidirectional"):
            np.testing.assert_allclose(by[repr(f)][d], ref["max_yq"][d], rtol=1e-9, atol=1e-15)


def test_general_form_from_a_scenario_yaml(tmp_path):
    """The general form read from a scenario file: per-zone factors and delays resolve as
    written, and the zones' motions are f u(t - tau) of the record's."""
    from vrbi_ros.engine.paths import config_dir
    text = (config_dir() / "scenarios" / "moving_train.yaml").read_text().replace(
        "excitation:\n  model: uniform",
        "excitation:\n  model: zones\n  left_roadbed: {factor: 0.5, delay_s: 0.1}\n  right_roadbed: {factor: 0.25}")
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    sc = load_scenario(path).with_overrides(cars=1)
    zones = sc.excitation.resolve(30.0)
    assert [z.factor for z in zones] == [0.5, 1.0, 1.0, 0.25] and zones[0].delay_s == 0.1
    sim = Simulation(sc, build=False)
    ref = delayed(sim.processed_motion, 0.1)
    i0 = int(round(sim.start_record_time_s / ref.dt))
    # after the fade: left roadbed minus left bearing = 0.5 u(t - 0.1) - u(t), exactly
    acc, vel, disp = sim.support.arrays()
    k = int(round(sc.fade_in / ref.dt)) + 5
    np.testing.assert_allclose(disp[k:200, LR] - disp[k:200, LB],
                               0.5 * ref.disp[i0 + k:i0 + 200] - sim.processed_motion.disp[i0 + k:i0 + 200], atol=1e-15)


def test_output_names_carry_the_model_and_stay_in_the_folder(tmp_path, capsys):
    """Every file of a sweep under wave-passage lands in --out itself (no '/' from "m/s" in a
    name), named after the model."""
    assert main(["simulate", "moving_train", "--cars", "1", "--pga-sweep", "0:20:10", "--approach", "wave-passage",
                 "--apparent-velocity", "500", "--out", str(tmp_path), "--quiet"]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["moving_train_max_yq_vs_pga_lateral_wave-passage-500mps.csv",
                     "moving_train_max_yq_vs_pga_lateral_wave-passage-500mps.png"]
