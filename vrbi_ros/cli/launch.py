"""``vrbi launch``: the live node graph of one run, started, watched and shut down.

    vrbi launch [SCENARIO] [--rate R | --max-speed] [--single-process] [--bag PATH] [--rrd PATH]
                [--overwrite] [--serve-rerun] [--json] [--record ...] [--pga ...] [--vertical]
                [--speed ...] [--cars ...] [--duration ...] [--approach MODEL] [--apparent-velocity M_S]
                [--approach-factor F] [--approach-delay S] [--approach-record R]
                [--corners F1,F2,F3,F4] [--baseline-order N] [--vehicle PRESET|YAML] [--limit NAME=VALUE ...]
                [--cpu-affinity auto|off] [--param NODE:NAME=VALUE ...]

The ground motion by zone (``--approach`` ...) and the record processing options are those of
``vrbi simulate`` and give the same physics: the nodes get the resolved excitation as the
``excitation`` parameter (JSON), the processing as ``ormsby_corners_hz`` / ``baseline_order``
/ ``fade_in_s`` when the scenario sets them, and the ground-motion publisher sends every
zone's motion (non-uniform excitations) for the solver to step with.  ``--vehicle`` and
``--limit`` (the car and the limits of the running-safety criteria, as for ``vrbi simulate``)
reach the publisher and the solver as the ``vehicle`` and ``criteria`` (JSON) parameters; the
publisher's RunInfo carries the vehicle name and the limits to the derailment monitor, whose
final DerailmentStatus gives the summary's ``criteria`` (every criterion with its limit, peak,
where and when, first exceedance) and ``tripped_first`` - those of ``vrbi simulate --json``.

Before any node starts (each an error naming the option, exit status 2):

* the scenario and its overrides are checked (an error names the field);
* the outputs: an existing ``--bag`` / ``--rrd`` needs ``--overwrite``; when the default name
  ``bags/<run name>.mcap`` / ``.rrd`` exists, the run takes a fresh one (``-2``, ``-3``, ...)
  and says so; a destination that cannot be written (its folder cannot be made, or written in)
  is an error naming the option and the path;
* the ROS domain: one run per domain and machine - a second ``vrbi launch`` on a domain whose
  run is live (the domain's lock file in /tmp, held by the launcher) refuses to start, naming
  the domain and the run.  A run that is live elsewhere on the domain (another host, a
  ``vrbi replay``) and is discovered before the ground-motion publisher starts (publishers of
  RunInfo or a stream) stops the launch the same way.  Should another run appear all the same,
  the run identity keeps them apart: every run has a ``run_id`` (a UUID, in RunInfo and in
  every message), every node ignores (and counts) other runs' messages, and the summary
  reports them (``foreign_runs``).

Then, by default, every node runs as its own process (``python -m vrbi_ros.nodes.<node>``, one
parameters file for all, same ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set);
``--single-process`` runs them all in this process, in one executor.  Consumers start first, the
ground-motion publisher last, once the solver has subscribed to the ground motion (after
building its model; at most 120 s), so that the stream starts with the solver ready.  The
launcher's own node subscribes to every topic (:data:`vrbi_ros.nodes.qos.TOPICS`), counts this
run's messages and checks their ``seq`` (messages lost = samples of a stream's EndOfStream
``total_count`` that never arrived).

Every sample reaches every sink: the recorder and the Rerun logger take part in the flow
control (the publisher's parameter ``sinks``: it waits for their progress as for the solver's),
and each reports at the end how many samples of each stream it received and wrote against the
publisher's count (SinkReport).  The summary's ``sinks`` gives their accounts; a sink that did
not write every sample fails the run, naming the sink and the count.

The run is over when every stream's EndOfStream, all its samples and the monitor's final
DerailmentStatus have arrived at the launcher and the sinks (which finish by themselves once
they hold the whole run) have sent their final reports and the launcher has them; the launcher
then stops every node.  It starts them all with ``exit_when_done: false``, so that each keeps
serving its transient-local history (the sinks: their final report) and any repair until every
consumer has everything: a node that exits as soon as it has sent its last message can take
with it what a slowly discovered reader has not yet received.

Verdicts only from complete data: the summary's ``status`` is ``completed`` (exit 0), or
``aborted`` / ``incomplete`` (exit 1) with the reason, the last simulated time reached and
the node that failed first (``first_failure``) - then no safety level, maximum YQ or criteria
are given.  A node that dies ends the run at once: the launcher publishes its verdict (RunEnd,
outcome "aborted", the reason and the node), which the recorder writes into the bag as its end
marker before it closes it, waits for the sinks to finish, stops the other nodes and exits 1
naming the node, its exit status and the tail of its output (node logs kept).  Ctrl-C (or
SIGTERM) does the same with the reason "interrupted" and exits 130.  Exit status 0 only for a
completed run with every sample everywhere; 2 for bad input or a busy domain.

Node processes get one BLAS thread each (OPENBLAS/OMP/MKL_NUM_THREADS=1 unless set): several
busy processes with default OpenBLAS pools oversubscribe the cores.  They publish in Fast DDS'
default synchronous mode (:mod:`vrbi_ros.nodes.qos`, "Publishing", says why; set
``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` to try the other), read the middleware profile
of :func:`vrbi_ros.nodes.qos.use_fastdds_profiles`, and the sinks run at a lower priority
(:data:`SINK_NICENESS`).  With two or more CPUs the solver runs on one of its own and the other
nodes and the launcher share the rest (``--cpu-affinity auto``, the default, at ``--max-speed``; :class:`CpuPlacement`
says why and when, the summary's ``cpu_affinity`` where; ``off`` leaves it to the scheduler).

``--param NODE:NAME=VALUE`` sets one node's parameter (repeatable; VALUE is YAML), e.g.
``rerun_logger:delay_per_message_s=0.01`` (a slow sink, for tests).

The mcap_recorder and rerun_logger nodes are launched when their modules are installed;
otherwise the launcher warns and runs without them (bag / rrd then null in the summary).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .common import add_excitation_options, add_scenario_overrides, add_vehicle_options, criteria_lines, print_json
from .network import add_network_options, apply_network_options

#: BLAS thread pools, one thread per node process unless set: the graph runs several busy
#: processes, and OpenBLAS threads oversubscribing the cores slow the solver's step by up to 50x
#: (measured on 2 cores: 124 ms against 2.3 ms per step of 15 cars).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
END_GRACE_S = 30.0       # [s] for the sinks to finish after the end of the run, without progress
STOP_GRACE_S = 10.0      # [s] after SIGINT before SIGKILL
SETTLE_S = 3.0           # [s] for stragglers after every EndOfStream has arrived
SINK_STOP_S = 10.0       # [s] for the sinks to finish by themselves after the RunEnd of an aborted run
FLUSH_S = 5.0            # [s] single process: for slow readers to acknowledge everything before the nodes go
DISCOVERY_CHECK_S = 0.5  # [s] at least, between the launcher's node starting and the publisher starting
OBSERVER_PERIOD_S = 0.02  # [s] multi-process: pause between two spins of the launcher's own node
SOLVER_READY_S = 120.0   # [s] at most, for the solver to subscribe before the publisher starts
LOCK_DIR = Path("/tmp") if Path("/tmp").is_dir() else Path(tempfile.gettempdir())


@dataclass(frozen=True)
class NodeSpec:
    name: str            # node and executable name
    module: str          # vrbi_ros.nodes.<module>
    cls: str             # its Node subclass
    optional: bool       # launched only when the module is installed (the sinks)


#: start order: consumers first, the ground-motion publisher (the source) last
GRAPH = (
    NodeSpec("mcap_recorder", "vrbi_ros.nodes.mcap_recorder", "McapRecorder", True),
    NodeSpec("rerun_logger", "vrbi_ros.nodes.rerun_logger", "RerunLogger", True),
    NodeSpec("derailment_monitor", "vrbi_ros.nodes.derailment_monitor", "DerailmentMonitor", False),
    NodeSpec("vrbi_solver", "vrbi_ros.nodes.vrbi_solver", "VrbiSolver", False),
    NodeSpec("ground_motion_publisher", "vrbi_ros.nodes.ground_motion_publisher", "GroundMotionPublisher", False),
)
SOURCE = "ground_motion_publisher"


def add_parser(sub) -> None:
    p = sub.add_parser("launch", help="run the live ROS 2 node graph of a scenario (bag + Rerun recording)",
                       description="Start the ground-motion publisher, solver, derailment monitor, MCAP "
                                   "recorder and Rerun logger for one scenario run, wait for the end and "
                                   "print the summary.")
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default="moving_train",
                   help="scenario YAML, or a bundled name (default: moving_train)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, metavar="R", default=None,
                      help="stream the ground motion at R x real time (default 1)")
    pace.add_argument("--max-speed", action="store_true", help="as fast as the solver consumes, nothing lost")
    p.add_argument("--single-process", action="store_true", help="all nodes in this process, one executor")
    p.add_argument("--bag", metavar="PATH", help="MCAP bag (default bags/<run name>.mcap)")
    p.add_argument("--rrd", metavar="PATH", help="Rerun recording (default bags/<run name>.rrd)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --bag / --rrd (without it an existing file is an error)")
    p.add_argument("--no-bag", action="store_true", help="do not record a bag")
    p.add_argument("--no-rrd", action="store_true", help="do not run the Rerun logger")
    p.add_argument("--serve-rerun", action="store_true", help="also serve the run live to a Rerun viewer")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address the Rerun server and web viewer bind (default 127.0.0.1: this machine only)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_scenario_overrides(p, record_help="ground-motion record (bundled name or file)")
    add_excitation_options(p)
    add_vehicle_options(p)
    p.add_argument("--window", type=int, default=128, metavar="N",
                   help="flow control: samples in flight ahead of the slowest of the solver and the sinks (default 128)")
    p.add_argument("--sink-window", type=int, default=1024, metavar="N",
                   help="flow control: samples in flight ahead of the slowest sink (the recorder, the Rerun "
                        "logger; default 1024)")
    p.add_argument("--batch", type=int, default=16, metavar="N",
                   help="samples per stream message at most: the samples released at one moment go together "
                        "(at --rate 1 one; default 16)")
    p.add_argument("--cpu-affinity", choices=("auto", "off"), default="auto",
                   help="auto (default): at --max-speed with two or more CPUs, one of them idle, the solver runs "
                        "on one of its own and the other nodes share the rest; off: the scheduler places every node")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="abort if the run has not ended after S seconds of wall time (0: never)")
    p.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="set a parameter of one node (repeatable; VALUE is YAML), e.g. "
                        "rerun_logger:delay_per_message_s=0.01")
    p.add_argument("--verbose", action="store_true", help="show the nodes' log output")
    add_network_options(p)
    p.set_defaults(func=run)


# ============================================================================ entry
def run(args: argparse.Namespace) -> int:
    t_start = time.monotonic()
    plan = _plan(args)                                   # raises ValueError before any node starts
    net = apply_network_options(args)                    # ROS_DOMAIN_ID, discovery range (LOCALHOST default)
    plan.domain = int(net.get("ROS_DOMAIN_ID") or 0)
    lock = _claim_domain(plan)                           # DomainBusy (a ValueError) if a run is live on it
    try:
        for w in plan.warnings:
            print(f"vrbi launch: warning: {w}", file=sys.stderr)
        runner = (_SingleProcess if args.single_process else _MultiProcess)(plan, args)
        # SIGINT / SIGTERM: noted, and acted on between two spins (an exception raised inside the
        # middleware's take would surface as a RuntimeError instead of a KeyboardInterrupt)
        _SIGNALS.clear()
        previous = {s: signal.signal(s, _note_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            outcome = runner.execute()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
    finally:
        lock.close()
    summary = _summary(plan, runner.observer, outcome, time.monotonic() - t_start)
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    if outcome.error:
        print(f"vrbi launch: error: {outcome.error}", file=sys.stderr)
        if outcome.detail:
            print(outcome.detail, file=sys.stderr)
    return outcome.exit_code


# ============================================================================ plan
@dataclass
class Plan:
    scenario: object                     # ScenarioConfig with the overrides
    run_id: str                          # a UUID: in RunInfo and every message of the run
    run_name: str                        # <scenario>_<record>_<pga>gal_<UTC time>: names the outputs
    params: dict                         # ROS parameters (one /** section for every node)
    nodes: list                          # NodeSpecs to run, in start order
    bag: str | None
    rrd: str | None
    mode: str
    rate: float
    warnings: list = field(default_factory=list)
    node_params: dict = field(default_factory=dict)   # node -> {name: value} (--param)
    domain: int = 0
    cpu_affinity: dict | None = None     # multi-process: {"solver": [cpu], "others": [cpus]} (CpuPlacement)

    @property
    def sinks(self) -> list[str]:
        return [s.name for s in self.nodes if s.optional]


def _plan(args) -> Plan:
    from vrbi_ros.engine.records import load_record
    from vrbi_ros.engine.vehicle import load_vehicle
    from vrbi_ros.io.messages import make_run_id, new_run_id
    from vrbi_ros.nodes import criteria_parameter, excitation_parameter
    from vrbi_ros.nodes.qos import WHEELSET_SAFETY
    from vrbi_ros.nodes.streams import BATCH_LIMIT

    from .simulate import _scenario

    if args.rate is not None and not (args.rate > 0 and args.rate < 1e4):
        raise ValueError(f"--rate must be > 0 (x real time), got {args.rate}")
    if not 0 <= args.window <= 1000:
        raise ValueError(f"--window must be in 0..1000 samples, got {args.window}")
    if not 0 <= args.sink_window <= 4096:
        raise ValueError(f"--sink-window must be in 0..4096 samples, got {args.sink_window}")
    if not 1 <= args.batch <= BATCH_LIMIT:
        raise ValueError(f"--batch must be in 1..{BATCH_LIMIT} samples, got {args.batch}")
    if args.duration is not None and not args.duration >= 0:
        raise ValueError(f"--duration must be >= 0 s, got {args.duration}")
    args.pga_sweep = None
    sc = _scenario(args)                                   # the field is named in any error (with the
                                                           # --approach options: excitation_overrides)
    record = load_record(sc.record)                        # a bad record fails here, not in a node
    try:
        load_vehicle(sc.vehicle)                           # so does a bad vehicle file
    except (ValueError, FileNotFoundError) as exc:
        raise ValueError(f"--vehicle {args.vehicle}: {exc}" if args.vehicle else str(exc)) from None
    vehicle_arg = str(Path(sc.vehicle).resolve()) if Path(sc.vehicle).is_file() else sc.vehicle
    if sc.direction == "bidirectional" and "vertical" not in record.components:
        raise ValueError(f"record {sc.record!r} has no vertical component: --vertical needs one")
    node_params = _node_params(getattr(args, "param", []) or [])
    run_id = new_run_id()
    run_name = make_run_id(sc.name, sc.record, sc.pga_lateral_gal)
    scenario_arg = str(Path(args.scenario).resolve()) if Path(args.scenario).is_file() else args.scenario
    record_arg = str(Path(sc.record).resolve()) if Path(sc.record).is_file() else sc.record
    rate = 0.0 if args.max_speed else (1.0 if args.rate is None else float(args.rate))
    plan = Plan(scenario=sc, run_id=run_id, run_name=run_name, params={}, nodes=[], bag=None, rrd=None,
                mode="single-process" if args.single_process else "multi-process", rate=rate,
                node_params=node_params)
    want = {"mcap_recorder": not args.no_bag, "rerun_logger": not args.no_rrd or args.serve_rerun}
    for spec in GRAPH:
        if spec.optional:
            if not want[spec.name]:
                continue
            if importlib.util.find_spec(spec.module) is None:
                plan.warnings.append(f"{spec.module} is not installed: running without {spec.name}")
                continue
        plan.nodes.append(spec)
    names = {s.name for s in plan.nodes}
    unknown = sorted(set(node_params) - names)
    if unknown:
        raise ValueError(f"--param: node {unknown[0]!r} is not in this run's graph ({', '.join(sorted(names))})")
    overwrite = bool(getattr(args, "overwrite", False))
    if "mcap_recorder" in names:
        plan.bag = _output("--bag", args.bag, Path("bags") / f"{run_name}.mcap", overwrite, plan.warnings)
    if "rerun_logger" in names and not args.no_rrd:
        plan.rrd = _output("--rrd", args.rrd, Path("bags") / f"{run_name}.rrd", overwrite, plan.warnings)
    if plan.bag and plan.rrd and Path(plan.bag).resolve() == Path(plan.rrd).resolve():
        raise ValueError(f"--bag and --rrd name the same file {plan.bag}")
    _make_folders(plan)
    plan.params = {
        # scenario, fully resolved, for the publisher and the solver (same Simulation in both)
        "scenario": scenario_arg, "record": record_arg, "pga_lateral_gal": float(sc.pga_lateral_gal),
        "direction": sc.direction, "speed_kmh": float(sc.speed_kmh), "cars": int(sc.cars),
        "duration_s": float(sc.duration_s),
        "excitation": excitation_parameter(sc.excitation),
        "vehicle": vehicle_arg, "criteria": criteria_parameter(sc.criteria),
        "yq_filter_hz": float(sc.yq_filter_hz),      # for the monitor
        "run_id": run_id, "run_name": run_name, "rate": rate, "window": int(args.window),
        "batch": int(args.batch), "sink_window": int(args.sink_window),
        "sinks": ",".join(plan.sinks),               # the publisher's flow control waits for them too
        "start_on": WHEELSET_SAFETY,                 # the rate clock starts when the monitor answers sample 0
    }
    if sc.fade_in_s is not None:                     # processing, only when the scenario sets it
        plan.params["fade_in_s"] = float(sc.fade_in_s)
    if sc.ormsby_corners_hz is not None:
        plan.params["ormsby_corners_hz"] = [float(c) for c in sc.ormsby_corners_hz]
    if sc.baseline_order is not None:
        plan.params["baseline_order"] = int(sc.baseline_order)
    if plan.bag or plan.rrd:
        plan.params["overwrite"] = overwrite         # checked here: the sinks refuse an existing file otherwise
    if plan.bag:
        plan.params["bag_path"] = plan.bag
    if "rerun_logger" in names:
        plan.params["rrd_path"] = plan.rrd or ""
        plan.params["serve"] = bool(args.serve_rerun)
        plan.params["bind"] = args.bind
    return plan


def _node_params(items: list[str]) -> dict:
    """``--param NODE:NAME=VALUE`` (VALUE as YAML) -> {node: {name: value}}; ValueError naming it."""
    out: dict[str, dict] = {}
    for item in items:
        node, sep, rest = item.partition(":")
        name, eq, text = rest.partition("=")
        if not (sep and eq and node.strip() and name.strip()):
            raise ValueError(f"--param {item!r}: expected NODE:NAME=VALUE, e.g. rerun_logger:delay_per_message_s=0.01")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"--param {item!r}: VALUE is not YAML ({exc})") from None
        out.setdefault(node.strip(), {})[name.strip()] = value
    return out


def _output(option: str, given: str | None, default: Path, overwrite: bool, warnings: list) -> str:
    """The path an output goes to, checked before any node starts: an existing file needs
    ``--overwrite`` (the default name is replaced by a fresh one instead, and a warning says so);
    the folder must be creatable and writable.  ValueError naming ``option`` and the path."""
    path = Path(given) if given else default
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a folder, not a file")
    if path.exists() and not overwrite:
        if given:
            raise ValueError(f"{option} {path}: the file exists (give --overwrite to replace it, or another path)")
        fresh = next(p for p in (path.with_name(f"{path.stem}-{k}{path.suffix}") for k in range(2, 10000))
                     if not p.exists())
        warnings.append(f"{path} exists: writing {fresh} instead (give --overwrite to replace it)")
        path = fresh
    folder = path.parent
    while not folder.exists() and folder != folder.parent:      # the nearest folder that exists
        folder = folder.parent
    if not folder.is_dir():
        raise ValueError(f"{option} {path}: cannot write there ({folder} is not a folder)")
    try:
        if folder == path.parent:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".vrbi_launch_write_test_"):
                pass
        elif not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(13, "Permission denied")
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{option} {path}: the file cannot be replaced (not writable)")
    return str(path)


def _make_folders(plan: Plan) -> None:
    """The outputs' folders, once every check has passed (ValueError naming the option)."""
    for option, path in (("--bag", plan.bag), ("--rrd", plan.rrd)):
        if path:
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ValueError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None


def _write_params(plan: Plan, folder: Path) -> Path:
    """One parameters file: the run's parameters for every node (a node takes those it declares),
    ``exit_when_done: false`` for every node, which the launcher stops once it holds the whole run
    and every sink's final report, and the nodes' --param values."""
    doc = {"/**": {"ros__parameters": plan.params}}
    for spec in plan.nodes:
        own = {"exit_when_done": False}
        own.update(plan.node_params.get(spec.name, {}))
        if own:
            doc[f"/{spec.name}"] = {"ros__parameters": own}
    path = folder / "params.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# ============================================================================ one run per domain
class DomainBusy(ValueError):
    """Another run is live on the ROS domain (exit status 2, one line)."""


def _busy(plan: Plan, who: str) -> DomainBusy:
    return DomainBusy(f"ROS_DOMAIN_ID {plan.domain} is busy: {who} is live on it; wait for it to end, "
                      f"or choose another --domain-id")


def _claim_domain(plan: Plan):
    """The domain's lock file, held (flock) for the launcher's lifetime; DomainBusy naming the run
    that holds it."""
    import fcntl

    path = LOCK_DIR / f"vrbi_ros_domain_{plan.domain}.lock"
    handle = open(path, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        try:
            other = json.loads(handle.read() or "{}")
        except ValueError:
            other = {}
        handle.close()
        who = (f"run {other.get('run_name', '?')} ({other.get('run_id', '?')}) of vrbi launch pid {other.get('pid', '?')}"
               if other else f"another vrbi launch (lock {path})")
        raise _busy(plan, who) from None
    handle.seek(0)
    handle.truncate()
    handle.write(json.dumps({"run_id": plan.run_id, "run_name": plan.run_name, "pid": os.getpid()}))
    handle.flush()
    return handle


def _check_domain(plan: Plan, observer, started: float) -> None:
    """Before the source starts: DomainBusy if the graph shows another run's publishers (RunInfo or
    a stream) or the launcher has received another run's messages.  Waits until at least
    DISCOVERY_CHECK_S after ``started`` (the launcher's node's creation) for discovery."""
    from vrbi_ros.nodes.qos import CONTACT_FORCES, GROUND_MOTION, RUN_INFO, WHEELSET_SAFETY

    while time.monotonic() < started + DISCOVERY_CHECK_S:
        time.sleep(0.02)
    if observer.foreign:
        rid = next(iter(observer.foreign))
        name = observer.foreign_names.get(rid)
        raise _busy(plan, f"run {name + ' ' if name else ''}({rid})")
    ours = {s.name for s in plan.nodes}
    for topic in (RUN_INFO, GROUND_MOTION) + ((CONTACT_FORCES, WHEELSET_SAFETY) if SOURCE not in ours else ()):
        infos = observer.get_publishers_info_by_topic(topic)
        if topic in (CONTACT_FORCES, WHEELSET_SAFETY):
            infos = [i for i in infos if i.node_name not in ours]
        if infos:
            nodes = ", ".join(sorted({i.node_name for i in infos}))
            raise _busy(plan, f"another run (publishers of {topic}: {nodes})")


# ============================================================================ observing
@dataclass
class Outcome:
    exit_code: int = 0
    error: str = ""                      # one line: what went wrong
    detail: str = ""                     # e.g. the tail of a dead node's output
    node_status: dict = field(default_factory=dict)   # node -> exit status / "ok" / "failed"
    status: str = "completed"            # completed | aborted | incomplete
    first_failure: dict | None = None    # {"node", "what"}: the node that failed first


def _aborted(error: str, node: str = "", detail: str = "", exit_code: int = 1) -> Outcome:
    return Outcome(exit_code, error, detail, status="aborted",
                   first_failure={"node": node, "what": error} if node else None)


def _observer_node(run_id: str):
    """The launcher's own node: subscribes to every topic of the graph and tallies this run's
    messages (``run_id``); counts other runs' as foreign; publishes the verdict (RunEnd)."""
    from rclpy.node import Node
    from vrbi_msgs.msg import RunEnd

    from vrbi_ros.engine.safety import linear_validity
    from vrbi_ros.io.messages import BatchError, SequenceTally, batch_samples, cdr_batch_header, run_end_msg, sink_report_from_msg
    from vrbi_ros.nodes import create_drained_subscription
    from vrbi_ros.nodes.qos import (BRIDGE_STATE, CONTACT_FORCES, DERAILMENT_STATUS, DIAGNOSTICS, END_OF_STREAM,
                                    GROUND_MOTION, LATCHED_QOS, RUN_END, RUN_INFO, SINK_REPORT, STREAMS, TOPICS,
                                    WHEELSET_SAFETY, keep_all, topic_types)

    #: the streams the launcher reads raw (counts, seq, time); BridgeState is decoded (its ballast maximum)
    RAW_STREAMS = (GROUND_MOTION, CONTACT_FORCES, WHEELSET_SAFETY)

    class RunObserver(Node):
        """Counts every message of the run on every topic and keeps what the summary needs."""

        def __init__(self):
            super().__init__("vrbi_launch")
            self.run_id = run_id
            self.counts = {topic: 0 for topic in TOPICS}
            self.tallies = {topic: SequenceTally(topic) for topic in STREAMS}
            self.eos: dict[str, object] = {}
            self.status = None                   # last DerailmentStatus
            self.run_info = None
            self.sink_reports: dict[str, dict] = {}        # sink -> its latest report (dict)
            self.sink_report_wall: dict[str, float] = {}   # sink -> monotonic time of it
            self.foreign: dict[str, int] = {}              # other run id -> messages seen
            self.foreign_names: dict[str, str] = {}        # other run id -> its run_name
            self.max_ballast = 0.0
            self.first_sample_wall: float | None = None   # [s] UNIX time seq 0 of contact forces was sent
            self.last_sample_wall: float | None = None    # [s] UNIX time the last safety sample was sent
            self.all_eos_wall: float | None = None
            self.last_time_s = 0.0                        # [s] the monitor's last sample
            self.sim_time_s = 0.0                         # [s] the solver's last step
            types = topic_types()
            for topic, (_, qos) in TOPICS.items():   # a backlog in one wake-up (vrbi_ros.nodes)
                raw = topic in RAW_STREAMS
                handler = self._on_raw if raw else self._on
                create_drained_subscription(self, types[topic], topic, lambda m, info, t=topic, h=handler: h(t, m, info),
                                            keep_all(qos), with_info=True, raw=raw)
            self._run_end_pub = self.create_publisher(RunEnd, RUN_END, LATCHED_QOS)
            self.run_end_sent = None

        def _mine(self, topic: str, msg) -> bool:
            if topic == DIAGNOSTICS:
                ids = {s.hardware_id for s in msg.status}
                return not ids or self.run_id in ids or "" in ids   # a node's first status may precede its run
            if topic == RUN_INFO and msg.run_id != self.run_id and msg.run_name:
                self.foreign_names[msg.run_id] = msg.run_name
            return self._own(msg.run_id)

        def _own(self, rid: str) -> bool:
            """This run's message (True), or another run's (counted as foreign)."""
            if rid == self.run_id:
                return True
            self.foreign[rid] = self.foreign.get(rid, 0) + 1
            return False

        def _on_raw(self, topic: str, data: bytes, info) -> None:
            """A batch of :data:`RAW_STREAMS`: what the summary needs (run, seqs, times) read from
            its CDR bytes (:func:`~vrbi_ros.io.messages.cdr_batch_header`), nothing decoded."""
            head = cdr_batch_header(data)
            if head is None:
                return
            rid, seq, time_s, count, last_time_s = head
            if not self._own(rid):
                return
            self.counts[topic] += count              # samples, as a bag counts them
            for i in range(seq, seq + count):
                self.tallies[topic].add(i)
            sent = info.get("source_timestamp", 0) * 1e-9 if isinstance(info, dict) else 0.0
            if topic == CONTACT_FORCES:
                self.sim_time_s = max(self.sim_time_s, last_time_s)
                if seq == 0:
                    self.first_sample_wall = sent             # the solver's first step: the stream is on
            elif topic == WHEELSET_SAFETY:
                self.last_sample_wall = max(self.last_sample_wall or 0.0, sent)
                self.last_time_s = max(self.last_time_s, last_time_s)

        def _on(self, topic: str, msg, info) -> None:
            if not self._mine(topic, msg):
                return
            now = time.monotonic()
            if topic in self.tallies:                # BridgeState batches (decoded: the ballast maximum)
                try:
                    samples = batch_samples(msg)
                except BatchError:                   # its samples stay missing in the tally: counted as lost
                    return
                self.counts[topic] += len(samples)
                for m in samples:
                    self.tallies[topic].add(m.seq)
                    self.max_ballast = max(self.max_ballast, m.max_ballast_relative_displacement_m)
                return
            self.counts[topic] += 1
            if topic == END_OF_STREAM:
                if msg.topic in self.tallies and msg.topic not in self.eos:
                    self.eos[msg.topic] = msg
                    self.tallies[msg.topic].expected = int(msg.total_count)
                    if all(t in self.eos for t in STREAMS):
                        self.all_eos_wall = now
            elif topic == DERAILMENT_STATUS:
                if self.status is None or msg.seq >= self.status.seq:
                    self.status = msg
            elif topic == RUN_INFO:
                self.run_info = msg
            elif topic == SINK_REPORT:
                report = sink_report_from_msg(msg)
                if not self.sink_reports.get(report["sink"], {}).get("final"):
                    self.sink_reports[report["sink"]] = report
                    self.sink_report_wall[report["sink"]] = now

        def end_reached(self) -> bool:
            """Every EndOfStream, every sample and the final status are in (or SETTLE_S passed)."""
            if self.all_eos_wall is None:
                return False
            if time.monotonic() - self.all_eos_wall > SETTLE_S:
                return True
            return self.final_status_in() and all(t.complete for t in self.tallies.values())

        def final_status_in(self) -> bool:
            last = self.eos.get(WHEELSET_SAFETY)
            return last is not None and self.status is not None and self.status.current_time_s >= last.time_s - 1e-12

        def sink_final(self, sink: str) -> dict | None:
            report = self.sink_reports.get(sink)
            return report if report is not None and report["final"] else None

        @property
        def end_reason(self) -> str | None:
            eos = self.eos.get(WHEELSET_SAFETY)
            return eos.reason if eos is not None else None

        def validity(self) -> tuple[float, bool]:
            return linear_validity([self.max_ballast])

        def publish_run_end(self, outcome: str, reason: str, failed_node: str = "") -> None:
            """The verdict, once (an aborted run's reaches the sinks before they stop: the bag's marker)."""
            if self.run_end_sent is None:
                self.run_end_sent = (outcome, reason, failed_node)
                self._run_end_pub.publish(run_end_msg(self.run_id, outcome, reason, time_s=self.sim_time_s,
                                                      failed_node=failed_node))

    return RunObserver()


# ============================================================================ multi-process
class _MultiProcess:
    """Every node its own process; the launcher watches them and the topics."""

    def __init__(self, plan: Plan, args):
        self.plan, self.args = plan, args
        self.observer = None
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.placement = CpuPlacement.choose(getattr(args, "cpu_affinity", "auto"), plan.rate)
        plan.cpu_affinity = self.placement.describe() if self.placement is not None else None

    def execute(self) -> Outcome:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from vrbi_ros.nodes import qos

        folder = Path(tempfile.mkdtemp(prefix=f"vrbi_launch_{self.plan.run_name}_"))
        params = _write_params(self.plan, folder)
        qos.use_fastdds_profiles()               # the launcher's node, and the nodes it starts
        own_cpus = self.placement.enter() if self.placement is not None else None   # before the DDS threads
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        outcome = Outcome()
        executor = None
        busy = None
        try:
            self.observer = _observer_node(self.plan.run_id)
            started = time.monotonic()
            executor = SingleThreadedExecutor()
            executor.add_node(self.observer)
            for spec in self.plan.nodes:
                if spec.name == SOURCE:
                    self._wait_for_solver(executor)
                    try:
                        _check_domain(self.plan, self.observer, started)
                    except DomainBusy as exc:
                        busy = exc
                        break
                self._start(spec, params, folder)
            if busy is None:
                outcome = self._watch(executor)
        except KeyboardInterrupt:
            outcome = self._abort_run(executor, "", f"interrupted ({_signal_name()}): nodes stopped", exit_code=130)
        finally:
            self._stop_all(executor)
            outcome.node_status = {name: self._describe(p.returncode) for name, p in self.procs.items()}
            if executor is not None:
                executor.shutdown()
            if self.observer is not None:
                self.observer.destroy_node()
            rclpy.try_shutdown()
            if own_cpus is not None:
                self.placement.leave(own_cpus)
        if busy is not None:
            _remove_tree(folder)
            raise busy
        if outcome.exit_code == 0:
            _remove_tree(folder)
        else:
            outcome.detail += f"\n(node logs kept in {folder})"
        return outcome

    def _start(self, spec: NodeSpec, params: Path, folder: Path) -> None:
        log = folder / f"{spec.name}.log"
        self.logs[spec.name] = log
        out = None if self.args.verbose else open(log, "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for var in BLAS_THREAD_VARIABLES:
            env.setdefault(var, "1")
        cmd = [sys.executable, "-m", spec.module, "--ros-args", "--params-file", str(params)]
        child = _sink_child if spec.optional else _die_with_parent
        if self.placement is not None:
            child = functools.partial(_placed_child, self.placement.cpus_of(spec.name), child)
        self.procs[spec.name] = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=out,
                                                 stderr=subprocess.STDOUT if out else None,
                                                 start_new_session=True, preexec_fn=child)
        if out is not None:
            out.close()

    def _wait_for_solver(self, executor) -> None:
        """Until the solver subscribes to the ground motion (it does once its model is built), it
        exits, or SOLVER_READY_S pass: the stream then starts with the solver stepping, not while
        it builds (the publisher itself is up in about a second)."""
        from vrbi_ros.nodes.qos import GROUND_MOTION

        solver = self.procs.get("vrbi_solver")
        deadline = time.monotonic() + SOLVER_READY_S
        while solver is not None and solver.poll() is None and time.monotonic() < deadline:
            if any(i.node_name == "vrbi_solver" for i in self.observer.get_subscriptions_info_by_topic(GROUND_MOTION)):
                return
            executor.spin_once(timeout_sec=0.05)
            _check_signals()

    def _spin(self, executor, timeout: float = 0.02) -> None:
        """What is ready, then a pause: the launcher wakes OBSERVER_PERIOD_S apart and takes the
        messages queued meanwhile at once (vrbi_ros.nodes.spin_ready), leaving the CPU to the nodes."""
        from vrbi_ros.nodes import spin_ready

        spin_ready(executor, timeout)
        _check_signals()
        time.sleep(OBSERVER_PERIOD_S)
        _check_signals()

    def _watch(self, executor) -> Outcome:
        """Until the run is over (or a node dies): then stop the nodes and judge the run."""
        deadline = time.monotonic() + self.args.timeout if self.args.timeout > 0 else None
        sinks = self.plan.sinks                   # they finish by themselves, then the launcher stops them
        ended_at = None
        while True:
            self._spin(executor)
            for name, proc in self.procs.items():
                rc = proc.poll()
                if rc in (None, 0):
                    continue
                if name in sinks and self.observer.sink_final(name) is not None:
                    continue                      # a sink that gave its final account: judged below
                return self._abort_run(executor, name, f"node {name} died ({self._describe(rc)})",
                                       f"--- last output of {name} ---\n{_tail(self.logs[name])}")
            alive = [n for n, p in self.procs.items() if p.poll() is None]
            if ended_at is None and self.observer.end_reached():
                ended_at = time.monotonic()
            if ended_at is not None:
                waiting = [n for n in sinks if n in alive and self.observer.sink_final(n) is None]
                progress = max([ended_at, *(self.observer.sink_report_wall.get(n, 0.0) for n in waiting)])
                late = time.monotonic() - progress > END_GRACE_S
                if not waiting or late:
                    self._settle_reports(executor)
                    outcome = _judge(self.observer, self.plan)
                    if late and waiting and outcome.exit_code == 0:
                        outcome = Outcome(1, f"node(s) {', '.join(waiting)} did not finish within {END_GRACE_S:g} s "
                                             f"of the end of the run", status="incomplete")
                    self.observer.publish_run_end(outcome.status, outcome.error or "completed")
                    self._stop_all(executor)
                    return outcome
            elif not alive:
                settle = time.monotonic() + SETTLE_S      # what they sent may still wait in our queues
                while not self.observer.end_reached() and time.monotonic() < settle:
                    self._spin(executor)
                if self.observer.end_reached():
                    return _judge(self.observer, self.plan)
                missing = [t for t in _streams() if t not in self.observer.eos]
                return _aborted("every node exited but the run did not end: no EndOfStream on " + ", ".join(missing))
            if deadline is not None and time.monotonic() > deadline:
                return self._abort_run(executor, "", f"--timeout: the run did not end within {self.args.timeout:g} s")

    def _settle_reports(self, executor) -> None:
        """Until every sink's final report is in (a few seconds at most: they are sent before exit)."""
        end = time.monotonic() + SETTLE_S
        while time.monotonic() < end and any(self.observer.sink_final(n) is None for n in self.plan.sinks
                                             if n in self.procs):
            executor.spin_once(timeout_sec=0.02)

    def _abort_run(self, executor, node: str, error: str, detail: str = "", exit_code: int = 1) -> Outcome:
        """The run is aborted (``node`` failed first, or the user / --timeout stopped it): tell the
        sinks (RunEnd, their end marker), let them finish, then stop everything."""
        if self.observer is not None and executor is not None:
            self.observer.publish_run_end("aborted", error, node)
            end = time.monotonic() + SINK_STOP_S
            while time.monotonic() < end and any(self.procs[n].poll() is None and self.observer.sink_final(n) is None
                                                 for n in self.plan.sinks if n in self.procs):
                executor.spin_once(timeout_sec=0.05)
            self._settle_reports(executor)
        self._stop_all(executor)
        return _aborted(error, node, detail, exit_code)

    def _stop_all(self, executor) -> None:
        """SIGINT to every running node, source first; SIGKILL after STOP_GRACE_S."""
        running = [p for p in reversed(list(self.procs.values())) if p.poll() is None]
        for p in running:
            _signal(p, signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        while any(p.poll() is None for p in running) and time.monotonic() < deadline:
            if executor is not None and self.observer is not None:
                try:
                    executor.spin_once(timeout_sec=0.02)
                except Exception:                # noqa: BLE001 - shutting down anyway
                    time.sleep(0.02)
            else:
                time.sleep(0.02)
        for p in running:
            if p.poll() is None:
                _signal(p, signal.SIGKILL)
                p.wait(timeout=5)

    @staticmethod
    def _describe(rc) -> str:
        if rc is None:
            return "running"
        if rc < 0:
            return f"killed by {signal.Signals(-rc).name}"
        return f"exit status {rc}"


# ============================================================================ single process
class _SingleProcess:
    """All nodes in this process, spun by one executor."""

    def __init__(self, plan: Plan, args):
        self.plan, self.args = plan, args
        self.observer = None
        self.nodes: dict[str, object] = {}

    def execute(self) -> Outcome:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from vrbi_ros.nodes import qos

        folder = Path(tempfile.mkdtemp(prefix=f"vrbi_launch_{self.plan.run_name}_"))
        params = _write_params(self.plan, folder)
        if not any(os.environ.get(v) for v in BLAS_THREAD_VARIABLES):
            _limit_blas_threads(1)               # numpy / scipy are loaded already: set the pools
        ros_args = ["--ros-args", "--params-file", str(params)]
        if not self.args.verbose:
            ros_args += ["--log-level", "warn"]
        qos.use_fastdds_profiles()               # quick discovery and repair (vrbi_ros.nodes.qos)
        rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
        outcome = Outcome()
        executor = SingleThreadedExecutor()
        busy = None
        try:
            self.observer = _observer_node(self.plan.run_id)
            started = time.monotonic()
            executor.add_node(self.observer)
            for spec in self.plan.nodes:
                if spec.name == SOURCE:
                    try:
                        _check_domain(self.plan, self.observer, started)
                    except DomainBusy as exc:
                        busy = exc
                        break
                try:
                    cls = getattr(importlib.import_module(spec.module), spec.cls)
                    node = cls()
                except Exception as exc:         # noqa: BLE001 - reported with the node's name
                    if spec.optional and isinstance(exc, (ImportError, AttributeError)):
                        print(f"vrbi launch: warning: cannot load {spec.name} ({exc}); running without it",
                              file=sys.stderr)
                        continue
                    raise _NodeFailure(spec.name, exc) from exc
                self.nodes[spec.name] = node
                executor.add_node(node)
            if busy is None:
                outcome = self._watch(executor)
        except _NodeFailure as failure:
            outcome = self._abort_run(executor, failure.node,
                                      f"node {failure.node} failed: {type(failure.exc).__name__}: {failure.exc}",
                                      "".join(traceback.format_exception(failure.exc))[-3000:])
        except KeyboardInterrupt:
            outcome = self._abort_run(executor, "", f"interrupted ({_signal_name()}): nodes stopped", exit_code=130)
        finally:
            outcome.node_status = {name: ("failed" if getattr(n, "exit_code", 0) else "ok")
                                   for name, n in self.nodes.items()}
            deadline = time.monotonic() + FLUSH_S     # slow readers (a `vrbi monitor`) get the rest first
            for node in self.nodes.values():
                try:
                    node.flush(max(0.0, deadline - time.monotonic()))
                except Exception:                # noqa: BLE001 - best effort while stopping
                    pass
            for node in reversed(list(self.nodes.values())):
                try:
                    node.destroy_node()
                except Exception as exc:         # noqa: BLE001
                    print(f"vrbi launch: warning: destroying {node.get_name()}: {exc}", file=sys.stderr)
            executor.shutdown()
            if self.observer is not None:
                self.observer.destroy_node()
            rclpy.try_shutdown()
            _remove_tree(folder)
        if busy is not None:
            raise busy
        if self.plan.bag and "mcap_recorder" not in self.nodes:
            self.plan.bag = None
        if self.plan.rrd and "rerun_logger" not in self.nodes:
            self.plan.rrd = None
        return outcome

    def _spin(self, executor, timeout: float) -> None:
        try:
            executor.spin_once(timeout_sec=timeout)
        except (KeyboardInterrupt, _NodeFailure):
            raise
        except Exception as exc:                 # noqa: BLE001 - name the node whose callback raised
            raise _NodeFailure(_culprit(exc, self.nodes), exc) from exc
        _check_signals()

    def _watch(self, executor) -> Outcome:
        deadline = time.monotonic() + self.args.timeout if self.args.timeout > 0 else None
        sinks = [n for n in self.plan.sinks if n in self.nodes]
        ended_at = None
        while True:
            self._spin(executor, 0.02)
            for name, node in self.nodes.items():
                if getattr(node, "done", False) and getattr(node, "exit_code", 0):
                    if name in sinks and ended_at is not None:
                        continue                  # a sink's final account (incomplete): judged below
                    reason = getattr(node, "reason", "") or "error"
                    # let the error reach every node and the recorder before stopping
                    settle = time.monotonic() + SETTLE_S
                    while not self.observer.end_reached() and time.monotonic() < settle:
                        self._spin(executor, 0.02)
                    error = f"node {name} stopped with exit status {node.exit_code}: {reason}"
                    return self._abort_run(executor, name, error)
            if ended_at is None and self.observer.end_reached():
                ended_at = time.monotonic()
            if ended_at is not None:
                pending = [n for n in sinks if not getattr(self.nodes[n], "done", True)]
                progress = max([ended_at, *(self.observer.sink_report_wall.get(n, 0.0) for n in pending)])
                late = time.monotonic() - progress > END_GRACE_S
                if not pending or late:
                    settle = time.monotonic() + SETTLE_S
                    while time.monotonic() < settle and any(self.observer.sink_final(n) is None for n in sinks):
                        self._spin(executor, 0.02)
                    outcome = _judge(self.observer, self.plan)
                    if late and pending and outcome.exit_code == 0:
                        outcome = Outcome(1, f"node(s) {', '.join(pending)} did not finish after the run",
                                          status="incomplete")
                    self.observer.publish_run_end(outcome.status, outcome.error or "completed")
                    return outcome
            if deadline is not None and time.monotonic() > deadline:
                return self._abort_run(executor, "", f"--timeout: the run did not end within {self.args.timeout:g} s")

    def _abort_run(self, executor, node: str, error: str, detail: str = "", exit_code: int = 1) -> Outcome:
        """As in multi-process mode: RunEnd to the sinks, let them finish, then end every node."""
        if self.observer is not None:
            self.observer.publish_run_end("aborted", error, node)
            end = time.monotonic() + SINK_STOP_S
            while time.monotonic() < end and any(not getattr(self.nodes[n], "done", True)
                                                 for n in self.plan.sinks if n in self.nodes):
                try:
                    executor.spin_once(timeout_sec=0.05)
                except Exception:                # noqa: BLE001 - best effort while stopping
                    break
        self._abort_all(executor, f"aborted: vrbi launch: {error}")
        return _aborted(error, node, detail, exit_code)

    def _abort_all(self, executor, reason: str) -> None:
        for node in reversed(list(self.nodes.values())):      # the source first
            if hasattr(node, "abort") and not getattr(node, "done", True):
                try:
                    node.abort(reason)
                except Exception:                # noqa: BLE001 - best effort while stopping
                    pass
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            try:
                executor.spin_once(timeout_sec=0.02)
            except Exception:                    # noqa: BLE001
                break


class _NodeFailure(Exception):
    def __init__(self, node: str, exc: BaseException):
        super().__init__(f"{node}: {exc}")
        self.node, self.exc = node, exc


def _culprit(exc: BaseException, nodes: dict) -> str:
    """The node whose method raised ``exc`` (innermost frame whose ``self`` is one of ``nodes``)."""
    ids = {id(n): name for name, n in nodes.items()}
    name = "unknown node"
    tb = exc.__traceback__
    while tb is not None:
        me = tb.tb_frame.f_locals.get("self")
        if id(me) in ids:
            name = ids[id(me)]
        tb = tb.tb_next
    return name


# ============================================================================ summary
def _streams():
    from vrbi_ros.nodes.qos import STREAMS

    return STREAMS


def _judge(observer, plan: Plan) -> Outcome:
    """Completed with every sample at the launcher and in every sink -> 0; otherwise 1 with the
    status (aborted: the run ended early; incomplete: samples missing somewhere) and the reason."""
    reason = observer.end_reason
    lost = sum(t.lost for t in observer.tallies.values())
    if reason is None:
        return _aborted("the run did not end (no EndOfStream from the derailment monitor)")
    if reason != "completed":
        node = _node_of(reason)
        return _aborted(f"the run ended early: {reason}", node)
    if not observer.final_status_in():
        return Outcome(1, "the monitor's final DerailmentStatus did not arrive", status="incomplete")
    if lost:
        return Outcome(1, f"{lost} message(s) lost", status="incomplete")
    for sink in plan.sinks:
        report = observer.sink_final(sink)
        if report is None:
            return Outcome(1, f"{sink} sent no final account of its samples", status="incomplete")
        short = _sink_shortfall(report, observer)
        if report["outcome"] != "complete" or short:
            return Outcome(1, f"{sink} {report['outcome'] or 'did not finish'}: {short or report['reason']}",
                           status="incomplete")
    return Outcome(0)


def _node_of(reason: str) -> str:
    """The node a reason names (``error: vrbi_solver: ...``, ``aborted: derailment_monitor: ...``)."""
    parts = [p.strip() for p in reason.split(":")]
    return parts[1] if len(parts) > 2 and parts[0] in ("error", "aborted") and " " not in parts[1] else ""


def _sink_shortfall(report: dict, observer) -> str:
    """'' or what a sink did not write of what the publishers sent (their EndOfStream counts)."""
    parts = []
    for stream in _streams():
        eos = observer.eos.get(stream)
        if eos is None:
            continue
        written = report["streams"].get(stream, {}).get("written", 0)
        if written < eos.total_count:
            parts.append(f"wrote {written} of {eos.total_count} samples of {stream}")
    return "; ".join(parts)


def _sink_summary(plan: Plan, observer) -> dict:
    """sink -> its final account: outcome, reason, path, per stream published / received / written."""
    out = {}
    for sink in plan.sinks:
        report = observer.sink_final(sink) if observer is not None else None
        if report is None:
            out[sink] = {"outcome": None, "reason": "no final report", "path": None, "streams": {},
                         "foreign_messages": None}
            continue
        streams = {}
        for stream, acc in report["streams"].items():
            eos = observer.eos.get(stream)
            streams[stream] = {"published": int(eos.total_count) if eos is not None else acc["expected"],
                               "received": acc["received"], "written": acc["written"]}
        out[sink] = {"outcome": report["outcome"], "reason": report["reason"], "path": report["path"],
                     "streams": streams, "foreign_messages": report["foreign_messages"]}
    return out


def _summary(plan: Plan, observer, outcome: Outcome, wall: float) -> dict:
    from vrbi_ros.engine.safety import level_name

    from vrbi_ros.io.messages import (criteria_report_from_msg, derailment_status_worst, run_info_excitation,
                                      tripped_first_from_msg)

    sc = plan.scenario
    complete = outcome.status == "completed" and outcome.exit_code == 0
    s = observer.status if observer is not None and complete else None       # verdicts from complete data only
    info = observer.run_info if observer is not None else None
    ballast, valid = observer.validity() if observer is not None else (0.0, True)
    tallies = observer.tallies if observer is not None else {}
    counts = observer.counts if observer is not None else {}
    stream_wall = None
    if observer is not None and observer.first_sample_wall and observer.last_sample_wall:
        stream_wall = observer.last_sample_wall - observer.first_sample_wall
    sim_time = (observer.last_time_s if complete else observer.sim_time_s) if observer is not None else 0.0
    steps = tallies[_streams()[-1]].distinct - 1 if tallies else -1
    foreign = dict(observer.foreign) if observer is not None else {}
    return {
        "run_id": plan.run_id, "run_name": plan.run_name,
        "scenario": sc.name, "record": sc.record, "pga_lateral_gal": sc.pga_lateral_gal,
        "direction": sc.direction, "speed_kmh": sc.speed_kmh, "cars": sc.cars, "dt_s": sc.dt_s,
        "excitation": _excitation_summary(sc),
        # what the graph's RunInfo said (the solver refuses a RunInfo that differs from its scenario)
        "run_info_excitation": run_info_excitation(info) if info is not None else None,
        "mode": plan.mode, "rate": plan.rate if plan.rate > 0 else "max-speed",
        "cpu_affinity": plan.cpu_affinity,
        "ros_domain_id": plan.domain,
        "status": outcome.status,
        "ok": outcome.exit_code == 0, "error": outcome.error or None,
        "first_failure": outcome.first_failure,
        "end_reason": observer.end_reason if observer is not None else None,
        # the safety verdict: only from a completed run (null otherwise)
        "max_yq": float(s.max_yq) if s is not None else None,
        "level": level_name(s.level) if s is not None else None,
        "worst": derailment_status_worst(s) if s is not None and s.max_yq > 0 else None,   # numbers from 1
        "jump": bool(s.jump_detected) if s is not None else None,
        # the running-safety criteria, from the monitor's last DerailmentStatus (as `vrbi simulate --json`)
        "vehicle": (info.vehicle or None) if info is not None else None,
        "criteria": (criteria_report_from_msg(s) or None) if s is not None else None,
        "tripped_first": tripped_first_from_msg(s) if s is not None else None,
        "max_ballast_relative_displacement_m": ballast if complete else None,
        "linear_validity": bool(valid) if complete else None,
        "steps": max(steps, 0),
        "simulated_time_s": sim_time,
        "wall_time_s": wall,
        "stream_wall_time_s": stream_wall,
        "real_time_factor": (sim_time / stream_wall) if stream_wall else None,
        "messages_per_topic": dict(counts),
        "messages_lost": int(sum(t.lost for t in tallies.values())),
        "messages_lost_per_topic": {topic: t.lost for topic, t in tallies.items()},
        "out_of_order_per_topic": {topic: t.out_of_order for topic, t in tallies.items()},
        "sinks": _sink_summary(plan, observer),
        "foreign_runs": foreign,
        "nodes": {spec.name: outcome.node_status.get(spec.name, "not started") for spec in plan.nodes},
        "bag": plan.bag,
        "rrd": plan.rrd,
    }


def _excitation_summary(sc) -> dict:
    """The scenario's excitation as ``vrbi simulate --json`` gives it: the model and its zones
    (``describe``), ``label`` and ``fade_in_s`` [s]."""
    from vrbi_ros.engine.config import load
    from vrbi_ros.engine.studies.scenario import resolve_config_path
    from vrbi_ros.engine.track_bridge.config import TrackBridgeConfig

    span = load(TrackBridgeConfig, resolve_config_path(sc.track_bridge)).bridge.span
    return {**sc.excitation.describe(span), "label": sc.excitation.label(), "fade_in_s": sc.fade_in}



def _print_summary(s: dict) -> None:
    from .simulate import _title

    print(f"{s['scenario']}: {_title(s)}")
    pace = "max speed" if s["rate"] == "max-speed" else f"{s['rate']:g} x real time"
    print(f"  run {s['run_name']} (id {s['run_id']}; {s['mode']}, {pace}, ROS_DOMAIN_ID {s['ros_domain_id']})")
    if s["status"] == "completed":
        print("  completed: every sample of every stream at the launcher and in every sink")
    else:
        failed = s["first_failure"]
        print(f"  {s['status'].upper()}: {s['error'] or s['end_reason'] or 'did not end'}")
        if failed and failed.get("node"):
            print(f"    the node that failed first: {failed['node']}")
        print(f"    last simulated time reached: {s['simulated_time_s']:.3f} s")
        print("    no safety verdict: the run's data are not complete")
    stream = (f"; streaming {s['stream_wall_time_s']:.1f} s, {s['real_time_factor']:.2f} x real time"
              if s["stream_wall_time_s"] and s["real_time_factor"] else "")
    print(f"  {s['steps']} steps of {s['dt_s']} s ({s['simulated_time_s']:.3f} s simulated) in "
          f"{s['wall_time_s']:.1f} s wall{stream}")
    if s["max_yq"] is not None:
        w = s["worst"]
        where = f" at car {w['car']}, wheelset {w['wheelset']}, t = {w['time_s']:.3f} s" if w else ""
        jump = ", wheel lift detected" if s["jump"] else ""
        print(f"  max YQ {s['max_yq']:.4f} ({s['level']}){where}{jump}")
    if s["criteria"]:
        print(f"  running-safety criteria (vehicle {s['vehicle'] or '?'}):")
        for line in criteria_lines(s["criteria"], s["tripped_first"]):
            print(f"    {line}")
    if s["linear_validity"] is not None:
        valid = "within" if s["linear_validity"] else "EXCEEDS"
        print(f"  max ballast relative displacement {1e3 * s['max_ballast_relative_displacement_m']:.4f} mm "
              f"({valid} the 2 mm linearity limit)")
    print(f"  messages lost: {s['messages_lost']}")
    for topic, n in s["messages_per_topic"].items():
        lost = s["messages_lost_per_topic"].get(topic)
        print(f"    {topic:<26} {n:>7}" + (f"  ({lost} lost)" if lost else ""))
    for sink, a in s["sinks"].items():
        where = f" -> {a['path']}" if a.get("path") else ""
        print(f"  {sink}: {a['outcome'] or 'no final report'}{where}"
              + (f" ({a['reason']})" if a["outcome"] != "complete" and a.get("reason") else ""))
        for topic, c in a["streams"].items():
            pub = "?" if c["published"] is None else c["published"]
            print(f"    {topic:<26} published {pub:>7}  received {c['received']:>7}  written {c['written']:>7}")
    for rid, n in s["foreign_runs"].items():
        print(f"  another run on ROS_DOMAIN_ID {s['ros_domain_id']}: {rid or '(no run id)'}, {n} message(s) ignored")
    for key, sink, what in (("bag", "mcap_recorder", "bag "), ("rrd", "rerun_logger", "rrd ")):
        path = s[key]
        if path:
            state = s["sinks"].get(sink, {}).get("outcome")
            exists = Path(path).is_file()
            note = "" if state == "complete" else (f" ({state})" if exists and state else " (not written)")
            print(f"  {what} {path}{note}")
    rrd_ok, bag_ok = (s[k] and Path(s[k]).is_file() and s["sinks"].get(n, {}).get("outcome") in ("complete", "aborted")
                      for k, n in (("rrd", "rerun_logger"), ("bag", "mcap_recorder")))
    if rrd_ok:
        print(f"open the Rerun recording:  {_rerun_command()} {s['rrd']}")
    if bag_ok:
        print(f"open the bag:              Foxglove (Open local file: {s['bag']}), or {_rerun_command()} {s['bag']}")


# ============================================================================ helpers
def _limit_blas_threads(n: int) -> int:
    """Set every OpenBLAS loaded in this process (numpy's and scipy's) to ``n`` threads, as the
    environment variables would have at start-up; returns how many libraries were set (best
    effort, Linux: the libraries are found in /proc/self/maps)."""
    import ctypes

    try:
        paths = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines()
                 if "openblas" in line.lower() and line.split()[-1].startswith("/")}
    except OSError:
        return 0
    done = 0
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                       "openblas_set_num_threads64_", "openblas_set_num_threads"):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn(ctypes.c_int(n))
                done += 1
                break
    return done


_SIGNALS: list[int] = []


def _note_signal(signum, frame) -> None:
    _SIGNALS.append(signum)


def _signal_name() -> str:
    return "Ctrl-C" if not _SIGNALS or _SIGNALS[0] == signal.SIGINT else signal.Signals(_SIGNALS[0]).name


def _check_signals() -> None:
    """KeyboardInterrupt once SIGINT or SIGTERM has arrived (see run)."""
    if _SIGNALS:
        raise KeyboardInterrupt


def _rerun_command() -> str:
    """``rerun`` if it is on PATH, else the viewer installed beside this Python (the venv's)."""
    import shutil

    if shutil.which("rerun"):
        return "rerun"
    beside = Path(sys.executable).parent / "rerun"
    if beside.exists():
        try:
            return str(beside.relative_to(Path.cwd()))
        except ValueError:
            return str(beside)
    return "rerun"


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM if the launcher dies (Linux), so no node is orphaned."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except Exception:                            # noqa: BLE001 - best effort, other platforms
        pass


#: scheduling niceness of the sinks' processes (the recorder, the Rerun logger): they are paced
#: by the flow-control window, not on the samples' path, so on busy cores the publisher, the
#: solver and the monitor run first.  Measured at rate 1 (15 cars, 2 cores, runs alternated):
#: latency p50 / p99 45-69 / 116-174 ms at niceness 0 against 4.8-6.9 / 44-148 ms at 10; the
#: Rerun logger sends a file recording in batches of 2000 messages, ~0.1 s of CPU every 2.5 s,
#: which at equal priority stalled the solver and the monitor (docs/benchmarks.md, 2026-12-16).
#: Not lower: under Linux' SCHED_IDLE policy (tried) a sink runs only on an idle core, so beside
#: any busy job (a ``vrbi map``) it would starve and, by the flow control, stall the run; and it
#: did not lower the rate-1 tail beyond what the sinks' own larger window (``--sink-window``) did
#: (four alternated runs each, docs/benchmarks.md, 2026-12-16 evening).
SINK_NICENESS = 10


def _sink_child() -> None:
    """:func:`_die_with_parent`, at a lower scheduling priority (:data:`SINK_NICENESS`)."""
    _die_with_parent()
    try:
        os.nice(SINK_NICENESS)
    except OSError:                              # pragma: no cover - not allowed: same priority
        pass



class CpuPlacement:
    """Where the node processes run (``--cpu-affinity auto``): the solver on one CPU of its own,
    every other node and the launcher on the rest of the CPUs this process may use.

    Why: the solver is the graph's critical path (every other node waits for its samples), and
    its step works on a few MB of factors and inverse blocks that stay in its core's cache only
    while nothing else runs there.  Left to the scheduler, the other nodes' short callbacks land
    on the solver's core too, preempt it and evict its cache: in the graph its engine step took
    about 1.0-1.1 ms against 0.85 ms alone, and the stream ran slower
    (docs/benchmarks.md, 2026-12-16 night).  The solver's CPU is the least busy one at the start
    (by /proc/stat over :data:`SAMPLE_S`), and only if it was idle at least :data:`IDLE_FRACTION`
    of that time: beside another busy job (a ``vrbi map`` on every core) a pinned solver could not
    move away from it, and alternated runs there gave no gain (2.70x against 2.86x), so the
    scheduler keeps the placement then.  Only at ``--max-speed``: a paced run (``--rate``) leaves
    the solver idle most of the time, and confining the five other processes to the remaining CPU
    then only crowds them (rate 1, alternated: p50 4.9-6.5 ms placed against 3.8-4.1 ms not,
    and no better tail; pinning the solver alone, the others free, was worse still).  With fewer
    than two CPUs allowed (or where the platform has no affinity) nothing is placed.
    """

    SAMPLE_S = 0.2         # [s] how long the CPUs' idle time is sampled to pick the solver's
    IDLE_FRACTION = 0.5    # [-] the solver's CPU must have been idle this much of SAMPLE_S

    def __init__(self, solver: int, others: frozenset):
        self.solver, self.others = solver, others

    @classmethod
    def choose(cls, mode: str, rate: float = 0.0) -> "CpuPlacement | None":
        """The placement for ``--cpu-affinity mode`` of a run at ``rate`` (0: ``--max-speed``), or None."""
        if mode == "off" or rate > 0 or not hasattr(os, "sched_getaffinity"):
            return None
        allowed = sorted(os.sched_getaffinity(0))
        if len(allowed) < 2:
            return None
        solver, idle = _least_busy(allowed, cls.SAMPLE_S)
        if idle < cls.IDLE_FRACTION:
            return None                          # no CPU to spare: the scheduler's placement
        return cls(solver, frozenset(allowed) - {solver})

    def cpus_of(self, node: str) -> frozenset:
        return frozenset({self.solver}) if node == "vrbi_solver" else self.others

    def describe(self) -> dict:
        return {"solver": [self.solver], "others": sorted(self.others)}

    def enter(self) -> set | None:
        """The launcher's own thread (and the threads it starts from now on) onto the others'
        CPUs; returns the affinity to restore (None if it could not be set)."""
        try:
            before = os.sched_getaffinity(0)
            os.sched_setaffinity(0, self.others)
            return before
        except OSError:
            return None

    def leave(self, before: set) -> None:
        try:
            os.sched_setaffinity(0, before)
        except OSError:
            pass


def _idle_ticks() -> dict[int, int]:
    """Idle + iowait time [clock ticks] of every CPU so far (/proc/stat)."""
    out = {}
    with open("/proc/stat") as fh:
        for line in fh:
            name, *fields = line.split()
            if name.startswith("cpu") and name[3:].isdigit():
                out[int(name[3:])] = int(fields[3]) + int(fields[4])
    return out


def _least_busy(cpus: list[int], sample_s: float, read=_idle_ticks) -> tuple[int, float]:
    """The CPU of ``cpus`` with the most idle time over ``sample_s`` [s] (ties: the
    highest-numbered, CPU 0 often serving more interrupts) and the fraction of that time it was
    idle [-]; (the last CPU, 1.0) if ``read`` fails."""
    try:
        first = read()
        t0 = time.monotonic()
        time.sleep(sample_s)
        last = read()
        elapsed = time.monotonic() - t0
        best = max(cpus, key=lambda c: (last.get(c, 0) - first.get(c, 0), c))
        ticks = (last.get(best, 0) - first.get(best, 0)) / os.sysconf("SC_CLK_TCK")
        return best, min(1.0, ticks / elapsed) if elapsed > 0 else 1.0
    except (OSError, ValueError, IndexError):
        return cpus[-1], 1.0


def _placed_child(cpus: frozenset, then) -> None:
    """In the child before exec: onto ``cpus`` (every thread it starts inherits them), then ``then``."""
    try:
        os.sched_setaffinity(0, cpus)
    except OSError:                              # pragma: no cover - a CPU went away: the scheduler's
        pass
    then()


def _signal(proc: subprocess.Popen, sig: int) -> None:
    try:
        proc.send_signal(sig)
    except ProcessLookupError:
        pass


def _tail(path: Path, lines: int = 25) -> str:
    try:
        with open(path, "rb") as fh:
            text = fh.read()[-20000:].decode(errors="replace")
    except OSError:
        return "(no output captured; run with --verbose)"
    return "\n".join(deque(text.splitlines(), maxlen=lines))


def _remove_tree(folder: Path) -> None:
    import shutil

    shutil.rmtree(folder, ignore_errors=True)
