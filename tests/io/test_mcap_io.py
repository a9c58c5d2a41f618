"""MCAP bags (vrbi_ros.io.mcap_io): round trip, field readers, QoS metadata, time order,
summary and loss, truncation, crash safety.

Messages are hand-built vrbi_msgs samples (tests/ros/vrbi_msg_samples.py) serialized with
rclpy; everything read back is compared byte for byte with the bytes that were written.
Each message is serialized exactly once: rclpy (Fast CDR) leaves the CDR alignment padding
uninitialised, so two serializations of one message may differ in their padding bytes.
"""

from __future__ import annotations

import io
import os
import select
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ros"))

from mcap.reader import make_reader  # noqa: E402
from mcap.records import Chunk  # noqa: E402
from mcap.stream_reader import breakup_chunk  # noqa: E402
from mcap.writer import Writer  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from vrbi_ros.io import mcap_io  # noqa: E402
from vrbi_ros.io.mcap_io import (BagReader, BagWriter, NotMcapError, RecordedQos,  # noqa: E402
                                 SchemaNotFoundError, TruncatedBagError, UnknownSchemaError, check_time_order,
                                 message_definition, offered_qos_profiles_yaml, parse_offered_qos_profiles,
                                 summarize)

ROOT = Path(__file__).resolve().parents[2]
MSG_DIR = ROOT / "msg_defs" / "msg"
VRBI_TYPES = sorted(p.stem for p in MSG_DIR.glob("*.msg"))


def rclpy_bits():
    """(serialize_message, deserialize_message, samples module), skipping without ROS."""
    pytest.importorskip("rclpy")
    pytest.importorskip("vrbi_msgs.msg")
    from rclpy.serialization import deserialize_message, serialize_message

    import vrbi_msg_samples
    return serialize_message, deserialize_message, vrbi_msg_samples


def sample_stream(samples_mod):
    """[(topic, message)]: every type once, interleaved with a GroundMotion stream seq 0..29."""
    out = []
    for seq in range(30):
        out.append(("/vrbi/ground_motion", samples_mod.ground_motion(seq)))
        if seq < len(VRBI_TYPES):
            name = VRBI_TYPES[seq]
            out.append((f"/vrbi/sample/{name}", samples_mod.samples()[name]))
    return out


def decoded_equal(rclpy_msg, decoded, where="msg"):
    """Field-by-field: an mcap_ros2 decoded message equals the rclpy message."""
    for name in type(rclpy_msg).get_fields_and_field_types():
        a, b = getattr(rclpy_msg, name), getattr(decoded, name)
        if hasattr(type(a), "get_fields_and_field_types"):
            decoded_equal(a, b, f"{where}.{name}")
        elif isinstance(a, (list, tuple)) and a and hasattr(type(a[0]), "get_fields_and_field_types"):
            assert len(a) == len(b), f"{where}.{name}: {len(a)} elements != {len(b)}"
            for i, (ea, eb) in enumerate(zip(a, b)):            # e.g. GroundMotion.zone_acceleration
                decoded_equal(ea, eb, f"{where}.{name}[{i}]")
        elif isinstance(a, (list, tuple)) or hasattr(a, "tolist"):
            assert list(a) == list(b), f"{where}.{name}: {list(a)[:4]} != {list(b)[:4]}"
        else:
            assert a == b, f"{where}.{name}: {a!r} != {b!r}"


# --- schema text --------------------------------------------------------------------------------

@pytest.mark.parametrize("name", VRBI_TYPES)
def test_definition_is_msg_file_plus_nested(name):
    """Schema text = the .msg file verbatim, then each nested type once after a MSG: line."""
    text = message_definition(f"vrbi_msgs/msg/{name}")
    own = (MSG_DIR / f"{name}.msg").read_text().rstrip("\n")
    assert text.startswith(own)
    nested = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(nested) == len(set(nested))
    if "stamp" in own:
        assert "builtin_interfaces/Time" in nested
    # directly or through a nested vrbi type (a batch's samples)
    vector3_inside = "geometry_msgs/Vector3" in own or any(
        "geometry_msgs/Vector3" in (MSG_DIR / f"{n.split('/')[-1]}.msg").read_text()
        for n in nested if n.startswith("vrbi_msgs/"))
    assert ("geometry_msgs/Vector3" in nested) == vector3_inside
    assert all(f"MSG: {n}\n" in text and ("=" * 80 + f"\nMSG: {n}") in text for n in nested)


def test_definition_not_found_names_type():
    with pytest.raises(SchemaNotFoundError, match="nope_msgs/Missing"):
        message_definition("nope_msgs/msg/Missing")


@pytest.mark.ros
@pytest.mark.parametrize("name", VRBI_TYPES)
def test_fixed_offset_readers_match_rclpy(name):
    """stamp (ns) and seq read straight from the CDR bytes equal the message's own fields."""
    serialize, _, S = rclpy_bits()
    msg = S.samples()[name]
    data = serialize(msg)
    text = message_definition(f"vrbi_msgs/msg/{name}")
    stamp = mcap_io.stamp_reader(text, f"vrbi_msgs/msg/{name}")
    if hasattr(msg, "stamp"):
        assert stamp(data) == msg.stamp.sec * 10**9 + msg.stamp.nanosec
    else:
        assert stamp is None
    seq = mcap_io.field_reader(text, f"vrbi_msgs/msg/{name}", "seq")
    assert (seq(data) if seq else None) == getattr(msg, "seq", None)
    time_s = mcap_io.field_reader(text, f"vrbi_msgs/msg/{name}", "time_s")
    if hasattr(msg, "time_s") and time_s is not None:
        assert time_s(data) == msg.time_s


_PRIMITIVES = {"boolean", "octet", "char", "float", "double", "int8", "uint8", "int16", "uint16", "int32",
               "uint32", "int64", "uint64"}


def _primitive_paths(msg, prefix=""):
    """(dotted path, value) of every primitive field, through nested messages (not arrays)."""
    for name, kind in type(msg).get_fields_and_field_types().items():
        value = getattr(msg, name)
        if kind in _PRIMITIVES:
            yield prefix + name, kind, value
        elif "/" in kind and "sequence" not in kind and "[" not in kind:
            yield from _primitive_paths(value, f"{prefix}{name}.")


def _with_odd_strings(msg, k=[0]):
    """Every string field (also inside sequences of messages) set to a different odd-length text,
    every empty sequence of messages given two elements: the CDR positions behind them shift."""
    for name, kind in type(msg).get_fields_and_field_types().items():
        value = getattr(msg, name)
        if kind == "string":
            k[0] += 1
            setattr(msg, name, "r" * (2 * k[0] + 1))
        elif kind.startswith("sequence<") and "/" in kind:
            items = list(value) or [_element_class(msg, name)() for _ in range(2)]
            setattr(msg, name, [_with_odd_strings(item) for item in items])
        elif "/" in kind and "sequence" not in kind and "[" not in kind:
            _with_odd_strings(value)
    return msg


def _element_class(msg, name):
    import importlib
    kind = type(msg).get_fields_and_field_types()[name][len("sequence<"):-1]
    package, cls = kind.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), cls)


@pytest.mark.ros
@pytest.mark.parametrize("name", VRBI_TYPES)
def test_field_readers_walk_strings_and_sequences(name):
    """Exact answer: every primitive field of every vrbi type (e.g. seq and stamp behind a
    run_id string, DerailmentStatus.tripped_first_time_s behind a sequence of CriterionStatus
    full of strings) read straight from the CDR bytes equals the message's own value, with every
    string of a different odd length so that the alignment behind it shifts."""
    import math
    import struct as st

    serialize, _, S = rclpy_bits()
    import vrbi_msgs.msg as vrbi_msgs
    cls = getattr(vrbi_msgs, name)
    msg = _with_odd_strings(S.samples().get(name) or cls())
    data = serialize(msg)
    text = message_definition(f"vrbi_msgs/msg/{name}")
    paths = list(_primitive_paths(msg))
    assert paths
    for path, kind, value in paths:
        reader = mcap_io.field_reader(text, f"vrbi_msgs/msg/{name}", path)
        assert reader is not None, path
        got = reader(data)
        if kind == "float":
            value = st.unpack("<f", st.pack("<f", value))[0]
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(got), path
        else:
            assert got == value, (path, got, value)
        assert reader(data[:4]) is None and reader(b"\x01\x00" + data[2:]) is None   # too short / not plain CDR
    stamp = mcap_io.stamp_reader(text, f"vrbi_msgs/msg/{name}")
    assert (stamp(data) if stamp else None) == (
        msg.stamp.sec * 10**9 + msg.stamp.nanosec if hasattr(msg, "stamp") else None)


# --- QoS metadata ---------------------------------------------------------------------------------

STREAM_QOS_YAML = """\
- history: keep_all
  depth: 1
  reliability: reliable
  durability: transient_local
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false
"""


@pytest.mark.ros
def test_qos_metadata_as_ros2_bag_writes_it(tmp_path):
    """Exact answer: each topic of the graph, registered with its QoS, records one offered
    profile in ros2 bag's form (the stream profile: exactly STREAM_QOS_YAML) that reads back
    as the graph's history, depth, reliability and durability; no two policies collide."""
    pytest.importorskip("rclpy")
    from vrbi_ros.nodes import qos
    path = tmp_path / "qos.mcap"
    with BagWriter(path) as bag:
        for topic, (type_name, profile) in qos.TOPICS.items():
            package, name = type_name.split("/")
            bag.add_topic(topic, f"{package}/msg/{name}", qos=profile)
        bag.add_topic("/two_publishers", "vrbi_msgs/msg/RunInfo", qos=[qos.LATCHED_QOS, {
            "history": "keep_last", "depth": 3, "reliability": "best_effort", "durability": "volatile"}])
    reader = BagReader(path)
    channel = next(c for c in reader.channels.values() if c.topic == qos.GROUND_MOTION)
    assert channel.metadata["offered_qos_profiles"] == STREAM_QOS_YAML
    for topic, (_, profile) in qos.TOPICS.items():
        (offer,) = reader.offered_qos(topic)
        assert (offer.history, offer.depth, offer.reliability, offer.durability) == (
            profile.history.name.lower(), profile.depth, profile.reliability.name.lower(),
            profile.durability.name.lower()), topic
    assert [(o.history, o.depth, o.reliability, o.durability) for o in reader.offered_qos("/two_publishers")] == [
        ("keep_last", 1, "reliable", "transient_local"), ("keep_last", 3, "best_effort", "volatile")]
    with pytest.raises(ValueError, match="not both"):
        with BagWriter(tmp_path / "both.mcap") as bag:
            bag.add_topic("/t", "vrbi_msgs/msg/RunInfo", qos=qos.LATCHED_QOS,
                          metadata={"offered_qos_profiles": STREAM_QOS_YAML})


def test_qos_metadata_parsing():
    """Exact answer: the text round-trips; the integer form of older rosbag2 bags (metadata
    version <= 8) reads as the same policies; a finite duration stays; the colliding form of
    bags written before (history: volatile) and malformed text are errors naming the field."""
    (offer,) = parse_offered_qos_profiles(STREAM_QOS_YAML)
    assert offer == RecordedQos(history="keep_all", depth=1, reliability="reliable", durability="transient_local")
    assert offered_qos_profiles_yaml(offer) == STREAM_QOS_YAML
    old = "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n  liveliness: 1\n" \
          "  deadline: {sec: 1, nsec: 500}\n"
    (offer,) = parse_offered_qos_profiles(old)
    assert (offer.history, offer.depth, offer.reliability, offer.durability, offer.deadline_ns) == (
        "keep_last", 5, "best_effort", "transient_local", 1_000_000_500)
    assert parse_offered_qos_profiles(offered_qos_profiles_yaml(offer)) == [offer]
    assert parse_offered_qos_profiles("") == []
    for text, problem in (("- history: volatile\n  reliability: transient_local\n", "history 'volatile'.*durability"),
                          ("- depth: -1\n", "depth"), ("history: keep_all\n", "sequence"),
                          ("- lifespan: 5\n", "lifespan"), ("- colour: red\n", "colour"), ("- [\n", "YAML")):
        with pytest.raises(ValueError, match=problem):
            parse_offered_qos_profiles(text)


# --- time order ------------------------------------------------------------------------------------

def _interleaved_diagnostics(path: Path, writer_cls=BagWriter) -> list[tuple[int, int]]:
    """/diagnostics as the solver and the monitor publish it: each stamps the simulation time it
    has reached, the monitor behind the solver (so stamps go back), plus one log time going back
    (a sample taken after a later one).  (log, stamp) [ns] of each message, in writing order."""
    from mcap.well_known import MessageEncoding, SchemaEncoding

    times = []
    for k in range(60):
        solver, monitor = 0.1 * k + 0.3, 0.1 * k          # [s] the monitor lags 0.3 s
        for sim in (solver, monitor):
            times.append((10**18 + len(times) * 10**7, round(sim * 1e9)))
    times[41] = (times[40][0] - 5, times[41][1])
    header = struct.Struct("<4sIIII")
    if writer_cls is BagWriter:
        with BagWriter(path, chunk_size=1024) as bag:
            bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
            for log, stamp in times:
                bag.write("/diagnostics", header.pack(b"\0\1\0\0", *divmod(stamp, 10**9), 0, 0), log_time_ns=log)
    else:                                             # the plain mcap Writer: times as given
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=1024)
            w.start(profile="ros2")
            sid = w.register_schema("diagnostic_msgs/msg/DiagnosticArray", SchemaEncoding.ROS2,
                                    message_definition("diagnostic_msgs/msg/DiagnosticArray").encode())
            cid = w.register_channel("/diagnostics", MessageEncoding.CDR, sid)
            for log, stamp in times:
                w.add_message(cid, log_time=log, publish_time=stamp, data=header.pack(
                    b"\0\1\0\0", *divmod(stamp, 10**9), 0, 0))
            w.finish()
    return times


def test_every_channel_is_written_in_time_order(tmp_path):
    """Exact answer: BagWriter keeps /diagnostics in time order -- publish time = the latest
    stamp so far (the message's own stamp stays in its payload), log time never back --
    so the check finds nothing (and rerun mcap check neither, when the rerun CLI is here);
    the same messages written as given have 60 publish times and 1 log time going back and
    unordered chunks, which the check names."""
    import shutil

    ours, plain = tmp_path / "ours.mcap", tmp_path / "plain.mcap"
    times = _interleaved_diagnostics(ours)
    _interleaved_diagnostics(plain, writer_cls=Writer)
    back = list(BagReader(ours).messages())
    running = [max(stamp for _, stamp in times[:k + 1]) for k in range(len(times))]
    assert [m.publish_time_ns for m in back] == running
    assert [m.log_time_ns for m in back] == [max(log for log, _ in times[:k + 1]) for k in range(len(times))]
    assert [struct.unpack_from("<II", m.data, 4) for m in back] == [divmod(stamp, 10**9) for _, stamp in times]
    assert BagReader(ours).chunk_count > 3
    assert check_time_order(ours) == []
    problems = check_time_order(plain)
    assert any("60 message(s) with a publish time earlier" in p for p in problems), problems
    assert any("1 message(s) with a log time earlier" in p for p in problems), problems
    assert any("unordered chunk(s) on the publish time" in p for p in problems), problems
    rerun = shutil.which("rerun") or (str(Path(sys.executable).with_name("rerun"))
                                      if Path(sys.executable).with_name("rerun").exists() else None)
    if rerun:
        out = subprocess.run([rerun, "mcap", "check", str(ours)], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and "PROBLEM" not in out.stdout, out.stdout + out.stderr
        out = subprocess.run([rerun, "mcap", "check", str(plain)], capture_output=True, text=True, timeout=120)
        assert "PROBLEM" in out.stdout, out.stdout          # positive control


# --- round trip ----------------------------------------------------------------------------------

@pytest.mark.ros
def test_round_trip_every_type(tmp_path):
    """Every vrbi type: same bytes in the same order; deserializes with rclpy and decodes with
    mcap_ros2 to the original; log time as given, publish time = the stamp."""
    serialize, deserialize, S = rclpy_bits()
    stream = sample_stream(S)
    written = [(topic, serialize(msg)) for topic, msg in stream]
    path = tmp_path / "round.mcap"
    with BagWriter(path, chunk_size=2048) as bag:
        for topic, msg in stream:
            bag.add_topic(topic, f"vrbi_msgs/msg/{type(msg).__name__}")
        for k, (topic, data) in enumerate(written):
            bag.write(topic, data, log_time_ns=1_000_000_000 + k)
    reader = BagReader(path)
    assert reader.complete and reader.chunk_count > 3
    back = list(reader.messages())
    assert [(m.topic, m.data) for m in back] == written
    assert [m.log_time_ns for m in back] == [1_000_000_000 + k for k in range(len(stream))]
    for (topic, msg), m in zip(stream, back):
        S.assert_msg_equal(msg, deserialize(m.data, type(msg)))
        decoded_equal(msg, reader.decode(m))
        assert m.type_name == f"vrbi_msgs/msg/{type(msg).__name__}"
        expected_publish = (msg.stamp.sec * 10**9 + msg.stamp.nanosec) if hasattr(msg, "stamp") else m.log_time_ns
        assert m.publish_time_ns == expected_publish
    # the plain mcap library (with mcap_ros2) reads the same file, in the same order
    with open(path, "rb") as f:
        plain = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=False))
    assert [(c.topic, m.data) for _, c, m, _ in plain] == written
    assert {s.encoding for s, _, _, _ in plain} == {"ros2msg"} and {c.message_encoding for _, c, _, _ in plain} == {"cdr"}


@pytest.mark.ros
def test_diagnostics_round_trip(tmp_path):
    """diagnostic_msgs/DiagnosticArray (nested Header, DiagnosticStatus, KeyValue) round-trips;
    publish time = header.stamp."""
    serialize, _, _ = rclpy_bits()
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    msg = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.WARN, name="vrbi", message="m",
                                                   hardware_id="h", values=[KeyValue(key="k", value="v")])])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 250
    path = tmp_path / "diag.mcap"
    data = serialize(msg)
    with BagWriter(path) as bag:
        bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
        bag.write("/diagnostics", data)
    reader = BagReader(path)
    (m,) = reader.messages()
    assert m.data == data and m.publish_time_ns == 3 * 10**9 + 250
    decoded = reader.decode(m)
    assert decoded.status[0].values[0].value == "v" and decoded.status[0].level == 1


# --- summary ---------------------------------------------------------------------------------------

@pytest.mark.ros
def test_summarize_counts_duration_and_loss(tmp_path):
    """GroundMotion seq 0..99 without 40..44 -> lost 5, gap (40, 44); ContactForces seq 0..89 with an
    EndOfStream saying 100 were sent -> lost 10; RunInfo has no seq -> lost None.  Log times
    1 ms apart -> duration = (messages - 1) ms."""
    serialize, _, S = rclpy_bits()
    from vrbi_msgs.msg import EndOfStream
    path = tmp_path / "loss.mcap"
    k = 0
    with BagWriter(path) as bag:
        for topic, type_name in (("/vrbi/ground_motion", "GroundMotion"), ("/vrbi/contact_forces", "ContactForces"),
                                 ("/vrbi/run_info", "RunInfo"), ("/vrbi/end_of_stream", "EndOfStream")):
            bag.add_topic(topic, f"vrbi_msgs/msg/{type_name}")

        def put(topic, msg):
            nonlocal k
            bag.write(topic, serialize(msg), log_time_ns=5 * 10**9 + k * 1_000_000)
            k += 1

        put("/vrbi/run_info", S.run_info())
        for seq in range(100):
            if not 40 <= seq <= 44:
                put("/vrbi/ground_motion", S.ground_motion(seq))
            if seq < 90:
                cf = S.contact_forces()
                cf.seq = seq
                put("/vrbi/contact_forces", cf)
        put("/vrbi/end_of_stream", EndOfStream(stamp=S.stamp_of(2.0), time_s=2.0, last_seq=99, total_count=100,
                                               topic="/vrbi/contact_forces", reason="completed"))
    s = summarize(path)
    assert s.complete and s.messages == k == 1 + 95 + 90 + 1
    gm, cf, ri = (s.topics[t] for t in ("/vrbi/ground_motion", "/vrbi/contact_forces", "/vrbi/run_info"))
    assert (gm.count, gm.first_seq, gm.last_seq, gm.expected, gm.lost, gm.gaps) == (95, 0, 99, 100, 5, [(40, 44)])
    assert (cf.count, cf.last_seq, cf.expected, cf.lost, cf.gaps) == (90, 89, 100, 10, [(90, 99)])
    assert ri.count == 1 and ri.lost is None and ri.type == "vrbi_msgs/msg/RunInfo"
    assert s.messages_lost == 15
    assert s.duration_s == pytest.approx((k - 1) * 1e-3, abs=1e-12)
    assert s.sim_time_start_s == pytest.approx(S.ground_motion(0).time_s)
    assert s.to_dict()["topics"]["/vrbi/ground_motion"]["lost"] == 5


@pytest.mark.ros
def test_summarize_duplicates_and_reordering(tmp_path):
    """seq 0,1,2,2,4,3 -> 1 duplicate, 1 step backwards, nothing lost (0..4 all present)."""
    serialize, _, S = rclpy_bits()
    path = tmp_path / "dup.mcap"
    with BagWriter(path) as bag:
        bag.add_topic("/vrbi/ground_motion", "vrbi_msgs/msg/GroundMotion")
        for seq in (0, 1, 2, 2, 4, 3):
            bag.write("/vrbi/ground_motion", serialize(S.ground_motion(seq)))
    t = summarize(path).topics["/vrbi/ground_motion"]
    assert (t.count, t.duplicates, t.out_of_order, t.lost) == (6, 1, 1, 0)


# --- truncation, wrong files, unknown schemas --------------------------------------------------------

def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset, messages inside) of every chunk record, read independently of mcap_io."""
    data = path.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if opcode == 0x06:
            from mcap.data_stream import ReadDataStream
            chunk = Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9:end])))
            out.append((end, sum(type(r).__name__ == "Message" for r in breakup_chunk(chunk))))
        if opcode == 0x02:
            break
        pos = end
    return out


@pytest.mark.ros
def test_truncated_bag_at_many_offsets(tmp_path):
    """A bag cut at byte c: strict open -> TruncatedBagError naming the file; allow_truncated -> exactly
    the messages of the chunks that end at or before c, in order, byte for byte."""
    serialize, _, S = rclpy_bits()
    full = tmp_path / "full.mcap"
    payloads = [serialize(S.ground_motion(seq)) for seq in range(300)]
    with BagWriter(full, chunk_size=1500) as bag:
        bag.add_topic("/vrbi/ground_motion", "vrbi_msgs/msg/GroundMotion")
        for data in payloads:
            bag.write("/vrbi/ground_motion", data)
    ends = _chunk_ends(full)
    assert len(ends) > 10 and sum(n for _, n in ends) == 300
    size = full.stat().st_size
    data_end = ends[-1][0]
    cuts = [0, 3, 8, 20, ends[0][0] - 1, ends[0][0], ends[3][0], ends[3][0] + 1, (ends[5][0] + ends[6][0]) // 2,
            data_end, data_end + 5, size - 40, size - 1]
    for cut in cuts:
        part = tmp_path / f"cut_{cut}.mcap"
        part.write_bytes(full.read_bytes()[:cut])
        with pytest.raises(TruncatedBagError, match=str(part)) as excinfo:
            BagReader(part)
        assert "allow_truncated" in str(excinfo.value)
        expected = sum(n for end, n in ends if end <= cut)
        assert excinfo.value.complete_chunks == sum(1 for end, _ in ends if end <= cut), cut
        reader = BagReader(part, allow_truncated=True)
        got = [m.data for m in reader.messages()]
        assert got == payloads[:expected], f"cut at {cut}: {len(got)} messages, expected {expected}"
        assert not reader.complete
        assert summarize(part).topics.get("/vrbi/ground_motion", None) is None or \
            summarize(part).topics["/vrbi/ground_motion"].count == expected
    assert BagReader(full).complete


def test_not_mcap_file_is_named(tmp_path):
    """A text file and a PNG -> NotMcapError naming the file (strict or not)."""
    for name, content in (("notes.mcap", b"hello, this is text\n"), ("image.mcap", b"\x89PNG\r\n\x1a\n" + b"\0" * 64)):
        path = tmp_path / name
        path.write_bytes(content)
        for allow in (False, True):
            with pytest.raises(NotMcapError, match=name):
                BagReader(path, allow_truncated=allow)


def _bag_with_raw_schema(path: Path, encoding: str, name: str, text: str) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema(name, encoding, text.encode())
        cid = w.register_channel("/odd", "cdr", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00")
        nid = w.register_channel("/no_schema", "cdr", 0)
        w.add_message(nid, log_time=2, publish_time=2, data=b"\x00\x01\x00\x00")
        w.finish()


@pytest.mark.parametrize("encoding,text,problem", [
    ("jsonschema", "{}", "encoding 'jsonschema'"),
    ("ros2msg", "foo_msgs/Missing inner\nint32 x\n", "foo_msgs/Missing"),
    ("ros2msg", "int32 x y z !!\n", "cannot be parsed"),
])
def test_unknown_schema_is_a_clear_error(tmp_path, encoding, text, problem):
    """A schema that cannot be decoded -> UnknownSchemaError naming the topic and the problem, before
    any message is decoded; raw reading still works."""
    path = tmp_path / "odd.mcap"
    _bag_with_raw_schema(path, encoding, "foo_msgs/msg/Odd", text)
    reader = BagReader(path)
    assert [m.topic for m in reader.messages()] == ["/odd", "/no_schema"]
    with pytest.raises(UnknownSchemaError, match=f"'/odd'.*{problem}"):
        next(reader.decoded_messages(["/odd"]))
    with pytest.raises(UnknownSchemaError, match="'/no_schema': no schema"):
        reader.check_decodable(["/no_schema"])


def test_writer_refuses_unregistered_topic_and_bad_options(tmp_path):
    with BagWriter(tmp_path / "w.mcap") as bag:
        with pytest.raises(KeyError, match="/nowhere"):
            bag.write("/nowhere", b"\x00\x01\x00\x00")
        bag.add_topic("/t", "vrbi_msgs/GroundMotion")
        with pytest.raises(ValueError, match="already recorded"):
            bag.add_topic("/t", "vrbi_msgs/msg/RunInfo")
    with pytest.raises(ValueError, match="chunk_size"):
        BagWriter(tmp_path / "x.mcap", chunk_size=0)
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "w.mcap", overwrite=False)


def test_chunk_age_flush_reaches_disk(tmp_path):
    """One small message with max_chunk_age_s = 0.05: not on disk at once, on disk after 0.05 s
    (flush_if_due), readable with allow_truncated while the writer is still open."""
    path = tmp_path / "age.mcap"
    bag = BagWriter(path, max_chunk_age_s=0.05)
    bag.add_topic("/vrbi/end_of_stream", "vrbi_msgs/msg/EndOfStream")
    bag.write("/vrbi/end_of_stream", b"\x00\x01\x00\x00" + b"\x00" * 40)
    assert bag.durable_count == 0
    time.sleep(0.06)
    assert bag.flush_if_due() and bag.durable_count == 1
    assert [m.topic for m in BagReader(path, allow_truncated=True).messages()] == ["/vrbi/end_of_stream"]
    bag.close()
    assert BagReader(path).complete


# --- kill -9 -----------------------------------------------------------------------------------------

CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {samples_dir!r})
    from rclpy.serialization import serialize_message
    import vrbi_msg_samples as S
    from vrbi_ros.io.mcap_io import BagWriter
    bag = BagWriter({path!r}, chunk_size=4096)
    bag.add_topic("/vrbi/ground_motion", "vrbi_msgs/msg/GroundMotion")
    durable = 0
    seq = 0
    while True:
        bag.write("/vrbi/ground_motion", serialize_message(S.ground_motion(seq)))
        seq += 1
        if bag.durable_count != durable:
            durable = bag.durable_count
            print("DURABLE", durable, flush=True)
        if seq % 20 == 0:
            time.sleep(0.002)
""")


@pytest.mark.ros
def test_kill_9_mid_stream_leaves_a_readable_bag(tmp_path):
    """SIGKILL a process writing with BagWriter: every message it reported durable (its chunk handed
    to the kernel) is in the file, as the consecutive prefix seq 0..n-1, byte for byte; the
    strict reader says it is truncated; the plain mcap StreamReader also reads the prefix."""
    serialize, _, S = rclpy_bits()
    path = tmp_path / "killed.mcap"
    code = CHILD.format(samples_dir=str(ROOT / "tests" / "ros"), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    durable = 0
    deadline = time.monotonic() + 30
    try:
        while durable < 200 and time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                if not line:
                    break
                durable = int(line.split()[1])
        assert durable >= 200, f"child reported only {durable} durable messages: {proc.stderr.read()[-2000:]}"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(TruncatedBagError):
        BagReader(path)
    reader = BagReader(path, allow_truncated=True)
    back = list(reader.messages())
    got = [m.data for m in back]
    assert len(got) >= durable
    _, deserialize, _ = rclpy_bits()
    from vrbi_msgs.msg import GroundMotion
    for seq, data in enumerate(got):          # bytes differ only in padding: compare the fields
        S.assert_msg_equal(S.ground_motion(seq), deserialize(data, GroundMotion), f"seq {seq}")
    summary = summarize(path)
    assert not summary.complete and summary.topics["/vrbi/ground_motion"].lost == 0
    # the mcap library's own sequential reader gets the same prefix before it hits the cut
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    plain = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    plain.append(record.data)
        except EndOfFile:
            pass
    assert plain == got
