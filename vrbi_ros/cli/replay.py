"""``vrbi replay``: republish a recorded run (MCAP) as if it were live, or rebuild its Rerun views.

    vrbi replay BAG.mcap [--rate R] [--pace sim|wall] [--start-offset S | --start-time T] [--until T]
                [--loop [N]] [--topics REGEX] [--exclude REGEX] [--clock] [--qos-overrides FILE] [--json]
                [--rerun OUT.rrd | --serve-rerun] [network options]

Before playing it prints what the bag holds (topics, types, counts, duration) and the loss
it can detect per topic from the ``seq`` fields, and the recorded run's safety from its last
DerailmentStatus (maximum YQ and level, every running-safety criterion with its limit, peak,
where and when, and the criterion that tripped first; the vehicle from its RunInfo); ``--json``
prints that as one JSON line (``{"bag": ..., "run": ...}``) and, at the end, one JSON line with
what was played.

Playback: every selected message is published on its recorded topic with its recorded
payload bytes (CDR, not re-encoded; a stream's samples, one record per step in the bag, each
as a batch of one sample, the type the graph's streams carry), in recording order, paced by ``--pace``:
``sim`` (default) by simulation time, the messages' stamps: a message is published when the
playback has reached its stamp, so ``--rate 5`` plays 5 s of simulated time per second
whatever speed the run was recorded at (a message without a stamp -- RunInfo, EndOfStream --
or with a stamp behind the playback's time follows the one before it at once); ``wall`` by
the recording's clock, each message at its receive time relative to the first played one.
Either is divided by ``--rate``.  Times for ``--start-offset`` and ``--until`` are seconds from
the bag's first message on the recording's clock; ``--start-time`` is simulation time (the
messages' stamps; messages without one are kept).  ``--clock`` publishes ``/clock``
(rosgraph_msgs/Clock) with the simulation time played so far (it never goes back), for nodes
with ``use_sim_time``.  Each topic's QoS is the one its publishers offered as the bag records it
(``offered_qos_profiles``, as ros2 bag writes it); when the bag has none (or one that cannot
be read, or offers that disagree) the graph's (``vrbi_ros.nodes.qos``); either is changed per
topic by ``--qos-overrides`` (YAML: ``/topic: {reliability: reliable|best_effort,
durability: volatile|transient_local, history: keep_all|keep_last, depth: N}``).  Playing
starts once every played topic has a subscriber, or after ``--wait-subscribers`` seconds.

``--rerun OUT.rrd`` / ``--serve-rerun`` rebuild the prepared Rerun views from the bag with no
ROS graph (nothing is published).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import yaml

from .network import add_network_options, apply_network_options


PACES = ("sim", "wall")
ACK_TIMEOUT_S = 10.0   # [s] at the end, wait at most this long for subscribers to acknowledge everything


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="republish a recorded MCAP run, or rebuild its Rerun views",
                       description=__doc__.split("\n\n")[2])
    p.add_argument("bag", metavar="BAG.mcap", help="an MCAP bag written by vrbi launch")
    p.add_argument("--rate", type=float, default=1.0, metavar="R", help="speed factor of the playback (default 1)")
    p.add_argument("--pace", choices=PACES, default="sim",
                   help="pace by simulation time, the messages' stamps (sim, default), or by the recording's "
                        "wall clock (wall)")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--start-offset", type=float, metavar="S", help="skip the first S seconds of the bag")
    start.add_argument("--start-time", type=float, metavar="T", help="start at simulation time T [s]")
    p.add_argument("--until", type=float, metavar="T", help="stop T seconds after the bag's first message")
    p.add_argument("--loop", type=int, nargs="?", const=0, metavar="N", help="play N times (no N: until Ctrl-C)")
    p.add_argument("--topics", metavar="REGEX", help="play only topics matching REGEX")
    p.add_argument("--exclude", metavar="REGEX", help="do not play topics matching REGEX")
    p.add_argument("--clock", action="store_true", help="publish /clock with the simulation time played")
    p.add_argument("--qos-overrides", metavar="FILE", help="YAML of per-topic QoS overrides")
    p.add_argument("--json", action="store_true", help="print the bag summary and the playback result as JSON lines")
    p.add_argument("--wait-subscribers", type=float, default=2.0, metavar="S",
                   help="wait up to S seconds for subscribers on every played topic before playing (default 2)")
    p.add_argument("--rerun", metavar="OUT.rrd", help="write the Rerun views of the bag to OUT.rrd (no ROS)")
    p.add_argument("--serve-rerun", action="store_true", help="serve the Rerun views live (bound to --bind)")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR", help="address the Rerun server binds (default 127.0.0.1)")
    p.add_argument("--allow-truncated", action="store_true",
                   help="read a bag cut short (e.g. by a crash) up to its last complete chunk")
    add_network_options(p)
    p.set_defaults(func=run)


def _check(args) -> None:
    if not (args.rate > 0 and args.rate < float("inf")):
        raise ValueError(f"--rate must be > 0, got {args.rate}")
    for name in ("start_offset", "until"):
        v = getattr(args, name)
        if v is not None and v < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0 s, got {v}")
    if args.loop is not None and args.loop < 0:
        raise ValueError(f"--loop must be >= 1 (or no number for ever), got {args.loop}")
    for name in ("topics", "exclude"):
        v = getattr(args, name)
        if v is not None:
            try:
                re.compile(v)
            except re.error as exc:
                raise ValueError(f"--{name} {v!r} is not a regular expression: {exc}") from None


def _print_contents(summary: dict) -> None:
    print(f"{summary.get('path', '')}: {summary.get('messages', 0)} messages, "
          f"{summary.get('duration_s', 0.0):.3f} s recorded")
    print(f"  {'topic':32s} {'type':36s} {'count':>8s} {'lost':>6s}")
    for topic, t in sorted(summary.get("topics", {}).items()):
        lost = t.get("lost")
        print(f"  {topic:32s} {t.get('type', ''):36s} {t.get('count', 0):>8d} {'' if lost is None else lost:>6}")


def recorded_safety(reader) -> dict | None:
    """The run's safety as the bag recorded it: from the DerailmentStatus with the highest seq
    (the monitor's final one in a complete bag) and the RunInfo: ``run_id``, ``vehicle``,
    ``max_yq``, ``level``, ``criteria`` (the report, as ``vrbi simulate --json`` gives it; {} in
    a bag from before the criteria), ``tripped_first``.  None without a decodable status."""
    from vrbi_ros.io.mcap_io import BagError
    from vrbi_ros.io.messages import criteria_report_from_msg, tripped_first_from_msg
    from vrbi_ros.nodes.qos import DERAILMENT_STATUS, RUN_INFO

    from .monitor import LEVELS

    if DERAILMENT_STATUS not in reader.topics:
        return None
    try:
        statuses = [m for _, m in reader.decoded_messages(DERAILMENT_STATUS)]
        infos = [m for _, m in reader.decoded_messages(RUN_INFO)] if RUN_INFO in reader.topics else []
    except BagError:
        return None
    if not statuses:
        return None
    last = max(statuses, key=lambda m: int(m.seq))
    return {"run_id": str(last.run_id), "vehicle": str(getattr(infos[-1], "vehicle", "")) if infos else "",
            "max_yq": float(last.max_yq), "level": LEVELS[min(int(last.level), 2)],
            "criteria": criteria_report_from_msg(last), "tripped_first": tripped_first_from_msg(last)}


def _print_safety(run: dict | None) -> None:
    from .common import criteria_lines

    if run is None:
        return
    vehicle = f", vehicle {run['vehicle']}" if run["vehicle"] else ""
    print(f"  recorded status: max YQ {run['max_yq']:.4f} ({run['level']}){vehicle}")
    if run["criteria"]:
        for line in criteria_lines(run["criteria"], run["tripped_first"]):
            print(f"    {line}")


def _selected(topics: dict, args) -> list[str]:
    out = [t for t in topics if (args.topics is None or re.search(args.topics, t))
           and (args.exclude is None or not re.search(args.exclude, t))]
    if not out:
        raise ValueError(f"no topic of the bag matches --topics {args.topics!r} / --exclude {args.exclude!r} "
                         f"(topics: {', '.join(sorted(topics))})")
    return out


_OVERRIDE_NAMES = {"reliability": ("reliable", "best_effort"), "durability": ("volatile", "transient_local"),
                   "history": ("keep_all", "keep_last")}


def _qos_profile(spec: dict | None, default):
    """``default`` (an rclpy QoSProfile) changed by one topic's ``--qos-overrides`` entry."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not spec:
        return default
    enums = {"reliability": ReliabilityPolicy, "durability": DurabilityPolicy, "history": HistoryPolicy}
    kw = {"reliability": default.reliability, "durability": default.durability, "history": default.history,
          "depth": default.depth, "deadline": default.deadline, "lifespan": default.lifespan,
          "liveliness": default.liveliness, "liveliness_lease_duration": default.liveliness_lease_duration}
    for key, value in spec.items():
        if key == "depth":
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"QoS override depth must be a positive integer, got {value!r}")
            kw["depth"] = value
        elif key in _OVERRIDE_NAMES and str(value).lower() in _OVERRIDE_NAMES[key]:
            kw[key] = enums[key][str(value).upper()]
        else:
            raise ValueError(f"QoS override {key}: {value!r} not understood "
                             f"(keys reliability, durability, history, depth)")
    return QoSProfile(**kw)


def _rclpy_qos(recorded):
    """An rclpy QoSProfile from a :class:`vrbi_ros.io.mcap_io.RecordedQos` (ValueError if unusable)."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    if "unknown" in (recorded.history, recorded.reliability, recorded.durability, recorded.liveliness):
        raise ValueError("a policy is 'unknown'")
    liveliness = "manual_by_topic" if recorded.liveliness == "manual_by_node" else recorded.liveliness
    kw = {"history": HistoryPolicy[recorded.history.upper()], "depth": max(1, int(recorded.depth)),
          "reliability": ReliabilityPolicy[recorded.reliability.upper()],
          "durability": DurabilityPolicy[recorded.durability.upper()],
          "liveliness": LivelinessPolicy[liveliness.upper()]}
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        ns = getattr(recorded, f"{name}_ns")
        if ns is not None:
            kw[name] = Duration(nanoseconds=ns)
    return QoSProfile(**kw)


def _recorded_profile(offers):
    """One profile to offer for a topic recorded with ``offers`` (one per original publisher), or
    None with the reason: as ros2 bag play, only when the offers agree on what decides matching;
    the history is the deepest of theirs."""
    if not offers:
        return None, "the bag records no QoS for it"
    if len({o.compatibility_key() for o in offers}) > 1:
        return None, "its publishers offered different QoS"
    keep_all = [o for o in offers if o.history == "keep_all"]
    chosen = keep_all[0] if keep_all else max(offers, key=lambda o: o.depth)
    try:
        return _rclpy_qos(chosen), ""
    except ValueError as exc:
        return None, f"its recorded QoS cannot be offered ({exc})"


def topic_qos(reader, topic: str, override: dict | None = None) -> tuple:
    """(rclpy QoSProfile, source, note) replay offers on ``topic``: source ``recorded`` (the
    bag's ``offered_qos_profiles``), ``graph`` (``vrbi_ros.nodes.qos``: the bag has no usable
    QoS for it, ``note`` says why) or ``default`` (neither: reliable, KEEP_ALL,
    transient-local, which every subscriber matches), with ``+override`` for ``--qos-overrides``."""
    from vrbi_ros.io.mcap_io import BagError
    from vrbi_ros.nodes import qos

    try:
        profile, note = _recorded_profile(reader.offered_qos(topic))
    except BagError as exc:
        profile, note = None, f"its recorded QoS cannot be read: {str(exc).rsplit('cannot be read: ', 1)[-1]}"
    source = "recorded"
    if profile is None:
        source = "graph" if topic in qos.TOPICS else "default"
        profile = qos.TOPICS[topic][1] if topic in qos.TOPICS else qos.STREAM_QOS
    if override:
        profile, source = _qos_profile(override, profile), source + "+override"
    return profile, source, note


def _describe_qos(profile) -> dict:
    return {"history": profile.history.name.lower(), "depth": int(profile.depth),
            "reliability": profile.reliability.name.lower(), "durability": profile.durability.name.lower()}


def _load_overrides(path: str | None) -> dict:
    if path is None:
        return {}
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except OSError as exc:
        raise ValueError(f"--qos-overrides {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"--qos-overrides {path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(f"--qos-overrides {path}: expected a mapping of topic -> QoS settings")
    return data


def run(args: argparse.Namespace) -> int:
    from vrbi_ros.io.mcap_io import BagError, BagReader, summarize

    _check(args)
    try:
        reader = BagReader(args.bag, allow_truncated=args.allow_truncated)   # errors name the file
        summary = summarize(reader).to_dict()
        topics = _selected(reader.topics, args)
        if not (args.rerun or args.serve_rerun):
            for t in topics:
                _message_class(reader.topics[t], args.bag)
            reader.check_decodable(topics)
    except BagError as exc:
        raise ValueError(" ".join(str(exc).split())) from None
    run = recorded_safety(reader)
    if args.json:
        print(json.dumps({"bag": summary, "run": run}), flush=True)
    else:
        _print_contents(summary)
        _print_safety(run)
    if args.rerun or args.serve_rerun:
        from vrbi_ros.io.rerun_views import bag_to_rrd
        counts = bag_to_rrd(args.bag, args.rerun, serve=args.serve_rerun, bind=args.bind,
                            allow_truncated=args.allow_truncated, linger_s=3600.0 if args.serve_rerun else 0.0)
        result = {"rrd": args.rerun, "served": bool(args.serve_rerun), "logged": counts}
        print(json.dumps(result)) if args.json else print(f"Rerun views written to {args.rerun}" if args.rerun else "")
        return 0
    overrides = _load_overrides(args.qos_overrides)
    unknown = [t for t in overrides if t not in reader.topics]
    if unknown:
        raise ValueError(f"--qos-overrides names topics not in the bag: {', '.join(unknown)}")
    plan = _plan(reader, topics, args)
    due, pace = playback_schedule([(wall, sim) for wall, sim, _ in plan], args.pace, args.rate)
    profiles = {t: topic_qos(reader, t, overrides.get(t)) for t in topics}
    _report_plan(plan, due, pace, profiles, args)
    apply_network_options(args)
    played = _play(plan, due, {t: reader.topics[t] for t in topics}, profiles, args)
    played.update({"pace": pace, "scheduled_s": due[-1],
                   "qos": {t: dict(_describe_qos(p), source=src) for t, (p, src, _) in profiles.items()}})
    result = {"played": played}
    if args.json:
        print(json.dumps(result), flush=True)
    else:
        total = sum(played["per_topic"].values())
        print(f"played {total} messages in {played['loops']} loop(s), {played['wall_time_s']:.2f} s")
    return 0 if not played["interrupted"] else 130


def _report_plan(plan, due, pace, profiles, args) -> None:
    """Say how the playback is paced and which QoS each topic is offered with (stderr with --json)."""
    import sys

    out = sys.stderr if args.json else sys.stdout
    if pace == "sim":
        stamped = [sim for _, sim, _ in plan if sim is not None]
        what = f"simulation time {min(stamped):.3f}..{max(stamped):.3f} s (the messages' stamps)"
    else:
        what = f"the recording's clock ({plan[-1][0] - plan[0][0]:.3f} s)"
    note = " (no played message has a stamp)" if pace != args.pace else ""
    print(f"  pace: {what} at rate {args.rate:g}: {due[-1]:.3f} s per loop{note}", file=out)
    for topic, (profile, source, why) in sorted(profiles.items()):
        d = _describe_qos(profile)
        history = "keep_all" if d["history"] == "keep_all" else f"keep_last {d['depth']}"
        reason = f"; {why}" if why and source.startswith(("graph", "default")) else ""
        print(f"  QoS {topic:30s} {history}, {d['reliability']}, {d['durability']} ({source}{reason})", file=out)
    out.flush()


def _plan(reader, topics: list[str], args) -> list:
    """The messages to play (in recording order): (seconds from the bag's first message on the
    recording's clock, simulation time [s] of its stamp or None, message)."""
    msgs = list(reader.messages(topics))
    if not msgs:
        raise ValueError(f"{args.bag}: no message on the selected topics")
    first = min(m.log_time_ns for m in reader.messages())
    stamped = {cid: _has_stamp(reader, cid) for cid in reader.channels}
    out = []
    for m in msgs:
        rel = (m.log_time_ns - first) * 1e-9
        sim = m.publish_time_ns * 1e-9 if stamped[m.channel_id] else None
        if args.start_offset is not None and rel < args.start_offset:
            continue
        if args.start_time is not None and sim is not None and sim < args.start_time:
            continue
        if args.until is not None and rel > args.until:
            continue
        out.append((rel, sim, m))
    if not out:
        raise ValueError(f"{args.bag}: no message left after --start-offset/--start-time/--until")
    return out


def _has_stamp(reader, channel_id: int) -> bool:
    meta = reader.channels[channel_id].metadata or {}
    return meta.get("publish_time", "stamp") == "stamp"


def playback_schedule(times: list[tuple[float, float | None]], pace: str, rate: float) -> tuple[list[float], str]:
    """When to publish each message: [s] after the start of a loop, and the pace used.

    ``times``: (recording clock [s], simulation time [s] or None) of each message in playback
    order.  ``sim``: a message is due when the playback reaches the latest simulation time of
    the messages up to it (so one without a stamp, or with a stamp behind, follows the message
    before it at once), counted from the first stamped message; ``wall``: at its recording time
    from the first message's (never before the message before it).  Both divided by ``rate``.
    A selection without any stamp is paced by the recording's clock (the pace returned says so).
    """
    if pace not in PACES:
        raise ValueError(f"pace must be one of {', '.join(PACES)}, got {pace!r}")
    if pace == "sim" and all(sim is None for _, sim in times):
        pace = "wall"
    if pace == "sim":
        origin = next(sim for _, sim in times if sim is not None)
        clock = [sim for _, sim in times]
    else:
        origin = times[0][0]
        clock = [wall for wall, _ in times]
    due, reached = [], origin
    for t in clock:
        if t is not None and t > reached:
            reached = t
        due.append((reached - origin) / rate)
    return due, pace


def _play(plan, due, types: dict[str, str], profiles, args) -> dict:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from rclpy.serialization import deserialize_message

    from vrbi_ros.io.messages import batch_msg
    from vrbi_ros.nodes.qos import SAMPLE_TYPES, STREAMS, topic_types, use_fastdds_profiles

    use_fastdds_profiles()                   # quick discovery and repair (vrbi_ros.nodes.qos)
    stream_types = topic_types()
    rclpy.init(args=None)
    interrupted = False
    topics = list(types)
    counts = {t: 0 for t in topics}
    loops = 0
    matched: dict[str, int] = {}
    start_monotonic = None
    t_start = time.monotonic()
    try:
        node = rclpy.create_node("vrbi_replay")
        # a stream's samples (one record per step in a bag) go out as batches of one, the type
        # its live readers take (vrbi_ros.nodes.streams)
        wrap = {t: _message_class(types[t]) for t in topics
                if t in STREAMS and types[t].replace("/msg/", "/") == SAMPLE_TYPES[t]}
        pubs = {t: node.create_publisher(stream_types[t] if t in wrap else _message_class(types[t]), t, profiles[t][0])
                for t in topics}
        clock_pub = clock_msg = None
        if args.clock:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock
            clock_pub, clock_msg = node.create_publisher(Clock, "/clock", QoSProfile(depth=10)), Clock()
        matched = _wait_for_subscribers(node, pubs, timeout=args.wait_subscribers)
        while True:
            loops += 1
            start = time.monotonic()
            if start_monotonic is None:
                start_monotonic = start
            reached_ns = None
            for (_, sim, m), when in zip(plan, due):
                delay = start + when - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if m.topic in wrap:
                    pubs[m.topic].publish(batch_msg([deserialize_message(m.data, wrap[m.topic])]))
                else:
                    pubs[m.topic].publish(m.data)
                counts[m.topic] += 1
                if clock_pub is not None and sim is not None and (reached_ns is None or m.publish_time_ns > reached_ns):
                    reached_ns = int(m.publish_time_ns)
                    clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(reached_ns, 1_000_000_000)
                    clock_pub.publish(clock_msg)
            if args.loop is None or (args.loop and loops >= args.loop):
                break
        _wait_all_acked(pubs.values(), ACK_TIMEOUT_S)   # reliable writers deliver the last samples
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    finally:
        try:
            rclpy.try_shutdown()
        except Exception:            # a SIGINT handler may have shut the context down already (RCLError)
            if rclpy.ok():
                raise
    return {"per_topic": counts, "loops": loops, "rate": args.rate, "wall_time_s": time.monotonic() - t_start,
            "subscribers": matched, "start_monotonic_s": start_monotonic, "interrupted": interrupted}


def _wait_all_acked(pubs, timeout: float) -> None:
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    for p in pubs:
        left = deadline - time.monotonic()
        if left <= 0 or not p.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            return


def _message_class(type_name: str, bag: str = ""):
    import importlib

    package, _, name = type_name.replace("/msg/", "/").partition("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise ValueError(f"{bag}: unknown schema: message type {type_name!r} is not installed here") from None


MATCH_SETTLE_S = 0.5   # [s] for the subscribers' side of discovery to finish after ours


def _wait_for_subscribers(node, pubs: dict, timeout: float) -> dict[str, int]:
    """Wait until every played topic has a subscriber (at most ``timeout`` s); the counts then.

    Matching is seen by the publisher before the subscriber has discovered the publisher in
    turn; samples sent in between reach it only later, in a burst, through the reliable
    history.  So after a subscriber has just appeared, wait MATCH_SETTLE_S before playing,
    to keep the recorded timing from the first message on."""
    deadline = time.monotonic() + timeout
    waited = False
    while time.monotonic() < deadline and not all(p.get_subscription_count() for p in pubs.values()):
        waited = True
        time.sleep(0.02)
    if waited and all(p.get_subscription_count() for p in pubs.values()):
        time.sleep(MATCH_SETTLE_S)
    return {t: p.get_subscription_count() for t, p in pubs.items()}
