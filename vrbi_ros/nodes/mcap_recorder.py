"""Node ``mcap_recorder``: every message of the run into an MCAP bag, byte for byte.

Subscribes
    every topic of :data:`vrbi_ros.nodes.qos.TOPICS` that matches the ``topics`` patterns
    (default ``/vrbi/*`` and ``/diagnostics``) with that topic's profile (streams reliable +
    KEEP_ALL + transient-local, so nothing is dropped and a late start still gets the history;
    latched topics transient-local) but always a KEEP_ALL reader history, as *raw* subscriptions: the CDR bytes are written exactly as
    they arrived, never decoded and re-encoded - except the streams' batches
    (:mod:`vrbi_ros.nodes.streams`): each sample of a batch becomes its own record, of the sample
    type (``vrbi_msgs/msg/GroundMotion``, ...), serialized on its own, so the bag holds one
    message per simulation step as plotting tools expect.  With ``discover`` other matching topics seen in
    the graph are recorded too (their types are looked up in the graph, their QoS adapted to the
    publishers': reliable and transient-local only if every publisher offers it).
Writes
    ``bag_path`` (default ``bags/<UTC time>.mcap``) with :class:`vrbi_ros.io.mcap_io.BagWriter`:
    ros2msg schemas, zstd chunks of ``chunk_size`` bytes, log time = receive time, publish time =
    the message stamp.  Each chunk reaches the kernel as soon as it is complete (and at the
    latest ``max_chunk_age_s`` after its first message), so after a ``kill -9`` the file is
    readable up to its last complete chunk (``BagReader(path, allow_truncated=True)``).

Only this run's messages: every vrbi message carries ``run_id`` as its first field, read here
from the raw bytes (:func:`vrbi_ros.io.messages.cdr_run_id`; ``/diagnostics``: the statuses'
``hardware_id``); messages of another run on the same ROS domain are not recorded, but counted
(``foreign_messages``).  The run is the parameter ``run_id`` (the launcher's), or with '' the run
of the first message that names one (messages before it wait for it).  Of ``/vrbi/sink_report``
only final reports are recorded.

Accounting and flow control (:class:`vrbi_ros.nodes.sink.SinkAccount`): the recorder publishes
its progress (``acked_seq``) for the ground-motion publisher's flow control, so the bag holds
every sample at any speed, and at the end its final SinkReport (received / written per stream
against the publisher's count, outcome complete / aborted / incomplete), which is also written
into the bag as its last message: the bag's end marker.  An aborted run's bag also holds the
launcher's RunEnd (outcome "aborted", the reason, the node that failed first) just before it.

End of the run (:class:`vrbi_ros.nodes.sink.RunEndWatch`, shared with ``rerun_logger``): the
recorder finishes the bag (summary, footer) once the EndOfStream of ``/vrbi/wheelset_safety``
(the run's last word, see :mod:`vrbi_ros.nodes.qos`) has arrived, every stream that sent an
EndOfStream has delivered ``total_count`` samples, the final DerailmentStatus is in and nothing
more has arrived for ``settle_s``; a stream still delivering is waited for, one that stalls for
``grace_period_s`` is given up (outcome incomplete, exit status 1).  A RunEnd of an aborted run
ends it after ``settle_s`` of quiet; SIGINT / SIGTERM also finish the file properly.  Without
``/vrbi/end_of_stream`` among the recorded topics only a signal ends the recording.

An existing ``bag_path`` is an error (exit 2) unless ``overwrite`` is true.  ``delay_per_message_s``
(tests only) makes the recorder slow on purpose.
"""

from __future__ import annotations

import fnmatch
import functools
import importlib
import inspect
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from vrbi_ros.io.mcap_io import BagWriter, DEFAULT_CHUNK_SIZE, DEFAULT_MAX_CHUNK_AGE_S, SchemaNotFoundError
from vrbi_ros.io.messages import cdr_run_id
from vrbi_ros.nodes import (RunFilter, create_drained_subscription, declare, declare_run_id, run_node,
                            wait_all_acked)
from vrbi_ros.nodes.qos import (DEFAULT_WINDOW, DERAILMENT_STATUS, DIAGNOSTICS, END_OF_STREAM, RUN_END, SAMPLE_TYPES,
                                SINK_REPORT, STREAMS, TOPICS, keep_all)
from vrbi_ros.nodes.sink import COMPLETE, INCOMPLETE, RunEndWatch, SinkAccount

__all__ = ["McapRecorder", "RunEndWatch", "default_bag_path", "keep_all", "main"]

DEFAULT_TOPICS = ["/vrbi/*", "/diagnostics"]


def default_bag_path() -> str:
    return str(Path("bags") / f"{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}.mcap")


def rosbag2_qos_yaml(qos: QoSProfile) -> str:
    """The QoS as rosbag2 writes it in the ``offered_qos_profiles`` channel metadata (policies by
    their names: rclpy's policy IntEnums share values across policies - KEEP_LAST, RELIABLE and
    TRANSIENT_LOCAL are all 1 - so they cannot be keys of one table).  Used only when
    :meth:`BagWriter.add_topic` takes no ``qos`` argument (it writes the full profile itself)."""
    def name(policy) -> str:
        return str(getattr(policy, "name", policy)).lower()

    return (f"- history: {name(qos.history)}\n"
            f"  depth: {int(qos.depth)}\n"
            f"  reliability: {name(qos.reliability)}\n"
            f"  durability: {name(qos.durability)}\n"
            f"  liveliness: automatic\n"
            f"  avoid_ros_namespace_conventions: false\n")


_ADD_TOPIC_TAKES_QOS = "qos" in inspect.signature(BagWriter.add_topic).parameters


def _message_class(type_name: str):
    """``pkg/msg/Type`` or ``pkg/Type`` -> the generated Python class."""
    parts = type_name.split("/")
    package, name = parts[0], parts[-1]
    return getattr(importlib.import_module(f"{package}.msg"), name)


class McapRecorder(Node):
    """Records the run's topics, raw, into an MCAP bag (module docstring)."""

    NODE_NAME = "mcap_recorder"
    SPIN_PERIOD_S = 0.02   # run_node: take what is queued 50 times a second (vrbi_ros.nodes, spin_ready)

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.done = False
        self.exit_code = 0
        self.reason = ""
        self.outcome = ""
        path = declare(self, "bag_path", "", "the .mcap file to write; '' = bags/<UTC time>.mcap")
        overwrite = declare(self, "overwrite", False, "replace an existing bag_path (false: an existing file is an error)")
        self.patterns = list(declare(self, "topics", DEFAULT_TOPICS,
                                     "topics to record (glob patterns, e.g. /vrbi/*)"))
        chunk_size = declare(self, "chunk_size", DEFAULT_CHUNK_SIZE,
                             "uncompressed MCAP chunk size: what a kill -9 can lose at most",
                             unit="bytes", low=1024, high=64 * 2**20)
        max_age = declare(self, "max_chunk_age_s", DEFAULT_MAX_CHUNK_AGE_S,
                          "a partly filled chunk is written once its first message is this old",
                          unit="s", low=0.01, high=60.0)
        grace = declare(self, "grace_period_s", 2.0,
                        "after the final EndOfStream, give up a stream that delivers nothing for this long",
                        unit="s", low=0.0, high=600.0)
        self.discover = declare(self, "discover", True, "also record matching topics found in the graph")
        fsync = declare(self, "fsync", False, "fsync every chunk (survives a power loss, slower)")
        window = declare(self, "window", DEFAULT_WINDOW, "the publisher's flow-control window (progress is reported "
                         "every window / 4 samples)", unit="samples", low=0, high=1000)
        self.delay_s = declare(self, "delay_per_message_s", 0.0, "tests only: sleep this long per message "
                               "(a sink that cannot keep up)", unit="s", low=0.0, high=10.0)
        self.runs = RunFilter(self.NODE_NAME, declare_run_id(self), self.get_logger().warning)
        self.bag_path = path or default_bag_path()
        settle = declare(self, "settle_s", 0.25, "once the run is complete, close after this long without a message",
                         unit="s", low=0.0, high=60.0)
        self.watch = RunEndWatch(grace, settle_s=settle)
        try:
            self.writer = BagWriter(self.bag_path, chunk_size=int(chunk_size), max_chunk_age_s=float(max_age),
                                    fsync=bool(fsync), overwrite=bool(overwrite), metadata={
                                        "recorder": self.NODE_NAME,
                                        "started_utc": datetime.now(timezone.utc).isoformat(),
                                        "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
                                        "run_id": self.runs.run_id,
                                        "topics": " ".join(self.patterns)})
        except FileExistsError:
            raise ValueError(f"parameter bag_path: {self.bag_path} exists (set overwrite to replace it)") from None
        except OSError as exc:
            raise ValueError(f"parameter bag_path: cannot write {self.bag_path}: {exc.strerror or exc}") from None
        self.account = SinkAccount(self, self.NODE_NAME, self.bag_path, lambda: self.runs.run_id, window=window)
        self._raw_subscriptions: dict[str, object] = {}
        self._decoders: dict[str, type] = {}          # topics whose messages the recorder reads
        self._with_run_id = {t for t, (type_name, _) in TOPICS.items() if type_name.startswith("vrbi_msgs/")}
        self._waiting: list[tuple[str, bytes, int]] = []   # messages that came before the run was known
        for topic, (type_name, qos) in TOPICS.items():
            if self._wanted(topic):
                self._subscribe(topic, type_name, keep_all(qos), offered=qos)
        self._timer = self.create_timer(0.1, self._tick)
        self._discover_timer = self.create_timer(0.5, self._discover) if self.discover else None
        self.get_logger().info(f"recording {len(self._raw_subscriptions)} topics into {self.bag_path}"
                               + (f" (run {self.runs.run_id})" if self.runs.run_id else ""))

    # ------------------------------------------------------------------ subscriptions
    def _wanted(self, topic: str) -> bool:
        return any(fnmatch.fnmatchcase(topic, pattern) for pattern in self.patterns)

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile, offered=None) -> bool:
        """Subscribe (raw) with reader profile ``qos``; the channel records ``offered``: the
        publishers' profile(s) (default ``qos``)."""
        offered = qos if offered is None else offered
        try:
            cls = _message_class(type_name)
            recorded = SAMPLE_TYPES.get(topic, type_name) if topic in STREAMS else type_name   # a stream: its samples
            full_type = f"{recorded.split('/')[0]}/msg/{recorded.split('/')[-1]}"
            if _ADD_TOPIC_TAKES_QOS:
                self.writer.add_topic(topic, full_type, qos=offered)
            else:
                first = offered[0] if isinstance(offered, (list, tuple)) else offered
                self.writer.add_topic(topic, full_type, metadata={"offered_qos_profiles": rosbag2_qos_yaml(first)})
        except (ImportError, AttributeError, SchemaNotFoundError, ValueError) as exc:
            self.get_logger().warning(f"not recording {topic} ({type_name}): {exc}")
            return False
        if topic in (END_OF_STREAM, DERAILMENT_STATUS, SINK_REPORT, RUN_END, DIAGNOSTICS) or topic in STREAMS:
            self._decoders[topic] = cls
        self._raw_subscriptions[topic] = create_drained_subscription(
            self, cls, topic, functools.partial(self._on_message, topic), qos, raw=True, with_info=True)
        return True

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._raw_subscriptions or not self._wanted(topic) or len(types) != 1:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            if any(i.qos_profile.reliability != ReliabilityPolicy.RELIABLE for i in infos):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if any(i.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
                qos.durability = DurabilityPolicy.VOLATILE
            if self._subscribe(topic, types[0], qos, offered=[i.qos_profile for i in infos]):
                self.get_logger().info(f"recording discovered topic {topic} ({types[0]})")

    # ------------------------------------------------------------------ messages
    def _run_of(self, topic: str, data: bytes):
        """The run id a message names (None: it names none, e.g. a discovered topic's)."""
        if topic in self._with_run_id:
            rid = cdr_run_id(data)
            return "" if rid is None else rid
        if topic == DIAGNOSTICS:
            ids = {s.hardware_id for s in deserialize_message(data, self._decoders[DIAGNOSTICS]).status}
            return self.runs.run_id if self.runs.run_id in ids else (sorted(ids)[0] if ids else "")
        return None

    def _on_message(self, topic: str, data: bytes, info) -> None:
        if self.done:
            return
        received = info.get("received_timestamp") if isinstance(info, dict) else None
        log_time = int(received) if received else time.time_ns()
        rid = self._run_of(topic, data)
        if rid is not None:
            if not self.runs.run_id and topic in self._with_run_id and rid:
                self.runs.adopt(rid)             # the first message that names a run
                self.get_logger().info(f"recording run {rid}")
                waiting, self._waiting = self._waiting, []
                for t, d, lt in waiting:
                    self._take(t, d, lt, self._run_of(t, d))
            elif not self.runs.run_id:
                self._waiting.append((topic, bytes(data), log_time))
                return
        self._take(topic, data, log_time, rid)
        self._maybe_finish()

    def _take(self, topic: str, data: bytes, log_time: int, rid) -> None:
        if rid is not None and not self.runs.accept(topic, rid):
            return
        if topic in STREAMS:
            self._take_batch(topic, data, log_time)
            return
        if self.delay_s:
            time.sleep(self.delay_s)
        cls = self._decoders.get(topic)
        msg = deserialize_message(data, cls) if cls is not None and topic != DIAGNOSTICS else None
        if topic == SINK_REPORT and not msg.final:
            return                                # progress: flow control, not part of the record
        self.account.on_received(topic)
        self.writer.write(topic, data, log_time_ns=log_time)
        self.watch.on_message(topic)
        if topic == END_OF_STREAM:
            self.watch.on_end_of_stream(msg.topic, msg.total_count, msg.time_s, msg.reason)
            self.account.on_end_of_stream(msg.topic, msg.total_count)
            self.account.time_s = max(self.account.time_s, msg.time_s)
        elif topic == DERAILMENT_STATUS:
            self.watch.on_status(msg.current_time_s)
            self.account.time_s = max(self.account.time_s, msg.current_time_s)
        elif topic == RUN_END:
            self.watch.on_run_end(msg.outcome, msg.reason)

    def _take_batch(self, topic: str, data: bytes, log_time: int) -> None:
        """A stream's batch: each sample its own record (the sample type's schema), all with the
        batch's receive time; counted per sample."""
        def write(m) -> bool:
            self.writer.write(topic, serialize_message(m), log_time_ns=log_time)
            return True

        self.account.take_batch(topic, deserialize_message(data, self._decoders[topic]), write, watch=self.watch,
                                log=lambda why: self.get_logger().error(f"not recorded: {why}"), delay_s=self.delay_s)

    def _tick(self) -> None:
        if not self.done:
            self.writer.flush_if_due()
            self.account.progress(force=True)
            self._maybe_finish()

    def _maybe_finish(self) -> None:
        if self.done or not self.watch.done(set(self.writer.topics)):
            return
        outcome, reason = self.watch.outcome(set(self.writer.topics))
        if outcome == INCOMPLETE:
            self.get_logger().error(f"finishing incomplete after {self.watch.grace_period_s:g} s without progress: "
                                    f"{self.account.shortfall() or reason}")
        self._finish(reason, outcome)

    def _finish(self, reason: str, outcome: str = "aborted") -> None:
        from rclpy.serialization import serialize_message

        self.done = True
        self.reason, self.outcome = reason, outcome
        self._timer.cancel()
        if self._discover_timer is not None:
            self._discover_timer.cancel()
        if self._waiting:                         # the run never named itself: keep what came
            for t, d, lt in self._waiting:
                self.writer.write(t, d, log_time_ns=lt)
            self._waiting = []
        detail = self.account.shortfall() if outcome == INCOMPLETE else ""
        final = self.account.final(outcome, detail or reason, self.runs.ignored)
        if SINK_REPORT in self.writer.topics:     # the bag's last word: what it holds and how it ended
            self.writer.write(SINK_REPORT, serialize_message(final))
        self.writer.close()
        if outcome == INCOMPLETE:
            self.exit_code = 1
        counts = self.writer.counts
        ignored = self.runs.describe()
        log = self.get_logger().info if outcome == COMPLETE else self.get_logger().warning
        log(f"{sum(counts.values())} messages on {len(counts)} topics written to {self.bag_path} ({outcome}: "
            f"{detail or reason})" + (f"; {ignored}" if ignored else ""))

    # ------------------------------------------------------------------ lifecycle (run_node)
    def abort(self, reason: str) -> None:
        """Stop now: finish the bag properly (summary and footer) with what it holds."""
        if not self.done:
            self._finish(reason)

    def flush(self, timeout_s: float) -> bool:
        """Wait until the final SinkReport is acknowledged (at most ``timeout_s``)."""
        return wait_all_acked((self.account.publisher,), timeout_s)

    def destroy_node(self):
        if not self.done:
            self._finish("node destroyed")
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(McapRecorder, args)


if __name__ == "__main__":
    sys.exit(main())
