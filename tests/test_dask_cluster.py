"""``vrbi map --scheduler``: the small map on a real Dask cluster on loopback (a ``dask scheduler``
and two ``dask worker`` processes started from the venv, as docs/maps.md tells a user to) gives
the files of the local run, byte for byte.

The cluster is what a remote one would be, short of the network: the workers run in a working
directory of their own (not the client's), with none of the BLAS thread variables set, one with
Dask's nanny (which sets them for its worker process) and one without (``--no-nanny``: the map's
tasks must set them, ``vrbi_ros.engine.threads``).  One of the map's records is a file named by
a path relative to the client's working directory, which a worker can open only because the
client sends it absolute (``distributed.for_workers``).

The grid is tests/test_map_cli.py's (one car, 4 speeds, 5 PGA levels), with a copy of the El
Centro file in place of the bundled name: 8 runs in 4 engine runs.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vrbi_ros.engine.threads import THREAD_VARIABLES

VENV_BIN = Path(sys.executable).parent
DASK = VENV_BIN / "dask"
RECORD = "records/elcentro_copy.AT2"  # relative to the client's working directory
GRID = ["--records", f"tcu068,{RECORD}", "--speeds", "210,240,270,300", "--pga", "0:80:20", "--cars", "1",
        "--no-figures", "--json", "--quiet"]
DEADLINE_S = 240                       # for the cluster to come up; generous on a loaded 2-core machine

pytestmark = pytest.mark.skipif(not DASK.is_file(), reason=f"no dask CLI at {DASK}")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    """The test's environment without the BLAS thread variables (an earlier in-process command
    of the session may have set them in os.environ)."""
    return {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}


def _stop(procs) -> None:
    """Stop the processes we started, the workers before the scheduler (a worker without a nanny
    that loses its scheduler while it closes can hang): SIGTERM to each one's process group (a
    nanny's worker with it), then SIGKILL to the group for anything left."""
    def signal_group(p, sig):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            pass

    for group in (procs[1:], procs[:1]):
        for p in group:
            if p.poll() is None:
                signal_group(p, signal.SIGTERM)
        for p in group:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
            signal_group(p, signal.SIGKILL)
            p.wait(timeout=30)


@pytest.fixture
def cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1; yields the address."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    cwd = tmp_path / "workers"                 # not the client's directory
    cwd.mkdir()
    procs = []

    def start(name, *args):
        log = open(tmp_path / f"{name}.log", "w")
        procs.append(subprocess.Popen([str(DASK), *args], cwd=cwd, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True))
        log.close()

    def logs() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(tmp_path.glob("*.log")))

    from distributed import Client

    try:
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
              "--idle-timeout", "600s")
        try:
            client = Client(address, timeout=f"{DEADLINE_S}s")        # retries until the scheduler listens
        except (OSError, TimeoutError) as exc:
            pytest.fail(f"no scheduler at {address} within {DEADLINE_S} s: {exc}\n{logs()}")
        with client:
            for i, extra in enumerate((["--nanny"], ["--no-nanny"])):
                start(f"worker{i}", "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1",
                      "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}"), "--death-timeout", "120",
                      "--name", f"w{i}", *extra)
            try:
                client.wait_for_workers(2, timeout=DEADLINE_S)
            except TimeoutError:
                pytest.fail(f"the 2 workers did not join {address} within {DEADLINE_S} s\n{logs()}")
        yield address
    finally:
        _stop(procs)


def _map(out: Path, cwd: Path, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "vrbi_ros.cli.main", "map", *GRID, "--out", str(out), *extra]
    proc = subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _worker_threads(address: str) -> dict:
    """Per worker (by name): its BLAS / OpenMP pools' thread counts and whether vrbi_ros set them."""
    from distributed import Client

    def probe():
        from vrbi_ros.engine import threads
        return {"pools": threads.blas_threads(), "set_by_vrbi": threads._applied}

    with Client(address, timeout="60s") as client:
        names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}
        return {names[a]: v for a, v in client.run(probe).items()}


def test_map_on_a_loopback_cluster_equals_the_local_run(cluster, tmp_path):
    from vrbi_ros.engine.records import ground_motions_dir, registry

    client_dir = tmp_path / "client"
    client_dir.mkdir()
    (client_dir / RECORD).parent.mkdir()
    shutil.copy(ground_motions_dir() / registry()["elcentro"].file, client_dir / RECORD)
    remote, local = tmp_path / "remote", tmp_path / "local"

    t0 = time.perf_counter()
    s = _map(remote, client_dir, "--scheduler", cluster)
    t1 = time.perf_counter()
    ref = _map(local, client_dir, "--workers", "1")
    t2 = time.perf_counter()

    assert s["scheduler"] == cluster and s["workers"] == 2
    assert (s["runs"], s["runs_computed"], s["engine_runs_computed"]) == (8, 8, 4)
    assert (ref["workers"], ref["runs_computed"]) == (1, 8) and ref["scheduler"].startswith("tcp://127.0.0.1:")
    assert s["records"] == ["tcu068", RECORD]

    names = sorted(p.name for p in local.glob("*.csv"))
    assert names == ["allowable_speed.csv", "max_yq_elcentro_copy_lateral.csv", "max_yq_tcu068_bidirectional.csv",
                     "max_yq_tcu068_lateral.csv"]
    assert sorted(p.name for p in remote.glob("*.csv")) == names
    assert (remote / "allowable_speed.csv").read_bytes() == (local / "allowable_speed.csv").read_bytes()
    rows = list(csv.DictReader((remote / "allowable_speed.csv").open()))
    assert {r["record"] for r in rows} == {"tcu068", RECORD} and len(rows) == 3 * 5
    for name in names[1:]:
        a, b = list(csv.DictReader((remote / name).open())), list(csv.DictReader((local / name).open()))
        assert len(a) == len(b) == 4 * 5
        for ra, rb in zip(a, b):
            assert (ra["speed_kmh"], ra["pga_gal"], ra["level"]) == (rb["speed_kmh"], rb["pga_gal"], rb["level"])
            assert float(ra["max_yq"]) == pytest.approx(float(rb["max_yq"]), rel=1e-12, abs=0)
        assert (remote / name).read_bytes() == (local / name).read_bytes()     # the same engine, bit for bit
    assert [m["max_yq"] for m in s["maps"]] == [m["max_yq"] for m in ref["maps"]]

    # the cache is the client's: every run in --out/cache, nothing in the workers' directory
    assert len(list((remote / "cache").glob("*.json"))) == 8
    assert not list((tmp_path / "workers").rglob("*.json"))
    cached = json.loads(next((remote / "cache").glob("elcentro_copy_*.json")).read_text())
    assert cached["record"] == RECORD                   # the name as given, not the path sent to the workers

    # every worker ran on one BLAS thread; the one without a nanny (no thread variables) by vrbi_ros's setting
    threads = _worker_threads(cluster)
    assert set(threads) == {"w0", "w1"} and all(n == 1 for t in threads.values() for n in t["pools"]), threads
    assert threads["w1"]["set_by_vrbi"] == 1, threads

    print(f"\nloopback cluster: {t1 - t0:.1f} s wall, engine runs {s['run_cpu_time_s']:.2f} CPU s "
          f"({s['run_cpu_time_s'] / s['engine_runs_computed']:.2f} per engine run); "
          f"local --workers 1: {t2 - t1:.1f} s wall, {ref['run_cpu_time_s']:.2f} CPU s")


def test_a_worker_of_another_install_refuses_the_task(monkeypatch):
    """A worker whose vrbi_ros (engine code, config/) is not the client's computes nothing: its
    numbers would be cached under the client's key."""
    from vrbi_ros.engine import threads
    from vrbi_ros.engine.studies import distributed

    monkeypatch.setattr(threads, "engine_threads", lambda n=1: None)       # not this process's pools

    with pytest.raises(ValueError, match="differs from the client's"):
        distributed._task(object(), None, "0" * 64)
    assert distributed.install_digest() == distributed.install_digest()


def test_relative_files_are_sent_absolute(tmp_path, monkeypatch):
    """The files a map's scenario names relative to the client's directory reach the workers
    absolute; bundled names, presets and config/-relative names as they are; keys unchanged."""
    from vrbi_ros.engine.paths import config_dir
    from vrbi_ros.engine.records import ground_motions_dir, registry
    from vrbi_ros.engine.studies.distributed import for_workers
    from vrbi_ros.engine.studies.maps import MapBatch, map_grid, plan_map
    from vrbi_ros.engine.studies.scenario import load_scenario

    monkeypatch.chdir(tmp_path)
    Path(RECORD).parent.mkdir()
    shutil.copy(ground_motions_dir() / registry()["elcentro"].file, RECORD)
    shutil.copy(config_dir() / "vehicles" / "shinkansen300.yaml", "car.yaml")
    base = load_scenario("moving_train").with_overrides(cars=1, vehicle="car.yaml")
    plan = plan_map(base, map_grid(["tcu068", RECORD], [300.0], [0.0, 40.0], ["lateral"]))
    batch = MapBatch(tuple(plan.runs))
    sent = for_workers(batch)
    assert sent.key == batch.key and [r.key for r in sent.runs] == [r.key for r in batch.runs]
    assert {r.record: s.scenario.record for r, s in zip(batch.runs, sent.runs)} == {
        "tcu068": "tcu068", RECORD: str(Path.cwd() / RECORD)}
    assert {r.scenario.vehicle for r in sent.runs} == {str(Path.cwd() / "car.yaml")}
    assert {r.scenario.track_bridge for r in sent.runs} == {"track_bridge.yaml"}      # config/'s
    preset = MapBatch(tuple(dataclasses.replace(r, scenario=dataclasses.replace(r.scenario, vehicle="paper"))
                            for r in batch.runs))
    assert {r.scenario.vehicle for r in for_workers(preset).runs} == {"paper"}
