"""``vrbi map``: bad grids fail at once naming the argument; results are identical with 1 and 2
Dask workers; an interrupted map (SIGTERM / SIGINT after some runs are cached, or a cache filled
in part beforehand) resumes and ends with the same files; ``--criterion`` maps another
running-safety criterion beside the yq files.

A small map: one car, 2 records (tcu068 with a vertical component, elcentro without), 4 speeds,
5 PGA levels: 8 runs of about a second each."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vrbi_ros.cli.main import main

SMALL = ["--records", "tcu068,elcentro", "--speeds", "210,240,270,300", "--pga", "0:80:20", "--cars", "1"]
RESULT_FILES = ["allowable_speed.csv", "max_yq_tcu068_lateral.csv", "max_yq_tcu068_bidirectional.csv",
                "max_yq_elcentro_lateral.csv"]


def vrbi_map(out: Path, *extra: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "vrbi_ros.cli.main", "map", *SMALL, "--out", str(out), "--json", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def read_results(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in RESULT_FILES}


def finished(cache: Path) -> list[Path]:
    """The cache's finished run files (a file being written is a hidden temporary beside them)."""
    return sorted(p for p in cache.glob("*.json") if not p.name.startswith("."))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small map on one worker, with its figures."""
    out = tmp_path_factory.mktemp("map_ref")
    proc = vrbi_map(out, "--workers", "1")
    return out, json.loads(proc.stdout)


# ------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("args,needle", [
    (["--speeds", "300:100:10"], "--speeds"),            # reversed
    (["--speeds", ""], "--speeds"),                      # empty
    (["--speeds", "0,100"], "--speeds"),                 # zero speed
    (["--speeds=-20,100"], "--speeds"),               # negative speed
    (["--speeds", "100,50"], "--speeds"),                # a reversed list
    (["--pga=-5:10:5"], "--pga"),                     # negative PGA
    (["--pga", ""], "--pga"),
    (["--pga", "40:0:10"], "--pga"),
    (["--records", "nosuch"], "--records"),              # unknown record
    (["--records", ""], "--records"),
    (["--directions", "sideways"], "--directions"),      # unknown direction
    (["--directions", ""], "--directions"),
    (["--arrival-offsets", "1,x"], "--arrival-offsets"),
    (["--arrival-offsets", "0,0"], "--arrival-offsets"),
    (["--records", "elcentro", "--directions", "bidirectional"], "elcentro"),   # no vertical component
    (["--workers", "0"], "--workers"),
    (["--cars", "0"], "--cars"),
    (["--scenario", "resting_car"], "--scenario"),
    (["--criterion", "nosuch"], "--criterion"),
    (["--limit", "nosuch=1"], "--limit"),
    (["--limit", "unloading=2"], "--limit"),                # out of range (<= 1)
])
def test_bad_grid_is_one_line_naming_the_argument(tmp_path, capsys, args, needle):
    """Exit status 2, one line on stderr naming the argument, nothing written, within seconds."""
    out = tmp_path / "out"
    t0 = time.perf_counter()
    status = main(["map", "--out", str(out), *args])
    assert time.perf_counter() - t0 < 20
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert err.count("\n") == 0 and err.startswith("vrbi map: error:") and needle in err, err
    assert not out.exists()


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit):
        main(["map", "--help"])
    text = capsys.readouterr().out
    for opt in ("--records", "--speeds", "--pga", "--directions", "--arrival-offsets", "--workers",
                "--scheduler", "--out", "--json", "--criterion", "--limit", "--vehicle"):
        assert opt in text


# ------------------------------------------------------------------------- the map

def test_reference_map_contents(reference):
    """allowable_speed.csv has a row per (record, direction, PGA); the grid CSVs a row per (speed, PGA);
    the bidirectional map of elcentro (no vertical) is skipped with a note; the summary tells."""
    out, s = reference
    assert s["runs"] == 8 and s["runs_computed"] == 8 and s["runs_cached"] == 0 and s["workers"] == 1
    assert [(k["record"], k["direction"]) for k in s["skipped"]] == [("elcentro", "bidirectional")]
    rows = list(csv.DictReader((out / "allowable_speed.csv").open()))
    assert list(rows[0]) == ["record", "direction", "pga_gal", "max_allowable_speed_kmh"]
    assert len(rows) == 3 * 5
    assert {(r["record"], r["direction"]) for r in rows} == {
        ("tcu068", "lateral"), ("tcu068", "bidirectional"), ("elcentro", "lateral")}
    grid = list(csv.DictReader((out / "max_yq_tcu068_bidirectional.csv").open()))
    assert len(grid) == 4 * 5
    assert list(grid[0]) == ["speed_kmh", "pga_gal", "max_yq", "level", "governing_arrival_offset_s"]
    assert all(r["level"] in ("safe", "possible_derailment", "derailment") for r in grid)
    for m in s["maps"]:
        assert Path(out / f"safety_map_{m['record']}_{m['direction']}.png").stat().st_size > 10_000
    assert len(list((out / "cache").glob("*.json"))) == 8
    assert s["criterion"]["name"] == "yq" and s["criterion"]["limit"] == 1.5 and s["vehicle"] == "shinkansen300"


def test_identical_results_with_two_workers(reference, tmp_path):
    out, _ = reference
    proc = vrbi_map(tmp_path, "--workers", "2", "--no-figures")
    assert json.loads(proc.stdout)["workers"] == 2
    assert read_results(tmp_path) == read_results(out)


def test_second_run_uses_the_cache(reference, tmp_path):
    """A map whose cache is filled in part (3 of 8 runs copied) computes only the 5 others and
    ends with the same files."""
    out, _ = reference
    (tmp_path / "cache").mkdir()
    for p in sorted((out / "cache").glob("*.json"))[:3]:
        shutil.copy(p, tmp_path / "cache" / p.name)
    s = json.loads(vrbi_map(tmp_path, "--workers", "2", "--no-figures").stdout)
    assert (s["runs_cached"], s["runs_computed"]) == (3, 5)
    assert read_results(tmp_path) == read_results(out)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_interrupted_map_resumes(reference, tmp_path, sig):
    """Stop the command once two runs are cached - SIGTERM to the command (as ``kill`` does),
    SIGINT to its whole process group, Dask's worker processes included (as a terminal's Ctrl-C
    does): it exits with status 130, says how to resume, prints no traceback (the workers leave
    the signal to the client) and leaves only whole cache files; run again, it computes only
    what is missing and ends with the same files as an uninterrupted map."""
    out, _ = reference
    cmd = [sys.executable, "-m", "vrbi_ros.cli.main", "map", *SMALL, "--out", str(tmp_path), "--workers", "1",
           "--no-figures", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as in a terminal
    cache = tmp_path / "cache"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None and len(finished(cache)) < 2:
        time.sleep(0.05)
    assert proc.poll() is None, "the map finished before it could be interrupted"
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "the same command resumes" in err, err
    assert "Traceback" not in err, err
    done = len(finished(cache))
    assert 2 <= done < 8
    assert sorted(cache.iterdir()) == finished(cache)                           # no half-written file
    assert not (tmp_path / "allowable_speed.csv").exists()
    s = json.loads(vrbi_map(tmp_path, "--workers", "2", "--no-figures").stdout)
    assert (s["runs_cached"], s["runs_computed"]) == (done, 8 - done)
    assert read_results(tmp_path) == read_results(out)


def test_arrival_offsets_envelope(reference, tmp_path):
    """Two offsets: every cell is the worst of the two single-offset maps and names the offset
    that governs it (offset 0 is the reference map, whose cache is reused)."""
    out, _ = reference
    shutil.copytree(out / "cache", tmp_path / "cache")
    s = json.loads(vrbi_map(tmp_path, "--workers", "2", "--no-figures", "--arrival-offsets", "0,2.5").stdout)
    assert (s["runs"], s["runs_cached"], s["runs_computed"]) == (16, 8, 8)
    ref = {(r["speed_kmh"], r["pga_gal"]): float(r["max_yq"])
           for r in csv.DictReader((out / "max_yq_tcu068_lateral.csv").open())}
    offsets = set()
    for r in csv.DictReader((tmp_path / "max_yq_tcu068_lateral.csv").open()):
        y, o = float(r["max_yq"]), float(r["governing_arrival_offset_s"])
        assert y >= ref[(r["speed_kmh"], r["pga_gal"])]
        assert (y == ref[(r["speed_kmh"], r["pga_gal"])]) == (o == 0.0) or r["pga_gal"] == "0"
        offsets.add(o)
    assert offsets <= {0.0, 2.5} and 2.5 in offsets


def test_scheduler_address(reference, tmp_path):
    """--scheduler sends the runs to an existing cluster (here a local one started by the test)."""
    from distributed import LocalCluster

    out, _ = reference
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        s = json.loads(vrbi_map(tmp_path, "--scheduler", cluster.scheduler_address, "--no-figures").stdout)
    assert s["scheduler"] == cluster.scheduler_address and s["workers"] == 1 and s["runs_computed"] == 8
    assert read_results(tmp_path) == read_results(out)


def test_criterion_map_beside_the_yq_map(reference, tmp_path):
    """--criterion wheel_yq --limit wheel_yq=0.03 in the reference map's directory: files of the
    criterion's own name (the yq files untouched), naming the criterion and its limit; two regions
    judged against that limit (0.03 is exceeded at 270 km/h and 80 gal, not at 0 gal) and the
    allowable speed against it (none at 80 gal); its runs are its own (none of the yq runs' cache
    is used), and a second call uses its cache."""
    out, _ = reference
    shutil.copytree(out, tmp_path, dirs_exist_ok=True)
    extra = ["--workers", "1", "--records", "tcu068", "--speeds", "270,300", "--criterion", "wheel_yq",
             "--limit", "wheel_yq=0.03"]
    s = json.loads(vrbi_map(tmp_path, *extra).stdout)
    assert (s["runs"], s["runs_cached"], s["runs_computed"]) == (2, 0, 2)
    c = s["criterion"]
    assert (c["name"], c["limit"], c["unit"], c["window_m"]) == ("wheel_yq", 0.03, "-", 2.0)
    assert "EN 14363" in c["standard"]
    assert read_results(tmp_path) == read_results(out)
    assert [Path(p).name for p in s["outputs"]] == [
        "allowable_speed_wheel_yq.csv", "peak_wheel_yq_tcu068_lateral.csv", "peak_wheel_yq_tcu068_bidirectional.csv",
        "safety_map_wheel_yq_tcu068_lateral.png", "safety_map_wheel_yq_tcu068_bidirectional.png"]
    assert all(Path(p).stat().st_size > 10_000 for p in s["outputs"] if p.endswith(".png"))
    grid = list(csv.DictReader((tmp_path / "peak_wheel_yq_tcu068_lateral.csv").open()))
    assert list(grid[0]) == ["speed_kmh", "pga_gal", "peak_wheel_yq", "limit", "level", "governing_arrival_offset_s"]
    assert len(grid) == 2 * 5 and {r["limit"] for r in grid} == {"0.03"}
    for r in grid:
        assert r["level"] == ("exceeded" if float(r["peak_wheel_yq"]) > 0.03 else "within_limit")
    levels = {(r["speed_kmh"], r["pga_gal"]): r["level"] for r in grid}
    assert levels["270", "0"] == "within_limit" and levels["270", "80"] == "exceeded"
    allow = list(csv.DictReader((tmp_path / "allowable_speed_wheel_yq.csv").open()))
    assert list(allow[0]) == ["criterion", "limit", "record", "direction", "pga_gal", "max_allowable_speed_kmh"]
    lateral = {r["pga_gal"]: r["max_allowable_speed_kmh"] for r in allow if r["direction"] == "lateral"}
    for p in lateral:
        ok = [levels[v, p] == "within_limit" for v in ("270", "300")]
        assert lateral[p] == ("300" if all(ok) else "270" if ok[0] else "")
    assert (lateral["0"], lateral["80"]) == ("300", "")
    again = json.loads(vrbi_map(tmp_path, *extra, "--no-figures").stdout)
    assert (again["runs_cached"], again["runs_computed"]) == (2, 0)


def test_map_of_a_users_own_text_record(tmp_path, capsys):
    """A one-column text record maps with --record-dt / --record-units (the same options as
    simulate); its cell at 40 gal and 200 km/h equals the direct run's max YQ."""
    import numpy as np

    from vrbi_ros.cli.main import main
    from vrbi_ros.engine.studies.scenario import load_scenario
    from vrbi_ros.engine.studies.simulate import Simulation

    rec = tmp_path / "mine.txt"
    np.savetxt(rec, 0.05 * np.random.default_rng(5).standard_normal(2500))
    argv = ["map", "--records", str(rec), "--record-dt", "0.01", "--record-units", "g", "--speeds", "200",
            "--pga", "40", "--cars", "1", "--duration", "1.5", "--out", str(tmp_path / "m"), "--quiet", "--json",
            "--no-figures"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    cell = s["maps"][0]["max_yq"]
    direct = Simulation(load_scenario("moving_train").with_overrides(
        cars=1, duration_s=1.5, speed_kmh=200.0, pga_lateral_gal=40.0, record=str(rec), record_dt_s=0.01,
        record_units="g")).run().summary["max_yq"]
    assert cell == pytest.approx(direct, rel=1e-9)
    assert main(argv[:3] + argv[7:]) == 2                       # without --record-dt: named
    assert "--record-dt" in capsys.readouterr().err
