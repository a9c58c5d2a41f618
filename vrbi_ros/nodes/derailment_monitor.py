"""Node ``derailment_monitor``: derailment safety (YQ and the running-safety criteria) from the
wheel-rail contact forces.

Subscribes
    ``/vrbi/contact_forces`` (the solver's stream), ``/vrbi/run_info`` (for the run id),
    ``/vrbi/end_of_stream``.
Publishes
    ``/vrbi/wheelset_safety`` (WheelsetSafety, one per ContactForces, same seq; the answers to
    one ContactForcesBatch as one batch, :mod:`vrbi_ros.nodes.streams`): YQ, SYQ and
    level of every wheelset (:func:`vrbi_ros.engine.safety.wheelset_yq`), and the running
    maximum YQ and worst level (:class:`vrbi_ros.engine.safety.SafetyTracker`), all from the
    wheel forces low-passed at ``yq_filter_hz`` (:class:`vrbi_ros.engine.safety.ContactForceFilter`,
    starting at rest at the forces of seq 0, as the engine's batch run does), and the signals
    of the running-safety criteria with their running peaks
    (:class:`vrbi_ros.engine.criteria.CriteriaTracker` on the same filtered forces, Q0 = the
    forces of seq 0, the limits, speed and dt from RunInfo);
    ``/vrbi/derailment_status`` (DerailmentStatus, latched): at the first sample, at every
    change of the worst level, when a criterion is exceeded for the first time, and once at
    the end (the run's maximum YQ, where and when; every criterion with its limit, peak, where
    and when, first exceedance; the criterion exceeded first);
    ``/diagnostics``: the status for standard ROS tools (OK safe, WARN possible derailment,
    ERROR derailment), periodically and at every status;
    ``/vrbi/end_of_stream`` (topic ``/vrbi/wheelset_safety``) after the final status: the run's
    last word.  Its reason is the solver's when that is not "completed".

Run identity as in the solver: the run of the parameter ``run_id`` (or, with '', of the first
RunInfo); another run's RunInfo, forces and EndOfStreams are ignored and counted
(``foreign_messages`` in the diagnostics), and every message published carries the run's id.

Sequence numbers are checked as in the solver: a gap or reordering is reported and stops the
monitor (exit status 1).  The YQ is computed here from the (raw) forces the solver publishes;
the filter's time step is RunInfo's ``dt_s``, so samples wait for the RunInfo.  The run's
excitation model (RunInfo ``excitation``: uniform, fixed-approaches, ...) is logged and shown in
the diagnostics (key ``excitation``), as are the vehicle and the criteria (``tripped_first``,
``criteria``: each one's peak / limit).  The criteria limits are RunInfo's ``criteria_json``
(the defaults of :class:`~vrbi_ros.engine.criteria.CriteriaConfig` when it has none); the
report at the end equals the engine's batch ``Simulation(scenario).run().summary["criteria"]``.
"""

from __future__ import annotations

import sys
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from std_msgs.msg import Header
from vrbi_msgs.msg import ContactForces, DerailmentStatus, EndOfStream, RunInfo

from vrbi_ros.engine import safety
from vrbi_ros.engine.criteria import CRITERIA, CriteriaConfig, CriteriaTracker, first_tripped
from vrbi_ros.engine.numbering import number
from vrbi_ros.engine.studies import setup_cache
from vrbi_ros.io.messages import (SequenceChecker, contact_forces_from_msg, derailment_status_to_msg,
                                  diagnostic_status, end_of_stream_msg, run_info_criteria, time_to_stamp,
                                  wheelset_safety_to_msg)
from vrbi_ros.nodes import RunFilter, declare, declare_run_id, run_node, wait_all_acked
from vrbi_ros.nodes.qos import (CONTACT_FORCES, DERAILMENT_STATUS, DIAGNOSTICS, DIAGNOSTICS_QOS, END_OF_STREAM,
                                END_OF_STREAM_QOS, LATCHED_QOS, RUN_INFO, STATUS_QOS, WHEELSET_SAFETY, keep_all)
from vrbi_ros.nodes.streams import BatchPublisher, subscribe_stream

_DIAGNOSTIC_LEVEL = {safety.SAFE: DiagnosticStatus.OK, safety.POSSIBLE_DERAILMENT: DiagnosticStatus.WARN,
                     safety.DERAILMENT: DiagnosticStatus.ERROR}


class DerailmentMonitor(Node):
    """Turns ContactForces into WheelsetSafety, DerailmentStatus and diagnostics."""

    NODE_NAME = "derailment_monitor"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        period = declare(self, "diagnostics_period_s", 1.0, "period of the /diagnostics status",
                         unit="s", low=0.05, high=3600.0)
        self.yq_filter_hz = declare(self, "yq_filter_hz", 20.0, "low-pass cutoff of the wheel forces for "
                                    "YQ, SYQ and levels (the scenario's yq_filter_hz); 0 = raw forces",
                                    unit="Hz", low=0.0, high=10000.0)
        self.runs = RunFilter(self.NODE_NAME, declare_run_id(self), self.get_logger().warning)
        self.done = False
        self.exit_code = 0
        self.reason = ""
        self.excitation = ""                     # RunInfo's excitation label ("uniform", "fixed-approaches", ...)
        self.vehicle = ""                        # RunInfo's vehicle name
        self.criteria_cfg: CriteriaConfig | None = None   # limits, from RunInfo
        self.speed = 0.0                         # [m/s] from RunInfo
        self.criteria: CriteriaTracker | None = None       # running peaks and first exceedances
        self._exceeded: set = set()              # criteria exceeded so far (a new one: a status)
        self.checker = SequenceChecker(CONTACT_FORCES)
        self.tracker: safety.SafetyTracker | None = None
        self.force_filter: safety.ContactForceFilter | None = None
        self.dt: float | None = None             # [s] from RunInfo
        self._pending: deque = deque()           # ContactForces received before the RunInfo
        self._block: list = []                   # this batch's samples, consumed at its end
        self._pending_eos: list = []             # EndOfStreams received before it
        self._shape: tuple[int, int] | None = None
        self._status_seq = 0
        self._status_level = -1                  # worst level of the last status published
        self._last_time = 0.0
        self._upstream_total: int | None = None
        self._upstream_reason = ""

        # the filter design of the first sample is looked up in the set-up cache, keyed by the
        # library versions: read now, not when the first sample waits for it (when that lookup
        # imported numba, 0.25 s, the WheelsetSafety of the first ~30 samples at rate 1 lagged
        # 100-140 ms behind the stream)
        setup_cache.prepare()
        self._safety_pub = BatchPublisher(self, WHEELSET_SAFETY)     # one batch per ContactForcesBatch
        self._status_pub = self.create_publisher(DerailmentStatus, DERAILMENT_STATUS, STATUS_QOS)
        self._eos_pub = self.create_publisher(EndOfStream, END_OF_STREAM, END_OF_STREAM_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.create_subscription(RunInfo, RUN_INFO, self._on_run_info, keep_all(LATCHED_QOS))
        self.create_subscription(EndOfStream, END_OF_STREAM, self._on_end_of_stream, keep_all(END_OF_STREAM_QOS))
        subscribe_stream(self, CONTACT_FORCES, self._on_contact_forces, on_batch_end=self._end_of_batch,
                         on_bad_batch=self._on_bad_batch)
        self._timer = self.create_timer(period, self._publish_diagnostics)

    # ------------------------------------------------------------------ callbacks
    @property
    def run_id(self) -> str:
        """The run this monitor works for ('' until known)."""
        return self.runs.run_id

    def _on_run_info(self, msg: RunInfo) -> None:
        if self.done:
            return
        self.runs.adopt(msg.run_id)
        if not self.runs.accept(RUN_INFO, msg.run_id) or self.dt is not None:
            return
        try:
            cfg = run_info_criteria(msg)
        except ValueError as exc:
            self._fail(str(exc))
            return
        if cfg is None:
            self.get_logger().warning("RunInfo carries no criteria limits: using the defaults")
            cfg = CriteriaConfig()
        self.criteria_cfg = cfg
        self.dt = float(msg.dt_s)
        self.speed = float(msg.speed_kmh) / 3.6  # as ScenarioConfig.speed
        self.excitation = msg.excitation
        self.vehicle = msg.vehicle
        self.get_logger().info(f"run {self.run_id}: excitation {self.excitation or 'not given'}, "
                               f"vehicle {self.vehicle or 'not given'}")
        pending, self._pending = self._pending, deque()
        self._block = [m for m in pending if self.runs.accept(CONTACT_FORCES, m.run_id)]   # received before
        self._end_of_batch()                                                              # the run was known
        eos, self._pending_eos = self._pending_eos, []
        for m in eos:
            self._on_end_of_stream(m)

    def _on_end_of_stream(self, msg: EndOfStream) -> None:
        if self.dt is None and not self.done:    # the run (and its RunInfo) first
            self._pending_eos.append(msg)
            return
        if not self.runs.accept(END_OF_STREAM, msg.run_id):
            return
        if msg.topic != CONTACT_FORCES or self.done or self._upstream_total is not None:
            return
        self._upstream_total, self._upstream_reason = int(msg.total_count), msg.reason
        self._maybe_finish()

    def _on_bad_batch(self, reason: str, run_id: str) -> None:
        if not self.done and self.runs.accept(CONTACT_FORCES, run_id) is not False:
            self._fail(reason)

    def _on_contact_forces(self, msg: ContactForces) -> None:
        if self.done or self.runs.accept(CONTACT_FORCES, msg.run_id) is False:
            return
        if self.dt is None:
            self._pending.append(msg)
            return
        self._block.append(msg)

    def _end_of_batch(self) -> None:
        """Consume the batch's samples, then send their WheelsetSafety as one batch."""
        block, self._block = self._block, []
        if block and not self.done:
            self._consume(block)
        self._safety_pub.flush()

    def _consume(self, msgs: list) -> None:
        """The samples of a batch, in seq order: checked, filtered, and judged together (the
        numbers of one sample at a time: every index is elementwise or a running maximum)."""
        forces, error = [], None
        for m in msgs:                           # the samples before a bad one are still judged
            try:
                self.checker.check(m.seq)
                got = contact_forces_from_msg(m)
                shape = self._shape or (forces[0][0].shape[:2] if forces else got[0].shape[:2])
                if got[0].shape[:2] != shape:
                    raise ValueError(f"train changed from {shape} to {got[0].shape[:2]} (cars, wheelsets) "
                                     f"at seq {m.seq}")
            except ValueError as exc:            # SequenceError is a ValueError
                error = str(exc)
                break
            forces.append(got)
        msgs = msgs[:len(forces)]
        if msgs:
            self._judge_all(msgs, forces)
        if error is not None and not self.done:
            self._fail(error)

    def _judge_all(self, msgs: list, forces: list) -> None:
        try:
            if self._shape is None:             # seq 0: the static state, where the filter starts
                V, H, _ = forces[0]
                self._shape = V.shape[:2]
                self.tracker = safety.SafetyTracker(*self._shape)
                self.force_filter = safety.ContactForceFilter(self.dt, self.yq_filter_hz, V, H)
                # Q0: the (filtered) wheel loads at t = 0, as Simulation.criteria_report takes them
                self.criteria = CriteriaTracker(self.criteria_cfg, dt=self.dt, speed=self.speed, Q0=V,
                                                shape=V.shape)
                filtered = [(V, H)]
            else:
                filtered = []
            for V, H, _ in forces[len(filtered):]:
                filtered.append(self.force_filter.step(V, H))
        except ValueError as exc:                # a bad cutoff
            self._fail(str(exc))
            return
        times = np.array([m.time_s for m in msgs])
        Vf, Hf = np.stack([v for v, _ in filtered]), np.stack([h for _, h in filtered])
        x = np.stack([f[2] for f in forces])
        res = safety.wheelset_yq(Vf, Hf)
        sig = self.criteria.signals(Vf, Hf)
        start = 0
        while start < len(msgs):                 # up to the next status (a level change, a criterion
            start = self._judge(msgs, times, Vf, Hf, x, res, sig, start)   # exceeded first), then on
        self._maybe_finish()

    def _judge(self, msgs, times, Vf, Hf, x, res, sig, start: int) -> int:
        """Rows ``start``.. of a batch up to (and with) the first that calls for a status: their
        WheelsetSafety, the trackers advanced over them, then the status; returns the next row."""
        before = self.tracker.summary()
        part = {c: None if v is None else v[start:] for c, v in sig.items()}
        peaks = self.criteria.running_peaks(part)
        rows_yq = res.yq[start:].reshape(len(peaks), -1).max(axis=1)
        max_yq = np.maximum.accumulate(np.maximum(rows_yq, before.max_yq))            # SafetyTracker's, per row
        level = np.maximum.accumulate(np.maximum(res.level[start:].reshape(len(peaks), -1).max(axis=1),
                                                 before.level))
        n = len(peaks)
        for i in range(n):                       # the first row with a status to send
            exceeded = {c for c, e in peaks[i].items() if e["exceeded"]}
            if level[i] != self._status_level or exceeded - self._exceeded:
                n = i + 1
                break
        end = start + n
        for i in range(n):
            k = start + i
            signals = {c: None if v is None else v[k] for c, v in sig.items()}
            self._safety_pub.publish(wheelset_safety_to_msg(msgs[k].seq, msgs[k].time_s, res.yq[k], res.syq[k],
                                                            res.level[k], float(max_yq[i]), int(level[i]),
                                                            criteria_signals=signals, criteria_report=peaks[i],
                                                            run_id=self.run_id))
        self.tracker.update_batch(times[start:end], Vf[start:end], Hf[start:end])
        self.criteria.absorb(times[start:end], {c: None if v is None else v[start:end] for c, v in sig.items()},
                             x[start:end])
        self._last_time = float(times[end - 1])
        s = self.tracker.summary()
        exceeded = {c for c, e in self.criteria.peaks().items() if e["exceeded"]}
        new = sorted(exceeded - self._exceeded, key=CRITERIA.index)
        report = self.criteria.report() if new else None        # the places, for the log
        for c in new:
            e = report[c]["first_exceedance"]
            unit = "" if report[c]["unit"] == "-" else f" {report[c]['unit']}"
            self.get_logger().warning(f"criterion {c} exceeded at t = {e['time_s']:.3f} s (limit {report[c]['limit']:g}"
                                      f"{unit}; car {e['car']}, wheelset {e['wheelset']}"
                                      + (f", {e['wheel']} wheel)" if e["wheel"] else ")"))
        self._exceeded = exceeded
        if s.level != self._status_level or new:
            if self._status_level >= 0 and s.level != self._status_level:
                self.get_logger().warning(f"level {safety.level_name(s.level)} at t = {self._last_time:.3f} s "
                                          f"(max YQ {s.max_yq:.4f})")
            self._publish_status(s)
        return end

    # ------------------------------------------------------------------ status
    def _summary(self):
        if self.tracker is not None:
            return self.tracker.summary()
        return safety.SafetyTracker(0).summary()   # nothing received: no maximum yet

    def criteria_report(self) -> dict | None:
        """The criteria report so far (:meth:`CriteriaTracker.report`), None before the first sample."""
        return self.criteria.report() if self.criteria is not None else None

    def _publish_status(self, s) -> None:
        self._safety_pub.flush()                 # the samples the status speaks of go first
        self._status_pub.publish(derailment_status_to_msg(s, self._status_seq, self._last_time, self.run_id,
                                                          self.criteria_report()))
        self._status_seq += 1
        self._status_level = s.level
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        s = self._summary()
        car, wheelset = number(s.car), number(s.wheelset)          # SafetySummary's indices, as numbers from 1
        where = f" at car {car}, wheelset {wheelset}, t = {s.time:.3f} s" if car is not None else ""
        if self.done and self.reason != "completed":
            level, message = DiagnosticStatus.ERROR, f"{self.reason}; max YQ {s.max_yq:.4f}{where}"
        else:
            level, message = _DIAGNOSTIC_LEVEL[s.level], f"{s.level_name}: max YQ {s.max_yq:.4f}{where}"
        status = diagnostic_status(f"vrbi: {self.NODE_NAME}", level, message, self.run_id, {
            "max_yq": s.max_yq, "level": s.level_name, "car": "" if car is None else car,
            "wheelset": "" if wheelset is None else wheelset, "time_s": "" if s.time is None else s.time,
            "jump": s.jump, "samples": self.checker.count, "simulated_time_s": self._last_time,
            "run_ended": self.done, "excitation": self.excitation, "vehicle": self.vehicle,
            "foreign_messages": self.runs.ignored,
            **_criteria_values(self.criteria_report())})
        header = Header(stamp=time_to_stamp(self._last_time), frame_id="")
        self._diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    # ------------------------------------------------------------------ lifecycle
    def _maybe_finish(self) -> None:
        if self.done or self._upstream_total is None or self.checker.count < self._upstream_total:
            return
        self._finish(self._upstream_reason)

    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self.exit_code = 1
        self._finish(f"error: {self.NODE_NAME}: {reason}")

    def _finish(self, reason: str) -> None:
        self.reason = reason
        self.done = True
        self._timer.cancel()
        s = self._summary()
        self._publish_status(s)                  # the final status, then the end of the stream
        n = self.checker.count
        self._eos_pub.publish(end_of_stream_msg(WHEELSET_SAFETY, n - 1, n, self._last_time, reason, run_id=self.run_id))
        log = self.get_logger().info if reason == "completed" else self.get_logger().warning
        first = first_tripped(self.criteria_report() or {})
        tripped = f"{first['criterion']} tripped first at t = {first['time_s']:.3f} s" if first else "no criterion tripped"
        ignored = self.runs.describe()
        log(f"{n} samples, max YQ {s.max_yq:.4f} ({s.level_name}), {tripped}, excitation "
            f"{self.excitation or '?'}: {reason}" + (f"; {ignored}" if ignored else ""))

    def abort(self, reason: str) -> None:
        """End now: final status and EndOfStream with ``reason``."""
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        """Wait until every subscriber has acknowledged everything sent (at most ``timeout_s``)."""
        return wait_all_acked((self._safety_pub, self._status_pub, self._eos_pub, self._diag_pub), timeout_s)


def _criteria_values(report: dict | None) -> dict:
    """Diagnostic key/values of the criteria: ``tripped_first`` and ``criteria`` (name peak/limit, ...)."""
    if report is None:
        return {"tripped_first": "", "criteria": ""}
    first = first_tripped(report)
    text = ", ".join(f"{c} {'-' if e['peak'] is None else format(e['peak'], '.4g')}/{e['limit']:g}"
                     + (" EXCEEDED" if e["exceeded"] else "") for c, e in report.items())
    return {"tripped_first": "" if first is None else f"{first['criterion']} at t = {first['time_s']:.3f} s",
            "criteria": text}


def main(args=None) -> int:
    return run_node(DerailmentMonitor, args)


if __name__ == "__main__":
    sys.exit(main())
