"""The disk cache of a run's structural set-up (vrbi_ros.engine.studies.setup_cache).

Every test works in its own temporary cache directory (VRBI_CACHE_DIR), never the user's.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings

import numpy as np
import pytest

from vrbi_ros.engine.config import load
from vrbi_ros.engine.studies import setup_cache
from vrbi_ros.engine.studies.scenario import load_scenario, resolve_config_path
from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.engine.track_bridge.config import TrackBridgeConfig

#: a short moving train: two cars, 0.6 s (120 steps), over the span's left end
SHORT = dict(cars=2, duration_s=0.6, record="tcu068", pga_lateral_gal=80.0)


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("VRBI_CACHE_DIR", str(d))
    monkeypatch.delenv("VRBI_NO_CACHE", raising=False)
    monkeypatch.setattr(setup_cache, "_warned", set())            # each test sees its first warning
    return d / "setup"


def _run(disk_cache=None, **overrides):
    sc = load_scenario("moving_train").with_overrides(**{**SHORT, **overrides})
    sim = Simulation(sc, disk_cache=disk_cache)
    return sim, sim.run()


def _histories(r):
    return {"V": r.vertical_force, "H": r.lateral_force, "yq": r.yq, "midspan": r.midspan_displacement,
            "ballast": r.ballast_lateral, "kink": r.abutment_kink}


def _assert_clean_hit(reference):
    """The next run hits the (rewritten) entry without any warning and gives ``reference``."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sim, r = _run()
    assert sim.cache_status == "hit"
    _assert_identical(reference, r)


def _assert_identical(a, b):
    assert a.summary["max_yq"] == b.summary["max_yq"]
    assert a.summary["max_yq_per_wheelset"] == b.summary["max_yq_per_wheelset"]
    for k, x in _histories(a).items():
        np.testing.assert_array_equal(x, _histories(b)[k], err_msg=k)


def test_cached_run_is_bit_identical(cache_dir):
    """Exact answer: no cache, then a miss (which writes the entry: one .npz and one blocks
    file), then a hit give the same max YQ and histories to the bit; the summary reports the
    split and wall_time_s is its sum."""
    sim_off, off = _run(disk_cache=False)
    assert sim_off.cache_status == "off" and not cache_dir.exists()
    sim_miss, miss = _run()
    assert sim_miss.cache_status == "miss"
    files = sorted(p.name.split(".", 1)[1] for p in cache_dir.iterdir())
    assert files == ["blocks.npy", "npz", "windows.npz"]
    sim_hit, hit = _run()
    assert sim_hit.cache_status == "hit"
    for r in (miss, hit):
        _assert_identical(off, r)
    s = hit.summary
    assert s["cache"] == "hit" and off.summary["cache"] == "off" and miss.summary["cache"] == "miss"
    assert s["wall_time_s"] == pytest.approx(s["setup_s"] + s["stepping_s"] + s["post_s"], rel=1e-12)
    assert 0 < s["setup_s"] and 0 < s["stepping_s"] and 0 <= s["post_s"]
    # the inverse blocks are read from a memory mapping, the same numbers as computed
    np.testing.assert_array_equal(sim_hit.stepper.inverse.blocks, sim_off.stepper.inverse.blocks)
    assert not sim_hit.stepper.inverse.blocks.flags.writeable


def test_windows_made_by_a_run_are_added_to_the_entry(cache_dir):
    """The windows of the Woodbury correction a run makes (9 for one car over 6 s, more than
    the 8 a structure part keeps) are written to its entry after the run; the next run loads
    them all (and makes none) and gives the same numbers."""
    from vrbi_ros.engine.coupling import stepper

    assert stepper.WINDOWS_KEPT == 8
    _, first = _run(cars=1, duration_s=6.0)
    (path,) = cache_dir.glob("*.windows.npz")
    assert len(json.loads(bytes(np.load(path)["manifest"]).decode())["windows"]) == 9
    made = []
    original = stepper.Window.__init__

    def counting(self, *a, **k):
        made.append(1)
        original(self, *a, **k)

    stepper.Window.__init__ = counting
    try:
        sim, again = _run(cars=1, duration_s=6.0)
    finally:
        stepper.Window.__init__ = original
    assert sim.cache_status == "hit" and made == []
    _assert_identical(first, again)


def _corrupt_middle(path):
    data = bytearray(path.read_bytes())
    i = len(data) // 2
    data[i:i + 64] = bytes(255 - b for b in data[i:i + 64])
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["blocks_flipped", "blocks_truncated", "npz_truncated", "npz_garbage"])
def test_damaged_entry_is_detected_and_rebuilt(cache_dir, damage):
    """Exact answer: a damaged entry (bytes of the blocks changed, either file cut short or
    overwritten) is a miss with one RuntimeWarning naming it; the run computes the set-up
    again (the same numbers as without the cache), rewrites the entry, and the next run hits."""
    _, reference = _run(disk_cache=False)
    _run()
    (main,) = [p for p in cache_dir.glob("*.npz") if not p.name.endswith(".windows.npz")]
    (blocks,) = cache_dir.glob("*.blocks.npy")
    if damage == "blocks_flipped":
        _corrupt_middle(blocks)
    elif damage == "blocks_truncated":
        blocks.write_bytes(blocks.read_bytes()[:blocks.stat().st_size // 3])
    elif damage == "npz_truncated":
        main.write_bytes(main.read_bytes()[:main.stat().st_size // 2])
    else:
        main.write_bytes(b"not a cache entry" * 100)
    with pytest.warns(RuntimeWarning, match="cannot be used") as caught:
        sim, rebuilt = _run()
    assert len([w for w in caught if "setup cache" in str(w.message)]) == 1
    assert sim.cache_status == "miss"
    _assert_identical(reference, rebuilt)
    _assert_clean_hit(reference)


def test_damaged_windows_file_costs_only_its_windows(cache_dir):
    """A damaged windows file: one warning, the entry still hits (its windows are made
    again and the file rewritten after the run), the same numbers."""
    _, reference = _run(disk_cache=False)
    _run()
    (windows,) = cache_dir.glob("*.windows.npz")
    windows.write_bytes(windows.read_bytes()[:100])
    with pytest.warns(RuntimeWarning, match="windows are made again"):
        sim, r = _run()
    assert sim.cache_status == "hit"
    _assert_identical(reference, r)
    _assert_clean_hit(reference)


def test_key_holds_the_mesh_step_and_structure_only(cache_dir):
    """Exact answer: the key changes with the bridge span, the damping ratio, the track-A
    extents, dt and the Newmark parameters' code (the format); not with the vehicle, the
    record, its PGA, the speed or the excitation (they are not part of the set-up).  End to
    end: another record, PGA and excitation hit the entry; another dt misses."""
    cfg = load(TrackBridgeConfig, resolve_config_path("track_bridge.yaml"))
    key = setup_cache.setup_key(cfg, (100.0, 50.0), 0.005)
    assert key == setup_cache.setup_key(cfg, (100.0, 50.0), 0.005)
    longer = dataclasses.replace(cfg, bridge=dataclasses.replace(cfg.bridge, span=cfg.bridge.span + 1.0))
    damped = dataclasses.replace(cfg, damping=dataclasses.replace(cfg.damping, ratio=cfg.damping.ratio + 0.01))
    others = {setup_cache.setup_key(longer, (100.0, 50.0), 0.005), setup_cache.setup_key(damped, (100.0, 50.0), 0.005),
              setup_cache.setup_key(cfg, (100.0, 50.000001), 0.005), setup_cache.setup_key(cfg, (100.0, 50.0), 0.004)}
    assert key not in others and len(others) == 4
    # end to end
    sim, _ = _run()
    assert sim.cache_status == "miss"
    same_mesh = dict(record="elcentro", pga_lateral_gal=120.0,
                     excitation={"model": "fixed-approaches"})
    sim = Simulation(load_scenario("moving_train").with_overrides(**{**SHORT, **same_mesh}))
    assert sim.cache_status == "hit"
    sim = Simulation(load_scenario("moving_train").with_overrides(**{**SHORT, "dt_s": 0.004}))
    assert sim.cache_status == "miss"
    assert len(list(cache_dir.glob("*.blocks.npy"))) == 2


def test_other_vehicle_hits_the_same_entry(cache_dir):
    """The vehicle is not in the key: the paper's car on the same mesh (same train length and
    run) hits the default car's entry, and its numbers equal an uncached run's."""
    sc = load_scenario("moving_train").with_overrides(**SHORT)
    Simulation(sc)
    paper = sc.with_overrides(vehicle="paper")
    a, b = Simulation(paper), Simulation(paper, disk_cache=False)
    if a.track_a_extent_m != Simulation(sc, build=False).track_a_extent_m:
        pytest.skip("the paper's car makes another mesh")
    assert a.cache_status == "hit" and b.cache_status == "off"
    _assert_identical(a.run(), b.run())


def test_no_cache_switches(cache_dir, monkeypatch, capsys):
    """VRBI_NO_CACHE=1 and ``vrbi simulate --no-cache`` write nothing (not even the filter's
    coefficients); the JSON summary says
    ``"cache": "off"``; without them the command writes the entry and reports a miss, then a hit."""
    from vrbi_ros.cli.main import main

    argv = ["simulate", "moving_train", "--cars", "2", "--duration", "0.3", "--json", "--quiet"]
    monkeypatch.setenv("VRBI_NO_CACHE", "1")
    assert main(argv) == 0 and json.loads(capsys.readouterr().out)["cache"] == "off"
    monkeypatch.delenv("VRBI_NO_CACHE")
    assert main(argv + ["--no-cache"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["cache"] == "off" and not cache_dir.parent.exists()       # nothing written, small/ neither
    assert main(argv) == 0 and json.loads(capsys.readouterr().out)["cache"] == "miss"
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["cache"] == "hit" and {"setup_s", "stepping_s", "post_s"} <= set(s)


def test_prune_keeps_the_cache_bounded(cache_dir, monkeypatch):
    """Exact answer: with VRBI_CACHE_MAX_MB below two entries, writing a second entry removes
    the least recently used one (both files), keeping the one just written."""
    _run()
    first = {p.name for p in cache_dir.iterdir()}
    size = sum(p.stat().st_size for p in cache_dir.iterdir())
    monkeypatch.setenv("VRBI_CACHE_MAX_MB", str(1.5 * size / 1e6))
    sim, _ = _run(dt_s=0.004)
    assert sim.cache_status == "miss"
    left = {p.name for p in cache_dir.iterdir()}
    assert not (left & first) and len(left) == 3


def test_unwritable_cache_warns_once_and_runs(cache_dir, monkeypatch):
    """A cache directory that cannot be written: one warning, the run goes on ("miss")."""
    cache_dir.parent.mkdir(parents=True)
    cache_dir.write_text("a file where the directory should be")
    with pytest.warns(RuntimeWarning, match="cannot write"):
        sim, r = _run()
    assert sim.cache_status == "miss" and np.isfinite(r.summary["max_yq"])


def test_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("VRBI_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert setup_cache.cache_dir() == tmp_path / "xdg" / "vrbi_ros"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert setup_cache.cache_dir() == setup_cache.Path.home() / ".cache" / "vrbi_ros"
    monkeypatch.setenv("VRBI_CACHE_DIR", str(tmp_path / "mine"))
    assert setup_cache.cache_dir() == tmp_path / "mine"
    assert os.environ["VRBI_CACHE_DIR"] == str(tmp_path / "mine")


def test_remembered_butterworth_is_scipys(cache_dir, monkeypatch):
    """Exact answer: the safety filter's coefficients, remembered on disk so that a cached run
    need not import scipy.signal, are scipy.signal.butter's to the bit: computed, read back
    from the file, and computed again from a damaged file."""
    from scipy import signal

    from vrbi_ros.engine import safety

    monkeypatch.setattr(setup_cache, "_remembered", {})
    ref = signal.butter(2, 20.0, fs=1 / 0.005, output="sos")
    np.testing.assert_array_equal(safety.butterworth_sos(2, 20.0, 0.005), ref)
    (path,) = (cache_dir.parent / "small").glob("butterworth_sos-*.json")
    setup_cache._remembered.clear()
    np.testing.assert_array_equal(safety.butterworth_sos(2, 20.0, 0.005), ref)
    path.write_text("{broken")
    setup_cache._remembered.clear()
    np.testing.assert_array_equal(safety.butterworth_sos(2, 20.0, 0.005), ref)
    for args in ((4, 33.3, 0.001), (1, 5.0, 0.0025)):
        np.testing.assert_array_equal(safety.butterworth_sos(*args),
                                      signal.butter(args[0], args[1], fs=1 / args[2], output="sos"))
