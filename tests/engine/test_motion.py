"""Ground-motion processing: resampling, Ormsby band-pass, integration, scaling, GroundMotion."""

from __future__ import annotations

import dataclasses
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from vrbi_ros.engine import config
from vrbi_ros.engine.motion import (AXIS, GroundMotion, ProcessingConfig, ormsby_gain, process_record,
                                    resample)
from vrbi_ros.engine.records import Record, load_record, processing_config

DT = 0.005  # solver step [s]
X, Y, Z = 0, 1, 2


def synthetic(a, dt=DT, vertical=None) -> Record:
    components = {"lateral": a} if vertical is None else {"lateral": a, "vertical": vertical}
    return Record(name="synthetic", source=None, dt=dt, components=components, units="m/s2")


def pulse(t, t0=5.0, duration=10.0, f=2.0, amplitude=0.1):
    """d = D w sin(2 pi f s) with w = sin^2(pi s / T), s = t - t0 in [0, T]; v, a its derivatives.

    Returns (a [m/s^2], v [m/s], d [m]); all vanish outside [t0, t0 + T] (f T is an integer)."""
    s = np.clip(t - t0, 0.0, duration)
    k, w = np.pi / duration, 2 * np.pi * f
    win, dwin, ddwin = np.sin(k * s) ** 2, k * np.sin(2 * k * s), 2 * k ** 2 * np.cos(2 * k * s)
    inside = (t >= t0) & (t <= t0 + duration)
    d = amplitude * win * np.sin(w * s)
    v = amplitude * (dwin * np.sin(w * s) + w * win * np.cos(w * s))
    a = amplitude * (ddwin * np.sin(w * s) + 2 * w * dwin * np.cos(w * s) - w ** 2 * win * np.sin(w * s))
    return a * inside, v * inside, d * inside


def record_part(motion: GroundMotion, n: int) -> slice:
    start = int(round(motion.record_start / motion.dt))
    return slice(start, start + n)


def test_analytic_pulse_integrates_to_its_velocity_and_displacement():
    """Exact answer: a 2 Hz pulse d = D sin^2(pi s/T) sin(2 pi f s) (band 1.8-2.2 Hz, inside
    0.05-30 Hz) comes back with a, v, d equal to the analytic ones within 1e-3 of PGA, PGV, PGD:
    the trapezoidal rule's error is (omega dt)^2/12 = 3.3e-4 per integration (6.6e-4 for d)."""
    t = np.arange(0.0, 20.0, DT)
    a, v, d = pulse(t)
    motion = process_record(synthetic(a))
    part = record_part(motion, t.size)
    for got, exact in ((motion.acc, a), (motion.vel, v), (motion.disp, d)):
        scale = np.max(np.abs(exact))
        assert np.max(np.abs(got[part, Z] - exact)) <= 1e-3 * scale
        assert np.max(np.abs(got[:, Z])) <= (1 + 1e-3) * scale
        assert np.max(np.abs(got[:, [X, Y]])) == 0.0
    assert motion.scale_factor == 1.0


def test_ormsby_gain_trapezoid():
    """Exact answer: 0 below f1 and above f4, 1 on [f2, f3], linear ramps (0.5 at mid-ramp)."""
    corners = (0.05, 0.1, 25.0, 30.0)
    f = np.array([0.0, 0.02, 0.05, 0.075, 0.1, 5.0, 25.0, 27.5, 30.0, 40.0, -5.0])
    np.testing.assert_allclose(ormsby_gain(f, corners), [0, 0, 0, 0.5, 1, 1, 1, 0.5, 0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("freq, gain", [(5.0, 1.0), (0.5, 1.0), (20.0, 1.0), (0.01, 0.0), (45.0, 0.0)])
def test_filter_passes_band_and_removes_outside(freq, gain):
    """Exact answer: a Hann-windowed sine (spectral width 2/T) comes out multiplied by the gain,
    1 in the pass band, 0 below f1 = 0.05 Hz or above f4 = 30 Hz, within 1e-3 of its amplitude."""
    duration = 2000.0 if freq < 0.1 else 40.0  # the window's spectral width 2/T stays inside the band
    t = np.arange(0.0, duration, DT)
    a = np.sin(np.pi * t / duration) ** 2 * np.sin(2 * np.pi * freq * t)
    motion = process_record(synthetic(a))
    out = motion.acc[record_part(motion, t.size), Z]
    assert np.max(np.abs(out - gain * a)) <= 1e-3


def test_resampling_preserves_low_frequency_sine():
    """Exact answer: sin(2 pi 1 Hz t) sampled at 0.01 s, resampled to 0.005 s, equals the sine at
    the new instants within 1e-3 (away from the first and last second, where the FIR sees zeros);
    equal steps return the series unchanged; a non-rational ratio (cubic spline) also within 1e-3."""
    t = np.arange(0.0, 20.0, 0.01)
    out = resample(np.sin(2 * np.pi * t), 0.01, DT)
    t_out = np.arange(out.size) * DT
    interior = (t_out > 1.0) & (t_out < 19.0)
    assert out.size == 2 * t.size
    assert np.max(np.abs(out - np.sin(2 * np.pi * t_out))[interior]) <= 1e-3
    np.testing.assert_array_equal(resample(np.sin(t), DT, DT), np.sin(t))
    t_odd = np.arange(0.0, 20.0, 0.0073 * np.pi / 3)
    out = resample(np.sin(2 * np.pi * t_odd), t_odd[1], DT)
    t_out = np.arange(out.size) * DT
    assert np.max(np.abs(out - np.sin(2 * np.pi * t_out))) <= 1e-3


def test_pga_scaling_exact_and_vertical_by_the_same_factor():
    """Exact answer: lateral PGA = 0.8 m/s^2 to 1e-12 relative; the vertical is the unscaled
    vertical times the same factor (1e-12); the vertical/lateral PGA ratio is unchanged."""
    rec = load_record("tcu068")
    free, scaled = process_record(rec), process_record(rec, pga=0.8)
    assert abs(scaled.pga[Z] - 0.8) <= 1e-12 * 0.8
    assert scaled.scale_factor == pytest.approx(0.8 / free.pga[Z], rel=1e-12)
    np.testing.assert_allclose(scaled.acc, free.acc * scaled.scale_factor, rtol=1e-12, atol=1e-15)
    assert scaled.pga[Y] / scaled.pga[Z] == pytest.approx(free.pga[Y] / free.pga[Z], rel=1e-12)
    assert scaled.scaled_to(0.25).pga[Z] == pytest.approx(0.25, rel=1e-12)


def test_tcu068_a_v_d_consistent():
    """Exact answer: per step, v[k] - v[k-1] = dt/2 (a[k] + a[k-1]) and the same for d from v,
    to round-off (1e-9 of PGV, PGD); so |v - cumtrapz(a)| <= 5e-3 PGV and |d - cumtrapz(v)| <=
    5e-3 PGD, the remainder being the filter's leakage into the first sample; x stays at rest."""
    motion = process_record(load_record("tcu068"), pga=0.8)
    a, v, d, dt = motion.acc, motion.vel, motion.disp, motion.dt
    for c in (Y, Z):
        assert np.max(np.abs(np.diff(v[:, c]) - 0.5 * dt * (a[1:, c] + a[:-1, c]))) <= 1e-9 * motion.pgv[c]
        assert np.max(np.abs(np.diff(d[:, c]) - 0.5 * dt * (v[1:, c] + v[:-1, c]))) <= 1e-9 * motion.pgd[c]
        assert np.max(np.abs(v[:, c] - cumulative_trapezoid(a[:, c], dx=dt, initial=0))) <= 5e-3 * motion.pgv[c]
        assert np.max(np.abs(d[:, c] - cumulative_trapezoid(v[:, c], dx=dt, initial=0))) <= 5e-3 * motion.pgd[c]
    assert not np.any(motion.acc[:, X]) and not np.any(motion.disp[:, X])
    assert motion.components == ("lateral", "vertical")


def test_sample_lead_in_arias_and_lateral_only():
    """Exact answer: for |a_z| = 1 on [0, 100) s, 5 % of the Arias intensity is reached at 5 s;
    a 2 s lead-in shifts it and record_start by 2 s (400 steps); past the end sample() is zero."""
    n = 20000
    acc = np.zeros((n, 3))
    acc[:, Z] = np.where(np.arange(n) % 2, 1.0, -1.0)
    acc[:, Y] = 0.5
    motion = GroundMotion(record="box", dt=DT, time=np.arange(n) * DT, acc=acc, vel=np.zeros((n, 3)),
                          disp=np.zeros((n, 3)), scale_factor=1.0, corners=(0.05, 0.1, 25, 30),
                          record_start=0.0, components=("lateral", "vertical"))
    assert motion.arias_onset() == pytest.approx(5.0, abs=DT)
    later = motion.with_lead_in(2.0)
    assert later.npts == n + 400 and later.record_start == pytest.approx(2.0)
    assert later.arias_onset() == pytest.approx(7.0, abs=DT)
    assert not np.any(later.sample(399)[0]) and later.sample(400)[0][Z] == -1.0
    assert all(not np.any(x) for x in later.sample(n + 400))
    lateral = motion.lateral_only()
    assert lateral.components == ("lateral",) and not np.any(lateral.acc[:, Y])
    with pytest.raises(ValueError):
        motion.with_lead_in(-1.0)


def test_from_time_starts_at_rest_and_stays_consistent():
    """Exact answer: from any start the motion begins with v = d = 0 exactly, keeps the same
    acceleration, and remains the trapezoidal integral (round-off) of it."""
    motion = process_record(load_record("elcentro"), pga=0.8)
    part = motion.from_time(motion.record_start + 1.0)
    a, v, d, dt = part.acc, part.vel, part.disp, part.dt
    assert not np.any(v[0]) and not np.any(d[0])
    np.testing.assert_array_equal(a, motion.acc[-a.shape[0]:])
    np.testing.assert_allclose(v[:, Z], cumulative_trapezoid(a[:, Z], dx=dt, initial=0), atol=1e-9 * part.pgv[Z])
    np.testing.assert_allclose(d[:, Z], cumulative_trapezoid(v[:, Z], dx=dt, initial=0), atol=1e-9 * part.pgd[Z])
    assert part.record_start == pytest.approx(-1.0)


def test_lower_dt_record_is_resampled_to_solver_step():
    """Exact answer: El Centro (0.01 s, 4000 points) becomes 8000 samples at 0.005 s plus two
    60 s pads (24000 samples); the time axis is k * 0.005 s."""
    motion = process_record(load_record("elcentro"))
    assert motion.dt == DT and motion.npts == 8000 + 2 * 12000
    np.testing.assert_allclose(motion.time, np.arange(motion.npts) * DT)
    assert motion.record_start == 60.0


def test_processing_config_validation(tmp_path):
    """Exact answer: unordered corners, f4 above Nyquist and unknown keys are ConfigErrors
    naming the file; a valid file loads its values."""
    good = tmp_path / "ok.yaml"
    good.write_text("f1: 0.1\nf2: 0.2\nf3: 20\nf4: 24\npad: 40\n")
    assert config.load(ProcessingConfig, good).corners == (0.1, 0.2, 20.0, 24.0)
    for text, words in (("f2: 0.01\n", "f1 < f2 < f3 < f4"), ("dt: 0.02\n", "Nyquist"),
                        ("corner: 1\n", "unknown key")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(config.ConfigError, match=words) as info:
            config.load(ProcessingConfig, bad)
        assert str(bad) in str(info.value)
    with pytest.raises(ValueError):
        process_record(synthetic(np.ones(10)), pga=-1.0)


def test_motion_is_frozen():
    """Exact answer: fields cannot be reassigned and arrays cannot be written."""
    motion = process_record(synthetic(pulse(np.arange(0.0, 20.0, DT))[0]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        motion.dt = 0.01
    with pytest.raises(ValueError):
        motion.acc[0, Z] = 1.0
    assert AXIS == {"longitudinal": X, "vertical": Y, "lateral": Z}


# --- the corners as a stated input (registry, processing_config) and what they do to PGD

REPO = Path(__file__).resolve().parents[2]


def test_default_processing_config_is_bit_for_bit_the_old_default():
    """Exact answer: processing_config(name) for a bundled record is ProcessingConfig() with
    0.05, 0.1, 25, 30 Hz, order 1, pad 60 s, dt 0.005 s, and gives identical arrays."""
    assert ProcessingConfig() == ProcessingConfig(dt=0.005, baseline_order=1, f1=0.05, f2=0.1, f3=25.0, f4=30.0,
                                                  pad=60.0)
    record = load_record("tcu068")
    old = process_record(record, pga=0.8)
    new = process_record(record, pga=0.8, config=processing_config("tcu068"))
    for name in ("acc", "vel", "disp", "time"):
        np.testing.assert_array_equal(getattr(new, name), getattr(old, name))
    assert new.corners == old.corners == (0.05, 0.1, 25.0, 30.0) and new.scale_factor == old.scale_factor


def test_lower_low_cut_keeps_more_of_tcu068_fling():
    """Exact answer (direction): TCU068's lateral and vertical PGD at 80 gal lateral rise strictly
    as (f1, f2) come down from (0.2, 0.5) to (0.02, 0.05) Hz; a baseline order of 0 or 2
    changes them (the order is used)."""
    record = load_record("tcu068")
    pgd = [process_record(record, pga=0.8, config=processing_config("tcu068", corners=(f1, f2, 25.0, 30.0))).pgd
           for f1, f2 in ((0.2, 0.5), (0.1, 0.2), (0.05, 0.1), (0.02, 0.05))]
    for axis in (Y, Z):
        assert all(a[axis] < b[axis] for a, b in zip(pgd, pgd[1:]))
    for order in (0, 2):
        other = process_record(record, pga=0.8, config=processing_config("tcu068", baseline_order=order)).pgd
        assert other[Z] != pgd[2][Z]


def test_docs_pgd_table_is_what_the_script_measures():
    """Exact answer: every entry of the lateral-PGD table in docs/records.md equals, to 0.1 mm,
    what benchmarks/record_pgd_corners.py computes (80 gal, f3, f4 = 25, 30 Hz)."""
    spec = importlib.util.spec_from_file_location("record_pgd_corners", REPO / "benchmarks" / "record_pgd_corners.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    text = (REPO / "docs" / "records.md").read_text()
    section = text.split("### Why the low-cut corners matter", 1)[1].split("\n### ", 1)[0]
    rows = {m[1]: [float(x) for x in m[2].split("|")]
            for m in re.finditer(r"^\| `(\w+)` \|([\d.| ]+)\|$", section, re.M)}
    measured = script.pgd_table(80.0)
    assert set(rows) == set(measured) == {"elcentro", "northridge", "tcu068", "tap012"}
    for name, values in measured.items():
        assert rows[name] == [round(v, 1) for v in values], name
