"""Session-wide test setup.

ROS 2 isolation: every test session picks its own ROS_DOMAIN_ID (random in 1..101, skipping
domains whose Fast DDS ports are bound on this machine or that another test session holds a lock
on) and exports it, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, into os.environ, so the test
process and every subprocess it starts talk only to each other.  Two test runs in parallel (or
a running node graph) therefore cannot cross-talk.  Set VRBI_TEST_ROS_DOMAIN_ID to force a domain.

Ctrl-C: tests stop commands with SIGINT and expect status 130.  A shell that starts pytest in
the background (``nohup``, ``&`` without job control) leaves SIGINT ignored, and an ignored
signal stays ignored in every child; the default handler is put back here so that the
commands the tests start see SIGINT as a user would send it.
"""

from __future__ import annotations

import fcntl
import os
import random
import shutil
import signal
import tempfile
from pathlib import Path

import pytest

DOMAIN_RANGE = range(1, 102)          # 1..101: all valid for Fast DDS' default port mapping
_FASTDDS_PORT_BASE = 7400             # Fast DDS: ports of domain d are 7400 + 250 d + [0, 250)
_FASTDDS_DOMAIN_GAIN = 250

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

_lock_file = None                     # held open for the whole session: our claim on the domain
_log_dir: str | None = None


def _bound_udp_ports() -> set[int]:
    ports: set[int] = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and ":" in fields[1]:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def _domain_in_use(domain: int, bound: set[int]) -> bool:
    first = _FASTDDS_PORT_BASE + _FASTDDS_DOMAIN_GAIN * domain
    return any(first <= port < first + _FASTDDS_DOMAIN_GAIN for port in bound)


def _claim(domain: int):
    """Lock file for ``domain`` held by this process, or None if another session holds it."""
    path = Path(tempfile.gettempdir()) / f"vrbi_ros_test_domain_{domain}.lock"
    handle = open(path, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def claim_free_domain(exclude=()):
    """(domain, lock handle) of a random domain in 1..101 that nobody uses or holds."""
    bound = _bound_udp_ports()
    candidates = [d for d in DOMAIN_RANGE if d not in exclude]
    random.SystemRandom().shuffle(candidates)
    for domain in candidates:
        if _domain_in_use(domain, bound):
            continue
        handle = _claim(domain)
        if handle is not None:
            return domain, handle
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..101 for the tests (all bound or locked)")


def pick_ros_domain_id() -> int:
    global _lock_file
    forced = os.environ.get("VRBI_TEST_ROS_DOMAIN_ID")
    if forced:
        return int(forced)
    domain, _lock_file = claim_free_domain()
    return domain


@pytest.fixture
def other_ros_domain_id():
    """A second free domain (not the session's), claimed for the duration of one test."""
    domain, handle = claim_free_domain(exclude={int(os.environ["ROS_DOMAIN_ID"])})
    try:
        yield domain
    finally:
        handle.close()


def pytest_configure(config):
    global _log_dir
    domain = pick_ros_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ.pop("ROS_LOCALHOST_ONLY", None)       # deprecated in Jazzy; conflicts with the range
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if "ROS_LOG_DIR" not in os.environ:
        _log_dir = tempfile.mkdtemp(prefix="vrbi_ros_test_roslog_")
        os.environ["ROS_LOG_DIR"] = _log_dir


def pytest_unconfigure(config):
    global _lock_file
    if _lock_file is not None:
        _lock_file.close()
        _lock_file = None
    if _log_dir is not None:
        shutil.rmtree(_log_dir, ignore_errors=True)


def pytest_report_header(config):
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")
