"""ROS 2 nodes (rclpy): thin wrappers that convert messages and call the engine.

One ``Node`` subclass per module, each with a ``main(args=None)`` entry point (setup.py):

=========================  =========================================================
ground_motion_publisher    the processed record as GroundMotion, paced, flow-controlled
vrbi_solver                one engine step per sample: ContactForces, BridgeState
derailment_monitor         YQ from the contact forces: WheelsetSafety, DerailmentStatus
mcap_recorder              every topic into an MCAP bag
rerun_logger               the run in Rerun (live or .rrd)
=========================  =========================================================

Topic names and QoS: :mod:`vrbi_ros.nodes.qos`.  Message conversion: :mod:`vrbi_ros.io.messages`.

What the nodes share, here:

* the scenario parameters (the ground-motion publisher and the solver take the same ones, so
  that both build the same :class:`~vrbi_ros.engine.studies.simulate.Simulation`, including
  ``vehicle`` and the running-safety limits ``criteria``, which RunInfo passes on to the
  derailment monitor);
* :func:`declare` - a parameter with a descriptor giving its unit and range;
* :class:`RunFilter` - the run a node works for (parameter ``run_id``, a UUID, or adopted from
  the first RunInfo / message): messages of another run on the same ROS domain are ignored,
  counted and reported (a warning when a run is first seen, ``foreign_messages`` in the
  diagnostics and the sinks' reports, a line at the end), never mixed into this run's;
* :func:`create_drained_subscription` and :func:`spin_ready` - the sinks' (and the
  launcher's) cheap way to take many messages: a callback that, after the message the executor
  took, takes what else is queued on that subscription (at most ``DRAIN_LIMIT``), and one spin
  that runs every callback ready now.  A node with ``SPIN_PERIOD_S`` > 0 (the recorder and the
  Rerun logger) is spun that way, sleeping ``SPIN_PERIOD_S`` between spins: it wakes 50 times a
  second and takes a backlog at once instead of waking up for every sample (each wake-up of an
  rclpy node costs ~0.35 ms of CPU, against ~0.05 ms per message taken in a batch; measured,
  docs/benchmarks.md "Node graph"), which leaves the CPU to the solver.  Nothing waits longer
  for them than that period: they are not on the path of the samples, and the flow-control
  window (128 samples) is far larger than what arrives in 20 ms at the graph's speed;
* :func:`run_node` - the body of every ``main``: init, spin until the node says it is done,
  wait until subscribers have acknowledged everything, shut down.  SIGINT / SIGTERM make the
  node end its streams with an EndOfStream whose reason is ``"aborted: <node>: SIGINT"`` (or
  SIGTERM) before it exits.  Reasons name the node where they arose ("error: vrbi_solver: ...");
  downstream nodes pass a reason other than "completed" on unchanged.

The lifecycle protocol a node follows for :func:`run_node` and for the launcher's
single-process mode (duck typing): ``done`` (bool: its part of the run is over),
``exit_code`` (int, 0 = fine), ``abort(reason)`` (end now, publishing EndOfStream) and
``flush(timeout_s)`` (wait for acknowledgements).  Exit status of ``main``: 0 done, 1 the node
stopped on an error it reported (e.g. a sequence gap), 2 bad parameters or scenario,
128 + signal number when stopped by a signal.
"""

from __future__ import annotations

import math
import signal
import sys
import time

__all__ = ["declare", "declare_scenario_parameters", "scenario_from_parameters", "excitation_parameter",
           "criteria_parameter", "declare_run_id", "RunFilter", "create_drained_subscription", "spin_ready",
           "run_info_for", "run_node", "GAL", "DRAIN_LIMIT"]

GAL = 0.01  # [m/s^2 per gal]
DRAIN_LIMIT = 64  # [-] messages one drained callback takes at most (then the executor's other work)


def declare(node, name: str, default, description: str, *, unit: str = "", low=None, high=None,
            constraints: str = ""):
    """Declare parameter ``name`` on ``node`` with a descriptor (description with ``[unit]``, range)
    and return its value.  An override outside the range fails here, naming the parameter."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    text = f"{description} [{unit}]" if unit else description
    desc = ParameterDescriptor(name=name, description=text, additional_constraints=constraints)
    if low is not None and high is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise TypeError(f"parameter {name}: a range needs a numeric default, got {default!r}")
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return node.declare_parameter(name, default, desc).value


def declare_run_id(node) -> str:
    """The parameter ``run_id`` (the launcher gives every node the run's UUID); '' = adopt the run
    of the first RunInfo (solver, monitor) or message (recorder, logger) seen."""
    return declare(node, "run_id", "", "the run this node works for (RunInfo.run_id, a UUID); messages of "
                   "other runs are ignored; '' = the first run seen")


class RunFilter:
    """Which run a node works for, and what it ignored of other runs (no ROS needed).

    ``run_id`` '' = not known yet (:meth:`adopt` sets it).  :meth:`accept` returns True for a
    message of this run, False for another run's (counted per run; ``log`` gets a warning the
    first time a run is seen) and None while the node's own run is not known yet.
    """

    def __init__(self, node_name: str, run_id: str = "", log=None):
        self.node_name = node_name
        self.run_id = str(run_id or "")
        self.log = log
        self.foreign: dict[str, int] = {}        # other run id -> messages ignored

    def adopt(self, run_id: str) -> bool:
        """Work for ``run_id`` if no run is set yet; True if it is (now) this node's run."""
        if not self.run_id:
            self.run_id = str(run_id)
        return self.run_id == str(run_id)

    def accept(self, topic: str, run_id: str) -> bool | None:
        run_id = str(run_id)
        if not self.run_id:
            return None
        if run_id == self.run_id:
            return True
        if run_id not in self.foreign:
            self.foreign[run_id] = 0
            if self.log is not None:
                self.log(f"ignoring the messages of another run on this ROS domain: run {run_id or '(no run id)'} "
                         f"(first on {topic}); this node works for run {self.run_id}")
        self.foreign[run_id] += 1
        return False

    @property
    def ignored(self) -> int:
        """Messages of other runs ignored so far."""
        return sum(self.foreign.values())

    def describe(self) -> str:
        """'' or e.g. '12 message(s) of 1 other run(s) ignored (3f0c...: 12)'."""
        if not self.foreign:
            return ""
        runs = ", ".join(f"{r or '(no run id)'}: {n}" for r, n in self.foreign.items())
        return f"{self.ignored} message(s) of {len(self.foreign)} other run(s) ignored ({runs})"


def declare_scenario_parameters(node) -> None:
    """The scenario and its overrides, as for ``vrbi simulate`` (defaults: the scenario's own values)."""
    from rclpy.parameter import Parameter

    declare(node, "scenario", "moving_train", "scenario: bundled name (moving_train, resting_car) or YAML path")
    declare(node, "record", "", "ground-motion record (bundled name or file); '' = the scenario's")
    declare(node, "pga_lateral_gal", -1.0, "lateral PGA the record is scaled to; -1 = the scenario's",
            unit="gal", low=-1.0, high=2000.0)
    declare(node, "direction", "", "excitation direction; '' = the scenario's",
            constraints="'', 'lateral' or 'bidirectional'")
    declare(node, "speed_kmh", -1.0, "train speed; -1 = the scenario's", unit="km/h", low=-1.0, high=600.0)
    declare(node, "cars", 0, "number of cars; 0 = the scenario's", unit="-", low=0, high=64)
    declare(node, "duration_s", -1.0, "simulated duration; 0 = automatic, -1 = the scenario's",
            unit="s", low=-1.0, high=100000.0)
    declare(node, "excitation", "", "ground motion by zone, as JSON (the fields of ExcitationConfig: model, "
            "apparent_velocity_m_s, left_roadbed, left_bearing, right_bearing, right_roadbed); '' = the scenario's",
            constraints='e.g. {"model": "fixed-approaches"}')
    declare(node, "fade_in_s", -1.0, "fade-in of the ground motion from the start; -1 = the scenario's",
            unit="s", low=-1.0, high=60.0)
    declare(node, "ormsby_corners_hz", Parameter.Type.DOUBLE_ARRAY,
            "Ormsby band-pass corners f1 < f2 < f3 < f4; unset = the scenario's (the record's)", unit="Hz")
    declare(node, "baseline_order", -1, "baseline-correction order 0..3; -1 = the scenario's (the record's)",
            unit="-", low=-1, high=3)
    declare(node, "vehicle", "", "vehicle preset (shinkansen300, paper) or vehicle YAML path; '' = the scenario's")
    declare(node, "criteria", "", "limits of the running-safety criteria, as JSON (fields of CriteriaConfig: yq, "
            "wheel_yq, wheel_yq_window_m, yq_duration, yq_duration_time_s, unloading, lift_off; those not given "
            "keep the scenario's); '' = the scenario's", constraints='e.g. {"yq": 1.2, "unloading": 0.8}')


def scenario_from_parameters(node):
    """The :class:`ScenarioConfig` the parameters describe; ConfigError (a ValueError) names the
    field or parameter that is wrong."""
    from vrbi_ros.engine.config import ConfigError
    from vrbi_ros.engine.studies.scenario import load_scenario

    p = {name: node.get_parameter(name).value for name in
         ("scenario", "record", "pga_lateral_gal", "direction", "speed_kmh", "cars", "duration_s")}
    if p["direction"] not in ("", "lateral", "bidirectional"):
        raise ConfigError(f"parameter direction: expected '', 'lateral' or 'bidirectional', got {p['direction']!r}")
    for name in ("pga_lateral_gal", "speed_kmh", "duration_s"):
        if not math.isfinite(p[name]):
            raise ConfigError(f"parameter {name}: must be finite, got {p[name]}")
    sc = load_scenario(p["scenario"])
    return sc.with_overrides(**_vehicle_overrides(node, sc), record=p["record"] or None,
                             pga_lateral_gal=p["pga_lateral_gal"] if p["pga_lateral_gal"] >= 0 else None,
                             direction=p["direction"] or None,
                             speed_kmh=p["speed_kmh"] if p["speed_kmh"] >= 0 else None,
                             cars=p["cars"] or None,
                             duration_s=p["duration_s"] if p["duration_s"] >= 0 else None,
                             **_processing_overrides(node))


def criteria_parameter(criteria) -> str:
    """The ``criteria`` parameter's value for a :class:`CriteriaConfig` (JSON of its fields)."""
    import dataclasses
    import json

    return json.dumps(dataclasses.asdict(criteria), sort_keys=True)


def _vehicle_overrides(node, sc) -> dict:
    """Overrides from the parameters vehicle and criteria (empty ones give none); ConfigError
    naming the parameter."""
    import dataclasses
    import json

    from vrbi_ros.engine.config import ConfigError, from_mapping
    from vrbi_ros.engine.criteria import CriteriaConfig
    from vrbi_ros.engine.vehicle import vehicle_path

    out = {}
    vehicle = node.get_parameter("vehicle").value
    if vehicle:
        try:
            vehicle_path(vehicle)
        except ConfigError as exc:
            raise ConfigError(f"parameter vehicle: {exc}") from None
        out["vehicle"] = vehicle
    text = node.get_parameter("criteria").value
    if text:
        try:
            mapping = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"parameter criteria: not JSON ({exc}): {text!r}") from None
        if not isinstance(mapping, dict):
            raise ConfigError(f"parameter criteria: expected a JSON object, got {text!r}")
        merged = {**dataclasses.asdict(sc.criteria), **mapping}
        out["criteria"] = dataclasses.asdict(from_mapping(CriteriaConfig, merged, source="parameter criteria"))
    return out


def excitation_parameter(excitation) -> str:
    """The ``excitation`` parameter's value for an :class:`ExcitationConfig` (JSON of its fields)."""
    import dataclasses
    import json

    return json.dumps(dataclasses.asdict(excitation), sort_keys=True)


def _processing_overrides(node) -> dict:
    """Overrides from the parameters excitation, fade_in_s, ormsby_corners_hz and baseline_order
    (those left at their defaults give none)."""
    import dataclasses
    import json

    from rclpy.exceptions import ParameterUninitializedException

    from vrbi_ros.engine.config import ConfigError, from_mapping
    from vrbi_ros.engine.excitation import ExcitationConfig

    out = {}
    text = node.get_parameter("excitation").value
    if text:
        try:
            mapping = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"parameter excitation: not JSON ({exc}): {text!r}") from None
        if not isinstance(mapping, dict):
            raise ConfigError(f"parameter excitation: expected a JSON object, got {text!r}")
        exc = from_mapping(ExcitationConfig, mapping, source="parameter excitation")   # names a bad key
        out["excitation"] = dataclasses.asdict(exc)
    fade = node.get_parameter("fade_in_s").value
    if not math.isfinite(fade):
        raise ConfigError(f"parameter fade_in_s: must be finite, got {fade}")
    if fade >= 0:
        out["fade_in_s"] = fade
    try:
        corners = node.get_parameter("ormsby_corners_hz").value
    except ParameterUninitializedException:
        corners = None
    if corners is not None and len(corners):
        out["ormsby_corners_hz"] = tuple(float(c) for c in corners)
    order = node.get_parameter("baseline_order").value
    if order >= 0:
        out["baseline_order"] = int(order)
    return out


def run_info_for(sim, run_id: str, run_name: str = ""):
    """The RunInfo message of ``sim`` (a Simulation): PGAs as scaled and aligned for the run."""
    from vrbi_ros import __version__
    from vrbi_ros.io.messages import run_info_msg

    acc = sim.motion.acc                       # (n, 3) engine frame: y up, z lateral
    return run_info_msg(run_id, sim.scenario, pga_lateral_gal=float(abs(acc[:, 2]).max() / GAL),
                        pga_vertical_gal=float(abs(acc[:, 1]).max() / GAL), duration_s=sim.t_end,
                        software_version=__version__, span_m=sim.tb_cfg.bridge.span,
                        vehicle=sim.car.config.name, run_name=run_name)


def create_drained_subscription(node, msg_type, topic: str, callback, qos, *, raw: bool = False,
                                with_info: bool = False, limit: int = DRAIN_LIMIT):
    """``node.create_subscription`` whose callback, after the message the executor took, takes
    the messages already queued on the subscription too (at most ``limit`` in all, in order)
    and hands each to ``callback`` (``callback(msg)``, or ``callback(msg, info)`` with
    ``with_info``): a backlog costs one executor wake-up instead of one per message."""
    holder = []

    def more():
        sub = holder[0]
        for _ in range(max(0, int(limit) - 1)):
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                return
            yield got

    if with_info:
        def drained(msg, info):
            callback(msg, info)
            for m, i in more():
                callback(m, i)
    else:
        def drained(msg):
            callback(msg)
            for m, _ in more():
                callback(m)
    sub = node.create_subscription(msg_type, topic, drained, qos, raw=raw)
    holder.append(sub)
    return sub


def spin_ready(executor, timeout_sec: float, limit: int = 1000) -> int:
    """Wait at most ``timeout_sec`` for a callback to be ready, then run it and every other one
    ready by now (at most ``limit``); returns how many ran.  As ``spin_once`` for the first."""
    from rclpy.executors import ShutdownException, TimeoutException

    ran = 0
    timeout = timeout_sec
    while ran < limit:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=timeout)
        except (TimeoutException, ShutdownException):
            break
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        handler.result()
        ran += 1
        timeout = 0.0
    return ran


def events_executor():
    """rclpy's C++ events executor (``rclpy.experimental.EventsExecutor``) where this rclpy has it,
    else a ``SingleThreadedExecutor``.  The streaming nodes (publisher, solver, monitor) wake for
    every message; the Python executor rebuilds its wait set in Python on each wake-up, which at
    200 samples a second cost the publisher alone about a quarter of a core (rate 1, py-spy: 43 %
    of its samples in ``_wait_for_ready_callbacks``).  With the events executor (and the other
    changes of that afternoon) the publisher took 0.14 instead of 0.28 of a core, the monitor 0.24
    instead of 0.39 (docs/benchmarks.md, 2026-12-16 afternoon).  The sinks keep the Python
    executor: they take backlogs (:func:`spin_ready`), which the events executor does not offer."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:                                  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    return EventsExecutor()


def run_node(node_class, args=None, *, flush_timeout_s: float = 10.0) -> int:
    """Run one node in its own process; returns the exit status (see above).

    With the parameter ``exit_when_done`` true (the default) the node exits when its part of the
    run is over, after every matched subscriber has acknowledged what it sent.  The launcher sets
    it false: the nodes then stay up (serving their transient-local history and any repair) until
    the launcher has seen the whole run arrive and stops them with SIGINT.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from vrbi_ros.nodes.qos import use_fastdds_profiles

    name = getattr(node_class, "NODE_NAME", node_class.__name__)
    use_fastdds_profiles()                       # quick discovery and repair (vrbi_ros.nodes.qos)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    received: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: received.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        try:
            node = node_class()
            exit_when_done = declare(node, "exit_when_done", True, "exit when the node's part of the run "
                                     "is over (false: stay up until SIGINT / SIGTERM, as under the launcher)")
        except (ValueError, FileNotFoundError, ParameterException) as exc:   # ConfigError is a ValueError
            print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
            return 2
        period = float(getattr(node, "SPIN_PERIOD_S", 0.0) or 0.0)
        executor = SingleThreadedExecutor() if period > 0 else events_executor()
        executor.add_node(node)
        while not received and not (node.done and exit_when_done):
            if period > 0:                       # a sink: take whatever is ready, then sleep
                spin_ready(executor, 0.1)
                if not node.done:
                    time.sleep(period)
            else:
                executor.spin_once(timeout_sec=0.1)
        if not received:
            node.flush(flush_timeout_s)
            return int(node.exit_code)
        if not node.done:                        # interrupted mid-run: end the streams first
            node.abort(f"aborted: {name}: {signal.Signals(received[0]).name}")
            node.flush(min(flush_timeout_s, 2.0))
            return 128 + received[0]
        # stopped after the run: what is still unacknowledged goes to slow readers first (e.g. a
        # `vrbi monitor` watching at maximum speed, which the flow control does not wait for)
        node.flush(min(flush_timeout_s, 5.0))
        return int(node.exit_code)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def wait_all_acked(publishers, timeout_s: float) -> bool:
    """Wait until every matched subscriber has acknowledged everything the publishers sent (at
    most ``timeout_s`` [s] in all); True when all did."""
    import time

    from rclpy.duration import Duration

    deadline = time.monotonic() + float(timeout_s)
    ok = True
    for p in publishers:
        if p is None:
            continue
        left = max(0.0, deadline - time.monotonic())
        ok = p.wait_for_all_acked(Duration(seconds=left)) and ok
    return ok
