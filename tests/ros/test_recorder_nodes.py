"""The mcap_recorder and rerun_logger nodes as processes, fed by a publisher in this test process.

The test publishes every topic of vrbi_ros.nodes.qos.TOPICS (with its profile) as raw CDR
bytes, serialized once and kept, so the bag can be compared byte for byte with what was sent
(the streams in batches of BATCH samples, which the bag holds one record per sample: compared
field by field):
RunInfo, STEPS samples of each stream, diagnostics, two DerailmentStatus, then the
EndOfStream of every stream with the final status just before the last one, as the graph does.
Both nodes must then finish by themselves (exit 0) with a final SinkReport accounting for every
sample (the recorder's is the bag's last message).  Beside the run, another run's messages
(another run_id: its RunInfo, samples and EndOfStreams) are published too: neither node takes
any of them.  Domain: the session's ROS_DOMAIN_ID
(tests/conftest.py); every wait is bounded.

What "byte for byte" means here: the recorder stores the payload exactly as the middleware
delivers it, and Fast DDS delivers a serialized payload zero-padded at the end to a multiple of
4 bytes (seen: RunInfo 146 bytes sent, 148 received).  So the expectation is
``recorded == sent + b"\0" * (-len(sent) % 4)``; a payload whose length is already a multiple
of 4 (most of them) arrives unchanged.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vrbi_msgs.msg")

from rclpy.context import Context  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

import vrbi_msg_samples as S  # noqa: E402
from vrbi_ros.io import messages as M  # noqa: E402
from vrbi_ros.io.mcap_io import BagReader, TruncatedBagError, summarize  # noqa: E402
from vrbi_ros.nodes import qos  # noqa: E402

STEPS = 40
BATCH = 3          # samples per published stream batch (40 = 13 batches of 3 and one of 1)
OTHER_RUN = "another-run-on-the-same-domain"
TIMEOUT_S = 40.0
ROOT = Path(__file__).resolve().parents[2]


def on_the_wire(data: bytes) -> bytes:
    """A payload as a subscriber receives it: zero-padded to a multiple of 4 bytes."""
    return data + b"\0" * (-len(data) % 4)


def recorded_as_sent(reader, topic: str, sent: list) -> tuple[bool, str]:
    """Are the bag's messages of ``topic`` what was sent?  Byte for byte as delivered
    (:func:`on_the_wire`); a stream's, one record per sample of the batches sent, each equal field
    by field to the sample (the recorder serializes each sample of a batch on its own, and the
    CDR alignment padding of a fresh serialization is uninitialised, so bytes cannot be compared)."""
    from rclpy.serialization import deserialize_message

    got = [m.data for m in reader.messages(topic)]
    if len(got) != len(sent):
        return False, f"{topic}: {len(got)} recorded, {len(sent)} sent"
    if topic not in qos.STREAMS:
        same = got == [on_the_wire(d) for d in sent]
        return same, "" if same else f"{topic}: bytes differ"
    cls = qos.sample_types()[topic]
    assert reader.topics[topic] == qos.SAMPLE_TYPES[topic].replace("/", "/msg/")
    for i, (data, msg) in enumerate(zip(got, sent)):
        try:
            S.assert_msg_equal(msg, deserialize_message(data, cls))
        except AssertionError as exc:
            return False, f"{topic}: record {i}: {exc}"
    return True, ""


def start_node(module: str, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", f"vrbi_ros.nodes.{module}", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.kill()
    out, _ = proc.communicate(timeout=10)
    return out[-3000:]


def deep(profile):
    """The graph's profile with a writer history of at least 64 samples.

    The publisher counts a subscription as soon as *it* has matched the reader, which can be
    before the reader has matched the writer; what is published in between reaches the reader
    only through the writer's transient-local history, and LATCHED_QOS keeps 1 sample.  This
    test publishes a whole run within milliseconds of the match, so with depth 1 the early
    DerailmentStatus were sometimes never delivered (seen: 1 of 3).  That is the documented
    late-joiner behaviour of a latched topic, not the recorder; a deeper writer history makes
    the test exact.  History depth takes no part in QoS matching, so the nodes match as in the graph.
    """
    from rclpy.qos import HistoryPolicy, QoSProfile
    if profile.history != HistoryPolicy.KEEP_LAST:
        return profile
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(64, profile.depth),
                      reliability=profile.reliability, durability=profile.durability)


class Publisher:
    """One publisher per graph topic, in a private context; publishes raw bytes and remembers them."""

    created = 0

    def __init__(self):
        Publisher.created += 1
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"vrbi_test_graph_{os.getpid()}_{Publisher.created}", context=self.context)
        types = qos.topic_types()
        self.pubs = {topic: self.node.create_publisher(types[topic], topic, deep(profile))
                     for topic, (_, profile) in qos.TOPICS.items()}
        self.sent: dict[str, list] = {topic: [] for topic in self.pubs}   # bytes; a stream's: its samples
        self.pending: dict[str, list] = {topic: [] for topic in qos.STREAMS}

    def wait_for_subscribers(self, counts: dict[str, int], procs=(), timeout: float = TIMEOUT_S) -> bool:
        """Until each topic has ``counts[topic]`` subscribers; False on timeout or if a process died."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and all(p.poll() is None for p in procs):
            if all(self.pubs[t].get_subscription_count() >= n for t, n in counts.items()):
                return True
            time.sleep(0.05)
        return False

    def publish(self, topic: str, msg) -> None:
        """Non-stream topics: sent now (bytes remembered).  A stream's sample: collected, sent in
        batches of ``BATCH`` (:meth:`flush` sends the rest; the samples are remembered)."""
        if topic in qos.STREAMS:
            self.pending[topic].append(msg)
            self.sent[topic].append(msg)
            if len(self.pending[topic]) >= BATCH:
                self.flush(topic)
            return
        data = serialize_message(msg)
        self.pubs[topic].publish(data)
        self.sent[topic].append(data)

    def flush(self, *topics: str) -> None:
        for topic in topics or qos.STREAMS:
            if self.pending[topic]:
                self.pubs[topic].publish(M.batch_msg(self.pending[topic]))
                self.pending[topic] = []

    def close(self) -> None:
        self.node.destroy_node()
        self.context.try_shutdown()


def publish_run(pub: Publisher, steps: int = STEPS, *, end: bool = True, foreign: bool = False) -> None:
    """The messages of a short run, in the graph's order (see the module docstring); with
    ``foreign``, another run's messages interleaved (published, not remembered as sent)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from vrbi_msgs.msg import EndOfStream

    def other(topic, msg):
        if foreign:
            msg.run_id = OTHER_RUN
            pub.pubs[topic].publish(M.batch_msg([msg]) if topic in qos.STREAMS else msg)

    other(qos.RUN_INFO, S.run_info())
    pub.publish(qos.RUN_INFO, S.run_info())
    t = 0.0
    for k in range(steps):
        t = 0.005 * k
        gm = S.ground_motion(k)
        cf, bs, ws = S.contact_forces(), S.bridge_state(), S.wheelset_safety()
        for msg in (gm, cf, bs, ws):
            msg.seq, msg.stamp, msg.time_s = k, S.stamp_of(t), t
        pub.publish(qos.GROUND_MOTION, gm)
        pub.publish(qos.CONTACT_FORCES, cf)
        pub.publish(qos.BRIDGE_STATE, bs)
        pub.publish(qos.WHEELSET_SAFETY, ws)
        if k < 5:
            other(qos.WHEELSET_SAFETY, S.wheelset_safety())
        if k in (0, steps // 2):
            status = S.derailment_status()
            status.seq, status.current_time_s = (0 if k == 0 else 1), t
            pub.publish(qos.DERAILMENT_STATUS, status)
        if k % 10 == 0:
            diag = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.OK, name="vrbi", message=f"{k}",
                                                            hardware_id=S.RUN_ID)])
            diag.header.stamp = S.stamp_of(t)
            pub.publish(qos.DIAGNOSTICS, diag)
    pub.flush()
    if not end:
        return
    for stream in (qos.GROUND_MOTION, qos.CONTACT_FORCES, qos.BRIDGE_STATE):
        pub.publish(qos.END_OF_STREAM, EndOfStream(run_id=S.RUN_ID, stamp=S.stamp_of(t), time_s=t, last_seq=steps - 1,
                                                   total_count=steps, topic=stream, reason="completed"))
    other(qos.END_OF_STREAM, EndOfStream(stamp=S.stamp_of(t), time_s=t, last_seq=4, total_count=5,
                                         topic=qos.WHEELSET_SAFETY, reason="completed"))
    final = S.derailment_status()
    final.seq, final.current_time_s = 2, t
    pub.publish(qos.DERAILMENT_STATUS, final)
    pub.publish(qos.END_OF_STREAM, EndOfStream(run_id=S.RUN_ID, stamp=S.stamp_of(t), time_s=t, last_seq=steps - 1,
                                               total_count=steps, topic=qos.WHEELSET_SAFETY, reason="completed"))


def wait_exit(procs, timeout: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(p.poll() is None for p in procs):
        time.sleep(0.05)


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    """Recorder and Rerun logger recording one published run; both left to exit by themselves."""
    out = tmp_path_factory.mktemp("graph")
    bag, rrd = out / "run.mcap", out / "run.rrd"
    recorder = start_node("mcap_recorder", f"bag_path:={bag}", "grace_period_s:=10.0", f"run_id:={S.RUN_ID}")
    logger = start_node("rerun_logger", f"rrd_path:={rrd}", "grace_period_s:=10.0", f"run_id:={S.RUN_ID}")
    pub = Publisher()
    from vrbi_msgs.msg import SinkReport
    reports = []
    pub.node.create_subscription(SinkReport, qos.SINK_REPORT, reports.append, qos.keep_all(qos.SINK_REPORT_QOS))
    try:
        wanted = {t: (1 if t in (qos.DIAGNOSTICS, qos.SINK_REPORT) else 2) for t in qos.TOPICS}
        matched = pub.wait_for_subscribers(wanted, (recorder, logger))
        deadline = time.monotonic() + TIMEOUT_S          # and their report writers found ours (final reports)
        while matched and len(pub.node.get_publishers_info_by_topic(qos.SINK_REPORT)) < 2:
            matched = time.monotonic() < deadline and recorder.poll() is None and logger.poll() is None
            time.sleep(0.05)
        if matched:
            publish_run(pub, foreign=True)
            wait_exit([recorder, logger])
            from rclpy.executors import SingleThreadedExecutor
            executor = SingleThreadedExecutor(context=pub.context)
            executor.add_node(pub.node)
            deadline = time.monotonic() + 10                 # their final reports, sent before they exited
            while time.monotonic() < deadline and len({r.sink for r in reports if r.final}) < 2:
                executor.spin_once(timeout_sec=0.05)
            executor.shutdown()
        logs = {"mcap_recorder": (recorder.poll(), stop(recorder)), "rerun_logger": (logger.poll(), stop(logger))}
    finally:
        pub.close()          # now: its transient-local history must not reach the other tests' nodes
        for proc in (recorder, logger):
            if proc.poll() is None:
                stop(proc)
    assert matched, f"the nodes never subscribed to every topic: {logs}"
    finals = {r.sink: r for r in reports if r.final}
    return {"bag": bag, "rrd": rrd, "sent": pub.sent, "logs": logs, "finals": finals}


def test_recorder_exits_after_the_end_of_the_run(graph_run):
    """Exit status 0 after the final EndOfStream (not killed by the fixture), bag complete."""
    code, log = graph_run["logs"]["mcap_recorder"]
    assert code == 0, log
    assert BagReader(graph_run["bag"]).complete


def test_recorder_stores_every_message_byte_for_byte(graph_run):
    """Every topic: the recorded payloads are exactly the published bytes of the run (as delivered,
    see the module docstring), in publication order, none of the other run's; types are the
    graph's; no stream loss; publish time = stamp."""
    reader = BagReader(graph_run["bag"])
    sent = graph_run["sent"]
    assert set(reader.topics) == set(qos.TOPICS)
    for topic, (type_name, _) in qos.TOPICS.items():
        package, name = qos.SAMPLE_TYPES.get(topic, type_name).split("/")   # a stream: its samples
        assert reader.topics[topic] == f"{package}/msg/{name}"
        if topic == qos.SINK_REPORT:                    # the sinks' own final reports (next test)
            continue
        ok, why = recorded_as_sent(reader, topic, sent[topic])
        assert ok, why
    summary = summarize(graph_run["bag"])
    for stream in qos.STREAMS:
        assert summary.topics[stream].count == STEPS and summary.topics[stream].lost == 0
    for m in reader.messages(qos.CONTACT_FORCES):
        assert m.publish_time_ns == int(round(0.005 * m.sequence * 1e9)) or m.sequence >= STEPS
    assert summary.sim_time_end_s == pytest.approx(max(S.derailment_status().time_s, 0.005 * (STEPS - 1)))


def test_sinks_account_for_every_sample(graph_run):
    """Each sink's final SinkReport: complete, STEPS of STEPS samples of every stream received and
    written, the other run's 7 messages (RunInfo, 5 samples, EndOfStream) ignored; the recorder's
    is the bag's last message."""
    finals = graph_run["finals"]
    assert set(finals) == {"mcap_recorder", "rerun_logger"}, graph_run["logs"]
    for sink, report in finals.items():
        assert (report.outcome, report.reason, report.run_id) == ("complete", "completed", S.RUN_ID), sink
        assert list(report.streams) == list(qos.STREAMS)
        assert list(report.expected) == list(report.received) == list(report.written) == [STEPS] * 4, sink
        assert report.foreign_messages == 7 and report.acked_seq == STEPS - 1, sink
    assert finals["mcap_recorder"].path == str(graph_run["bag"]) and finals["rerun_logger"].path == str(graph_run["rrd"])
    last = list(BagReader(graph_run["bag"]).decoded_messages())[-1]
    assert last[0].topic == qos.SINK_REPORT and last[1].sink == "mcap_recorder" and last[1].final


def test_rerun_logger_writes_the_views(graph_run):
    """rerun_logger exits 0 and its .rrd holds STEPS YQ samples for each wheelset and the 3-D train."""
    code, log = graph_run["logs"]["rerun_logger"]
    assert code == 0, log
    from rerun.chunk import RrdReader
    yq_rows: dict[str, int] = {}
    entities = set()
    for chunk in RrdReader(str(graph_run["rrd"])).stream():
        entities.add(chunk.entity_path)
        batch = chunk.to_record_batch()
        if chunk.entity_path.startswith("/yq/car_") and "Scalars:scalars" in batch.schema.names:
            yq_rows[chunk.entity_path] = yq_rows.get(chunk.entity_path, 0) + chunk.num_rows
    n_ws = S.CARS * S.WHEELSETS
    assert len(yq_rows) == n_ws and set(yq_rows.values()) == {STEPS}
    # numbered from 1, as every output: car_01 .. car_CARS, wheelset_1 .. wheelset_4
    assert set(yq_rows) == {f"/yq/car_{c:02d}/wheelset_{w}" for c in range(1, S.CARS + 1)
                            for w in range(1, S.WHEELSETS + 1)}
    assert {f"/train/car_{c:02d}" for c in range(1, S.CARS + 1)} <= entities
    assert {"/bridge/deck", "/run/info", "/run/status", "/ground/acceleration"} <= entities


def test_recorder_sigkill_leaves_a_readable_bag(tmp_path):
    """SIGKILL after the run was published (chunks written by age): strict open says truncated;
    allow_truncated reads every message, each topic a byte-identical prefix of what was sent."""
    bag = tmp_path / "killed.mcap"
    recorder = start_node("mcap_recorder", f"bag_path:={bag}", "max_chunk_age_s:=0.05")
    pub = Publisher()
    try:
        assert pub.wait_for_subscribers({t: 1 for t in qos.TOPICS}, (recorder,)), stop(recorder)
        publish_run(pub, 30, end=False)
        deadline = time.monotonic() + 10
        total = sum(len(v) for v in pub.sent.values())
        while time.monotonic() < deadline:               # until every message has reached the file
            time.sleep(0.3)
            try:
                if sum(1 for _ in BagReader(bag, allow_truncated=True).messages()) == total:
                    break
            except Exception:
                pass
        os.kill(recorder.pid, signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        pub.close()
        stop(recorder)
    assert recorder.returncode == -signal.SIGKILL
    with pytest.raises(TruncatedBagError):
        BagReader(bag)
    reader = BagReader(bag, allow_truncated=True)
    for topic, sent in pub.sent.items():
        ok, why = recorded_as_sent(reader, topic, sent)
        assert ok, f"after SIGKILL: {why}"


def test_recorder_sigint_finishes_the_bag(tmp_path):
    """SIGINT mid-run: exit status 130 and a complete bag (summary and footer) with what arrived."""
    bag = tmp_path / "interrupted.mcap"
    recorder = start_node("mcap_recorder", f"bag_path:={bag}")
    pub = Publisher()
    try:
        assert pub.wait_for_subscribers({t: 1 for t in qos.TOPICS}, (recorder,)), stop(recorder)
        publish_run(pub, 10, end=False)
        time.sleep(0.5)
        recorder.send_signal(signal.SIGINT)
        wait_exit([recorder], 15)
        log = stop(recorder)
    finally:
        pub.close()
    assert recorder.returncode == 130, log
    reader = BagReader(bag)
    assert reader.complete
    ok, why = recorded_as_sent(reader, qos.GROUND_MOTION, pub.sent[qos.GROUND_MOTION])
    assert ok, why
    topic, marker = [(m.topic, d) for m, d in reader.decoded_messages()][-1]   # the bag says how it ended
    assert topic == qos.SINK_REPORT and marker.final and marker.outcome == "aborted"
    assert marker.reason == "aborted: mcap_recorder: SIGINT" and list(marker.written) == [10] * 4


def test_run_end_watch_rule():
    """Done only after the EndOfStream of /vrbi/wheelset_safety and of every other stream, every
    stream's total_count, the final status (current_time_s >= the end) and settle_s of silence;
    with something missing, only after grace_period_s without any message (a stream still
    delivering is waited for); after an aborted run's RunEnd, after settle_s of silence.  The
    outcome says which."""
    from vrbi_ros.nodes.mcap_recorder import RunEndWatch
    watch = RunEndWatch(grace_period_s=0.6, settle_s=0.1)
    for _ in range(3):
        watch.on_message(qos.CONTACT_FORCES)
    for _ in range(4):
        watch.on_message(qos.WHEELSET_SAFETY)
    watch.on_end_of_stream(qos.CONTACT_FORCES, 4, 1.0, "completed")
    assert not watch.ended and not watch.done()
    watch.on_end_of_stream(qos.WHEELSET_SAFETY, 4, 1.0, "completed")
    assert watch.ended
    assert watch.missing() == [f"EndOfStream of {qos.GROUND_MOTION}", f"EndOfStream of {qos.BRIDGE_STATE}",
                               f"1 of 4 samples of {qos.CONTACT_FORCES}", f"the final {qos.DERAILMENT_STATUS}"]
    for stream in (qos.GROUND_MOTION, qos.BRIDGE_STATE):
        watch.on_end_of_stream(stream, 0, 1.0, "completed")
    assert watch.missing() == [f"1 of 4 samples of {qos.CONTACT_FORCES}", f"the final {qos.DERAILMENT_STATUS}"]
    watch.on_message(qos.CONTACT_FORCES)
    watch.on_status(0.5)                                   # an earlier status is not the final one
    assert watch.missing() == [f"the final {qos.DERAILMENT_STATUS}"]
    watch.on_status(1.0)
    watch.on_message(qos.DERAILMENT_STATUS)
    assert watch.missing() == [] and not watch.done()      # complete, but not yet settled
    time.sleep(0.12)
    assert watch.done() and watch.outcome() == ("complete", "completed")
    # a stream whose writer the sink never matched (neither samples nor EndOfStream): not taken
    # for empty, the outcome incomplete after the grace period, naming it
    unmatched = RunEndWatch(grace_period_s=0.2, settle_s=0.05)
    for stream in (qos.CONTACT_FORCES, qos.BRIDGE_STATE, qos.WHEELSET_SAFETY):
        unmatched.on_message(stream)
        unmatched.on_end_of_stream(stream, 1, 1.0, "completed")
    unmatched.on_status(1.0)
    time.sleep(0.07)
    assert not unmatched.done()
    time.sleep(0.2)
    assert unmatched.done()
    assert unmatched.outcome() == ("incomplete", f"missing EndOfStream of {qos.GROUND_MOTION}")
    late = RunEndWatch(grace_period_s=0.3, settle_s=0.05)
    for stream in (qos.GROUND_MOTION, qos.CONTACT_FORCES, qos.BRIDGE_STATE):
        late.on_end_of_stream(stream, 0, 2.0, "aborted: x")
    late.on_end_of_stream(qos.WHEELSET_SAFETY, 10, 2.0, "aborted: x")
    assert not late.done()
    for _ in range(4):                                     # still delivering: waited for beyond the grace
        time.sleep(0.15)
        late.on_message(qos.WHEELSET_SAFETY)
        assert not late.done()
    time.sleep(0.32)
    assert late.done() and late.missing() == [f"6 of 10 samples of {qos.WHEELSET_SAFETY}",
                                              f"the final {qos.DERAILMENT_STATUS}"]
    assert late.outcome() == ("incomplete", f"missing 6 of 10 samples of {qos.WHEELSET_SAFETY}, "
                                            f"the final {qos.DERAILMENT_STATUS}")
    # topics that are not recorded are not waited for; an upstream abort is "aborted"
    assert late.missing(recorded={qos.END_OF_STREAM}) == [] and late.outcome({qos.END_OF_STREAM}) == ("aborted", "aborted: x")
    stopped = RunEndWatch(grace_period_s=5.0, settle_s=0.05)
    stopped.on_message(qos.CONTACT_FORCES)
    stopped.on_run_end("aborted", "node vrbi_solver died (killed by SIGKILL)")
    assert not stopped.done()
    time.sleep(0.07)
    assert stopped.done() and stopped.outcome() == ("aborted", "node vrbi_solver died (killed by SIGKILL)")


def test_sinks_never_replace_an_existing_file(tmp_path):
    """bag_path / rrd_path naming an existing file: exit status 2 naming the parameter, the file
    untouched (the launcher passes overwrite only after --overwrite)."""
    bag, rrd = tmp_path / "old.mcap", tmp_path / "old.rrd"
    for path in (bag, rrd):
        path.write_bytes(b"an earlier run")
    procs = {"bag_path": start_node("mcap_recorder", f"bag_path:={bag}"),
             "rrd_path": start_node("rerun_logger", f"rrd_path:={rrd}")}
    for option, proc in procs.items():
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 2 and f"parameter {option}:" in out and "exists (set overwrite" in out, out[-2000:]
    assert bag.read_bytes() == rrd.read_bytes() == b"an earlier run"
