"""The graph's streams in batches: one message carries the samples a writer has at one moment.

The four streams (:data:`~vrbi_ros.nodes.qos.STREAMS`) are one sample per simulation step, but
a topic carries *batches* of consecutive samples (``GroundMotionBatch`` of ``GroundMotion``, ...,
msg_defs/msg/*Batch.msg).  Why: every message costs its writer and each of its readers a
delivery, a wake-up and an executor turn (~0.1-0.4 ms of CPU each on this machine, against
10-15 us to decode a sample; docs/benchmarks.md), and at 1759 samples x 4 streams x 4 readers
per run those costs, not the engine, bounded the graph at ~1.5x real time.  A batch pays them
once for all its samples.

Batches form by themselves: a node answers a batch with one batch (the solver steps every
sample of a GroundMotionBatch, then sends one ContactForcesBatch and one BridgeStateBatch), and
the ground-motion publisher puts into one message the samples its rate clock and flow-control
window release at one moment (at rate 1 usually one: no sample waits for a batch to fill; as
fast as possible up to its ``batch`` parameter).  So batching never adds latency: a sample is
sent the moment it would have been sent alone.

:class:`BatchPublisher` collects samples and sends them on :meth:`~BatchPublisher.flush`;
:func:`subscribe_stream` hands a node each sample of each batch, checked
(:func:`~vrbi_ros.io.messages.batch_samples`), and calls ``on_batch_end`` after the last one:
where the node flushes what it made of them.
"""

from __future__ import annotations

from vrbi_ros.io.messages import BatchError, batch_msg, batch_samples
from vrbi_ros.nodes.qos import STREAM_QOS, topic_types

__all__ = ["BATCH_LIMIT", "BatchPublisher", "subscribe_stream", "BatchError"]

#: at most this many samples per message (a longer run of samples goes out in several)
BATCH_LIMIT = 64


class BatchPublisher:
    """The writer of one stream: :meth:`publish` collects a sample, :meth:`flush` sends the
    samples collected since the last flush as batches of at most ``limit`` samples."""

    def __init__(self, node, topic: str, qos=STREAM_QOS, *, limit: int = BATCH_LIMIT):
        self.limit = max(1, int(limit))
        self.publisher = node.create_publisher(topic_types()[topic], topic, qos)
        self._pending: list = []

    def publish(self, sample) -> None:
        """Add ``sample`` (the stream's sample type, next seq) to the next batch."""
        self._pending.append(sample)
        if len(self._pending) >= self.limit:
            self.flush()

    def flush(self) -> None:
        """Send what was collected (nothing if nothing was)."""
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        self.publisher.publish(batch_msg(pending))

    def wait_for_all_acked(self, timeout):
        return self.publisher.wait_for_all_acked(timeout)


def subscribe_stream(node, topic: str, on_sample, qos=STREAM_QOS, *, on_batch_end=None, on_bad_batch=None):
    """Subscribe ``node`` to a stream: ``on_sample(sample)`` for every sample of every batch, in
    seq order, then ``on_batch_end()``.  A batch that breaks its invariants goes to
    ``on_bad_batch(reason, run_id)`` (none of its samples is handed on); without one it raises
    :class:`~vrbi_ros.io.messages.BatchError`."""

    def on_batch(batch) -> None:
        try:
            samples = batch_samples(batch)
        except BatchError as exc:
            if on_bad_batch is None:
                raise
            on_bad_batch(f"{topic}: {exc}", batch.run_id)
            return
        for m in samples:
            on_sample(m)
        if on_batch_end is not None:
            on_batch_end()

    return node.create_subscription(topic_types()[topic], topic, on_batch, qos)
