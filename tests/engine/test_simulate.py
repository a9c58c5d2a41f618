"""Scenario runs of the coupled train-track-bridge system: statics, symmetry, linearity and
superposition, step = batch, convergence, and bad input."""

import json

import numpy as np
import pytest

from vrbi_ros.cli.main import main
from vrbi_ros.engine.config import ConfigError
from vrbi_ros.engine.studies.scenario import load_scenario
from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.engine.studies.superposition import combine

W_WHEEL = (41.75 + 2 * 3.04 + 4 * 1.78) * 1e3 * 9.81 / 8   # 67 382.4375 N


def resting(**kw):
    return load_scenario("resting_car").with_overrides(**kw)


def test_static_wheel_load_on_roadbed_is_exact():
    """Exact answer: a symmetric car at rest off the bridge (flexible track on the roadbed)
    carries (41.75 + 2*3.04 + 4*1.78) t * g / 8 = 67.38 kN on every wheel, H = 0."""
    sim = Simulation(resting(first_wheelset_x_m=-20.0, pga_lateral_gal=0.0, duration_s=0.05))
    r = sim.run()
    assert W_WHEEL == pytest.approx(67382.4375)
    np.testing.assert_allclose(r.vertical_force, W_WHEEL, rtol=1e-9)
    assert np.abs(r.lateral_force).max() < 1e-9 * W_WHEEL


def test_contact_forces_on_the_bridge_sum_to_the_weight():
    """Exact answer: at rest on the flexible bridge (tracks eccentric, the girder twists) the
    wheel loads differ slightly left/right but their sum is the car's weight, 8 x 67.38 kN;
    H = 0 with no ground motion."""
    sim = Simulation(resting(pga_lateral_gal=0.0, duration_s=0.5))
    r = sim.run()
    np.testing.assert_allclose(r.vertical_force.sum(axis=(1, 2, 3)), 8 * W_WHEEL, rtol=1e-9)
    assert np.abs(r.lateral_force).max() < 1e-9 * W_WHEEL
    assert np.abs(r.vertical_force / W_WHEEL - 1).max() < 1e-4


def test_moving_train_without_ground_motion_symmetry(tmp_path):
    """Exact answer (symmetry): with the tracks on the girder's centreline (l_b = 0) the
    system is symmetric about the vertical plane, so a train on straight track with no
    ground motion has H = 0 and V_L = V_R on every wheel at every step.  With the real
    eccentric track A (l_b = 2.25 m) the girder twists under the train and H stays below
    1e-3 of the static wheel load."""
    from vrbi_ros.engine.paths import config_dir
    text = (config_dir() / "track_bridge.yaml").read_text().replace("track_offset: 2.25", "track_offset: 0.0")
    centred = tmp_path / "centred.yaml"
    centred.write_text(text)
    sc = load_scenario("moving_train").with_overrides(cars=2, pga_lateral_gal=0.0)
    r = Simulation(sc.with_overrides(track_bridge=str(centred))).run()
    assert np.abs(r.lateral_force).max() < 1e-8 * W_WHEEL
    assert np.abs(r.vertical_force[..., 0] - r.vertical_force[..., 1]).max() < 1e-8 * W_WHEEL
    eccentric = Simulation(sc).run()
    assert 0 < np.abs(eccentric.lateral_force).max() < 1e-3 * W_WHEEL


def test_resting_car_yq_proportional_to_pga():
    """Exact answer to first order: lateral motion changes V only through roll, so the
    resting car's max YQ doubles with the lateral PGA (20 -> 40 gal) within 1 %."""
    base = dict(arrival="onset", lead_in_s=1.0, duration_s=6.0)
    y20 = Simulation(resting(pga_lateral_gal=20.0, **base)).run().summary["max_yq"]
    y40 = Simulation(resting(pga_lateral_gal=40.0, **base)).run().summary["max_yq"]
    assert y40 / y20 == pytest.approx(2.0, rel=1e-2)


def test_superposition_equals_separate_run():
    """Exact answer (linearity): gravity + 60 gal lateral + vertical from one three-column run
    equals the bi-directional single run at 60 gal, forces to 1e-9 relative."""
    sc = resting(direction="bidirectional", pga_lateral_gal=60.0, arrival="onset", duration_s=3.0)
    single = Simulation(sc).run()
    _, V, H = Simulation(sc, columns="superposition").run_superposition()
    Vp, Hp = combine(V, H, 60.0, bidirectional=True)
    scale = np.abs(single.vertical_force).max()
    assert np.abs(Vp - single.vertical_force).max() < 1e-9 * scale
    assert np.abs(Hp - single.lateral_force).max() < 1e-9 * scale


@pytest.mark.parametrize("excitation", ["uniform", "wave-passage"])
def test_step_by_step_equals_batch(excitation):
    """Exact answer: stepping with the scenario's own ground samples reproduces run() bit for
    bit, every result it stores (run() writes them straight into its arrays, step() returns
    them as a StepResult), on the bridge under a uniform and a zoned ground motion; and so does
    the general path of the results (the one superposition runs take, each result computed on
    its own and stored from a StepResult)."""
    over = {} if excitation == "uniform" else {"excitation": {"model": "wave-passage", "apparent_velocity_m_s": 500.0}}
    sc = load_scenario("moving_train").with_overrides(cars=2, duration_s=0.4, lead_in_s=0.1,
                                                      direction="bidirectional", **over)
    batch = Simulation(sc).run()
    sim = Simulation(sc)
    steps = [sim.initial_result()] + [sim.step(sim.ground_sample(i) if excitation == "uniform" else None)
                                      for i in range(1, sim.n_steps + 1)]
    got = {
        "vertical_force": [r.vertical_force for r in steps], "lateral_force": [r.lateral_force for r in steps],
        "filtered_vertical_force": [r.filtered_vertical_force for r in steps],
        "filtered_lateral_force": [r.filtered_lateral_force for r in steps],
        "yq": [r.yq for r in steps], "syq": [np.where(np.isfinite(r.syq), r.syq, np.nan) for r in steps],
        "level": [r.level for r in steps], "wheelset_x": [r.wheelset_x for r in steps],
        "midspan_displacement": [[*r.bridge.midspan_displacement, r.bridge.midspan_torsion] for r in steps],
        "midspan_acceleration": [[*r.bridge.midspan_acceleration, r.bridge.midspan_torsion_acceleration]
                                 for r in steps],
        "ballast_lateral": [r.bridge.ballast_lateral for r in steps],
        "ballast_vertical": [r.bridge.ballast_vertical for r in steps],
        "abutment_kink": [r.bridge.abutment_kink for r in steps],
        "ballast_by_region": [r.bridge.ballast_by_region for r in steps],
    }
    general = Simulation(sc)
    general._recorder = lambda out: None
    general = general.run()
    rowless = Simulation(sc)                        # the output rows lost on the way: the general path
    rowless._output_rows = lambda: None if rowless.step_index > 20 else Simulation._output_rows(rowless)
    rowless = rowless.run()
    for name, values in got.items():
        np.testing.assert_array_equal(np.array(values), getattr(batch, name), err_msg=name)
        np.testing.assert_array_equal(getattr(general, name), getattr(batch, name), err_msg=name)
        np.testing.assert_array_equal(getattr(rowless, name), getattr(batch, name), err_msg=name)
    assert np.abs(batch.midspan_acceleration).max() > 0 and np.abs(batch.abutment_kink).max() > 0


def test_convergence_in_time_step_and_element_length(tmp_path):
    """Exact answer (convergence): halving the time step and the element length changes the
    moving train's maximum YQ by less than 2 % (3 cars at 200 km/h, tcu068 at 80 gal, to keep
    the suite short; the 15-car figure is in docs/benchmarks.md)."""
    from vrbi_ros.engine.paths import config_dir
    text = (config_dir() / "track_bridge.yaml").read_text().replace("element_length: 1.0", "element_length: 0.5")
    fine = tmp_path / "track_bridge_fine.yaml"
    fine.write_text(text)
    sc = load_scenario("moving_train").with_overrides(cars=3)
    coarse = Simulation(sc).run().summary["max_yq"]
    refined = Simulation(sc.with_overrides(dt_s=0.0025, track_bridge=str(fine))).run().summary["max_yq"]
    assert abs(refined / coarse - 1) < 0.02


@pytest.mark.parametrize("override, field", [
    (dict(speed_kmh=0.0), "speed_kmh"), (dict(speed_kmh=-10.0), "speed_kmh"), (dict(cars=0), "cars"),
])
def test_bad_scenario_values_name_the_field(override, field):
    """Exact answer: the error names the offending field, before any stepping."""
    with pytest.raises(ConfigError, match=field):
        load_scenario("moving_train").with_overrides(**override)


def test_car_off_the_modelled_track_is_an_error():
    """Exact answer: a car placed far beyond the modelled track is refused naming its position."""
    with pytest.raises(ConfigError, match="first_wheelset_x_m"):
        Simulation(resting(first_wheelset_x_m=1.0e5))


def test_negative_or_nan_mass_in_vehicle_config_named(tmp_path):
    """Exact answer: a negative / NaN mass in the vehicle YAML is an error naming the key."""
    from vrbi_ros.engine.paths import config_dir
    src = (config_dir() / "vehicles" / "shinkansen300.yaml").read_text()
    for bad in ("-41750.0", ".nan"):
        p = tmp_path / "veh.yaml"
        p.write_text(src.replace("mass: 41750.0", f"mass: {bad}", 1))
        with pytest.raises(ConfigError, match="car_body.mass"):
            Simulation(resting(vehicle=str(p)))


def test_bad_members_are_refused_before_any_work():
    """Members of one superposition run may change only their ground motion; members need a
    superposition run; a planning-only Simulation (build=False) cannot step."""
    sc = load_scenario("moving_train").with_overrides(cars=1)
    with pytest.raises(ValueError, match="speed_kmh"):
        Simulation(sc, columns="superposition", members=[sc, sc.with_overrides(speed_kmh=150.0)], build=False)
    with pytest.raises(ValueError, match="superposition"):
        Simulation(sc, members=[sc], build=False)
    with pytest.raises(ValueError, match="at least one"):
        Simulation(sc, columns="superposition", members=[], build=False)
    plan = Simulation(sc, columns="superposition", members=[sc, sc.with_overrides(record="elcentro")], build=False)
    assert plan.n_steps > 0 and plan.track_a_extent_m[0] > 0
    with pytest.raises(RuntimeError, match="build=False"):
        plan.step()


def test_simulate_cli_json_and_outputs(capsys, tmp_path):
    """Exact answer: the documented JSON keys; resting car at 0 gal gives the 67.4 kN static
    load; --out writes a NetCDF file with units and the figures."""
    assert main(["simulate", "resting_car", "--pga", "0", "--duration", "0.2", "--json", "--out", str(tmp_path)]) == 0
    s = json.loads(capsys.readouterr().out)
    keys = {"scenario", "record", "pga_lateral_gal", "pga_vertical_gal", "speed_kmh", "cars", "dt_s", "steps",
            "simulated_time_s", "wall_time_s", "max_yq", "level", "max_yq_per_wheelset", "worst",
            "static_wheel_load_n", "min_vertical_contact_force_n", "max_vertical_contact_force_n",
            "wheelset1_vertical_force_n", "max_ballast_relative_displacement_m", "linear_validity", "outputs"}
    assert keys <= set(s)
    assert s["static_wheel_load_n"] == pytest.approx(67382.4375)
    assert s["level"] == "safe" and s["steps"] == 40
    assert set(s["wheelset1_vertical_force_n"]) == {"left", "right"}
    nc = [p for p in s["outputs"] if p.endswith(".nc")][0]
    from vrbi_ros.io.netcdf import read_run
    data = read_run(nc)
    assert data["units"]["vertical_force"] == "N" and data["vertical_force"].shape == (41, 1, 4, 2)
    assert sum(p.endswith(".png") for p in s["outputs"]) == 2
    # every criterion named with its value and limit; their histories in the NetCDF
    assert set(s["criteria"]) == {"yq", "wheel_yq", "yq_duration", "unloading", "lift_off"}
    assert all({"limit", "peak", "exceeded", "standard"} <= set(c) for c in s["criteria"].values())
    np.testing.assert_array_equal(data["criterion_yq"], data["yq"])          # the paper's YQ itself
    assert data["criterion_unloading"].max() == pytest.approx(s["criteria"]["unloading"]["peak"], rel=1e-12)
    assert "criterion_wheel_yq" not in data                                  # cars at rest: not applicable


def test_the_worst_wheelset_has_one_number_in_summary_json_and_netcdf(capsys, tmp_path):
    """Exact answer: 2 moving cars, 0.3 s at 25 gal: the human summary's "car K, wheelset W" are
    --json's worst.car / worst.wheelset, numbers from 1; the criterion yq peaks at the same place
    (the same first maximum); the NetCDF's coordinates are car 1, 2 and wheelset 1..4, and its YQ
    at coordinate (K, W) - array position [K - 1, W - 1], max_yq_per_wheelset's (K - 1) 4 + W - 1 -
    is the summary's max_yq at its time."""
    xr = pytest.importorskip("xarray")
    argv = ["simulate", "moving_train", "--cars", "2", "--duration", "0.3", "--pga", "25", "--quiet"]
    assert main(argv + ["--json", "--out", str(tmp_path)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    human = capsys.readouterr().out
    w = s["worst"]
    car, wheelset = w["car"], w["wheelset"]
    assert car in (1, 2) and wheelset in (1, 2, 3, 4)
    assert f"max YQ {s['max_yq']:.4f} ({s['level']}) at car {car}, wheelset {wheelset}, t = {w['time_s']:.3f} s" in human
    peak = s["criteria"]["yq"]["peak_at"]
    assert (peak["car"], peak["wheelset"], peak["time_s"]) == (car, wheelset, w["time_s"])
    assert f"at car {car}, wheelset {wheelset}, t = {w['time_s']:.3f} s" in human.split("running-safety")[1]
    assert s["max_yq_per_wheelset"][(car - 1) * 4 + (wheelset - 1)] == s["max_yq"]
    nc = [p for p in s["outputs"] if p.endswith(".nc")][0]
    from vrbi_ros.io.netcdf import read_run
    data = read_run(nc)
    assert data["car"].tolist() == [1, 2] and data["wheelset"].tolist() == [1, 2, 3, 4]
    step = int(round(w["time_s"] / s["dt_s"]))
    assert data["yq"][step, car - 1, wheelset - 1] == pytest.approx(s["max_yq"], rel=1e-12)
    with xr.open_dataset(nc, engine="scipy") as ds:
        assert ds["car"].values.tolist() == [1, 2] and ds["wheelset"].values.tolist() == [1, 2, 3, 4]
        assert float(ds["yq"].sel(car=car, wheelset=wheelset).max()) == pytest.approx(s["max_yq"], rel=1e-12)
        assert json.loads(ds.attrs["summary"])["worst"]["car"] == car


def test_energy_and_limits_on_the_command_line(capsys):
    """--energy gives the balance in the summary; --limit yq=0.02 makes the paper's index trip
    first, at the first step its YQ exceeds 0.02 (a low limit on purpose)."""
    argv = ["simulate", "moving_train", "--cars", "1", "--duration", "1.5", "--json", "--quiet"]
    assert main(argv + ["--energy", "--limit", "yq=0.02"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["energy"]["final_j"]["work_moving_contact"] > 0 and 0 < s["energy"]["relative_residual"] < 0.05   # measured 0.008: the moving contact's discretisation
    first = s["criteria"]["yq"]["first_exceedance"]
    assert s["tripped_first"] == {"criterion": "yq", "time_s": first["time_s"]}
    w = s["record_window_s"]                                   # the record time the run covered
    assert w["head_enters_bridge"] == pytest.approx(s["arrival_record_time_s"], abs=1e-9)
    assert w["end"] - w["start"] == pytest.approx(s["simulated_time_s"], abs=1e-9)
    assert s["criteria"]["yq"]["limit"] == 0.02 and s["criteria"]["yq"]["exceeded"]
    sim = Simulation(load_scenario("moving_train").with_overrides(cars=1, duration_s=1.5))
    r = sim.run()
    k = int(np.flatnonzero((r.yq > 0.02).reshape(r.yq.shape[0], -1).any(axis=1))[0])
    assert first["time_s"] == pytest.approx(k * sim.dt)
    assert main(argv + ["--limit", "unloading=2"]) == 2
    assert "unloading" in capsys.readouterr().err
    assert main(argv + ["--vehicle", "nosuch"]) == 2
    assert "shinkansen300, paper" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["simulate", "moving_train", "--speed", "0"], "--speed"),
    (["simulate", "moving_train", "--cars", "0"], "--cars"),
    (["simulate", "nosuch"], "not found"),
    (["simulate", "moving_train", "--record", "nosuch"], "unknown record"),
])
def test_simulate_bad_input_one_line(capsys, argv, message):
    """Exact answer: exit 2, one line naming the problem."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_a_record_of_the_users_own_drives_a_train(capsys, tmp_path):
    """A one-column text file with --record-dt / --record-units, and a miniSEED file written with
    ObsPy (no units declared: scaled to the PGA, which needs none), each run a train; the text
    file without --record-dt is refused naming the option."""
    obspy = pytest.importorskip("obspy")
    acc = 0.05 * np.random.default_rng(2).standard_normal(2500)           # [g]
    text = tmp_path / "mine.txt"
    np.savetxt(text, acc)
    mseed = tmp_path / "mine.mseed"
    obspy.Stream([obspy.Trace(acc, header={"delta": 0.01, "channel": "HNE"})]).write(str(mseed), format="MSEED")
    base = ["simulate", "moving_train", "--cars", "1", "--duration", "1.2", "--pga", "40", "--json", "--quiet"]
    results = []
    for extra in (["--record", str(text), "--record-dt", "0.01", "--record-units", "g"], ["--record", str(mseed)]):
        assert main(base + extra) == 0
        s = json.loads(capsys.readouterr().out)
        assert s["pga_lateral_gal"] == pytest.approx(40.0) and s["max_yq"] > 0
        results.append(s["max_yq"])
    assert results[0] == pytest.approx(results[1], rel=1e-12)    # the same samples, scaled to the same PGA
    assert main(base + ["--record", str(text), "--record-units", "g"]) == 2
    assert "--record-dt" in capsys.readouterr().err
