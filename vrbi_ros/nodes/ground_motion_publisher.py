"""Node ``ground_motion_publisher``: the processed, aligned ground motion as a paced stream.

Publishes
    ``/vrbi/run_info`` (RunInfo, latched) once at start;
    ``/vrbi/ground_motion`` (GroundMotion) samples seq 0 .. n_steps, sample i at t = i dt;
    ``/vrbi/end_of_stream`` (EndOfStream, topic ``/vrbi/ground_motion``) after the last one.
Subscribes
    ``/vrbi/bridge_state`` (the solver's output: its seq acknowledges the sample of that seq);
    ``/vrbi/end_of_stream`` (to stop if the solver ends its streams early).

The samples are exactly those the engine's batch run uses: ``Simulation(scenario).motion``
(record read, processed, scaled and aligned by the engine) in the main fields and, unless the
excitation is uniform, every ground zone's motion (``Simulation.zone_sample``) in the zone
arrays (empty under a uniform excitation: every zone moves with the main fields).

Flow control - a bounded in-flight window
-----------------------------------------
Sample i is sent only when ``i <= acked + window``, where ``acked`` is the highest seq of the
solver's BridgeState seen (the solver publishes one per sample it has stepped).  At most
``window`` samples are therefore queued ahead of the solver, whatever the solver's speed, so
the reliable KEEP_ALL queues stay bounded (far below Fast DDS' 5000-sample limit) and nothing
is dropped or overwritten.  On top of that:

* ``rate > 0``: sample i is also not sent before ``t0 + i dt / rate`` (wall clock), with t0 the
  moment the solver has answered sample 0 (so its start-up, building the model, is not counted);
  a solver slower than the rate paces the stream instead (a warning says so once);
* ``rate = 0``: as fast as the solver consumes (the window alone paces it);
* ``window = 0``: no flow control (the rate alone; use only without a solver, or with a
  solver known to be faster than the rate).

Sending is triggered by each acknowledgement and by a timer (the rate clock).
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from vrbi_msgs.msg import BridgeState, EndOfStream, GroundMotion, RunInfo

from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.io.messages import end_of_stream_msg, ground_motion_to_msg, make_run_id
from vrbi_ros.nodes import declare, declare_scenario_parameters, run_info_for, run_node, scenario_from_parameters
from vrbi_ros.nodes.qos import (BRIDGE_STATE, CONTACT_FORCES, END_OF_STREAM, END_OF_STREAM_QOS, GROUND_MOTION,
                                LATCHED_QOS, RUN_INFO, STREAM_QOS)


class GroundMotionPublisher(Node):
    """Publishes the ground motion of one scenario run, flow-controlled by the solver's answers."""

    NODE_NAME = "ground_motion_publisher"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        declare_scenario_parameters(self)
        self.rate = declare(self, "rate", 1.0, "speed of the stream: rate x real time; 0 = as fast as the "
                            "solver consumes", unit="-", low=0.0, high=10000.0)
        self.window = declare(self, "window", 32, "samples in flight ahead of the solver's acknowledgement; "
                              "0 = no flow control", unit="samples", low=0, high=1000)
        run_id = declare(self, "run_id", "", "identifier of the run; '' = <scenario>_<record>_<pga>gal_<UTC time>")
        scenario = scenario_from_parameters(self)
        self.sim = Simulation(scenario)          # the engine's aligned motion and step count
        self.n_steps = self.sim.n_steps
        self.dt = self.sim.dt
        self.zoned = not scenario.excitation.is_uniform   # publish the zones' samples too
        self.run_id = run_id or make_run_id(scenario.name, scenario.record, scenario.pga_lateral_gal)
        self.done = False
        self.exit_code = 0
        self._next = 0                           # seq of the next sample to send
        self._acked = -1                         # highest seq the solver has answered
        self._t0: float | None = None            # wall time [s] of sample 0 on the rate clock
        self._warned_slow = False

        self._run_info_pub = self.create_publisher(RunInfo, RUN_INFO, LATCHED_QOS)
        self._motion_pub = self.create_publisher(GroundMotion, GROUND_MOTION, STREAM_QOS)
        self._eos_pub = self.create_publisher(EndOfStream, END_OF_STREAM, END_OF_STREAM_QOS)
        self._run_info_pub.publish(run_info_for(self.sim, self.run_id))
        self.create_subscription(BridgeState, BRIDGE_STATE, self._on_ack, STREAM_QOS)
        self.create_subscription(EndOfStream, END_OF_STREAM, self._on_end_of_stream, END_OF_STREAM_QOS)
        period = max(0.001, self.dt / self.rate) if self.rate > 0 else 0.05
        self._timer = self.create_timer(period, self._pump)
        pace = f"{self.rate:g} x real time" if self.rate > 0 else "as fast as the solver consumes"
        self.get_logger().info(f"run {self.run_id}: {self.n_steps + 1} samples of {self.dt} s, {pace}, "
                               f"window {self.window or 'off'}, excitation {scenario.excitation.label()}")

    # ------------------------------------------------------------------ callbacks
    def _on_ack(self, msg: BridgeState) -> None:
        if msg.seq > self._acked:
            if self._acked < 0 and self._t0 is None:
                self._t0 = time.monotonic()      # the rate clock starts when the solver answers sample 0
            self._acked = int(msg.seq)
            self._pump()

    def _on_end_of_stream(self, msg: EndOfStream) -> None:
        if msg.topic in (CONTACT_FORCES, BRIDGE_STATE) and msg.reason != "completed" and not self.done:
            self.get_logger().error(f"the solver ended {msg.topic} early ({msg.reason}); stopping")
            self._finish(f"aborted: {self.NODE_NAME}: the solver ended its streams early")

    def _pump(self) -> None:
        """Send every sample the window and the rate clock allow now."""
        if self.done:
            return
        now = time.monotonic()
        while self._next <= self.n_steps:
            i = self._next
            if self.window and i > self._acked + self.window:
                if self.rate > 0 and self._t0 is not None and not self._warned_slow \
                        and now > self._t0 + i * self.dt / self.rate + 1.0:
                    self._warned_slow = True
                    self.get_logger().warning(f"the solver is slower than {self.rate:g} x real time; "
                                              "the stream follows the solver")
                break
            if self.rate > 0 and i > 0:
                if self._t0 is None:
                    if self.window:
                        break                    # wait for the solver's answer to sample 0
                    self._t0 = now
                if now < self._t0 + i * self.dt / self.rate:
                    break
            acc, vel, disp = self.sim.ground_sample(i)
            zones = self.sim.zone_sample(i) if self.zoned else None
            self._motion_pub.publish(ground_motion_to_msg(i, i * self.dt, acc, vel, disp, zones))
            self._next = i + 1
        if self._next > self.n_steps:
            self._finish("completed")

    # ------------------------------------------------------------------ lifecycle
    def _finish(self, reason: str) -> None:
        sent = self._next
        self._eos_pub.publish(end_of_stream_msg(GROUND_MOTION, sent - 1, sent, max(0, sent - 1) * self.dt, reason))
        self._timer.cancel()
        self.done = True
        self.get_logger().info(f"sent {sent} samples: {reason}")

    def abort(self, reason: str) -> None:
        """End the stream now (EndOfStream with ``reason``)."""
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        """Wait until every subscriber has acknowledged everything sent (at most ``timeout_s``)."""
        from rclpy.duration import Duration

        return all(p.wait_for_all_acked(Duration(seconds=timeout_s))
                   for p in (self._motion_pub, self._eos_pub, self._run_info_pub))


def main(args=None) -> int:
    return run_node(GroundMotionPublisher, args)


if __name__ == "__main__":
    sys.exit(main())
