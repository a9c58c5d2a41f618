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

Ends like ``mcap_recorder`` (:class:`vrbi_ros.nodes.mcap_recorder.RunEndWatch`): after the
EndOfStream of ``/vrbi/wheelset_safety``, every stream complete and the final DerailmentStatus
in, or ``grace_period_s`` later; it then flushes the views, keeps serving ``linger_s`` more
seconds, closes the recording and exits 0.
"""

from __future__ import annotations

import functools
import sys

from rclpy.node import Node

from vrbi_ros.io.rerun_views import DEFAULT_MAGNIFICATION, RerunViews, SceneGeometry
from vrbi_ros.nodes import declare, run_node
from vrbi_ros.nodes.mcap_recorder import RunEndWatch, keep_all
from vrbi_ros.nodes.qos import DERAILMENT_STATUS, DIAGNOSTICS, END_OF_STREAM, TOPICS, WHEELSET_SAFETY, topic_types

__all__ = ["RerunLogger", "main"]


class RerunLogger(Node):
    """Logs the run's messages into Rerun through :class:`RerunViews` (module docstring)."""

    NODE_NAME = "rerun_logger"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.done = False
        self.exit_code = 0
        self.reason = ""
        rrd_path = declare(self, "rrd_path", "", "the .rrd file to write; '' = none")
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
                        "after the final EndOfStream, wait at most this long for missing messages",
                        unit="s", low=0.0, high=600.0)
        self.linger_s = declare(self, "linger_s", 0.0, "keep serving this long after the run", unit="s",
                                low=0.0, high=86400.0)
        self.views = RerunViews.create(rrd_path=rrd_path or None, serve=serve, spawn=spawn, bind=bind,
                                       grpc_port=grpc_port, web_port=web_port, magnification=magnification,
                                       scene_interval_s=scene_interval, geometry=SceneGeometry(span_m=span))
        self.watch = RunEndWatch(grace)
        classes = topic_types()
        for topic, (type_name, qos) in TOPICS.items():
            if topic == DIAGNOSTICS:
                continue
            self.create_subscription(classes[topic], topic,
                                     functools.partial(self._on_message, topic, type_name), keep_all(qos))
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
        self.views.log_message(type_name, msg)
        self.watch.on_message(topic)
        if topic == END_OF_STREAM:
            self.watch.on_end_of_stream(msg.topic, msg.total_count, msg.time_s, msg.reason)
        elif topic == DERAILMENT_STATUS:
            self.watch.on_status(msg.current_time_s)
        self._maybe_finish()

    def _tick(self) -> None:
        if not self.done:
            self.views.poll()
            self._maybe_finish()

    def _maybe_finish(self) -> None:
        if self.done or not self.watch.done():
            return
        missing = self.watch.missing()
        if missing:
            self.get_logger().warning(f"finishing after the {self.watch.grace_period_s:g} s grace period "
                                      f"without {', '.join(missing)}")
        self._finish(self.watch.reasons.get(WHEELSET_SAFETY, "completed"), self.linger_s)

    def _finish(self, reason: str, linger_s: float = 0.0) -> None:
        self.done = True
        self.reason = reason
        self._timer.cancel()
        self.views.close(linger_s=linger_s)
        counts = ", ".join(f"{n} {t}" for t, n in self.views.counts.items())
        self.get_logger().info(f"logged {counts or 'nothing'} ({reason})")

    # ------------------------------------------------------------------ lifecycle (run_node)
    def abort(self, reason: str) -> None:
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        return True                                   # publishes nothing

    def destroy_node(self):
        if not self.done:
            self._finish("node destroyed")
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(RerunLogger, args)


if __name__ == "__main__":
    sys.exit(main())
