"""Node ``ground_motion_publisher``: the processed, aligned ground motion as a paced stream.

Publishes
    ``/vrbi/run_info`` (RunInfo, latched) once at start;
    ``/vrbi/ground_motion`` (GroundMotion) samples seq 0 .. n_steps, sample i at t = i dt, in
    batches (GroundMotionBatch, :mod:`vrbi_ros.nodes.streams`): the samples released at one
    moment (by the rate clock and the window) go in one message of at most ``batch`` samples;
    ``/vrbi/end_of_stream`` (EndOfStream, topic ``/vrbi/ground_motion``) after the last one.
Subscribes
    ``/vrbi/bridge_state`` (the solver's output: its seq acknowledges the sample of that seq);
    ``/vrbi/sink_report`` (each sink's ``acked_seq``: the samples it has written, see below);
    ``/vrbi/end_of_stream`` (to stop if the solver ends its streams early).

Every message carries the run's ``run_id`` (parameter ``run_id``; '' = a fresh UUID) and only
this run's answers count: another run's solver or sinks on the same domain are ignored (and
counted, :class:`vrbi_ros.nodes.RunFilter`).

The samples are exactly those the engine's batch run uses: ``Simulation(scenario).motion``
(record read, processed, scaled and aligned by the engine; the publisher takes it from
``Simulation(scenario, build=False)``, which plans the run without assembling the structure or
its inverse: the same arrays, bit for bit) in the main fields and, unless the
excitation is uniform, every ground zone's motion (``Simulation.zone_sample``) in the zone
arrays (empty under a uniform excitation: every zone moves with the main fields).

Flow control - a bounded in-flight window
-----------------------------------------
Sample i is sent only when ``i <= acked + window``, where ``acked`` is the highest seq of the
solver's BridgeState seen (the solver publishes one per sample it has stepped), and, for every
sink named in the parameter ``sinks`` (``mcap_recorder,rerun_logger`` under the launcher),
``i <= acked_seq + sink_window`` with that sink's ``acked_seq`` (SinkReport: every stream
written up to that seq).  At most ``window`` samples are therefore queued ahead of the solver
and at most ``sink_window`` ahead of the slowest sink, whatever their speed, so the reliable
KEEP_ALL queues stay bounded (far below Fast DDS' 5000-sample limit) and nothing is dropped or
overwritten: a sink that cannot keep up slows the run down.  The sinks' window is the larger
(default 1024 samples, 5 s of ground motion at dt 0.005 s, against 128 for the solver): a sink
runs at a lower scheduling priority (niceness 10 under ``vrbi launch``) and catches up when
the cores have time, and its start-up or a burst of its own work must not hold the samples
back (with one window of 128 for both, a Rerun logger busy for 0.6 s at the start held samples
128-237 of a rate-1 run for up to 56 ms).  A sink whose final report says it stopped (outcome
other than "complete") ends the stream (reason ``aborted: ground_motion_publisher: sink <name> stopped: ...``).  On top of that:

* ``rate > 0``: sample i is also not sent before ``t0 + i dt / rate`` (wall clock), with t0 the
  moment the solver has answered sample 0 (so its start-up, building the model, is not counted)
  or, with the parameter ``start_on`` naming a stream (``/vrbi/wheelset_safety`` under the
  launcher), the moment that stream's sample 0 of this run arrives: the whole chain publisher ->
  solver -> monitor has then matched and answered.  Why: a reader that matches its writer late
  (discovery finishing at different moments on the two sides, up to the participants' 0.5 s
  announcement period, :data:`~vrbi_ros.nodes.qos.FASTDDS_PROFILES_XML`) gets what it missed in one burst, and every sample sent meanwhile waits for it: a
  monitor that matched the solver 0.4 s late made the first ~80 samples' latency 0.1-0.4 s at
  rate 1.  Sample 0 itself still waits for the discovery (the first sample of a live feed);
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
from vrbi_msgs.msg import EndOfStream, RunInfo, SinkReport

from vrbi_ros.engine.studies.simulate import Simulation
from vrbi_ros.io.messages import (cdr_batch_header, cdr_stream_header, end_of_stream_msg, ground_motion_to_msg,
                                  make_run_id, new_run_id)
from vrbi_ros.nodes import (RunFilter, declare, declare_run_id, declare_scenario_parameters, run_info_for, run_node,
                            scenario_from_parameters, wait_all_acked)
from vrbi_ros.nodes.qos import (BRIDGE_STATE, CONTACT_FORCES, DEFAULT_SINK_WINDOW, DEFAULT_WINDOW, END_OF_STREAM,
                                END_OF_STREAM_QOS, GROUND_MOTION, LATCHED_QOS, RUN_INFO, SINK_REPORT, SINK_REPORT_QOS,
                                STREAM_QOS, STREAMS, keep_all, topic_types)
from vrbi_ros.nodes.streams import BATCH_LIMIT, BatchPublisher


class GroundMotionPublisher(Node):
    """Publishes the ground motion of one scenario run, flow-controlled by the solver's answers."""

    NODE_NAME = "ground_motion_publisher"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        declare_scenario_parameters(self)
        self.rate = declare(self, "rate", 1.0, "speed of the stream: rate x real time; 0 = as fast as the "
                            "solver consumes", unit="-", low=0.0, high=10000.0)
        self.window = declare(self, "window", DEFAULT_WINDOW, "samples in flight ahead of the solver's acknowledgement; "
                              "0 = no flow control", unit="samples", low=0, high=1000)
        self.batch = declare(self, "batch", 16, "samples per GroundMotionBatch at most: the samples the rate "
                             "clock and the window release at one moment go out in one message", unit="samples",
                             low=1, high=BATCH_LIMIT)
        run_id = declare_run_id(self)
        run_name = declare(self, "run_name", "", "readable name of the run; '' = <scenario>_<record>_<pga>gal_<UTC time>")
        self.start_on = declare(self, "start_on", "", "stream whose sample 0 of this run starts the rate clock "
                                "(e.g. /vrbi/wheelset_safety: the end of the chain has answered); '' = the "
                                "solver's BridgeState")
        self.sink_window = declare(self, "sink_window", DEFAULT_SINK_WINDOW, "samples in flight ahead of the "
                                   "slowest sink's acked_seq (see sinks); 0 = no flow control by the sinks",
                                   unit="samples", low=0, high=4096)
        sinks = declare(self, "sinks", "", "sinks whose SinkReport acked_seq also paces the stream, comma-separated "
                        "(e.g. mcap_recorder,rerun_logger); '' = none")
        if self.start_on and self.start_on not in STREAMS:   # refused before any entity exists: a node
            # that raises here must leave nothing on the domain (no latched RunInfo of a run never streamed)
            raise ValueError(f"parameter start_on: {self.start_on!r} is not a stream of the graph "
                             f"({', '.join(STREAMS)})")
        scenario = scenario_from_parameters(self)
        # the engine's aligned motion and step count: planning only (build=False), the samples and
        # the RunInfo are those of the full Simulation (bit-identical) without assembling the
        # structure and its inverse (several seconds of CPU the solver needs at the same moment)
        self.sim = Simulation(scenario, build=False)
        self.n_steps = self.sim.n_steps
        self.dt = self.sim.dt
        self.zoned = not scenario.excitation.is_uniform   # publish the zones' samples too
        self.run_id = run_id or new_run_id()
        self.run_name = run_name or make_run_id(scenario.name, scenario.record, scenario.pga_lateral_gal)
        self.runs = RunFilter(self.NODE_NAME, self.run_id, self.get_logger().warning)
        self.sinks = [s.strip() for s in sinks.split(",") if s.strip()]
        self._sink_acked = {s: -1 for s in self.sinks}   # sink -> its acked_seq
        self.done = False
        self.exit_code = 0
        self._next = 0                           # seq of the next sample to send
        self._acked = -1                         # highest seq the solver has answered
        self._t0: float | None = None            # wall time [s] of sample 0 on the rate clock
        self._warned_slow = False

        self._run_info_pub = self.create_publisher(RunInfo, RUN_INFO, LATCHED_QOS)
        self._motion_pub = BatchPublisher(self, GROUND_MOTION, limit=self.batch)
        self._eos_pub = self.create_publisher(EndOfStream, END_OF_STREAM, END_OF_STREAM_QOS)
        self._run_info_pub.publish(run_info_for(self.sim, self.run_id, self.run_name))
        # raw: the acknowledgement is the seq only, read from the CDR bytes (nothing decoded)
        self.create_subscription(topic_types()[BRIDGE_STATE], BRIDGE_STATE, self._on_ack, STREAM_QOS, raw=True)
        self._started = not self.start_on         # the chain's end has answered sample 0
        self._start_sub = None
        if self.start_on:
            # raw: only run_id and seq are read (from the CDR bytes), nothing is decoded
            self._start_sub = self.create_subscription(topic_types()[self.start_on], self.start_on, self._on_start,
                                                       STREAM_QOS, raw=True)
        self.create_subscription(EndOfStream, END_OF_STREAM, self._on_end_of_stream, keep_all(END_OF_STREAM_QOS))
        if self.sinks:
            self.create_subscription(SinkReport, SINK_REPORT, self._on_sink_report, keep_all(SINK_REPORT_QOS))
        period = max(0.001, self.dt / self.rate) if self.rate > 0 else 0.05
        self._timer = self.create_timer(period, self._pump)
        pace = f"{self.rate:g} x real time" if self.rate > 0 else "as fast as the solver consumes"
        self.get_logger().info(f"run {self.run_name} ({self.run_id}): {self.n_steps + 1} samples of {self.dt} s, "
                               f"{pace}, window {self.window or 'off'}"
                               + (f", sinks' window {self.sink_window or 'off'}" if self.sinks else "")
                               + (f" (paced by {', '.join(self.sinks)} too)" if self.sinks else "")
                               + f", excitation {scenario.excitation.label()}")

    # ------------------------------------------------------------------ callbacks
    def _on_ack(self, data: bytes) -> None:
        head = cdr_batch_header(data)
        if head is None or not self.runs.accept(BRIDGE_STATE, head[0]):
            return
        seq = head[1] + head[3] - 1                # the batch's last sample
        if seq > self._acked:
            if self._acked < 0 and self._t0 is None and self._started:
                self._t0 = time.monotonic()      # the rate clock starts when the solver answers sample 0
            self._acked = int(seq)
            self._pump()

    def _on_start(self, data: bytes) -> None:
        got = cdr_stream_header(data)
        if self._started or got is None or not self.runs.accept(self.start_on, got[0]):
            return
        self._started = True
        self._t0 = time.monotonic()               # the rate clock starts with the chain's answer
        self.destroy_subscription(self._start_sub)   # one message was all it was for
        self._start_sub = None
        self._pump()

    def _on_sink_report(self, msg: SinkReport) -> None:
        if not self.runs.accept(SINK_REPORT, msg.run_id) or msg.sink not in self._sink_acked:
            return
        if msg.final and msg.outcome != "complete" and not self.done:
            self.get_logger().error(f"sink {msg.sink} stopped ({msg.outcome}: {msg.reason}); stopping")
            self._finish(f"aborted: {self.NODE_NAME}: sink {msg.sink} stopped: {msg.outcome}: {msg.reason}")
            return
        if msg.acked_seq > self._sink_acked[msg.sink]:
            self._sink_acked[msg.sink] = int(msg.acked_seq)
            self._pump()

    def _on_end_of_stream(self, msg: EndOfStream) -> None:
        if not self.runs.accept(END_OF_STREAM, msg.run_id):
            return
        if msg.topic in (CONTACT_FORCES, BRIDGE_STATE) and msg.reason != "completed" and not self.done:
            self.get_logger().error(f"the solver ended {msg.topic} early ({msg.reason}); stopping")
            self._finish(f"aborted: {self.NODE_NAME}: the solver ended its streams early")

    def _pump(self) -> None:
        """Send every sample the window and the rate clock allow now."""
        if self.done:
            return
        now = time.monotonic()
        sink_acked = min(self._sink_acked.values(), default=None)
        while self._next <= self.n_steps:
            i = self._next
            held_by_solver = self.window and i > self._acked + self.window
            held_by_sinks = (self.window and self.sink_window and sink_acked is not None
                             and i > sink_acked + self.sink_window)
            if held_by_solver or held_by_sinks:
                if self.rate > 0 and self._t0 is not None and not self._warned_slow \
                        and now > self._t0 + i * self.dt / self.rate + 1.0:
                    self._warned_slow = True
                    slow = ([s for s, a in self._sink_acked.items() if a == sink_acked] if held_by_sinks
                            else ["the solver"])
                    self.get_logger().warning(f"{', '.join(slow)} slower than {self.rate:g} x real time; "
                                              "the stream follows")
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
            self._motion_pub.publish(ground_motion_to_msg(i, i * self.dt, acc, vel, disp, zones, run_id=self.run_id))
            self._next = i + 1
        self._motion_pub.flush()                 # what was released now: one message (up to ``batch``)
        if self._next > self.n_steps:
            self._finish("completed")

    # ------------------------------------------------------------------ lifecycle
    def _finish(self, reason: str) -> None:
        sent = self._next
        self._eos_pub.publish(end_of_stream_msg(GROUND_MOTION, sent - 1, sent, max(0, sent - 1) * self.dt, reason,
                                                run_id=self.run_id))
        self._timer.cancel()
        self.done = True
        ignored = self.runs.describe()
        self.get_logger().info(f"sent {sent} samples: {reason}" + (f"; {ignored}" if ignored else ""))

    def abort(self, reason: str) -> None:
        """End the stream now (EndOfStream with ``reason``)."""
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        """Wait until every subscriber has acknowledged everything sent (at most ``timeout_s``)."""
        return wait_all_acked((self._motion_pub, self._eos_pub, self._run_info_pub), timeout_s)


def main(args=None) -> int:
    return run_node(GroundMotionPublisher, args)


if __name__ == "__main__":
    sys.exit(main())
