"""Node ``rerun_logger``: the run in Rerun, live and/or into a ``.rrd``.

Subscribes
    the vrbi topics of :data:`vrbi_ros.nodes.qos.TOPICS` (not ``/diagnostics``) with their
    profiles, and hands every message to :class:`vrbi_ros.io.rerun_views.RerunViews`: YQ of
    every wheelset with the 1.5 and 2.0 lines, contact forces, ground motion, bridge response,
    the 3-D deck with the cars moving along it (displacements x ``magnification``, coloured by
    level), run info and status, laid out by the prepared blueprint.
Sinks
    ``rrd_path`` (a ``.rrd`` file, '' = none); ``serve``: a gRPC server on ``bind``:``grpc_port``
    that viewers connect to (``rerun rerun+http://127.0.0.1:9876/proxy``), plus the web viewer on
    ``web_port`` if > 0; ``spawn``: a native viewer.  Servers bind to 127.0.0.1 unless ``bind``
    says otherwise (e.g. ``0.0.0.0`` to watch from another machine).

Only this run's messages (``run_id``: the parameter, or with '' the first message's run); another
run's on the same ROS domain are ignored and counted.  Like ``mcap_recorder`` it accounts for
every sample and takes part in the flow control (:class:`vrbi_ros.nodes.sink.SinkAccount`):
progress reports pace the ground-motion publisher, so the recording holds every sample however
slow the logging is, and the final SinkReport says what it received and wrote per stream.

Ends like ``mcap_recorder`` (:class:`vrbi_ros.nodes.sink.RunEndWatch`): after the EndOfStream of
``/vrbi/wheelset_safety``, every stream complete and the final DerailmentStatus in (a stalled
stream is given up after ``grace_period_s`` without progress: outcome incomplete, exit status
1), or after the launcher's RunEnd of an aborted run; it then flushes the views, keeps serving
``linger_s`` more seconds, closes the recording and publishes its final report.

An existing ``rrd_path`` is an error (exit 2) unless ``overwrite`` is true.
``delay_per_message_s`` (tests only) makes the logger slow on purpose.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path

from rclpy.node import Node

from vrbi_ros.io.rerun_views import DEFAULT_MAGNIFICATION, RerunViews, SceneGeometry
from vrbi_ros.nodes import (RunFilter, create_drained_subscription, declare, declare_run_id, run_node,
                            wait_all_acked)
from vrbi_ros.nodes.qos import (DEFAULT_WINDOW, DERAILMENT_STATUS, DIAGNOSTICS, END_OF_STREAM, RUN_END, SAMPLE_TYPES,
                                SINK_REPORT, STREAMS, TOPICS, keep_all, topic_types)
from vrbi_ros.nodes.sink import COMPLETE, INCOMPLETE, RunEndWatch, SinkAccount

__all__ = ["RerunLogger", "main"]


class RerunLogger(Node):
    """Logs the run's messages into Rerun through :class:`RerunViews` (module docstring)."""

    NODE_NAME = "rerun_logger"
    SPIN_PERIOD_S = 0.02   # run_node: take what is queued 50 times a second (vrbi_ros.nodes, spin_ready)

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.done = False
        self.exit_code = 0
        self.reason = ""
        self.outcome = ""
        rrd_path = declare(self, "rrd_path", "", "the .rrd file to write; '' = none")
        overwrite = declare(self, "overwrite", False, "replace an existing rrd_path (false: an existing file is an error)")
        serve = declare(self, "serve", False, "host a Rerun gRPC server for live viewers")
        spawn = declare(self, "spawn", False, "start a native Rerun viewer")
        bind = declare(self, "bind", "127.0.0.1", "address the Rerun servers listen on (0.0.0.0 = all interfaces)")
        grpc_port = declare(self, "grpc_port", 9876, "port of the Rerun gRPC server", unit="-", low=1, high=65535)
        web_port = declare(self, "web_port", 0, "port of the web viewer; 0 = none (needs serve)",
                           unit="-", low=0, high=65535)
        magnification = declare(self, "magnification", DEFAULT_MAGNIFICATION, "factor on displacements in the 3-D view",
                                unit="-", low=1e-3, high=1e6)
        scene_interval = declare(self, "scene_interval_s", 0.02, "simulated time between 3-D frames",
                                 unit="s", low=0.0, high=10.0)
        span = declare(self, "span_m", SceneGeometry.span_m, "bridge span drawn in the 3-D view",
                       unit="m", low=1.0, high=1000.0)
        grace = declare(self, "grace_period_s", 2.0,
                        "after the final EndOfStream, give up a stream that delivers nothing for this long",
                        unit="s", low=0.0, high=600.0)
        self.linger_s = declare(self, "linger_s", 0.0, "keep serving this long after the run", unit="s",
                                low=0.0, high=86400.0)
        window = declare(self, "window", DEFAULT_WINDOW, "the publisher's flow-control window (progress is reported "
                         "every window / 4 samples)", unit="samples", low=0, high=1000)
        self.delay_s = declare(self, "delay_per_message_s", 0.0, "tests only: sleep this long per message "
                               "(a sink that cannot keep up)", unit="s", low=0.0, high=10.0)
        self.runs = RunFilter(self.NODE_NAME, declare_run_id(self), self.get_logger().warning)
        if rrd_path:
            _check_writable("rrd_path", Path(rrd_path), overwrite)
        self.views = RerunViews.create(rrd_path=rrd_path or None, serve=serve, spawn=spawn, bind=bind,
                                       grpc_port=grpc_port, web_port=web_port, magnification=magnification,
                                       scene_interval_s=scene_interval, geometry=SceneGeometry(span_m=span))
        self.watch = RunEndWatch(grace)
        self.account = SinkAccount(self, self.NODE_NAME, rrd_path, lambda: self.runs.run_id, window=window)
        classes = topic_types()
        for topic, (type_name, qos) in TOPICS.items():
            if topic in (DIAGNOSTICS, SINK_REPORT):
                continue
            create_drained_subscription(self, classes[topic], topic,      # a stream's views: of its samples
                                        functools.partial(self._on_message, topic, SAMPLE_TYPES.get(topic, type_name)),
                                        keep_all(qos))
        self._timer = self.create_timer(0.1, self._tick)
        where = [f"file {rrd_path}"] if rrd_path else []
        if serve:
            where.append(f"server {self.views.server_uri}" + (f", web viewer http://{bind}:{web_port}" if web_port else ""))
        if spawn:
            where.append("a native viewer")
        self.get_logger().info(f"logging the run to {' and '.join(where)}")

    def _on_message(self, topic: str, type_name: str, msg) -> None:
        if self.done:
            return
        if not self.runs.run_id and msg.run_id:
            self.runs.adopt(msg.run_id)          # the first message that names a run
        if not self.runs.accept(topic, msg.run_id):
            return
        if topic in STREAMS:
            self.account.take_batch(topic, msg, lambda m: self.views.log_message(type_name, m), watch=self.watch,
                                    log=lambda why: self.get_logger().error(f"not logged: {why}"), delay_s=self.delay_s)
        else:
            self._on_other(topic, type_name, msg)
        self._maybe_finish()

    def _on_other(self, topic: str, type_name: str, msg) -> None:
        if self.delay_s:
            time.sleep(self.delay_s)
        self.account.on_received(topic)
        self.views.log_message(type_name, msg)
        self.watch.on_message(topic)
        if topic == END_OF_STREAM:
            self.watch.on_end_of_stream(msg.topic, msg.total_count, msg.time_s, msg.reason)
            self.account.on_end_of_stream(msg.topic, msg.total_count)
        elif topic == DERAILMENT_STATUS:
            self.watch.on_status(msg.current_time_s)
        elif topic == RUN_END:
            self.watch.on_run_end(msg.outcome, msg.reason)

    def _tick(self) -> None:
        if not self.done:
            self.views.poll()
            self.account.progress(force=True)
            self._maybe_finish()

    def _maybe_finish(self) -> None:
        if self.done or not self.watch.done():
            return
        outcome, reason = self.watch.outcome()
        if outcome == INCOMPLETE:
            self.get_logger().error(f"finishing incomplete after {self.watch.grace_period_s:g} s without progress: "
                                    f"{self.account.shortfall() or reason}")
        self._finish(reason, self.linger_s, outcome)

    def _finish(self, reason: str, linger_s: float = 0.0, outcome: str = "aborted") -> None:
        self.done = True
        self.reason, self.outcome = reason, outcome
        self._timer.cancel()
        self.views.close(linger_s=linger_s)      # everything logged is in the recording now
        detail = self.account.shortfall() if outcome == INCOMPLETE else ""
        self.account.final(outcome, detail or reason, self.runs.ignored)
        if outcome == INCOMPLETE:
            self.exit_code = 1
        counts = ", ".join(f"{n} {t}" for t, n in self.views.counts.items())
        ignored = self.runs.describe()
        log = self.get_logger().info if outcome == COMPLETE else self.get_logger().warning
        log(f"logged {counts or 'nothing'} ({outcome}: {detail or reason})" + (f"; {ignored}" if ignored else ""))

    # ------------------------------------------------------------------ lifecycle (run_node)
    def abort(self, reason: str) -> None:
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        """Wait until the final SinkReport is acknowledged (at most ``timeout_s``)."""
        return wait_all_acked((self.account.publisher,), timeout_s)

    def destroy_node(self):
        if not self.done:
            self._finish("node destroyed")
        return super().destroy_node()


def _check_writable(option: str, path: Path, overwrite: bool) -> None:
    """ValueError naming ``option`` when ``path`` exists (and not ``overwrite``) or its folder cannot
    be written."""
    if path.is_dir():
        raise ValueError(f"parameter {option}: {path} is a folder")
    if path.exists() and not overwrite:
        raise ValueError(f"parameter {option}: {path} exists (set overwrite to replace it)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"parameter {option}: cannot create the folder of {path}: {exc.strerror or exc}") from None
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise ValueError(f"parameter {option}: cannot write in {path.parent}")


def main(args=None) -> int:
    return run_node(RerunLogger, args)


if __name__ == "__main__":
    sys.exit(main())
