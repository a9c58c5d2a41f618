"""What the sinks (``mcap_recorder``, ``rerun_logger``) share: when the run is over for them
(:class:`RunEndWatch`) and their account of every stream (:class:`SinkAccount`).

A sink accounts for every sample: per stream it counts what it received and what it wrote,
against the publisher's count (the stream's EndOfStream ``total_count``), and publishes that
account on ``/vrbi/sink_report`` (:class:`vrbi_msgs.msg.SinkReport`):

* while the run goes on, its ``acked_seq`` (every stream written up to that seq), at least every
  ``max(1, window // 4)`` samples and on a 0.1 s timer: the ground-motion publisher's flow
  control waits for it as for the solver, so a sink that cannot keep up slows the run down and
  nothing is dropped, however fast the solver;
* at the end, once (``final``), with its outcome: ``complete`` (every sample of every stream
  that ended written), ``aborted`` (the run ended early - an EndOfStream whose reason is not
  "completed", the launcher's RunEnd, a signal - and the sink holds what was sent) or
  ``incomplete`` (samples missing: the node then exits 1 and the launcher fails the run naming
  the sink and the count).
"""

from __future__ import annotations

import time

from vrbi_ros.io.messages import BatchError, batch_samples, sink_report_from_msg, sink_report_msg
from vrbi_ros.nodes.qos import DEFAULT_WINDOW, DERAILMENT_STATUS, STREAMS, WHEELSET_SAFETY

__all__ = ["RunEndWatch", "SinkAccount", "COMPLETE", "ABORTED", "INCOMPLETE"]

COMPLETE, ABORTED, INCOMPLETE = "complete", "aborted", "incomplete"


class RunEndWatch:
    """When is the run over for a consumer that wants everything?  (No ROS needed.)

    Feed it every message (:meth:`on_message`) with its topic (and a stream batch's number of
    samples) and, for EndOfStream,
    DerailmentStatus and RunEnd, the decoded fields it needs (:meth:`on_end_of_stream`,
    :meth:`on_status`, :meth:`on_run_end`).  :meth:`done` is True

    * once the EndOfStream of ``final_stream`` and of every stream of ``streams`` has arrived (a
      sink that never matched a stream's writer - discovery can lag seconds on a loaded machine,
      and a sink runs at a lower priority - must not take that stream for empty), each stream
      holds its ``total_count`` samples, a DerailmentStatus published at (or after) the end of
      ``final_stream`` is in, and no message at all has arrived for ``settle_s`` [s] (stragglers
      on unsequenced topics, e.g. the monitor's last ``/diagnostics``);
    * or, with something still missing, once nothing has arrived for ``grace_period_s`` [s] after
      that EndOfStream: a stream still delivering is waited for however long it takes (a slow
      sink is paced by the flow control, never cut short), only a stalled one is given up;
    * or, after the launcher's RunEnd of an aborted run, once nothing has arrived for ``settle_s``
      (what was sent is in), at most ``grace_period_s`` after it.

    :meth:`outcome` then says ``complete``, ``aborted`` or ``incomplete`` and why.
    """

    def __init__(self, grace_period_s: float = 2.0, final_stream: str = WHEELSET_SAFETY,
                 status_topic: str | None = DERAILMENT_STATUS, settle_s: float = 0.25, streams=STREAMS):
        self.grace_period_s = float(grace_period_s)
        self.streams = tuple(streams)
        self.settle_s = float(settle_s)
        self._last_message = time.monotonic()
        self.final_stream = final_stream
        self.status_topic = status_topic
        self.counts: dict[str, int] = {}
        self.totals: dict[str, int] = {}              # stream -> total_count of its EndOfStream
        self.reasons: dict[str, str] = {}
        self.end_time_s: float | None = None          # [s] sim time of the final stream's end
        self._final_at: float | None = None           # monotonic time its EndOfStream arrived
        self._last_status_time_s: float | None = None
        self.run_end: tuple[str, str] | None = None   # (outcome, reason) of the launcher's RunEnd
        self._run_end_at: float | None = None

    def on_message(self, topic: str, samples: int = 1) -> None:
        """A message arrived on ``topic``: of a stream, a batch of ``samples`` samples."""
        self.counts[topic] = self.counts.get(topic, 0) + samples
        self._last_message = time.monotonic()

    def on_end_of_stream(self, stream: str, total_count: int, time_s: float, reason: str) -> None:
        self.totals[stream] = int(total_count)
        self.reasons[stream] = str(reason)
        if stream == self.final_stream and self._final_at is None:
            self._final_at = time.monotonic()
            self.end_time_s = float(time_s)

    def on_status(self, current_time_s: float) -> None:
        t = float(current_time_s)
        self._last_status_time_s = t if self._last_status_time_s is None else max(t, self._last_status_time_s)

    def on_run_end(self, outcome: str, reason: str) -> None:
        """The launcher's verdict: for an aborted run, finish with what was sent."""
        if self.run_end is None:
            self.run_end = (str(outcome), str(reason))
            self._run_end_at = time.monotonic()

    @property
    def ended(self) -> bool:
        """The final stream's EndOfStream has arrived."""
        return self._final_at is not None

    @property
    def aborted_by_launcher(self) -> bool:
        return self.run_end is not None and self.run_end[0] != "completed"

    def missing(self, recorded: set[str] | None = None) -> list[str]:
        """What is still awaited (empty when complete); ``recorded``: the topics received at all."""
        def wanted(topic: str) -> bool:
            return recorded is None or topic in recorded

        out = []
        if not self.ended:
            out.append(f"EndOfStream of {self.final_stream}")
        out += [f"EndOfStream of {s}" for s in self.streams
                if s != self.final_stream and s not in self.totals and wanted(s)]
        for stream, total in self.totals.items():
            if not wanted(stream):
                continue
            have = self.counts.get(stream, 0)
            if have < total:
                out.append(f"{total - have} of {total} samples of {stream}")
        status_awaited = self.status_topic and wanted(self.status_topic)
        if status_awaited and self.ended and (
                self._last_status_time_s is None or self._last_status_time_s < self.end_time_s - 1e-9):
            out.append(f"the final {self.status_topic}")
        return out

    def done(self, recorded: set[str] | None = None) -> bool:
        now = time.monotonic()
        quiet = now - self._last_message
        if self.aborted_by_launcher:
            return quiet >= self.settle_s or now - self._run_end_at >= self.grace_period_s
        if not self.ended:
            return False
        if not self.missing(recorded):
            return quiet >= self.settle_s
        return now - max(self._final_at, self._last_message) >= self.grace_period_s

    def outcome(self, recorded: set[str] | None = None) -> tuple[str, str]:
        """(``complete`` | ``aborted`` | ``incomplete``, reason) of what has arrived so far."""
        if self.aborted_by_launcher:
            return ABORTED, self.run_end[1]
        missing = self.missing(recorded)
        if self.ended and [m for m in missing if not m.startswith("the final")]:
            return INCOMPLETE, "missing " + ", ".join(missing)
        if not self.ended:
            return ABORTED, "the run did not end (no EndOfStream of " + self.final_stream + ")"
        reason = self.reasons.get(self.final_stream, "completed")
        if reason != "completed":
            return ABORTED, reason
        if missing:
            return INCOMPLETE, "missing " + ", ".join(missing)
        return COMPLETE, "completed"


class SinkAccount:
    """A sink's account of every stream and the SinkReports it publishes (module docstring).

    ``node``: the sink's rclpy node (``None``: no publishing, for tests); ``streams``: the
    streams it takes (default all of :data:`~vrbi_ros.nodes.qos.STREAMS`).
    """

    def __init__(self, node, sink: str, path: str, run_id_of, *, streams=STREAMS, window: int = DEFAULT_WINDOW):
        self.sink, self.path = sink, str(path or "")
        self.streams = list(streams)
        self.received = {s: 0 for s in self.streams}
        self.written = {s: 0 for s in self.streams}
        self.expected: dict[str, int | None] = {s: None for s in self.streams}
        self.time_s = 0.0
        self.ack_every = max(1, int(window) // 4)
        self._run_id_of = run_id_of                  # -> the sink's run id ('' until known)
        self._seq = 0
        self._reported_ack = -2
        self.final_report: dict | None = None
        self._pub = None
        if node is not None:
            from vrbi_msgs.msg import SinkReport

            from vrbi_ros.nodes.qos import SINK_REPORT, SINK_REPORT_QOS

            self._pub = node.create_publisher(SinkReport, SINK_REPORT, SINK_REPORT_QOS)

    # -- counting
    def on_received(self, stream: str) -> None:
        if stream in self.received:
            self.received[stream] += 1

    def on_written(self, stream: str, time_s: float | None = None) -> None:
        if stream in self.written:
            self.written[stream] += 1
            if time_s is not None:
                self.time_s = max(self.time_s, float(time_s))

    def take_batch(self, topic: str, batch, write, *, watch: RunEndWatch, log, delay_s: float = 0.0) -> None:
        """A stream's batch into the sink: its samples checked
        (:func:`~vrbi_ros.io.messages.batch_samples`), each received, handed to ``write`` (True:
        written) and counted, the batch noted by ``watch``, the progress reported.  A batch that
        breaks its invariants goes to ``log`` and is not taken: the shortfall says what is missing.
        ``delay_s`` [s] per sample: a slow sink on purpose (tests)."""
        try:
            samples = batch_samples(batch)
        except BatchError as exc:
            log(f"{topic}: {exc}")
            return
        for m in samples:
            if delay_s:
                time.sleep(delay_s)
            self.on_received(topic)
            if write(m):
                self.on_written(topic, m.time_s)
        watch.on_message(topic, len(samples))
        self.progress()

    def on_end_of_stream(self, stream: str, total_count: int) -> None:
        if stream in self.expected:
            self.expected[stream] = int(total_count)

    @property
    def acked_seq(self) -> int:
        """Every stream's samples 0 .. acked_seq are written (-1 before the first)."""
        return min(self.written.values(), default=0) - 1

    def accounts(self) -> dict:
        return {s: {"expected": self.expected[s], "received": self.received[s], "written": self.written[s]}
                for s in self.streams}

    # -- reports
    def progress(self, *, force: bool = False) -> bool:
        """Publish the progress if ``acked_seq`` moved ``ack_every`` samples (or at all, with
        ``force``: the timer) since the last report; True if published."""
        ack = self.acked_seq
        if ack == self._reported_ack or (not force and ack < self._reported_ack + self.ack_every):
            return False
        self._reported_ack = ack
        self._publish(self._message())
        return True

    def final(self, outcome: str, reason: str, foreign_messages: int = 0):
        """The final report (published, and returned as a message for the recorder's bag)."""
        msg = self._message(final=True, outcome=outcome, reason=reason, foreign_messages=foreign_messages)
        self.final_report = sink_report_from_msg(msg)
        self._publish(msg)
        return msg

    def shortfall(self) -> str:
        """'' or what was not written, e.g. 'wrote 1081 of 1759 samples of /vrbi/wheelset_safety'."""
        parts = [f"wrote {self.written[s]} of {self.expected[s]} samples of {s}" for s in self.streams
                 if self.expected[s] is not None and self.written[s] < self.expected[s]]
        return "; ".join(parts)

    def _message(self, **kw):
        msg = sink_report_msg(self._run_id_of(), self._seq, self.sink, self.path, time_s=self.time_s,
                              acked_seq=self.acked_seq, streams=self.accounts(), **kw)
        self._seq += 1
        return msg

    def _publish(self, msg) -> None:
        if self._pub is not None:
            self._pub.publish(msg)

    @property
    def publisher(self):
        return self._pub
