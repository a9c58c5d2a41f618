"""Session-wide test setup.

ROS 2 isolation: every test session picks its own ROS_DOMAIN_ID (at random in the test domain
range, skipping domains whose Fast DDS ports are bound on this machine or that another test
session holds a lock on) and exports it, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, into
os.environ, so the test process and every subprocess it starts talk only to each other.  Two
test runs in parallel (or a running node graph) therefore cannot cross-talk.  Tests that need a
second domain (fixture ``other_ros_domain_id``) claim it from the same range.

The range: every domain the tests use lies in VRBI_TEST_DOMAIN_BASE ..
VRBI_TEST_DOMAIN_BASE + VRBI_TEST_DOMAIN_COUNT - 1 (default 1..101; base >= 1, the last domain
<= 232, at least 2 domains).  On a machine whose domains are assigned (a shared CI host, a
colleague's runs), set it to your block, e.g. ``VRBI_TEST_DOMAIN_BASE=60 VRBI_TEST_DOMAIN_COUNT=10
make test``.  Fast DDS' ports of domains 102..214 fall into Linux' ephemeral port range
(32768..60999), where another program may hold one; 1..101 and 215..232 are clear of it.
VRBI_TEST_ROS_DOMAIN_ID forces the session's domain (it must lie in the range).

Set-up cache: the session exports VRBI_CACHE_DIR, a temporary directory of its own (removed at
the end), so that no test reads or writes the user's ~/.cache/vrbi_ros.

Compiled kernels: the session exports VRBI_KERNEL_CHECK=1 (the default, made explicit against a
user's 0), so that every call of a kernel built ahead of time (vrbi_ros.engine.integration.aot)
is checked against the argument types it was compiled for (a mismatch raises TypeError instead
of reading garbage), in this process and in every command the tests start.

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

os.environ["VRBI_KERNEL_CHECK"] = "1"     # before any vrbi_ros import (module docstring)

DEFAULT_DOMAIN_BASE, DEFAULT_DOMAIN_COUNT = 1, 101   # 1..101: clear of Linux' ephemeral ports
MAX_DOMAIN_ID = 232                   # Fast DDS' default port mapping ends there (ports < 65536)
_FASTDDS_PORT_BASE = 7400             # Fast DDS: ports of domain d are 7400 + 250 d + [0, 250)
_FASTDDS_DOMAIN_GAIN = 250

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

_lock_file = None                     # held open for the whole session: our claim on the domain
_log_dir: str | None = None
_cache_dir: str | None = None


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


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name, "").strip()
    if not value:
        return default
    try:
        return int(value)
    except ValueError:
        raise pytest.UsageError(f"{name}={value!r} is not an integer") from None


def domain_range() -> range:
    """The ROS domains the tests may use: VRBI_TEST_DOMAIN_BASE / VRBI_TEST_DOMAIN_COUNT (module doc)."""
    base = _env_int("VRBI_TEST_DOMAIN_BASE", DEFAULT_DOMAIN_BASE)
    count = _env_int("VRBI_TEST_DOMAIN_COUNT",
                     DEFAULT_DOMAIN_COUNT if base == DEFAULT_DOMAIN_BASE else min(DEFAULT_DOMAIN_COUNT, MAX_DOMAIN_ID + 1 - base))
    if base < 1 or count < 2 or base + count - 1 > MAX_DOMAIN_ID:
        raise pytest.UsageError(
            f"test domain range VRBI_TEST_DOMAIN_BASE={base} VRBI_TEST_DOMAIN_COUNT={count} "
            f"(domains {base}..{base + count - 1}) must lie in 1..{MAX_DOMAIN_ID} and hold at least 2 domains")
    return range(base, base + count)


def _describe(domains: range) -> str:
    return f"{domains.start}..{domains.stop - 1} (VRBI_TEST_DOMAIN_BASE / VRBI_TEST_DOMAIN_COUNT)"


def claim_free_domain(exclude=()):
    """(domain, lock handle) of a random domain of :func:`domain_range` that nobody uses or holds."""
    bound = _bound_udp_ports()
    domains = domain_range()
    candidates = [d for d in domains if d not in exclude]
    random.SystemRandom().shuffle(candidates)
    for domain in candidates:
        if _domain_in_use(domain, bound):
            continue
        handle = _claim(domain)
        if handle is not None:
            return domain, handle
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {_describe(domains)} for the tests "
                       f"(all bound, locked or excluded: {sorted(exclude)})")


def pick_ros_domain_id() -> int:
    global _lock_file
    domains = domain_range()
    if os.environ.get("VRBI_TEST_ROS_DOMAIN_ID", "").strip():
        forced = _env_int("VRBI_TEST_ROS_DOMAIN_ID", 0)
        if forced not in domains:
            raise pytest.UsageError(f"VRBI_TEST_ROS_DOMAIN_ID={forced} is outside the test domain range "
                                    f"{_describe(domains)}")
        _lock_file = _claim(forced)          # held if free: other sessions then pick another one
        return forced
    domain, _lock_file = claim_free_domain()
    return domain


@pytest.fixture
def other_ros_domain_id():
    """A second free domain of the test range (not the session's), claimed for one test."""
    domain, handle = claim_free_domain(exclude={int(os.environ["ROS_DOMAIN_ID"])})
    try:
        yield domain
    finally:
        handle.close()


def pytest_configure(config):
    global _log_dir, _cache_dir
    # the set-up disk cache (vrbi_ros.engine.studies.setup_cache): this session's own directory,
    # never the user's, shared by the session's tests and the commands and nodes they start
    _cache_dir = tempfile.mkdtemp(prefix="vrbi_ros_test_cache_")
    os.environ["VRBI_CACHE_DIR"] = _cache_dir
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
    if _cache_dir is not None:
        shutil.rmtree(_cache_dir, ignore_errors=True)


def pytest_report_header(config):
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} (test domains {_describe(domain_range())}) "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")
