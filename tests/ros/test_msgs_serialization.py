"""vrbi_msgs: every message type is built, documented, and survives a CDR round trip intact."""

from __future__ import annotations

import re

import pytest
from rclpy.serialization import deserialize_message, serialize_message

import vrbi_msg_samples as samples_mod
from vrbi_msg_samples import (MESSAGE_TYPES, MSG_DIR, assert_msg_equal, fields_equal_to_default,
                              samples, wheel_index, wheelset_index)

pytestmark = pytest.mark.ros

MSG_FILES = sorted(p.stem for p in MSG_DIR.glob("*.msg"))
TYPE_NAMES = sorted(MESSAGE_TYPES)
FIELD_LINE = re.compile(r"^\s*(?P<type>[A-Za-z_][\w/]*(\[\d*\])?)\s+(?P<name>[A-Za-z_]\w*)\s*(?P<const>=)?")


def test_every_msg_file_is_built_and_sampled():
    assert MSG_FILES, f"no .msg files in {MSG_DIR}"
    assert MSG_FILES == TYPE_NAMES, "msg_defs/msg/*.msg and the tested message types differ"
    cmake = (MSG_DIR.parent / "CMakeLists.txt").read_text()
    listed = sorted(re.findall(r'"msg/(\w+)\.msg"', cmake))
    assert listed == MSG_FILES, "msg_defs/CMakeLists.txt msg_files and msg_defs/msg/*.msg differ"
    import vrbi_msgs.msg as built
    for name in MSG_FILES:
        assert hasattr(built, name), f"vrbi_msgs.msg.{name} was not generated (rebuild: make venv)"
    assert sorted(samples()) == TYPE_NAMES


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_sample_sets_every_field(name):
    msg = samples()[name]
    assert fields_equal_to_default(msg) == [], f"{name} sample leaves fields at their default"


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_serialize_roundtrip_field_by_field(name):
    msg = samples()[name]
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 4
    back = deserialize_message(data, type(msg))
    assert_msg_equal(msg, back)
    # the same bytes but for CDR alignment padding, which serialize_message leaves uninitialised
    # (vrbi_ros.io.mcap_io): a batch's second sample starts at such padding after the first
    again = serialize_message(back)
    assert len(again) == len(data), "re-serialization changed the length"
    assert_msg_equal(msg, deserialize_message(again, type(msg)))


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_default_message_roundtrip(name):
    msg = MESSAGE_TYPES[name]()
    assert_msg_equal(msg, deserialize_message(serialize_message(msg), type(msg)))


def test_level_constants():
    from vrbi_msgs.msg import DerailmentStatus, WheelsetSafety
    for cls in (WheelsetSafety, DerailmentStatus):
        assert (cls.LEVEL_SAFE, cls.LEVEL_POSSIBLE_DERAILMENT, cls.LEVEL_DERAILMENT) == (0, 1, 2)
    back = deserialize_message(serialize_message(samples_mod.wheelset_safety()), WheelsetSafety)
    assert back.LEVEL_DERAILMENT == 2 and back.worst_level_so_far == back.LEVEL_DERAILMENT
    assert list(back.level) == [i % 3 for i in range(samples_mod.CARS * samples_mod.WHEELSETS)]
    status = deserialize_message(serialize_message(samples_mod.derailment_status()), DerailmentStatus)
    assert status.level == DerailmentStatus.LEVEL_POSSIBLE_DERAILMENT and status.jump_detected is True


def test_arrays_keep_documented_index_order():
    from vrbi_msgs.msg import ContactForces
    msg = samples_mod.contact_forces()
    back = deserialize_message(serialize_message(msg), ContactForces)
    n_ws = back.cars * back.wheelsets_per_car
    assert back.wheelsets_per_car == 4
    assert len(back.vertical_force_n) == len(back.lateral_force_n) == 2 * n_ws
    assert len(back.wheelset_position_m) == n_ws
    # index = ((car*4 + wheelset)*2 + side), side 0 = left, 1 = right
    assert back.vertical_force_n[wheel_index(1, 2, 0)] == 70e3 + 1000.0 + 200.0 + 0.5
    assert back.vertical_force_n[wheel_index(2, 3, 1)] == -12.5
    assert back.lateral_force_n[wheel_index(0, 1, 1)] == -(5e3 + 100.0) + 0.25
    assert back.wheelset_position_m[wheelset_index(1, 0)] == 100.0 - 25.0 - 2.5


@pytest.mark.parametrize("name", MSG_FILES)
def test_msg_file_conventions(name):
    """Every field has a unit comment; streams carry seq, stamp and time_s (not RunInfo, nor
    CriterionStatus, an element of DerailmentStatus)."""
    fields = {}
    for number, line in enumerate((MSG_DIR / f"{name}.msg").read_text().splitlines(), 1):
        code, _, comment = line.partition("#")
        match = FIELD_LINE.match(code)
        if not code.strip():
            continue
        assert match, f"{name}.msg:{number}: cannot parse {line!r}"
        if match["const"]:
            continue
        fields[match["name"]] = match["type"]
        assert re.search(r"\[[^\]]+\]", comment), f"{name}.msg:{number}: field without a [unit] comment"
    if "stamp" in fields:
        assert fields["stamp"] == "builtin_interfaces/Time" and fields.get("time_s") == "float64"
    if name not in ("RunInfo", "CriterionStatus"):
        assert fields.get("seq") == "uint64" or fields.get("last_seq") == "uint64", f"{name}: no uint64 seq"
        assert "stamp" in fields
