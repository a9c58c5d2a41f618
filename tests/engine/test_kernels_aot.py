"""The kernels built ahead of time (vrbi_ros.engine.integration.aot) against Numba's just-in-time
kernels, the check of their argument types, and the fallback when the source changes."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from vrbi_ros.engine.integration import aot, kernels

#: a short coupled run (three cars entering the span, three state columns) whose states are printed
RUN = textwrap.dedent("""
    import json, sys
    import numpy as np
    from vrbi_ros.engine.coupling import CoupledStepper, TrackLine, VehicleModel
    from vrbi_ros.engine.integration import kernels
    from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
    from vrbi_ros.engine.vehicle import Car, load_vehicle
    cfg = load_track_bridge_config()
    system = TrackBridgeSystem(cfg, track_a_before=70.0, track_a_after=40.0)
    car = Car(load_vehicle(), gravity=cfg.gravity)
    st = CoupledStepper(system, TrackLine(system, "A"), VehicleModel.from_car(car), [-45.0, -20.0, 5.0], 40.0,
                        0.005, gravity=np.eye(3)[0], t_end=0.2)
    rng = np.random.default_rng(3)
    for _ in range(30):
        st.step(*[rng.normal(size=(3, 3)) * np.array([[0.0], [0.3], [0.5]]) for _ in range(3)])
    q = st.vehicle_state()
    # a whole run: the window correction, contact forces, filtered YQ and bridge outputs
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation
    sim = Simulation(load_scenario("moving_train").with_overrides(record="tcu068", pga_lateral_gal=80, cars=2,
                                                                  duration_s=0.4))
    r = sim.run()
    run = {k: np.asarray(getattr(r, k)).tolist() for k in ("vertical_force", "lateral_force", "yq", "syq",
           "filtered_vertical_force", "filtered_lateral_force", "midspan_displacement", "midspan_acceleration",
           "ballast_lateral", "ballast_vertical", "abutment_kink")}
    json.dump({"backend": kernels.BACKEND, "d": st.d.tolist(), "ddd": st.ddd.tolist(),
               "q": [x.tolist() for x in q], "window": sim.stepper._pattern_cache.window is not None, "run": run},
              sys.stdout)
""")


def _run(env_extra: dict) -> dict:
    env = dict(os.environ, **env_extra)
    out = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def test_make_built_the_kernels_for_this_source():
    """``make`` builds the module when it sets up .venv (and again after kernels.py changes), so
    the engine runs the kernels built ahead of time: no Numba in a process that steps."""
    if os.environ.get("VRBI_KERNELS", "").lower() == "jit":
        pytest.skip("VRBI_KERNELS=jit forces Numba's just-in-time kernels")
    assert kernels.BACKEND == "aot", (
        f"no built kernel module {aot.module_name()} for this source, Python, numpy and CPU: `make test` rebuilds "
        "it after kernels.py changes; after other changes `rm .venv/.vrbi-kernels-built` first")
    out = subprocess.run([sys.executable, "-c", "import sys; from vrbi_ros.engine.integration import kernels; "
                          "print(kernels.BACKEND, 'numba' in sys.modules)"], capture_output=True, text=True,
                         timeout=300)
    assert out.stdout.split() == ["aot", "False"], out.stderr
    # every public kernel runs from the built module (none left a plain Python function)
    jit = subprocess.run([sys.executable, "-c", "from vrbi_ros.engine.integration import aot, kernels; "
                          "print(' '.join(aot.kernel_names(kernels)))"], env=dict(os.environ, VRBI_KERNELS="jit"),
                         capture_output=True, text=True, timeout=300)
    names = jit.stdout.split()
    assert len(names) >= 13, jit.stderr
    python_functions = [n for n in names if type(getattr(kernels, n)).__name__ == "function"
                        and getattr(getattr(kernels, n), "__module__", "") == kernels.__name__]
    assert not python_functions, f"kernels left as Python functions: {python_functions}"


def test_built_kernels_equal_the_jit_kernels():
    """Exact answer: the same source compiled ahead of time and just in time gives the same
    coupled states (structure displacement and acceleration, full vehicle states over 30 steps
    with three state columns) and the same run of two cars with its window correction (contact
    forces, filtered forces, YQ and its sliding mean, midspan, ballast and abutment outputs) to
    round-off, 1e-12 of each quantity's largest value."""
    built = _run({})
    jit = _run({"VRBI_KERNELS": "jit"})
    assert jit["backend"] == "jit"
    if built["backend"] != "aot":
        pytest.fail("no built kernel module for this source (see test_make_built_the_kernels_for_this_source)")
    for key in ("d", "ddd"):
        a, b = np.array(built[key]), np.array(jit[key])
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    for a, b in zip(built["q"], jit["q"]):
        a, b = np.array(a), np.array(b)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert built["window"] and jit["window"]
    for key, b in jit["run"].items():
        a, b = np.array(built["run"][key], dtype=float), np.array(b, dtype=float)
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)), key
        ok = ~np.isnan(b)
        assert np.abs(a[ok] - b[ok]).max() <= 1e-12 * max(np.abs(b[ok]).max(), 1e-300), key


def test_checked_kernel_names_the_wrong_argument():
    """A call with an argument of another dtype, dimension or layout than compiled for raises
    TypeError naming the kernel and the argument, and never reaches the compiled code."""
    calls = []
    spec = [["int32", 1, "C"], ["scalar", "float64"], ["float64", 2, "C"]]
    fn = aot.checked("cholesky_solve", lambda *a: calls.append(a) or "ran", spec)
    ok = (np.zeros(3, dtype=np.int32), 1.0, np.zeros((4, 2)))
    assert fn(*ok) == "ran"
    with pytest.raises(TypeError, match=r"kernel cholesky_solve: argument 0 is \(int64, 1-d, C\), compiled for "
                                        r"\(int32, 1-d, C\)"):
        fn(np.zeros(3, dtype=np.int64), 1.0, np.zeros((4, 2)))
    with pytest.raises(TypeError, match=r"argument 2 is \(float64, 2-d, F\)"):
        fn(ok[0], 1.0, np.asfortranarray(np.zeros((4, 2))))
    with pytest.raises(TypeError, match=r"argument 2 is \(float64, 1-d, C\)"):
        fn(ok[0], 1.0, np.zeros(8))
    with pytest.raises(TypeError, match="2 arguments, expected 3"):
        fn(ok[0], 1.0)
    assert len(calls) == 1


def test_engine_kernels_are_checked_in_the_tests():
    """The test session checks every call of the built kernels (conftest sets VRBI_KERNEL_CHECK=1):
    an int64 index array where the substitution was compiled for uint32 raises, not crashes."""
    if kernels.BACKEND != "aot":
        pytest.skip("Numba's just-in-time kernels compile for whatever types they get")
    ptr, idx, val = np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.uint32), np.zeros(0)
    with pytest.raises(TypeError, match="kernel cholesky_solve: argument 0 is"):
        kernels.cholesky_solve(ptr, idx, val, ptr, idx, val, np.ones(1), np.ones((1, 1)), np.empty((1, 1)))


def test_a_changed_source_names_another_module(tmp_path, monkeypatch):
    """The module's name follows the kernels' source: after an edit the built module no longer
    matches and ``load`` finds none (the kernels fall back to Numba until ``make`` rebuilds)."""
    src = tmp_path / "kernels.py"
    src.write_bytes(aot.SOURCE.read_bytes())
    monkeypatch.setattr(aot, "SOURCE", src)
    same = aot.module_name()
    src.write_bytes(aot.SOURCE.read_bytes() + b"\n# edited\n")
    edited = aot.module_name()
    assert same.startswith(aot.PREFIX) and edited.startswith(aot.PREFIX) and same != edited
    assert aot.load() is None


def test_integer_element_length_steps_as_a_float_one():
    """Exact answer: an element length given as an integer through the Python API (1 instead of
    1.0) builds the same system, and the coupled run steps to the same states bit for bit (the
    track line keeps its coordinates as floats, the type the compiled kernels take; an int64
    array there was read as floats by the kernel built ahead of time)."""
    from vrbi_ros.engine.coupling import CoupledStepper, TrackLine, VehicleModel
    from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
    from vrbi_ros.engine.vehicle import Car, load_vehicle
    cfg = load_track_bridge_config()
    car = VehicleModel.from_car(Car(load_vehicle(), gravity=cfg.gravity))
    states = []
    for h in (1, 1.0):
        system = TrackBridgeSystem(cfg.replace(mesh={"element_length": h}), track_a_before=40.0, track_a_after=20.0)
        line = TrackLine(system, "A")
        assert line.x.dtype == np.float64 and isinstance(line.h, float)
        st = CoupledStepper(system, line, car, [-15.0], 40.0, 0.005, t_end=0.1)
        rng = np.random.default_rng(2)
        for _ in range(10):
            st.step(*[rng.normal(size=3) * np.array([0.0, 0.3, 0.5]) for _ in range(3)])
        states.append((st.d, st.qf))
    assert np.array_equal(states[0][0], states[1][0]) and np.array_equal(states[0][1], states[1][1])


@pytest.mark.parametrize("variable, value", [("VRBI_KERNELS", "numba"), ("VRBI_KERNEL_CHECK", "yes")])
def test_a_mistyped_kernel_setting_is_an_error(variable, value):
    """A value of VRBI_KERNELS (auto, jit) or VRBI_KERNEL_CHECK (1, 0) the engine does not know
    stops the command before any work with an error naming the variable and the values it
    takes, instead of being ignored."""
    out = subprocess.run([sys.executable, "-m", "vrbi_ros.cli.main", "simulate", "moving_train", "--duration", "0.1",
                          "--json"], env=dict(os.environ, **{variable: value}), capture_output=True, text=True,
                         timeout=300)
    assert out.returncode != 0 and out.stdout == ""
    allowed = "auto, jit" if variable == "VRBI_KERNELS" else "1, 0"
    assert f"{variable}={value!r}: expected one of {allowed}" in out.stderr, out.stderr
