"""Node ``vrbi_solver``: one step of the coupled train-track-bridge engine per ground sample.

Subscribes
    ``/vrbi/run_info`` (latched; checked against the solver's own scenario before any step),
    ``/vrbi/ground_motion`` (the stream it steps on), ``/vrbi/end_of_stream``.
Publishes, for every sample seq i (i = 0 is the static state at t = 0)
    ``/vrbi/contact_forces`` (ContactForces, seq i) and ``/vrbi/bridge_state`` (BridgeState,
    seq i - also the acknowledgement the ground-motion publisher's flow control waits for), the
    answers to one GroundMotionBatch as one batch on each (:mod:`vrbi_ros.nodes.streams`);
    then an EndOfStream for each of the two streams, ``/diagnostics`` (status of the solver).

Run identity: the solver works for the run of its parameter ``run_id`` (the launcher's UUID), or
- with ``run_id`` '' - for the run of the first RunInfo it receives; messages of any other run
(another launch on the same ROS domain) are ignored and counted (a warning names the run, the
diagnostics carry ``foreign_messages``), and its own messages carry the run's ``run_id``.

The sequence is checked strictly: the samples must arrive as seq 0, 1, 2, ... .  A gap (a lost
sample) or a reordering is an error: the solver logs it, publishes an ERROR diagnostic and
EndOfStreams with ``reason = "error: vrbi_solver: sequence gap on ..."``, and stops (exit
status 1) - it never skips a sample.  So do a RunInfo that does not describe the solver's own scenario, a
sample whose time is not seq x dt, and more samples than the run has.

The solver builds its :class:`Simulation` from the same scenario parameters as the publisher
(:func:`vrbi_ros.nodes.declare_scenario_parameters`) and steps it with the received samples:
the numbers are those of the engine's batch run ``Simulation(scenario).run()``.  Under a
non-uniform excitation (RunInfo ``excitation`` other than uniform) each sample carries the
ground zones' motion and the solver steps with it; a sample without it is an error then
(``Simulation.step`` refuses one motion for every zone).
"""

from __future__ import annotations

import sys
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from vrbi_msgs.msg import EndOfStream, GroundMotion, RunInfo

from vrbi_ros.engine.integration.kernels import compile_all
from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.io.messages import (SequenceChecker, SequenceError, bridge_state_to_msg, contact_forces_to_msg,
                                  diagnostic_status, end_of_stream_msg, ground_motion_from_msg, time_to_stamp)
from vrbi_ros.nodes import (RunFilter, declare, declare_run_id, declare_scenario_parameters, run_info_for, run_node,
                            scenario_from_parameters, wait_all_acked)
from vrbi_ros.nodes.qos import (BRIDGE_STATE, CONTACT_FORCES, DIAGNOSTICS, DIAGNOSTICS_QOS, END_OF_STREAM,
                                END_OF_STREAM_QOS, GROUND_MOTION, LATCHED_QOS, RUN_INFO, keep_all)
from vrbi_ros.nodes.streams import BatchPublisher, subscribe_stream

_RUN_INFO_FLOATS = ("pga_lateral_gal", "pga_vertical_gal", "speed_kmh", "dt_s", "duration_s")
_RUN_INFO_EXACT = ("scenario", "record", "cars", "direction", "excitation", "excitation_json", "vehicle",
                   "criteria_json")


class VrbiSolver(Node):
    """Steps the engine once per GroundMotion sample and publishes contact forces and bridge state."""

    NODE_NAME = "vrbi_solver"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        declare_scenario_parameters(self)
        period = declare(self, "diagnostics_period_s", 1.0, "period of the /diagnostics status",
                         unit="s", low=0.05, high=3600.0)
        self.runs = RunFilter(self.NODE_NAME, declare_run_id(self), self.get_logger().warning)
        self.sim = Simulation(scenario_from_parameters(self))
        # the compiled kernels loaded (or compiled) now, not in the first steps, whose samples
        # would otherwise wait 0.2 s (p99 latency at rate 1: 128 ms with the load in step 1)
        self._kernels_s = compile_all()
        self.n_steps = self.sim.n_steps
        self.dt = self.sim.dt
        self.expected_info = run_info_for(self.sim, "")
        self.done = False
        self.exit_code = 0
        self.reason = ""
        self.checker = SequenceChecker(GROUND_MOTION)
        self._pending: deque = deque()           # samples received before the RunInfo
        self._pending_eos: list = []             # EndOfStreams received before it
        self._run_info_ok = False
        self._upstream_total: int | None = None  # total_count of the publisher's EndOfStream
        self._upstream_reason = ""
        self._last_time = 0.0
        self._step_wall = 0.0

        # the answers to one GroundMotionBatch go out as one batch per stream (nodes.streams)
        self._forces_pub = BatchPublisher(self, CONTACT_FORCES)
        self._bridge_pub = BatchPublisher(self, BRIDGE_STATE)
        self._eos_pub = self.create_publisher(EndOfStream, END_OF_STREAM, END_OF_STREAM_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.create_subscription(RunInfo, RUN_INFO, self._on_run_info, keep_all(LATCHED_QOS))
        self.create_subscription(EndOfStream, END_OF_STREAM, self._on_end_of_stream, keep_all(END_OF_STREAM_QOS))
        subscribe_stream(self, GROUND_MOTION, self._on_ground_motion, on_batch_end=self._flush,
                         on_bad_batch=self._on_bad_batch)
        self._timer = self.create_timer(period, self._publish_diagnostics)
        self.get_logger().info(f"ready: {self.sim.scenario.name}, {self.sim.scenario.cars} car(s), "
                               f"{self.n_steps} steps of {self.dt} s, excitation {self.sim.excitation.label()}; "
                               f"set-up {self.sim.setup_s:.2f} s (cache {self.sim.cache_status}), "
                               f"compiled kernels {self._kernels_s:.2f} s")

    # ------------------------------------------------------------------ callbacks
    @property
    def run_id(self) -> str:
        """The run this solver works for ('' until known)."""
        return self.runs.run_id

    def _on_run_info(self, msg: RunInfo) -> None:
        if self.done:
            return
        self.runs.adopt(msg.run_id)
        if not self.runs.accept(RUN_INFO, msg.run_id) or self._run_info_ok:
            return
        wrong = [f"{k} {getattr(msg, k)!r} (solver: {getattr(self.expected_info, k)!r})" for k in _RUN_INFO_EXACT
                 if getattr(msg, k) != getattr(self.expected_info, k)]
        wrong += [f"{k} {getattr(msg, k)!r} (solver: {getattr(self.expected_info, k)!r})" for k in _RUN_INFO_FLOATS
                  if abs(getattr(msg, k) - getattr(self.expected_info, k)) > 1e-9 * max(1.0, abs(getattr(msg, k)))]
        if wrong:
            self._fail("run_info does not describe the solver's scenario: " + "; ".join(wrong))
            return
        self._run_info_ok = True
        pending, self._pending = self._pending, deque()
        for m in pending:                        # received before the run was known: keep this run's
            if not self.done and self.runs.accept(GROUND_MOTION, m.run_id):
                self._consume(m)
        eos, self._pending_eos = self._pending_eos, []
        self._flush()
        for m in eos:
            self._on_end_of_stream(m)

    def _on_ground_motion(self, msg: GroundMotion) -> None:
        if self.done:
            return
        if self.runs.accept(GROUND_MOTION, msg.run_id) is False:
            return
        if not self._run_info_ok:
            self._pending.append(msg)
            return
        self._consume(msg)

    def _on_bad_batch(self, reason: str, run_id: str) -> None:
        if not self.done and self.runs.accept(GROUND_MOTION, run_id) is not False:
            self._fail(reason)

    def _flush(self) -> None:
        """Send the answers collected from one batch of samples."""
        self._forces_pub.flush()
        self._bridge_pub.flush()

    def _on_end_of_stream(self, msg: EndOfStream) -> None:
        if not self._run_info_ok:                # the run (and its RunInfo) first
            self._pending_eos.append(msg)
            return
        if not self.runs.accept(END_OF_STREAM, msg.run_id):
            return
        if msg.topic != GROUND_MOTION or self.done or self._upstream_total is not None:
            return
        self._upstream_total, self._upstream_reason = int(msg.total_count), msg.reason
        self._maybe_finish()

    # ------------------------------------------------------------------ stepping
    def _consume(self, msg: GroundMotion) -> None:
        try:
            self.checker.check(msg.seq)
        except SequenceError as exc:
            self._fail(str(exc))
            return
        i = int(msg.seq)
        if i > self.n_steps:
            self._fail(f"sample seq {i} beyond the run's last step {self.n_steps}")
            return
        if abs(msg.time_s - i * self.dt) > 1e-9 * max(1.0, i * self.dt):
            self._fail(f"sample seq {i} has time {msg.time_s!r} s, expected {i * self.dt!r} s (seq x dt)")
            return
        t0 = time.perf_counter()
        try:
            result = self.sim.initial_result() if i == 0 else self.sim.step(ground_motion_from_msg(msg))
        except ValueError as exc:                # zone arrays missing or malformed
            self._fail(f"sample seq {i}: {exc}")
            return
        self._step_wall += time.perf_counter() - t0
        self._forces_pub.publish(contact_forces_to_msg(i, result.time_s, result.vertical_force,
                                                       result.lateral_force, result.wheelset_x, run_id=self.run_id))
        self._bridge_pub.publish(bridge_state_to_msg(i, result.time_s, result.bridge, run_id=self.run_id))
        self._last_time = result.time_s
        if i == 0:
            self._publish_diagnostics()
        self._maybe_finish()

    def _maybe_finish(self) -> None:
        """End when the last step is done, or when the publisher's stream ended and all of it is
        stepped (an upstream reason other than "completed" is passed on unchanged)."""
        stepped = self.checker.count
        if self.done:
            return
        if stepped == self.n_steps + 1:
            self._finish("completed")
        elif self._upstream_total is not None and stepped >= self._upstream_total:
            if self._upstream_reason == "completed":
                self._fail(f"the ground motion ended after {stepped} of {self.n_steps + 1} samples")
            else:
                self._finish(self._upstream_reason)

    # ------------------------------------------------------------------ lifecycle
    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self.exit_code = 1
        self._finish(f"error: {self.NODE_NAME}: {reason}")

    def _finish(self, reason: str) -> None:
        self.reason = reason
        n = self.checker.count
        self._flush()                            # every answer before the streams' ends
        for topic in (CONTACT_FORCES, BRIDGE_STATE):
            self._eos_pub.publish(end_of_stream_msg(topic, n - 1, n, self._last_time, reason, run_id=self.run_id))
        self._timer.cancel()
        self.done = True
        self._publish_diagnostics()
        log = self.get_logger().info if reason == "completed" else self.get_logger().warning
        ignored = self.runs.describe()
        log(f"stepped {n} samples ({self._step_wall:.1f} s in the engine): {reason}" + (f"; {ignored}" if ignored else ""))
        if reason == "completed":
            self.sim.save_setup()                # the windows this run made, for the next run (after the streams end)

    def _publish_diagnostics(self) -> None:
        n = self.checker.count
        if self.done:
            level = DiagnosticStatus.OK if self.reason == "completed" else DiagnosticStatus.ERROR
            message = self.reason
        else:
            level = DiagnosticStatus.OK
            message = f"stepping: {n} of {self.n_steps + 1} samples" if n else "waiting for the ground motion"
        status = diagnostic_status(f"vrbi: {self.NODE_NAME}", level, message, self.run_id, {
            "samples_stepped": n, "samples_total": self.n_steps + 1, "simulated_time_s": self._last_time,
            "engine_wall_time_s": self._step_wall, "dt_s": self.dt,
            "setup_s": self.sim.setup_s, "setup_cache": self.sim.cache_status,
            "excitation": self.sim.excitation.label(), "foreign_messages": self.runs.ignored})
        self._diag_pub.publish(DiagnosticArray(header=_header(self._last_time), status=[status]))

    def abort(self, reason: str) -> None:
        """End the streams now (EndOfStream with ``reason``)."""
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        """Wait until every subscriber has acknowledged everything sent (at most ``timeout_s``)."""
        return wait_all_acked((self._forces_pub, self._bridge_pub, self._eos_pub, self._diag_pub), timeout_s)


def _header(time_s: float):
    from std_msgs.msg import Header

    return Header(stamp=time_to_stamp(time_s), frame_id="")


def main(args=None) -> int:
    return run_node(VrbiSolver, args)


if __name__ == "__main__":
    sys.exit(main())
