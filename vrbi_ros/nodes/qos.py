"""Topic names and QoS profiles of the vrbi node graph: the one place they are chosen.

Every node (and the launcher, the recorder and the viewer adapter) takes its topic names and
profiles from here, so publishers and subscribers always match.

Profiles
--------
``STREAM_QOS`` (``/vrbi/ground_motion``, ``/vrbi/contact_forces``, ``/vrbi/bridge_state``,
``/vrbi/wheelset_safety``): reliable, KEEP_ALL, transient-local.

* Reliable + KEEP_ALL: a sample is never overwritten or dropped; a slow reader slows the
  writer down instead (measured: best effort and KEEP_LAST lose samples under overload,
  KEEP_ALL loses none; shared/docs/TOOLCHAIN.md).
* Transient-local: a subscriber that matches late (processes start in any order) still gets
  the samples already sent.  Fast DDS keeps at most 5000 samples per writer (its default
  resource limit), far more than can be in flight: the ground-motion publisher keeps at most
  ``window`` samples ahead of the solver (flow control, see
  :mod:`vrbi_ros.nodes.ground_motion_publisher`) and every reader is started before it.
  Volatile subscribers (e.g. ``ros2 topic echo``) are compatible too; they just miss history.

Subscribe to streams with ``STREAM_QOS`` as well, to receive that history.

``LATCHED_QOS`` (``/vrbi/run_info``): reliable, transient-local, KEEP_LAST 1 - a late
subscriber gets the latest value only.

``STATUS_QOS`` (``/vrbi/derailment_status``): reliable, transient-local, KEEP_LAST 256.  The
status is latched (the last message is the current summary), but its history of level
changes is kept too, so that a monitor joining late - on another host discovery can take
longer than a short run - still receives every status change (the monitor dedups by
``seq``).  Status changes are few (one per change of level, one per criterion exceeded for the
first time, plus the first and the last: at most a dozen).

``END_OF_STREAM_QOS`` (``/vrbi/end_of_stream``): reliable, transient-local, KEEP_LAST 8.  One
topic carries the :class:`vrbi_msgs.msg.EndOfStream` of every stream (``msg.topic`` names the
stream), so a writer that ends two streams (the solver) must keep both.

``DIAGNOSTICS_QOS`` (``/diagnostics``, ``diagnostic_msgs/DiagnosticArray``): reliable,
KEEP_ALL, transient-local, so a recorder keeps every status; standard tools (volatile,
reliable, depth 10) match it.

``SINK_REPORT_QOS`` (``/vrbi/sink_report``, :class:`vrbi_msgs.msg.SinkReport`): reliable,
transient-local, KEEP_LAST 1 per writer - each sink's latest account is all that matters (its
progress for the ground-motion publisher's flow control, its final account for the launcher).

``RUN_END`` (``/vrbi/run_end``, :class:`vrbi_msgs.msg.RunEnd`): the launcher's verdict,
``LATCHED_QOS``.

Readers of topics that several writers share (RunInfo, EndOfStream, statuses, sink reports:
another run on the same domain has writers on them too) subscribe with :func:`keep_all` - a
KEEP_ALL reader history, so that one writer's sample never overwrites another's in the reader
before it is taken.

Batches
-------
A stream topic carries batches of consecutive samples (``vrbi_msgs/GroundMotionBatch`` of
``GroundMotion``, ... :data:`TOPICS`; the sample types in :data:`SAMPLE_TYPES`): every message
costs each reader a wake-up whatever it holds, and the writers put into one message what they
have at one moment (:mod:`vrbi_ros.nodes.streams`).  Seq, the EndOfStream's ``total_count`` and
the flow-control window count samples, never messages; the KEEP_ALL history holds at most
``window`` samples, so fewer messages.

Run identity
------------
Every message of a run carries its ``run_id`` (RunInfo.run_id, a UUID) as the first field;
every node ignores (and counts) messages of another run, see :class:`vrbi_ros.nodes.RunFilter`.

Flow control
------------
The ground-motion publisher sends sample i only when i <= acked + window, where acked is the
lowest of the solver's answer (the seq of its BridgeState) and every sink's ``acked_seq``
(SinkReport): a sink that cannot keep up slows the whole run down instead of losing samples.

Publishing
----------
What a ``publish`` costs (measured, docs/benchmarks.md "Node graph", 2026-12-16): with these
profiles Fast DDS never blocks a writer on its readers here - the history (KEEP_ALL, at most
``window`` samples in flight) stays far below its 5000-sample limit, so ``max_blocking_time`` is
never reached, and transient-local durability costs nothing measurable per sample (a writer
with 1500 samples kept publishes as fast as a volatile KEEP_LAST one).  In Fast DDS' default
*synchronous* mode the publishing thread itself serialises the sample and hands it to every
matched reader (shared-memory transport between local processes, no data-sharing: the types
are unbounded), waking each reader's receiving thread; on two busy cores that wall time (0.4 ms
for 4 readers of 5.5 kB, against 0.1 ms of its own CPU) grows with the load, as the readers'
processes run in between.  The *asynchronous* mode (``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``)
instead queues the sample for Fast DDS' sending thread, and a ``publish`` alone is cheaper
(0.09 ms); the launcher used it for a while.  End to end it is not: it adds a hand-off to
another thread per sample on a machine already switching ~100 times per sample, and in six
alternated rate-1 runs of the graph (events executor, 2 cores) the synchronous mode gave a
latency p50 / p99 of 6.0 / 84 ms (medians) against 15 / 127 ms, and ``--max-speed`` 1.47x
against 1.35x (docs/benchmarks.md, 2026-12-16 afternoon).  So the nodes publish synchronously
(Fast DDS' default; the environment may still choose the other mode).
Nothing is lost either way: the samples are still reliable and kept until acknowledged.

End of a run
------------
Each stream ends with an ``EndOfStream`` on ``/vrbi/end_of_stream`` (``topic`` = the stream,
``last_seq``, ``total_count``, ``reason``: ``"completed"`` or why not).  Nodes propagate the
reason downstream, so the run is over when the EndOfStream of ``/vrbi/wheelset_safety``
(the derailment monitor, last in the chain) has arrived; the monitor publishes its final
``DerailmentStatus`` just before it.  Messages on different topics are not ordered with respect
to each other: a consumer that wants every sample waits until it holds ``total_count`` samples
of the stream, not merely the EndOfStream.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    "GROUND_MOTION", "RUN_INFO", "END_OF_STREAM", "CONTACT_FORCES", "BRIDGE_STATE",
    "WHEELSET_SAFETY", "DERAILMENT_STATUS", "DIAGNOSTICS", "SINK_REPORT", "RUN_END", "STREAMS", "TOPICS",
    "STREAM_QOS", "LATCHED_QOS", "STATUS_QOS", "END_OF_STREAM_QOS", "DIAGNOSTICS_QOS", "SINK_REPORT_QOS",
    "DEFAULT_WINDOW", "DEFAULT_SINK_WINDOW", "SAMPLE_TYPES", "topic_types", "sample_types", "qos_for", "keep_all", "FASTDDS_PROFILES_XML", "PROFILES_VARIABLES", "use_fastdds_profiles",
]

# ----------------------------------------------------------------------------- topic names
GROUND_MOTION = "/vrbi/ground_motion"          # vrbi_msgs/GroundMotionBatch, stream (publisher)
RUN_INFO = "/vrbi/run_info"                    # vrbi_msgs/RunInfo, latched (publisher)
END_OF_STREAM = "/vrbi/end_of_stream"          # vrbi_msgs/EndOfStream, latched (every stream's writer)
CONTACT_FORCES = "/vrbi/contact_forces"        # vrbi_msgs/ContactForcesBatch, stream (solver)
BRIDGE_STATE = "/vrbi/bridge_state"            # vrbi_msgs/BridgeStateBatch, stream (solver)
WHEELSET_SAFETY = "/vrbi/wheelset_safety"      # vrbi_msgs/WheelsetSafetyBatch, stream (monitor)
DERAILMENT_STATUS = "/vrbi/derailment_status"  # vrbi_msgs/DerailmentStatus, latched (monitor)
DIAGNOSTICS = "/diagnostics"                   # diagnostic_msgs/DiagnosticArray (solver, monitor)
SINK_REPORT = "/vrbi/sink_report"              # vrbi_msgs/SinkReport, latest per writer (recorder, logger)
RUN_END = "/vrbi/run_end"                      # vrbi_msgs/RunEnd, latched (the launcher)

#: the sequenced streams (``seq`` consecutive from 0, ended by an EndOfStream), in data-flow order
STREAMS = (GROUND_MOTION, CONTACT_FORCES, BRIDGE_STATE, WHEELSET_SAFETY)

# ----------------------------------------------------------------------------- profiles
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=256,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
END_OF_STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=8,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
SINK_REPORT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: topic -> (message type name "package/Type", QoS profile) of every topic of the graph
TOPICS: dict[str, tuple[str, QoSProfile]] = {
    GROUND_MOTION: ("vrbi_msgs/GroundMotionBatch", STREAM_QOS),
    RUN_INFO: ("vrbi_msgs/RunInfo", LATCHED_QOS),
    END_OF_STREAM: ("vrbi_msgs/EndOfStream", END_OF_STREAM_QOS),
    CONTACT_FORCES: ("vrbi_msgs/ContactForcesBatch", STREAM_QOS),
    BRIDGE_STATE: ("vrbi_msgs/BridgeStateBatch", STREAM_QOS),
    WHEELSET_SAFETY: ("vrbi_msgs/WheelsetSafetyBatch", STREAM_QOS),
    DERAILMENT_STATUS: ("vrbi_msgs/DerailmentStatus", STATUS_QOS),
    DIAGNOSTICS: ("diagnostic_msgs/DiagnosticArray", DIAGNOSTICS_QOS),
    SINK_REPORT: ("vrbi_msgs/SinkReport", SINK_REPORT_QOS),
    RUN_END: ("vrbi_msgs/RunEnd", LATCHED_QOS),
}


#: the flow-control window's default [samples]: at most this many samples of a stream in flight
#: ahead of its slowest reader (the publisher's, the sinks' and ``vrbi launch --window`` default;
#: 128 = 0.64 s of ground motion at dt 0.005 s: alternated runs at --max-speed gave 1.47-2.20x
#: against 1.26-1.49x with 32, docs/benchmarks.md)
DEFAULT_WINDOW = 128
#: the sinks' flow-control window's default [samples]: at most this many samples in flight ahead
#: of the slowest sink (the recorder, the Rerun logger), which runs at the lowest priority and
#: catches up in idle time (``vrbi launch --sink-window``)
DEFAULT_SINK_WINDOW = 1024

#: stream -> the type of one sample ("package/Type"): what a stream's batches carry, and what a
#: bag records of it (one record per sample, see :mod:`vrbi_ros.nodes.mcap_recorder`)
SAMPLE_TYPES: dict[str, str] = {
    GROUND_MOTION: "vrbi_msgs/GroundMotion",
    CONTACT_FORCES: "vrbi_msgs/ContactForces",
    BRIDGE_STATE: "vrbi_msgs/BridgeState",
    WHEELSET_SAFETY: "vrbi_msgs/WheelsetSafety",
}


def _message_class(type_name: str) -> type:
    import importlib

    package, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def sample_types() -> dict[str, type]:
    """stream -> message class of one sample (:data:`SAMPLE_TYPES`)."""
    return {topic: _message_class(name) for topic, name in SAMPLE_TYPES.items()}


def topic_types() -> dict[str, type]:
    """topic -> message class of every topic in :data:`TOPICS` (imports the message packages)."""
    return {topic: _message_class(type_name) for topic, (type_name, _) in TOPICS.items()}


def qos_for(topic: str) -> QoSProfile:
    """The QoS profile of ``topic`` (one of :data:`TOPICS`)."""
    try:
        return TOPICS[topic][1]
    except KeyError:
        raise ValueError(f"topic {topic!r} is not a topic of the vrbi graph ({', '.join(TOPICS)})") from None


def keep_all(qos: QoSProfile) -> QoSProfile:
    """``qos`` with a KEEP_ALL reader history: matches the same publishers (history is not part of
    QoS matching) but never drops a sample that arrived before the executor took it -- e.g. two
    status changes in quick succession on a KEEP_LAST(1) latched topic, or the RunInfo of two
    runs on one domain."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=max(1, int(qos.depth)), reliability=qos.reliability,
                      durability=qos.durability, deadline=qos.deadline, lifespan=qos.lifespan,
                      liveliness=qos.liveliness, liveliness_lease_duration=qos.liveliness_lease_duration)


#: Fast DDS XML profile of every vrbi participant (:func:`use_fastdds_profiles`): every data
#: writer announces what it holds unacknowledged (a heartbeat) 100 ms after the last one instead
#: of Fast DDS' default 3 s, and 5 ms after a reader matches instead of 12 ms; every participant
#: announces itself 10 times 50 ms apart when it starts (Fast DDS: 5 times, 100 ms).  Why: a reader
#: that matches the writer after the writer matched it (discovery completes on the two sides at
#: different moments) discards the samples that came first - an unknown writer's - and asks
#: for them again only when the next heartbeat arrives.  With the default period the first
#: sample of a stream started right after a node came up waited 0.6-2.2 s for that repair
#: (measured on the GroundMotion -> ContactForces hop, 3 of 4 one-car runs; docs/benchmarks.md);
#: with 100 ms it waits at most about that.  A writer whose samples are all acknowledged sends
#: no periodic heartbeat, so an idle graph costs nothing more.  The QoS of every entity
#: (reliability, durability, history) is still the one rmw_fastrtps sets from this module's
#: profiles; only the timing comes from here.
#:
#: Every participant also repeats its announcement every 0.5 s (``leaseAnnouncement``; Fast DDS:
#: 3 s).  A participant that misses another's initial announcements (both starting on a busy CPU,
#: as the nodes of ``vrbi launch`` do) finds it only at the next periodic one: with 3 s the
#: monitor heard the publisher's RunInfo 2.9 s after the publisher came up and the solver began
#: its stream 2.3 s late, in nearly every ``vrbi launch --max-speed`` (whole command 8.6-9.0 s
#: against 6.5-7.0 s with 0.5 s; docs/benchmarks.md).  Six participants announcing twice a
#: second cost a few hundred bytes each time; the lease (Fast DDS' 20 s) is unchanged.
FASTDDS_PROFILES_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="vrbi_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="vrbi_writer" is_default_profile="true">
    <times>
      <initialHeartbeatDelay><sec>0</sec><nanosec>5000000</nanosec></initialHeartbeatDelay>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""

#: the variables through which Fast DDS finds an XML profiles file (2.x reads the first, 3.x the second)
PROFILES_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_fastdds_profiles() -> dict:
    """Make this process's participant (and its children's) use :data:`FASTDDS_PROFILES_XML`,
    unless the environment already names a profiles file (the user's own middleware settings
    win): writes it once into the temporary directory (its name holds a digest of the text) and
    sets :data:`PROFILES_VARIABLES`.  Call before ``rclpy.init``.  Returns the variables set ({}
    if none)."""
    import hashlib
    import os
    import tempfile

    from vrbi_ros.engine.paths import atomic_path

    if any(os.environ.get(v) for v in PROFILES_VARIABLES):
        return {}
    digest = hashlib.sha256(FASTDDS_PROFILES_XML.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"vrbi_fastdds_profiles_{digest}.xml"
    try:
        if not path.is_file() or path.read_text() != FASTDDS_PROFILES_XML:
            with atomic_path(path) as tmp:
                tmp.write_text(FASTDDS_PROFILES_XML)
    except OSError:                              # pragma: no cover - no writable temporary directory
        return {}
    out = {v: str(path) for v in PROFILES_VARIABLES}
    os.environ.update(out)
    return out
