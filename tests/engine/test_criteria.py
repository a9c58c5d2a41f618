"""Running-safety criteria beside the paper's YQ (vrbi_ros.engine.criteria): each signal against
its closed form for simple force histories, batches against one pass, the limits' validation."""

import numpy as np
import pytest

from vrbi_ros.engine.config import ConfigError, from_mapping
from vrbi_ros.engine.criteria import (CRITERIA, QUOTIENT_CAP, CriteriaConfig, CriteriaTracker, first_tripped,
                                      wheel_quotient)

DT = 0.005
Q0 = 70e3          # [N] static wheel load
SHAPE = (1, 4, 2)


def _forces(n, ratio=0.0):
    """n steps of every wheel at Q0 with H = ratio * Q0."""
    V = np.full((n,) + SHAPE, Q0)
    return V, ratio * V


def _signals(V, H, speed=50.0, cfg=CriteriaConfig()):
    return CriteriaTracker(cfg, dt=DT, speed=speed, Q0=Q0, shape=SHAPE).signals(V, H)


def test_wheel_quotient_caps_unloaded_wheels():
    """Exact: |H|/V where V > 0; QUOTIENT_CAP where V <= 0 or where |H|/V exceeds it."""
    q = wheel_quotient([[1.0, 0.0, -5.0, 1.0]], [[-0.5, 1.0, 1.0, 20.0]])
    np.testing.assert_array_equal(q, [[0.5, QUOTIENT_CAP, QUOTIENT_CAP, QUOTIENT_CAP]])


def test_sliding_mean_of_a_step_is_a_ramp_over_two_metres():
    """Exact: at 50 m/s and dt 5 ms, 2 m is n = 8 samples; Y/Q stepping from 0 to 0.8 at step 10
    gives a sliding mean rising by 0.1 per sample and holding 0.8 after 8 samples."""
    V, H = _forces(30)
    H[10:] = 0.8 * Q0
    s = _signals(V, H)["wheel_yq"][:, 0, 0, 0]
    expected = np.clip((np.arange(30) - 9) / 8.0, 0.0, 1.0) * 0.8
    np.testing.assert_allclose(s, expected, rtol=0, atol=1e-15)


def test_sliding_mean_needs_a_running_train():
    """At speed 0 a mean over a running distance is not defined: no signal, reported as not applicable."""
    V, H = _forces(5, 0.1)
    tr = CriteriaTracker(CriteriaConfig(), dt=DT, speed=0.0, Q0=Q0, shape=SHAPE)
    tr.update_batch(np.arange(5) * DT, V, H)
    rep = tr.report()["wheel_yq"]
    assert rep["applicable"] is False and rep["peak"] is None and rep["exceeded"] is False


@pytest.mark.parametrize("level, k, expected, exceeded", [
    (1.2, 5, 0.6, False),        # 25 ms at 1.2: limit 0.04 / 0.025 = 1.6 -> within (1.2 * 0.5 = 0.6)
    (1.0, 8, 0.8, False),        # 40 ms at 1.0: limit 0.04 / 0.04 = 1.0 -> exactly at the limit
    (1.0, 9, 0.9, True),         # 45 ms at 1.0: limit 0.889 -> exceeded
    (0.9, 30, 0.9, True),        # 150 ms at 0.9: longer than T -> the plain limit 0.8
])
def test_duration_rule_is_the_0_04_over_t_limit(level, k, expected, exceeded):
    """Exact: a rectangular pulse of Y/Q = level held for k samples gives the signal
    level * min(k dt / T, 1) (T = 0.05 s), exceeded iff level > 0.04 / t."""
    V, H = _forces(60)
    H[20:20 + k] = level * Q0
    tr = CriteriaTracker(CriteriaConfig(), dt=DT, speed=50.0, Q0=Q0, shape=SHAPE)
    tr.update_batch(np.arange(60) * DT, V, H)
    rep = tr.report()["yq_duration"]
    assert rep["peak"] == pytest.approx(expected, rel=1e-12)
    assert rep["exceeded"] is exceeded
    assert (level > 0.04 / (k * DT) + 1e-12) is exceeded


def test_unloading_and_lift_off():
    """Exact: V = Q0 / 4 is an unloading ratio of 0.75; V <= 0 for 3 steps is 15 ms off the rail,
    counted from the first step off and reset when the wheel is back."""
    V, H = _forces(20)
    V[5, 0, 1, 0] = 0.25 * Q0
    V[10:13, 0, 2, 1] = -1.0
    tr = CriteriaTracker(CriteriaConfig(), dt=DT, speed=50.0, Q0=Q0, shape=SHAPE)
    s = tr.signals(V, H)
    assert s["unloading"][5, 0, 1, 0] == pytest.approx(0.75, rel=1e-14)
    assert s["unloading"][10, 0, 2, 1] == pytest.approx(1.0 + 1.0 / Q0, rel=1e-14)
    np.testing.assert_allclose(s["lift_off"][9:14, 0, 2, 1], [0.0, DT, 2 * DT, 3 * DT, 0.0], atol=1e-15)
    tr = CriteriaTracker(CriteriaConfig(), dt=DT, speed=50.0, Q0=Q0, shape=SHAPE)
    tr.update_batch(np.arange(20) * DT, V, H)
    rep = tr.report()
    assert rep["lift_off"]["peak"] == pytest.approx(3 * DT)
    # the wheel at index [0, 2, 1] is named by number: car 1, wheelset 3, right
    assert rep["lift_off"]["first_exceedance"] == {"car": 1, "wheelset": 3, "wheel": "right", "time_s": 10 * DT,
                                                   "x_m": None}
    assert rep["unloading"]["first_exceedance"] == {"car": 1, "wheelset": 2, "wheel": "left", "time_s": 5 * DT,
                                                    "x_m": None}
    assert rep["unloading"]["first_exceedance"]["time_s"] == 5 * DT
    assert first_tripped(rep) == {"criterion": "unloading", "time_s": 5 * DT}


def test_batches_give_the_same_report_as_one_pass():
    """Any split of the steps into batches gives the one-pass report (to round-off)."""
    rng = np.random.default_rng(4)
    n, shape = 400, (3, 4, 2)
    V = Q0 + 0.4 * Q0 * rng.standard_normal((n,) + shape)
    H = 0.3 * Q0 * rng.standard_normal((n,) + shape)
    x = np.broadcast_to(np.arange(n)[:, None, None] * 0.3, (n, 3, 4))
    t = np.arange(n) * DT
    one = CriteriaTracker(CriteriaConfig(), dt=DT, speed=60.0, Q0=Q0, shape=shape)
    one.update_batch(t, V, H, x)
    many = CriteriaTracker(CriteriaConfig(), dt=DT, speed=60.0, Q0=Q0, shape=shape)
    edges = [0, 1, 2, 9, 10, 57, 200, 201, 399, 400]
    for a, b in zip(edges[:-1], edges[1:]):
        many.update_batch(t[a:b], V[a:b], H[a:b], x[a:b])
    r1, r2 = one.report(), many.report()
    for c in CRITERIA:
        assert r2[c]["peak"] == pytest.approx(r1[c]["peak"], rel=1e-12)
        assert r2[c]["peak_at"] == r1[c]["peak_at"]
        assert r2[c]["first_exceedance"] == r1[c]["first_exceedance"]


def test_limits_are_validated_naming_the_key():
    with pytest.raises(ConfigError, match="unloading"):
        from_mapping(CriteriaConfig, {"unloading": 1.5}, source="test")
    with pytest.raises(ConfigError, match="wheel_yq_window_m"):
        from_mapping(CriteriaConfig, {"wheel_yq_window_m": 0.0}, source="test")
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(CriteriaConfig, {"yq_limit": 1.0}, source="test")


def test_update_batch_returns_the_signals_and_peaks_match_the_report():
    """update_batch hands back the signals it computed (those of a second tracker fed the same
    steps, exactly), and peaks() is the report's peak / exceeded of every criterion."""
    rng = np.random.default_rng(3)
    shape = (2, 4, 2)
    Q0 = np.full(shape, 7.0e4)
    one = CriteriaTracker(CriteriaConfig(), dt=0.005, speed=50.0, Q0=Q0, shape=shape)
    other = CriteriaTracker(CriteriaConfig(), dt=0.005, speed=50.0, Q0=Q0, shape=shape)
    assert all(e == {"peak": None, "exceeded": False} for e in one.peaks().values())
    for i in range(40):
        V = Q0 * (1 + 0.6 * rng.standard_normal(shape))      # some wheels unload, some quotients pass limits
        H = 3.0e4 * rng.standard_normal(shape)
        got = one.update_batch([i * 0.005], V[None], H[None])
        want = other.signals(V[None], H[None])
        assert set(got) == set(want)
        for c in want:
            assert (got[c] is None and want[c] is None) or np.array_equal(got[c], want[c]), c
    report, peaks = one.report(), one.peaks()
    assert list(peaks) == list(CRITERIA)
    for c in CRITERIA:
        assert peaks[c] == {"peak": report[c]["peak"], "exceeded": report[c]["exceeded"]}, c
    assert any(e["exceeded"] for e in peaks.values())


def test_running_peaks_are_the_peaks_after_each_row():
    """running_peaks(signals of a block) row i = peaks() once rows 0..i of the same signals are
    absorbed, row by row, after an earlier block (exact: the same maxima of the same values);
    absorbing the block in two parts gives update_batch's report."""
    rng = np.random.default_rng(11)
    shape = (2, 4, 2)
    Q0 = np.full(shape, 7.0e4)
    make = lambda: CriteriaTracker(CriteriaConfig(), dt=0.005, speed=50.0, Q0=Q0, shape=shape)  # noqa: E731
    block, rowwise, whole = make(), make(), make()
    V = Q0 * (1 + 0.5 * rng.standard_normal((60,) + shape))
    H = 2.5e4 * rng.standard_normal((60,) + shape)
    t = np.arange(60) * 0.005
    for tr in (block, rowwise, whole):
        tr.update_batch(t[:20], V[:20], H[:20])
    sig = block.signals(V[20:], H[20:])
    expected = block.running_peaks(sig)
    assert len(expected) == 40 and list(expected[0]) == list(CRITERIA)
    for i in range(40):
        rowwise.absorb(t[20 + i:21 + i], {c: None if s is None else s[i:i + 1] for c, s in sig.items()})
        assert rowwise.peaks() == expected[i], i
    assert any(not expected[0][c]["exceeded"] and expected[-1][c]["exceeded"] for c in CRITERIA) or \
        all(e["exceeded"] for e in expected[0].values())
    block.absorb(t[20:45], {c: None if s is None else s[:25] for c, s in sig.items()})
    block.absorb(t[45:], {c: None if s is None else s[25:] for c, s in sig.items()})
    whole.update_batch(t[20:], V[20:], H[20:])
    assert block.report() == whole.report()
