"""``vrbi launch`` end to end: the whole graph, as a user runs it, in both modes.

Exact answer: the graph steps the engine with the same samples as the batch run
``Simulation(scenario).run()`` and the monitor applies the same force filter and trackers, so
the maximum YQ, its place and time, the level, the validity flag and every running-safety
criterion (limit, peak, where and when, first exceedance, the criterion tripped first) equal the
batch summary (to 1e-9 relative; only the BLAS thread count - one per node under the launcher -
can change the last digits), and every stream holds steps + 1 messages, none lost.

Every sink accounts for every sample: in the multi-process run the Rerun logger and the recorder
are slowed down on purpose (``--param NODE:delay_per_message_s=...``), and the flow control makes
the run wait for them - the .rrd and the bag hold every sample, and the summary's sink accounts
say so.  An aborted run (``kill -9`` of the solver) says ``aborted``, names the solver, gives no
safety level, and its bag ends with the marker.  One run per domain: a second launch on a busy
domain refuses to start, naming it.  Outputs are never replaced silently.

The launcher runs as a subprocess in the session's ROS_DOMAIN_ID (tests/conftest.py) with
LOCALHOST discovery; bags and recordings go to the test's tmp_path.
"""

from __future__ import annotations

import functools
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("vrbi_msgs.msg")

from vrbi_ros.engine.numbering import index  # noqa: E402
from vrbi_ros.engine.studies.scenario import load_scenario  # noqa: E402
from vrbi_ros.engine.studies.simulate import Simulation  # noqa: E402
from vrbi_ros.nodes.qos import STREAMS, TOPICS  # noqa: E402

pytestmark = pytest.mark.ros

LAUNCH = [sys.executable, "-m", "vrbi_ros.cli.main", "launch"]
CORE_NODES = ("derailment_monitor", "vrbi_solver", "ground_motion_publisher")


def launch(args, cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([*LAUNCH, *map(str, args)], cwd=cwd, env=env_in(cwd), capture_output=True, text=True,
                          timeout=timeout)


def env_in(folder: Path) -> dict:
    """The session's environment, with the launcher's scratch folders (node logs) in ``folder``."""
    return dict(os.environ, TMPDIR=str(folder))


def batch_summary(name: str, **overrides) -> dict:
    return batch_run(load_scenario(name).with_overrides(**overrides))


def batch_run(sc) -> dict:
    """The batch summary of ``sc``, with ``_signals``: the criteria's signals over the run
    (to settle near-ties of a peak's place)."""
    from vrbi_ros.engine.criteria import criterion_signals

    sim = Simulation(sc)
    r = sim.run()
    Vf = r.filtered_vertical_force
    signals = criterion_signals(Vf, r.filtered_lateral_force, cfg=sc.criteria, dt=sim.dt, speed=sim.speed, Q0=Vf[0])
    return {**r.summary, "_signals": signals}


def check_criteria(got: dict, batch: dict) -> None:
    """A criteria report from the graph equals the batch one: limits, units, standards and flags
    exactly, peaks to 1e-9 (relative, or absolute: the unloading ratio (Q0 - Q) / Q0 of a wheel
    near its static load cancels some 5 digits of the forces' last-digit differences, seen 6e-9
    relative at 4e-5), places and times exactly - but for a near-tie (two wheels whose signals
    differ in the last digits, which the BLAS thread count can swap), where the batch signal at
    the graph's place must equal the batch peak to the same tolerance."""
    want, signals, dt = batch["criteria"], batch["_signals"], batch["dt_s"]
    assert list(got) == list(want)
    for name, w in want.items():
        g = got[name]
        assert set(g) == set(w), name
        for key in ("limit", "unit", "standard", "applicable", "exceeded", "note", "window_m", "duration_s",
                    "derailment_limit"):
            assert g.get(key) == w.get(key), (name, key)
        if w["peak"] is None:
            assert g["peak"] is None, name
            continue
        assert g["peak"] == pytest.approx(w["peak"], rel=1e-9, abs=1e-9), name
        for key in ("peak_at", "first_exceedance"):
            if w.get(key) is None:
                assert g.get(key) is None, (name, key)
                continue
            ga, wa = g[key], w[key]
            assert ga["time_s"] == pytest.approx(wa["time_s"], abs=1e-12), (name, key)
            if (ga["car"], ga["wheelset"], ga["wheel"]) != (wa["car"], wa["wheelset"], wa["wheel"]):
                i = int(round(ga["time_s"] / dt))
                side = () if ga["wheel"] is None else (("left", "right").index(ga["wheel"]),)
                value = signals[name][(i, index(ga["car"]), index(ga["wheelset"])) + side]   # numbers -> indices
                target = w["peak"] if key == "peak_at" else w["limit"]
                assert value == pytest.approx(target, rel=1e-9, abs=1e-9) or (key == "first_exceedance"
                                                                              and value > target), \
                    (name, key, ga, wa)
            else:
                assert ga["x_m"] == pytest.approx(wa["x_m"], abs=1e-9), (name, key)


def check_against_batch(summary: dict, batch: dict) -> None:
    assert summary["ok"] and summary["end_reason"] == "completed", summary["error"]
    assert summary["status"] == "completed" and summary["first_failure"] is None and summary["foreign_runs"] == {}
    assert summary["messages_lost"] == 0, summary["messages_lost_per_topic"]
    steps = batch["steps"]
    assert summary["steps"] == steps
    for topic in STREAMS:
        assert summary["messages_per_topic"][topic] == steps + 1, topic
    assert set(summary["messages_per_topic"]) == set(TOPICS)
    assert summary["max_yq"] == pytest.approx(batch["max_yq"], rel=1e-9, abs=0.0)
    assert summary["level"] == batch["level"]
    worst = (summary["worst"]["car"], summary["worst"]["wheelset"])
    if worst != (batch["worst"]["car"], batch["worst"]["wheelset"]):
        # a tie within the last digits (the resting car's wheelsets 1 and 4 are symmetric: their maxima
        # differ by ~1e-13 relative, and the BLAS thread count decides which is the larger)
        per_car = len(batch["max_yq_per_wheelset"]) // batch["cars"]
        assert batch["max_yq_per_wheelset"][index(worst[0]) * per_car + index(worst[1])] == pytest.approx(
            batch["max_yq"], rel=1e-9, abs=0.0), (worst, batch["worst"])
    assert summary["worst"]["time_s"] == pytest.approx(batch["worst"]["time_s"], abs=1e-9)
    assert summary["linear_validity"] == batch["linear_validity"]
    assert summary["max_ballast_relative_displacement_m"] == pytest.approx(
        batch["max_ballast_relative_displacement_m"], rel=1e-9)
    assert summary["simulated_time_s"] == pytest.approx(batch["simulated_time_s"], abs=1e-9)
    assert summary["wall_time_s"] > 0
    assert summary["vehicle"] == batch["vehicle"]
    check_criteria(summary["criteria"], batch)
    assert (summary["tripped_first"] is None) == (batch["tripped_first"] is None)
    if batch["tripped_first"] is not None:
        assert summary["tripped_first"]["criterion"] == batch["tripped_first"]["criterion"]
        assert summary["tripped_first"]["time_s"] == pytest.approx(batch["tripped_first"]["time_s"], abs=1e-12)


def check_outputs(summary: dict, bag: Path, rrd: Path) -> None:
    """The paths asked for, and the files there, when the recorder / logger modules exist; each
    sink's account: complete, every sample of every stream received and written."""
    for key, path, module in (("bag", bag, "mcap_recorder"), ("rrd", rrd, "rerun_logger")):
        if summary["nodes"].get(module) is None:
            assert summary[key] is None and module not in summary["sinks"]
        else:
            assert summary[key] == str(path) and path.is_file() and path.stat().st_size > 0, key
            account = summary["sinks"][module]
            assert account["outcome"] == "complete" and account["path"] == str(path), account
            assert set(account["streams"]) == set(STREAMS)
            for stream, n in account["streams"].items():
                assert n["published"] == n["received"] == n["written"] == summary["steps"] + 1, (module, stream)


def rrd_yq_rows(rrd: Path) -> dict:
    """entity -> YQ samples in a .rrd (entities /yq/car_*, whatever their numbering)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path.startswith("/yq/car_") and "Scalars:scalars" in chunk.to_record_batch().schema.names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def rrd_yq_peaks(rrd: Path) -> dict:
    """entity -> the largest YQ sample of each /yq/car_* entity of a .rrd."""
    from rerun.chunk import RrdReader

    peaks: dict[str, float] = {}
    for chunk in RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path.startswith("/yq/car_") and "Scalars:scalars" in batch.schema.names:
            values = [row[0] for row in batch.column("Scalars:scalars").to_pylist() if row is not None]
            if values:
                peaks[chunk.entity_path] = max(peaks.get(chunk.entity_path, -np.inf), max(values))
    return peaks


LOGGER_DELAY_S = 0.01    # [s] per message: the Rerun logger slowed down (4 streams: ~40 ms per step)


def test_multi_process_run_matches_the_batch_run(tmp_path):
    """The graph with both sinks slowed down on purpose: the numbers are the batch run's, the
    .rrd holds every YQ sample of every wheelset and the bag every sample of every stream; the
    run waited for the logger (flow control: at most a sinks' window of 32 samples ahead of it,
    set so that the 101 samples do not fit in one window), so its stream took at least the
    logger's time for the samples beyond the window."""
    from vrbi_ros.io.mcap_io import BagReader

    bag, rrd = tmp_path / "run.mcap", tmp_path / "run.rrd"
    proc = launch(["moving_train", "--cars", 1, "--duration", 0.5, "--max-speed", "--json", "--bag", bag,
                   "--rrd", rrd, "--window", 32, "--sink-window", 32, "--param", f"rerun_logger:delay_per_message_s={LOGGER_DELAY_S}",
                   "--param", "mcap_recorder:delay_per_message_s=0.002"], tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    assert summary["mode"] == "multi-process" and summary["rate"] == "max-speed"
    allowed, placed = os.sched_getaffinity(0), summary["cpu_affinity"]     # --cpu-affinity auto (default;
    if placed is not None:                                                 # None beside busy jobs)
        assert len(placed["solver"]) == 1 and set(placed["solver"]) | set(placed["others"]) == allowed
        assert not set(placed["solver"]) & set(placed["others"])
    batch = batch_summary("moving_train", cars=1, duration_s=0.5)
    check_against_batch(summary, batch)
    assert all(summary["nodes"][n] == "exit status 0" for n in CORE_NODES), summary["nodes"]
    check_outputs(summary, bag, rrd)
    samples = batch["steps"] + 1
    if summary["rrd"] is not None:
        assert rrd_yq_rows(rrd) == {p: samples for p in rrd_yq_rows(rrd)} and len(rrd_yq_rows(rrd)) == 4
        # one numbering: the JSON's worst wheelset (car 1 of 1) names the .rrd entity that holds its YQ
        w, peaks = summary["worst"], rrd_yq_peaks(rrd)
        assert w["car"] == 1 and w["wheelset"] in (1, 2, 3, 4)
        assert set(peaks) == {f"/yq/car_01/wheelset_{k}" for k in (1, 2, 3, 4)}
        assert peaks[f"/yq/car_{w['car']:02d}/wheelset_{w['wheelset']}"] == pytest.approx(summary["max_yq"],
                                                                                          rel=1e-12)
        assert summary["stream_wall_time_s"] >= 0.9 * (samples - 32 - 8) * len(STREAMS) * LOGGER_DELAY_S
    if summary["bag"] is not None:
        reader = BagReader(bag)
        for stream in STREAMS:
            assert [m.seq for _, m in reader.decoded_messages(stream)] == list(range(samples)), stream
        assert {m.run_id for _, m in reader.decoded_messages(STREAMS)} == {summary["run_id"]}


@pytest.mark.parametrize("mode", ["multi-process", "single-process"])
def test_fixed_approaches_run_matches_the_batch_run(tmp_path, mode):
    """--approach fixed-approaches through the graph: the batch engine's numbers for the same
    excitation (they differ from the uniform run's, so the zones did arrive), and the RunInfo
    the graph published says fixed-approaches.  Single process: the bag also holds that RunInfo
    and every GroundMotion with its 4 zone samples, equal to the engine's (in multi-process mode
    the recorder may, rarely, not discover a node's writers before the run is over - see the
    report of the change - so the bag is checked where discovery is in-process)."""
    import json as json_

    import numpy as np

    from vrbi_ros.engine.frames import engine_to_rep103
    from vrbi_ros.io.mcap_io import BagReader

    bag, rrd = tmp_path / "zones.mcap", tmp_path / "zones.rrd"
    extra = ["--single-process"] if mode == "single-process" else []
    proc = launch(["moving_train", "--cars", 1, "--duration", 0.5, "--max-speed", "--json", *extra,
                   "--approach", "fixed-approaches", "--bag", bag, "--rrd", rrd], tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    assert summary["mode"] == mode
    sc = load_scenario("moving_train").with_overrides(cars=1, duration_s=0.5, excitation={"model": "fixed-approaches"})
    batch = batch_run(sc)
    check_against_batch(summary, batch)
    uniform = batch_summary("moving_train", cars=1, duration_s=0.5)
    assert abs(batch["max_yq"] - uniform["max_yq"]) > 1e-3 * uniform["max_yq"]
    described = {k: v for k, v in batch["excitation"].items() if k != "fade_in_s"}
    assert summary["excitation"] == batch["excitation"]             # as `vrbi simulate --json` gives it
    assert summary["run_info_excitation"] == described and described["label"] == "fixed-approaches"
    check_outputs(summary, bag, rrd)
    if mode == "single-process" and summary["bag"] is not None:
        reader = BagReader(bag)
        infos = [m for _, m in reader.decoded_messages("/vrbi/run_info")]
        assert len(infos) == 1 and infos[0].excitation == "fixed-approaches"
        assert {**json_.loads(infos[0].excitation_json), "label": "fixed-approaches"} == described
        sim = Simulation(sc)
        motion = [m for _, m in reader.decoded_messages("/vrbi/ground_motion")]
        assert [m.seq for m in motion] == list(range(batch["steps"] + 1))
        for m in motion:
            zones = [[(v.x, v.y, v.z) for v in getattr(m, f"zone_{q}")] for q in ("acceleration", "velocity",
                                                                                   "displacement")]
            for got, want in zip(zones, sim.zone_sample(m.seq)):
                assert np.array_equal(engine_to_rep103(want), np.array(got))    # REP 103, zone by zone


def test_single_process_run_matches_the_batch_run(tmp_path):
    bag, rrd = tmp_path / "one.mcap", tmp_path / "one.rrd"
    proc = launch(["resting_car", "--duration", 0.5, "--max-speed", "--single-process", "--json",
                   "--bag", bag, "--rrd", rrd], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    assert summary["mode"] == "single-process" and summary["cpu_affinity"] is None
    check_against_batch(summary, batch_summary("resting_car", duration_s=0.5))
    assert all(summary["nodes"][n] == "ok" for n in CORE_NODES), summary["nodes"]
    check_outputs(summary, bag, rrd)


def test_human_summary_and_default_paths(tmp_path):
    """Without --json: the summary lines and the bags/<run_id>.* paths (nothing recorded here)."""
    proc = launch(["resting_car", "--duration", 0.1, "--max-speed", "--single-process", "--no-bag", "--no-rrd"],
                  tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert "max YQ" in out and "(safe)" in out and "messages lost: 0" in out and "linearity limit" in out
    assert re.search(r"max YQ \d\.\d{4} \(safe\) at car 1, wheelset [1-4], t = ", out), out   # numbers from 1
    assert "/vrbi/contact_forces" in out and "resting_car_tcu068_80gal_" in out
    assert "running-safety criteria (vehicle shinkansen300):" in out and "tripped first: none" in out
    assert "wheel_yq     limit 0.8: not applicable (a sliding mean over a running distance needs" in out


def test_malformed_scenario_fails_before_any_node_starts(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nkind: moving\ncars: 0\nspeed_kmh: 200.0\n")
    t0 = time.monotonic()
    proc = launch([bad, "--max-speed"], tmp_path, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "cars" in proc.stderr and "bad.yaml" in proc.stderr
    assert not (tmp_path / "bags").exists() and proc.stdout == ""
    assert time.monotonic() - t0 < 30
    proc = launch(["resting_car", "--pga", -3], tmp_path, timeout=60)
    assert proc.returncode == 2 and "--pga" in proc.stderr


def start_monitor(cwd: Path) -> subprocess.Popen:
    """`vrbi monitor --json` in the session's domain, returned once it is subscribed and another
    participant on the domain has discovered its subscription.

    Without the second condition a launch started the instant the monitor's participant came up
    was, now and then (measured: 1 in 9 from a shell, more often under pytest, and as often with the
    code before issue 13), never discovered by the monitor during its few seconds of life: the
    monitor then heard nothing and timed out.  Waiting for the monitor to be discoverable (an event,
    with a generous deadline) removes it (10 of 10 with the same launch).
    """
    proc = subprocess.Popen([sys.executable, "-m", "vrbi_ros.cli.main", "monitor", "--json", "--timeout", "90"],
                            cwd=cwd, env=env_in(cwd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:
        if line.startswith("vrbi monitor: listening"):
            assert wait_discoverable(DERAILMENT_STATUS_TOPIC), "the monitor's subscription was never discovered"
            return proc
    raise AssertionError(f"the monitor ended before it was listening ({proc.wait()}): {proc.stdout.read()[-2000:]}")


DERAILMENT_STATUS_TOPIC = "/vrbi/derailment_status"


def wait_discoverable(topic: str, timeout: float = 60.0) -> bool:
    """Until a fresh participant of this process sees a subscription on ``topic`` (at most ``timeout``)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f"vrbi_test_probe_{os.getpid()}", context=context)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if node.get_subscriptions_info_by_topic(topic):
                return True
            time.sleep(0.05)
        return False
    finally:
        context.try_shutdown()


def monitor_result(proc: subprocess.Popen, timeout: float = 200.0) -> dict:
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_a_limit_trips_first_in_the_graph_as_in_the_engine(tmp_path):
    """--limit yq=0.004 (the run's YQ peaks at ~0.0063): the yq criterion trips first at the time
    the batch engine says, in the launcher's summary, in `vrbi monitor --json` watching the run,
    in the bag's last DerailmentStatus (what `vrbi replay` reports) and in `vrbi monitor --json`
    watching the bag replayed; every criterion equals the engine's (check_criteria)."""
    from vrbi_ros.cli.replay import recorded_safety
    from vrbi_ros.io.mcap_io import BagReader
    from vrbi_ros.io.messages import run_info_criteria

    sc = load_scenario("moving_train").with_overrides(cars=1, duration_s=0.5, criteria={"yq": 0.004})
    batch = batch_run(sc)
    assert batch["tripped_first"]["criterion"] == "yq" and batch["criteria"]["yq"]["limit"] == 0.004
    assert not any(e["exceeded"] for c, e in batch["criteria"].items() if c != "yq")
    bag = tmp_path / "limit.mcap"
    monitor = start_monitor(tmp_path)
    # paced at 0.1 x real time (5 s of streaming): the monitor has to discover the launcher's new
    # participant while it lives; at maximum speed this 1-car run (the publisher no longer builds the
    # model) could end, now and then, before the monitor had matched it, which then heard nothing
    proc = launch(["moving_train", "--cars", 1, "--duration", 0.5, "--rate", 0.1, "--single-process", "--json",
                   "--limit", "yq=0.004", "--bag", bag, "--no-rrd"], tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    check_against_batch(summary, batch)
    watched = monitor_result(monitor)
    check_criteria(watched["criteria"], batch)
    assert watched["tripped_first"] == summary["tripped_first"] and watched["vehicle"] == "shinkansen300"
    assert watched["criteria"] == summary["criteria"] and watched["samples"] == batch["steps"] + 1
    if summary["bag"] is None:                   # no recorder module installed: nothing more to check
        return
    reader = BagReader(bag)
    infos = [m for _, m in reader.decoded_messages("/vrbi/run_info")]
    assert run_info_criteria(infos[0]) == sc.criteria and infos[0].vehicle == "shinkansen300"
    recorded = recorded_safety(reader)
    assert recorded["criteria"] == summary["criteria"] and recorded["tripped_first"] == summary["tripped_first"]
    safety_msgs = [m for _, m in reader.decoded_messages("/vrbi/wheelset_safety")]
    sig = batch["_signals"]
    for m in safety_msgs[::10]:                 # each step's signals, as the engine's
        unloading = np.asarray(m.unloading).reshape(1, 4, 2)
        assert unloading == pytest.approx(sig["unloading"][m.seq], rel=1e-9, abs=1e-9)
        assert np.asarray(m.wheel_yq).reshape(1, 4, 2) == pytest.approx(sig["wheel_yq"][m.seq], rel=1e-9, abs=1e-9)
    assert list(safety_msgs[-1].criteria_exceeded_so_far) == [True, False, False, False, False]
    monitor = start_monitor(tmp_path)            # the bag replayed: the same report reaches a monitor
    replayed = subprocess.run([*LAUNCH[:-1], "replay", str(bag), "--rate", "5", "--wait-subscribers", "20"],
                              cwd=tmp_path, env=env_in(tmp_path), capture_output=True, text=True, timeout=300)
    assert replayed.returncode == 0, replayed.stderr[-3000:]
    assert "tripped first: yq at t = " in replayed.stdout
    again = monitor_result(monitor)
    assert again["criteria"] == summary["criteria"] and again["tripped_first"] == summary["tripped_first"]


@pytest.mark.parametrize("option, named", [
    (["--limit", "yq=abc"], "--limit 'yq=abc': 'abc' is not a number"),
    (["--limit", "speed=1"], "--limit 'speed=1': expected NAME=VALUE with NAME one of"),
    (["--limit", "unloading=1.5"], "--limit: key 'unloading': value 1.5"),
    (["--vehicle", "no_such_car"], "--vehicle: vehicle 'no_such_car': neither a preset"),
    (["--vehicle", "car.yaml"], "--vehicle car.yaml: car.yaml: key 'mass'"),
    (["--batch", "0"], "--batch must be in 1..64 samples, got 0"),
    (["--batch", "65"], "--batch must be in 1..64 samples, got 65"),
    (["--sink-window", "-1"], "--sink-window must be in 0..4096 samples, got -1"),
    (["--cpu-affinity", "sometimes"], "argument --cpu-affinity: invalid choice: 'sometimes' (choose from 'auto', 'off')")])
def test_bad_limit_or_vehicle_fails_before_any_node_starts(tmp_path, option, named):
    (tmp_path / "car.yaml").write_text("name: x\nmass: 3\n")
    t0 = time.monotonic()
    proc = launch(["resting_car", "--max-speed", *option], tmp_path, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert named in proc.stderr and proc.stdout == ""
    assert not (tmp_path / "bags").exists() and time.monotonic() - t0 < 30


# ----------------------------------------------------------------------------- failures and Ctrl-C
def children(pid: int) -> dict[int, str]:
    """pid -> command line of the live child processes of ``pid`` (Linux /proc)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid and stat.rsplit(")", 1)[1].split()[0] != "Z":
                out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
    return out


def start_long_run(tmp_path: Path, *extra, expect=CORE_NODES) -> tuple[subprocess.Popen, dict[int, str]]:
    """A 30 s run at real time (by default without recorder and logger); returns once every node is
    up and the run has streamed a second of simulated time (its bag, if any, shows it)."""
    extra = [str(a) for a in extra] or ["--no-bag", "--no-rrd"]
    proc = subprocess.Popen([*LAUNCH, "resting_car", "--duration", "30", "--rate", "1", *extra],
                            cwd=tmp_path, env=env_in(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 90
    nodes: dict[int, str] = {}
    while time.monotonic() < deadline and proc.poll() is None:
        nodes = children(proc.pid)
        if sum(any(n in cmd for n in expect) for cmd in nodes.values()) == len(expect):
            break
        time.sleep(0.1)
    assert proc.poll() is None and len(nodes) == len(expect), f"nodes did not start: {nodes}"
    log = next((p for p in tmp_path.glob("vrbi_launch_*/vrbi_solver.log")), None)
    while time.monotonic() < deadline and proc.poll() is None:   # the solver has stepped: the run is on
        if log is not None and "ready" in log.read_text(errors="replace"):
            break
        log = log or next((p for p in tmp_path.glob("vrbi_launch_*/vrbi_solver.log")), None)
        time.sleep(0.1)
    time.sleep(1.5)                                        # a second or so of streaming at real time
    return proc, nodes


def wait_gone(pids, timeout: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [p for p in pids if Path(f"/proc/{p}").exists() and "Z" not in _state(p)]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "Z"


def test_a_dead_node_makes_the_launcher_fail_naming_it(tmp_path, capsys):
    """kill -9 of the solver mid-run: exit 1, status aborted naming the solver (not a node stopped
    afterwards), the last simulated time reached, no safety level; the bag is finished and ends
    with the launcher's RunEnd (aborted, the solver) and the recorder's final SinkReport (aborted);
    the human summary says the same; no node is left."""
    from vrbi_ros.cli.launch import _print_summary
    from vrbi_ros.io.mcap_io import BagReader
    from vrbi_ros.nodes.qos import RUN_END, SINK_REPORT

    bag, rrd = tmp_path / "killed.mcap", tmp_path / "killed.rrd"
    proc, nodes = start_long_run(tmp_path, "--json", "--bag", bag, "--rrd", rrd,
                                 expect=CORE_NODES + ("mcap_recorder", "rerun_logger"))
    try:
        solver = next(p for p, cmd in nodes.items() if "vrbi_solver" in cmd)
        os.kill(solver, signal.SIGKILL)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=60)
        assert time.monotonic() - t0 < 40, "the launcher took too long to notice and stop"
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-3000:]
    assert "node vrbi_solver died (killed by SIGKILL)" in err
    assert wait_gone(list(nodes)) == [], "nodes left running"
    s = json.loads(out)
    assert s["status"] == "aborted" and not s["ok"] and s["error"] == "node vrbi_solver died (killed by SIGKILL)"
    assert s["first_failure"] == {"node": "vrbi_solver", "what": s["error"]}
    assert s["max_yq"] is None and s["level"] is None and s["criteria"] is None and s["worst"] is None
    assert s["simulated_time_s"] >= 0.0                      # the solver may die before its first step
    for sink in ("mcap_recorder", "rerun_logger"):
        assert s["sinks"][sink]["outcome"] == "aborted" and s["sinks"][sink]["reason"] == s["error"], s["sinks"]
    reader = BagReader(bag)                                # complete: summary and footer written
    messages = [(m.topic, d) for m, d in reader.decoded_messages()]
    ends = [k for k, (topic, _) in enumerate(messages) if topic == RUN_END]
    assert len(ends) == 1, [t for t, _ in messages[-5:]]
    end = messages[ends[0]][1]                             # the launcher's verdict
    assert (end.outcome, end.failed_node, end.reason) == ("aborted", "vrbi_solver", s["error"])
    # the verdict carries the time reached when the solver died; samples already in flight may
    # still reach the launcher afterwards (seen under load), so the summary's time is at least it
    assert end.run_id == s["run_id"] and 0.0 <= end.time_s <= s["simulated_time_s"] + 1e-9
    last_topic, last = messages[-1]                        # the bag's last word: how it ended
    assert last_topic == SINK_REPORT and last.sink == "mcap_recorder" and last.final
    assert (last.outcome, last.reason) == ("aborted", s["error"])
    _print_summary(s)
    text = capsys.readouterr().out
    assert "ABORTED: node vrbi_solver died (killed by SIGKILL)" in text and "the node that failed first: vrbi_solver" in text
    assert "no safety verdict" in text and "max YQ" not in text and "(safe)" not in text
    assert f"last simulated time reached: {s['simulated_time_s']:.3f} s" in text


def test_a_second_run_on_a_busy_domain_refuses_to_start_and_ctrl_c_stops_every_node(tmp_path):
    """While a run is live on the session's domain, a second `vrbi launch` there exits 2 at once,
    one line naming the domain and the live run, starting no node and writing nothing; Ctrl-C
    then stops the first run (exit 130) and all its nodes."""
    proc, nodes = start_long_run(tmp_path)
    try:
        t0 = time.monotonic()
        second = launch(["resting_car", "--duration", 0.1, "--max-speed", "--bag", tmp_path / "second.mcap"],
                        tmp_path, timeout=60)
        assert second.returncode == 2, second.stderr[-3000:]
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and second.stdout == "", second.stderr
        assert f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']} is busy: run resting_car_tcu068_80gal_" in lines[0]
        assert f"of vrbi launch pid {proc.pid} is live on it" in lines[0] and "--domain-id" in lines[0]
        assert not (tmp_path / "second.mcap").exists() and time.monotonic() - t0 < 30
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in err
    assert wait_gone(list(nodes)) == [], "nodes left running"


# ----------------------------------------------------------------------------- outputs
def run_cli(argv, capsys) -> tuple[int, str, str]:
    """`vrbi ...` in this process (checks that fail before any node starts need no subprocess)."""
    from vrbi_ros.cli.main import main

    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_outputs_are_never_replaced_silently(tmp_path, capsys, monkeypatch):
    """An existing --bag / --rrd: exit 2 naming the option and the path unless --overwrite (the
    file untouched); a destination that cannot be written: exit 2, one line naming the option and
    the path; an existing default name: a fresh name, said in a warning.  No node starts."""
    from vrbi_ros.cli import launch as L
    from vrbi_ros.cli.main import build_parser

    monkeypatch.chdir(tmp_path)
    old = tmp_path / "old.mcap"
    old.write_bytes(b"an earlier run")
    (tmp_path / "file.txt").write_text("not a folder")
    base = ["launch", "resting_car", "--duration", 0.1, "--max-speed"]
    for extra, named in ((["--bag", old], f"--bag {old}: the file exists (give --overwrite to replace it"),
                         (["--rrd", old], f"--rrd {old}: the file exists (give --overwrite to replace it"),
                         (["--bag", tmp_path / "file.txt" / "run.mcap"],
                          f"--bag {tmp_path / 'file.txt' / 'run.mcap'}: cannot write there"),
                         (["--rrd", tmp_path / "file.txt" / "run.rrd"],
                          f"--rrd {tmp_path / 'file.txt' / 'run.rrd'}: cannot write there")):
        code, out, err = run_cli(base + extra, capsys)
        assert code == 2 and out == "" and named in err and len(err.strip().splitlines()) == 1, err
    assert old.read_bytes() == b"an earlier run" and not (tmp_path / "bags").exists()
    plan = L._plan(build_parser().parse_args([str(a) for a in base + ["--bag", old, "--overwrite", "--no-rrd"]]))
    assert plan.bag == str(old) and plan.params["overwrite"] is True and plan.params["sinks"] == "mcap_recorder"
    monkeypatch.setattr("vrbi_ros.io.messages.make_run_id", lambda *a, **k: "fixed_name")
    (tmp_path / "bags").mkdir()
    (tmp_path / "bags" / "fixed_name.mcap").write_bytes(b"x")
    (tmp_path / "bags" / "fixed_name-2.mcap").write_bytes(b"x")
    plan = L._plan(build_parser().parse_args([str(a) for a in base]))
    assert plan.bag == str(Path("bags") / "fixed_name-3.mcap") and plan.rrd == str(Path("bags") / "fixed_name.rrd")
    assert plan.warnings == [f"{Path('bags') / 'fixed_name.mcap'} exists: writing {Path('bags') / 'fixed_name-3.mcap'} "
                             "instead (give --overwrite to replace it)"]
    assert plan.params["overwrite"] is False and plan.params["run_name"] == "fixed_name"
    assert len(plan.run_id) == 36 and plan.params["run_id"] == plan.run_id
    code, out, err = run_cli(base + ["--param", "no_such_node:x=1"], capsys)
    assert code == 2 and "--param: node 'no_such_node' is not in this run's graph" in err



def test_sinks_run_at_a_lower_priority():
    """A sink's process (started with the launcher's preexec hook) runs at niceness SINK_NICENESS
    above the launcher's (capped at 19), and so does a thread it starts."""
    from vrbi_ros.cli.launch import SINK_NICENESS, _sink_child

    probe = ("import os, threading; out = []; t = threading.Thread(target=lambda: out.append(os.nice(0)));"
             " t.start(); t.join(); print(os.nice(0), out[0])")
    got = subprocess.run([sys.executable, "-c", probe], preexec_fn=_sink_child, capture_output=True, text=True,
                         timeout=60)
    assert got.returncode == 0, got.stderr
    assert list(map(int, got.stdout.split())) == [min(19, os.nice(0) + SINK_NICENESS)] * 2


AFFINITY_PROBE = ("import json, os, threading; out = []; t = threading.Thread(target=lambda: out.append(sorted("
                  "os.sched_getaffinity(0)))); t.start(); t.join(); print(json.dumps([sorted(os.sched_getaffinity(0)), out[0]]))")


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs two CPUs or more")
def test_the_solver_gets_a_cpu_of_its_own(monkeypatch):
    """--cpu-affinity auto at --max-speed: the solver's process (and a thread it starts) on one CPU,
    every other node on the rest of the CPUs allowed, the two disjoint and together all of them;
    off, or a paced run: none.
    (The CPUs' load is the test's: the least busy is taken as idle, whatever runs beside.)"""
    import vrbi_ros.cli.launch as launch_mod
    from vrbi_ros.cli.launch import CpuPlacement, _die_with_parent, _placed_child, _sink_child

    least_busy = launch_mod._least_busy
    monkeypatch.setattr(launch_mod, "_least_busy", lambda cpus, s: (least_busy(cpus, s)[0], 1.0))
    allowed = os.sched_getaffinity(0)
    placement = CpuPlacement.choose("auto")
    assert placement.solver in allowed and placement.others == allowed - {placement.solver}
    assert placement.describe() == {"solver": [placement.solver], "others": sorted(allowed - {placement.solver})}
    for node, then in (("vrbi_solver", _die_with_parent), ("derailment_monitor", _die_with_parent),
                       ("mcap_recorder", _sink_child)):
        cpus = placement.cpus_of(node)
        got = subprocess.run([sys.executable, "-c", AFFINITY_PROBE], preexec_fn=functools.partial(_placed_child, cpus, then),
                             capture_output=True, text=True, timeout=60)
        assert got.returncode == 0, got.stderr
        assert json.loads(got.stdout) == [sorted(cpus)] * 2, (node, got.stdout)
    assert CpuPlacement.choose("off") is None
    assert CpuPlacement.choose("auto", 1.0) is None          # a paced run: the scheduler's placement
    # a process allowed one CPU only: nothing to place
    one = ("from vrbi_ros.cli.launch import CpuPlacement; print(CpuPlacement.choose('auto'))")
    got = subprocess.run([sys.executable, "-c", one], capture_output=True, text=True, timeout=60,
                         preexec_fn=lambda: os.sched_setaffinity(0, {min(allowed)}))
    assert got.returncode == 0 and got.stdout.strip() == "None", got.stderr


def test_the_solver_takes_the_least_busy_cpu():
    """_least_busy: the CPU whose idle time grew most over the sample, and the fraction of the
    sample it was idle; ties go to the highest-numbered; an unreadable /proc/stat falls back to
    the last CPU."""
    from vrbi_ros.cli.launch import _least_busy

    tick = os.sysconf("SC_CLK_TCK")

    def reader(*snapshots):
        it = iter(snapshots)
        return lambda: next(it)

    cpu, idle = _least_busy([0, 1, 2], 0.0, reader({0: 100, 1: 100, 2: 100}, {0: 190, 1: 120, 2: 150}))
    assert cpu == 0 and idle == 1.0                          # 90 ticks in (next to) no time: capped at 1
    assert _least_busy([0, 1], 0.0, reader({0: 5, 1: 7}, {0: 15, 1: 17}))[0] == 1
    assert _least_busy([1, 3], 0.0, reader({0: 0, 1: 0, 3: 0}, {0: 99, 1: 40, 3: 10}))[0] == 1   # only those allowed
    # half a second sampled, the best CPU idle for a tenth of it
    cpu, idle = _least_busy([0, 1], 0.5, reader({0: 0, 1: 0}, {0: 0, 1: round(0.05 * tick)}))
    assert cpu == 1 and 0.05 < idle < 0.11

    def broken():
        raise OSError("no /proc/stat")
    assert _least_busy([0, 1, 2], 0.0, broken) == (2, 1.0)


def test_no_cpu_is_pinned_when_none_is_idle(monkeypatch):
    """--cpu-affinity auto beside busy jobs: when even the least busy CPU was idle less than
    IDLE_FRACTION of the sample, the scheduler keeps the placement (choose gives None)."""
    import vrbi_ros.cli.launch as launch_mod

    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two CPUs or more")
    monkeypatch.setattr(launch_mod, "_least_busy", lambda cpus, s: (cpus[-1], launch_mod.CpuPlacement.IDLE_FRACTION / 2))
    assert launch_mod.CpuPlacement.choose("auto") is None
    monkeypatch.setattr(launch_mod, "_least_busy", lambda cpus, s: (cpus[0], 1.0))
    assert launch_mod.CpuPlacement.choose("auto").solver == sorted(os.sched_getaffinity(0))[0]
