"""Rerun views (vrbi_ros.io.rerun_views): a synthetic run logged to a .rrd and read back.

The synthetic run: 3 cars x 4 wheelsets, STEPS steps of 5 ms; wheelset i has YQ
``|sin(10 t + i)| * 2.2`` (so levels 0, 1 and 2 all occur), the girder midspan moves
laterally by ``3 mm * sin(20 t)``.  Read back with rerun.chunk.RrdReader.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ros"))

from rerun.chunk import RrdReader  # noqa: E402

from vrbi_ros.io.mcap_io import BagWriter, TruncatedBagError  # noqa: E402
from vrbi_ros.io.rerun_views import (LEVEL_COLORS, TIMELINE, RerunViews, SceneGeometry,  # noqa: E402
                                     bag_to_rrd)

CARS, PER_CAR, STEPS, DT = 3, 4, 60, 0.005
N_WS = CARS * PER_CAR


def synthetic_run(steps: int = STEPS) -> list[tuple[str, str, dict]]:
    """[(topic, type name, fields)] in publication order."""
    out = [("/vrbi/run_info", "RunInfo", dict(run_id="synthetic", scenario="moving_train", record="tcu068",
                                              pga_lateral_gal=80.0, pga_vertical_gal=0.0, speed_kmh=200.0,
                                              cars=CARS, dt_s=DT, duration_s=steps * DT, software_version="0.1.0",
                                              direction="lateral", excitation="fixed-approaches"))]
    for k in range(steps):
        t = k * DT
        out.append(("/vrbi/ground_motion", "GroundMotion", dict(
            seq=k, time_s=t, acceleration=dict(x=0.0, y=0.8 * np.sin(6 * t), z=0.0),
            velocity=dict(x=0.0, y=0.1 * t, z=0.0), displacement=dict(x=0.0, y=0.01 * t, z=0.0))))
        x_head = -10.0 + 55.6 * t
        positions = [x_head - 25.0 * c - d for c in range(CARS) for d in (2.5, 5.0, 20.0, 22.5)]
        out.append(("/vrbi/contact_forces", "ContactForces", dict(
            seq=k, time_s=t, cars=CARS, wheelsets_per_car=PER_CAR,
            vertical_force_n=[70e3 + 10.0 * i for i in range(2 * N_WS)],
            lateral_force_n=[1e3 * np.sin(10 * t) * (-1) ** i for i in range(2 * N_WS)],
            wheelset_position_m=positions)))
        out.append(("/vrbi/bridge_state", "BridgeState", dict(
            seq=k, time_s=t, midspan_displacement=dict(x=0.0, y=0.003 * np.sin(20 * t), z=-0.002),
            midspan_acceleration=dict(x=0.0, y=1.0, z=0.1), midspan_torsion_rad=1e-4,
            midspan_torsion_acceleration_radps2=0.01, max_ballast_relative_displacement_m=0.0012,
            max_ballast_lateral_relative_displacement_m=0.001, max_ballast_vertical_relative_displacement_m=0.0004)))
        yq = np.abs(np.sin(10 * t + np.arange(N_WS))) * 2.2
        level = (yq > 1.5).astype(int) + (yq > 2.0).astype(int)
        out.append(("/vrbi/wheelset_safety", "WheelsetSafety", dict(
            seq=k, time_s=t, cars=CARS, wheelsets_per_car=PER_CAR, yq=list(yq), syq=[0.1] * (2 * N_WS),
            level=bytes(level.tolist()), max_yq_so_far=float(yq.max()), worst_level_so_far=int(level.max()))))
        if k in (0, steps // 2):
            out.append(("/vrbi/derailment_status", "DerailmentStatus", dict(
                time_s=t, level=int(level.max()), max_yq=float(yq.max()), car=1, wheelset=2, current_time_s=t,
                jump_detected=False, seq=0 if k == 0 else 1, run_id="synthetic")))
    t_end = (steps - 1) * DT
    out.append(("/vrbi/end_of_stream", "EndOfStream", dict(time_s=t_end, last_seq=steps - 1, total_count=steps,
                                                          topic="/vrbi/wheelset_safety", reason="completed")))
    return out


def yq_of(fields_list) -> dict[str, list[float]]:
    """entity -> YQ values in order, as logged: array position i is car i // PER_CAR + 1,
    wheelset i % PER_CAR + 1 (numbers from 1)."""
    out: dict[str, list[float]] = {}
    for _, type_name, f in fields_list:
        if type_name == "WheelsetSafety":
            for i, value in enumerate(f["yq"]):
                out.setdefault(f"/yq/car_{i // PER_CAR + 1:02d}/wheelset_{i % PER_CAR + 1}", []).append(value)
    return out


def read_rrd(path: Path) -> dict[str, list]:
    """entity path -> list of pyarrow record batches of its chunks."""
    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def scalar_values(chunks) -> list:
    values = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            rows = [row for row in batch.column("Scalars:scalars").to_pylist() if row is not None]
            values += [row[0] if len(row) == 1 else row for row in rows]
    return values


def log_run(path: Path, messages, **options) -> RerunViews:
    views = RerunViews.create(rrd_path=path, **options)
    for _, type_name, msg in messages:
        views.log_message(type_name, msg)
    views.close()
    return views


def expected_entities() -> set[str]:
    out = {"/bridge/deck", "/bridge/piers", "/bridge/track", "/run/info", "/run/status",
           "/yq/limits/possible_derailment", "/yq/limits/derailment", "/ground/acceleration",
           "/ground/velocity", "/ground/displacement", "/bridge/midspan/displacement",
           "/bridge/midspan/acceleration", "/bridge/midspan/torsion", "/bridge/ballast/relative_displacement",
           "/bridge/ballast/limit"}
    for car in range(1, CARS + 1):                    # numbers from 1: car_01 .. car_03, wheelset_1 .. 4
        out |= {f"/train/car_{car:02d}", f"/train/car_{car:02d}/wheelsets"}
        for ws in range(1, PER_CAR + 1):
            out |= {f"/yq/car_{car:02d}/wheelset_{ws}", f"/forces/vertical/car_{car:02d}/wheelset_{ws}",
                    f"/forces/lateral/car_{car:02d}/wheelset_{ws}"}
    return out


def test_synthetic_run_to_rrd(tmp_path):
    """Every entity of the views is in the .rrd; each wheelset has exactly STEPS YQ samples with the
    logged values; the YQ limit lines have STEPS samples of 1.5 and 2.0; a blueprint is stored;
    temporal data uses the one timeline sim_time."""
    path = tmp_path / "run.rrd"
    run = synthetic_run()
    views = log_run(path, run)
    assert views.counts["WheelsetSafety"] == STEPS and views.counts["RunInfo"] == 1
    chunks = read_rrd(path)
    missing = expected_entities() - set(chunks)
    assert not missing, f"entities missing from the .rrd: {sorted(missing)}"
    assert not [e for e in chunks if "car_00" in e or e.endswith("wheelset_0")]     # nothing numbered from 0
    for entity, values in yq_of(run).items():
        assert scalar_values(chunks[entity]) == pytest.approx(values, rel=1e-15), entity
    assert scalar_values(chunks["/yq/limits/possible_derailment"]) == [1.5] * STEPS
    assert scalar_values(chunks["/yq/limits/derailment"]) == [2.0] * STEPS
    forces = scalar_values(chunks["/forces/vertical/car_03/wheelset_4"])     # the last wheelset: wheels 22, 23
    assert len(forces) == STEPS and forces[0] == [70e3 + 10.0 * 22, 70e3 + 10.0 * 23]     # (left, right)
    timelines = {name for entity_chunks in chunks.values() for c in entity_chunks for name in c.timeline_names}
    assert timelines == {TIMELINE}
    reader = RrdReader(str(path))
    assert len(reader.blueprints()) == 1 and len(reader.recordings()) == 1
    status = chunks["/run/status"]
    texts = [t[0] for c in status for t in c.to_record_batch().column("TextLog:text").to_pylist()]
    assert len(texts) == 3                     # two statuses and the end of stream (chunks not in time order)
    assert sum(t.startswith("end of stream /vrbi/wheelset_safety: 60 samples") for t in texts) == 1
    assert sum(t.startswith("derailment: max YQ") for t in texts) == 2
    assert sum(", car 1 wheelset 2" in t for t in texts) == 2                   # the statuses' numbers as they are
    info = [t for c in chunks["/run/info"] for t in c.to_record_batch().column("TextDocument:text").to_pylist()]
    assert len(info) == 1 and "| excitation | fixed-approaches |" in info[0][0]   # the model of the run


def test_criteria_peaks_limits_and_tripped_first(tmp_path):
    """RunInfo's criteria limits and WheelsetSafety's running peaks -> ``criteria/<name>`` with
    (peak so far, limit) per step; the status text names the criterion that tripped first; the
    run document names the vehicle.  Without them (an old bag) no criteria entity is logged."""
    import json

    from vrbi_ros.engine.criteria import CRITERIA

    run = synthetic_run(10)
    limits = {"yq": 1.5, "wheel_yq": 0.8, "wheel_yq_window_m": 2.0, "yq_duration": 0.8, "yq_duration_time_s": 0.05,
              "unloading": 0.6, "lift_off": 0.0}
    run[0][2].update(vehicle="paper", criteria_json=json.dumps(limits))
    steps = [f for _, ty, f in run if ty == "WheelsetSafety"]
    for k, f in enumerate(steps):
        f.update(criteria_peak_so_far=[0.1 * k, 0.01 * k, 0.02 * k, 0.05 * k, 0.0],
                 criteria_exceeded_so_far=[False, False, False, k >= 8, False])
    for _, ty, f in run:
        if ty == "DerailmentStatus" and f["seq"] == 1:
            f.update(tripped_first="unloading", tripped_first_time_s=0.04)
    path = tmp_path / "criteria.rrd"
    log_run(path, run)
    chunks = read_rrd(path)
    for j, name in enumerate(CRITERIA):
        rows = scalar_values(chunks[f"/criteria/{name}"])
        np.testing.assert_allclose(np.array(rows), [[f["criteria_peak_so_far"][j], limits[name]] for f in steps],
                                   rtol=1e-15, err_msg=name)
    texts = [t[0] for c in chunks["/run/status"] for t in c.to_record_batch().column("TextLog:text").to_pylist()]
    assert sum("; unloading tripped first, at t = 0.040 s" in t for t in texts) == 1
    info = [t for c in chunks["/run/info"] for t in c.to_record_batch().column("TextDocument:text").to_pylist()]
    assert "| vehicle | paper |" in info[0][0] and "unloading 0.6" in info[0][0]
    plain = tmp_path / "plain.rrd"
    log_run(plain, synthetic_run(10))
    assert not any(e.startswith("/criteria") for e in read_rrd(plain))


def test_scene_colours_and_magnification(tmp_path):
    """3-D frames every scene_interval_s; car colour = worst level of its wheelsets at the frame; the
    deck segment centres are offset laterally by magnification * y_midspan * sin(pi x / L)."""
    path = tmp_path / "scene.rrd"
    run = synthetic_run()
    magnification, interval = 100.0, 0.05
    log_run(path, run, magnification=magnification, scene_interval_s=interval)
    chunks = read_rrd(path)
    colors, times = [], []
    for chunk in chunks["/train/car_02"]:                 # the second car: array positions PER_CAR .. 2 PER_CAR - 1
        batch = chunk.to_record_batch()
        colors += batch.column("Boxes3D:colors").to_pylist()
        times += [v.total_seconds() if hasattr(v, "total_seconds") else v * 1e-9
                  for v in batch.column(TIMELINE).to_pylist()]
    t_last = (STEPS - 1) * DT
    # frames at 0, interval, 2 interval, ... <= t_last, and one at t_last when the views are closed
    assert times == pytest.approx([k * interval for k in range(int(t_last / interval + 1e-9) + 1)] + [t_last])
    safety = {round(f["time_s"], 9): f for _, ty, f in run if ty == "WheelsetSafety"}
    for t, color in zip(times, colors):
        level = max(safety[round(t, 9)]["level"][PER_CAR:2 * PER_CAR])
        rgb = tuple((color[0] >> shift) & 0xFF for shift in (24, 16, 8))
        assert rgb == LEVEL_COLORS[level], f"t = {t}: colour {rgb} for level {level}"
    g = SceneGeometry()
    deck = [c for c in chunks["/bridge/deck"]]
    last = deck[-1].to_record_batch()
    centers = np.array(last.column("Boxes3D:centers").to_pylist()[-1])
    seg = g.span_m / g.deck_segments
    x = (np.arange(g.deck_segments) + 0.5) * seg
    np.testing.assert_allclose(centers[:, 0], x)
    np.testing.assert_allclose(centers[:, 1], magnification * 0.003 * np.sin(20 * t_last) * np.sin(np.pi * x / g.span_m),
                               rtol=1e-6, atol=1e-9)


@pytest.mark.ros
def test_inputs_rclpy_and_dicts_give_the_same_rrd_entities(tmp_path):
    """rclpy messages and plain dicts of the same run log the same entities and YQ values."""
    to_rclpy = _rclpy_builder()
    run = synthetic_run(20)
    log_run(tmp_path / "dicts.rrd", run)
    log_run(tmp_path / "rclpy.rrd", [(t, ty, to_rclpy(ty, f)) for t, ty, f in run])
    a, b = read_rrd(tmp_path / "dicts.rrd"), read_rrd(tmp_path / "rclpy.rrd")
    assert set(a) == set(b)
    assert scalar_values(a["/yq/car_02/wheelset_1"]) == pytest.approx(scalar_values(b["/yq/car_02/wheelset_1"]))


@pytest.mark.ros
def test_the_status_names_the_entity_that_holds_the_worst_wheelset(tmp_path):
    """Exact answer: 2 cars at V = 70 kN; only the right wheel of array position [1, 2] - car 2,
    wheelset 3 - takes lateral force, H = 7 kN * (k + 1) at step k (YQ 0.1 (k + 1), the worst at
    step 4: 0.5).  The messages as the monitor builds them: the status says car 2, wheelset 3;
    the .rrd's ``/yq/car_02/wheelset_3`` holds that wheelset's YQ, 0.1 .. 0.5 (every other
    wheelset 0), its maximum is the status's max_yq; the status log and the 3-D labels name car 2,
    wheelset 3 alike."""
    from vrbi_ros.engine import safety
    from vrbi_ros.io import messages as M

    cars, steps = 2, 5
    tracker = safety.SafetyTracker(cars)
    views = RerunViews.create(rrd_path=tmp_path / "worst.rrd", scene_interval_s=0.0)
    status = None
    for k in range(steps):
        t = k * DT
        V, H = np.full((cars, PER_CAR, 2), 7.0e4), np.zeros((cars, PER_CAR, 2))
        H[1, 2, 1] = 7.0e3 * (k + 1)
        x = 100.0 - 25.0 * np.arange(cars)[:, None] - np.array([2.5, 5.0, 20.0, 22.5])[None, :]
        res = safety.wheelset_yq(V, H)
        tracker.update(t, V, H)
        s = tracker.summary()
        views.log_message("ContactForces", M.contact_forces_to_msg(k, t, V, H, x, run_id="r"))
        views.log_message("WheelsetSafety", M.wheelset_safety_to_msg(k, t, res.yq, res.syq, res.level, s.max_yq,
                                                                     s.level, run_id="r"))
        status = M.derailment_status_to_msg(s, k, t, "r")
        views.log_message("DerailmentStatus", status)
    views.close()
    assert (tracker.summary().car, tracker.summary().wheelset) == (1, 2)           # the engine's indices
    worst = M.derailment_status_worst(status)
    assert worst == {"car": 2, "wheelset": 3, "time_s": 4 * DT}                     # the numbers a user sees
    chunks = read_rrd(tmp_path / "worst.rrd")
    entity = f"/yq/car_{worst['car']:02d}/wheelset_{worst['wheelset']}"
    assert entity == "/yq/car_02/wheelset_3"
    assert scalar_values(chunks[entity]) == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5], rel=1e-14)
    assert max(scalar_values(chunks[entity])) == pytest.approx(status.max_yq, rel=1e-15)
    others = [e for e in chunks if e.startswith("/yq/car_") and e != entity]
    assert len(others) == cars * PER_CAR - 1 and all(max(scalar_values(chunks[e])) == 0.0 for e in others)
    texts = [t[0] for c in chunks["/run/status"] for t in c.to_record_batch().column("TextLog:text").to_pylist()]
    assert len(texts) == steps and all(t.endswith(", car 2 wheelset 3") for t in texts)
    labels = [label for c in chunks["/train/car_02/wheelsets"]
              for row in c.to_record_batch().column("Points3D:labels").to_pylist() if row for label in row]
    assert "car 2 wheelset 3" in labels and "car 2 wheelset 0" not in labels


@pytest.mark.ros
def test_bag_to_rrd_rebuilds_the_same_views(tmp_path):
    """A synthetic bag (written with rclpy-serialized messages) -> bag_to_rrd, no ROS graph -> the same
    entity set and YQ samples as logging the messages directly; a topic of a type the views do not
    show is skipped; a truncated bag is refused unless allow_truncated."""
    to_rclpy = _rclpy_builder()
    from rclpy.serialization import serialize_message
    run = synthetic_run()
    bag = tmp_path / "run.mcap"
    with BagWriter(bag, chunk_size=8192) as writer:
        for topic, type_name, _ in run:
            writer.add_topic(topic, f"vrbi_msgs/msg/{type_name}")
        writer.add_topic("/other/ground_motion_copy", "geometry_msgs/msg/Vector3")
        for topic, type_name, fields in run:
            writer.write(topic, serialize_message(to_rclpy(type_name, fields)))
    counts = bag_to_rrd(bag, tmp_path / "from_bag.rrd")
    assert counts["WheelsetSafety"] == STEPS and counts["ContactForces"] == STEPS
    log_run(tmp_path / "direct.rrd", run)
    from_bag, direct = read_rrd(tmp_path / "from_bag.rrd"), read_rrd(tmp_path / "direct.rrd")
    assert set(from_bag) == set(direct) and expected_entities() <= set(from_bag)
    for entity, values in yq_of(run).items():
        assert scalar_values(from_bag[entity]) == pytest.approx(values, rel=1e-15)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:bag.stat().st_size // 2])
    with pytest.raises(TruncatedBagError):
        bag_to_rrd(cut, tmp_path / "never.rrd")
    assert not (tmp_path / "never.rrd").exists()
    partial = bag_to_rrd(cut, tmp_path / "partial.rrd", allow_truncated=True)
    assert 0 < partial.get("WheelsetSafety", 0) < STEPS


def test_create_needs_a_sink_and_checks_options(tmp_path):
    """Bad options fail before any sink exists (no file is created)."""
    with pytest.raises(ValueError, match="nothing to log to"):
        RerunViews.create()
    with pytest.raises(ValueError, match="web_port needs serve"):
        RerunViews.create(rrd_path=tmp_path / "a.rrd", web_port=9090)
    with pytest.raises(ValueError, match="magnification"):
        RerunViews.create(rrd_path=tmp_path / "b.rrd", magnification=0.0)
    assert list(tmp_path.iterdir()) == []


def test_servers_bind_to_loopback_by_default(tmp_path):
    """serve=True, web_port set: the gRPC server and the web viewer listen on 127.0.0.1 only."""
    grpc_port, web_port = _free_port(), _free_port()
    views = RerunViews.create(serve=True, grpc_port=grpc_port, web_port=web_port)
    try:
        assert views.server_uri == f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and web_port not in _listening():
            time.sleep(0.1)
        listening = _listening()
        assert listening.get(grpc_port) == {"127.0.0.1"}, listening.get(grpc_port)
        assert listening.get(web_port) == {"127.0.0.1"}, listening.get(web_port)
    finally:
        views.close()


# --- helpers ------------------------------------------------------------------------------------

def _rclpy_builder():
    pytest.importorskip("rclpy")
    pytest.importorskip("vrbi_msgs.msg")
    import vrbi_msgs.msg as vm
    from geometry_msgs.msg import Vector3

    import vrbi_msg_samples as S

    def build(type_name: str, fields: dict):
        kwargs = {}
        for key, value in fields.items():
            if isinstance(value, dict):
                value = Vector3(**value)
            elif key == "level" and isinstance(value, bytes):
                value = list(value)
            kwargs[key] = value
        if "time_s" in kwargs and type_name != "RunInfo":
            kwargs["stamp"] = S.stamp_of(kwargs["time_s"])
        return getattr(vm, type_name)(**kwargs)

    return build


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening() -> dict[int, set[str]]:
    """TCP port -> local addresses in LISTEN state (IPv4 and IPv6), from /proc/net/tcp*."""
    out: dict[int, set[str]] = {}
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] != "0A":
                continue
            addr, port = fields[1].split(":")
            if v6:
                host = "::" if set(addr) == {"0"} else ("::1" if addr.endswith("01000000") and set(addr[:-8]) == {"0"} else addr)
            else:
                host = ".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0))
            out.setdefault(int(port, 16), set()).add(host)
    return out
