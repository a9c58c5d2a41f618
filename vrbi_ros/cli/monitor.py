"""``vrbi monitor``: watch the derailment safety of a running (or replayed) simulation.

Subscribes to ``/vrbi/wheelset_safety`` (every step), ``/vrbi/derailment_status``
(latched, one message per change of level, per criterion exceeded for the first time and one
at the end) and ``/vrbi/run_info`` (latched: the run's excitation model and vehicle) on this
machine or, with the network options, from another host, and shows a live terminal dashboard:
the excitation model, each car's worst wheelset, its YQ and level, the running maximum, every
running-safety criterion's peak so far against its limit, and alerts as levels change and
criteria trip.  At the end it prints every criterion with its limit, its peak (where and when),
its first exceedance and the criterion that tripped first.

``--json-lines`` prints one JSON object per status change instead (keys ``time_s``,
``level``, ``max_yq``, ``car``, ``wheelset`` (where max_yq occurred, numbered from 1 as on the
dashboard; null while there is none), ``current_time_s``, ``jump``, ``seq``,
``run_id``, ``criteria``: every criterion's ``limit``, ``unit``, ``standard``, ``peak``,
``peak_at`` {car, wheelset, wheel, time_s, x_m}, ``exceeded``, ``first_exceedance``, as in
``vrbi simulate --json``; ``tripped_first``: {criterion, time_s} or null; ``excitation``:
RunInfo's label of the ground motion by zone, e.g. ``uniform`` or ``fixed-approaches``, and
``vehicle``: RunInfo's car type; both "" if no RunInfo came within a few seconds of the
status), for scripts.  ``--json`` prints one JSON object at the end instead: the last status
with the same keys plus ``samples`` and ``statuses``.  ``--fail-on LEVEL`` exits with status 3
as soon as that level is reached, ``--fail-on-criterion`` as soon as any criterion is exceeded.
The monitor ends when the safety stream's end-of-stream has arrived (exit 0; exit 1 when the run
ended without completing - aborted, e.g. a node died: then no safety verdict is printed, only
the reason and the last simulated time), on the launcher's RunEnd of an aborted run (exit 1),
on Ctrl-C (130), or after ``--timeout`` seconds without any message (exit 4).

Runs apart: every message names its run (``run_id``, RunInfo's UUID).  The monitor watches one
run - ``--run ID`` (the run id, a unique prefix of it, or the run's name), else the first run it
hears of - and never mixes in another's messages: another run on the same ROS domain is named
on stderr when first seen (with the ``--run`` to watch it), listed under the dashboard and in
``--json``'s ``other_runs``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from vrbi_ros.engine.numbering import number

from .common import criteria_lines
from .network import add_network_options, apply_network_options

LEVELS = ("safe", "possible_derailment", "derailment")
EXIT_ABORTED = 1
EXIT_FAIL_ON = 3
EXIT_TIMEOUT = 4
RUN_INFO_WAIT_S = 3.0    # [s] a status waits at most this long for the RunInfo (its excitation)


def add_parser(sub) -> None:
    p = sub.add_parser("monitor", help="live dashboard of YQ and derailment level of a running simulation",
                       description=__doc__.split("\n\n")[1],
                       epilog="exit status: 0 the stream ended (end-of-stream received), 3 --fail-on / "
                              "--fail-on-criterion reached, 4 --timeout without any message, 130 Ctrl-C, "
                              "2 bad input")
    p.add_argument("--fail-on", choices=LEVELS[1:], help="exit 3 as soon as this level is reached")
    p.add_argument("--fail-on-criterion", action="store_true",
                   help="exit 3 as soon as any running-safety criterion is exceeded")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json-lines", action="store_true", help="one JSON object per status change, no dashboard")
    out.add_argument("--json", action="store_true", help="one JSON object at the end of the run, no dashboard")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="give up after S seconds without any message (0 = wait for ever)")
    p.add_argument("--run", metavar="ID",
                   help="watch this run only: its run id (or a unique prefix) or run name "
                        "(default: the first run seen; others are listed, not shown)")
    add_network_options(p)
    p.set_defaults(func=run)


class RunSelector:
    """Which run the monitor watches (``wanted``: an id, id prefix or run name; None = the first
    seen), and the other runs heard of on the domain: run id -> {"run_name", "messages"}."""

    def __init__(self, wanted: str | None = None, on_other=None):
        self.wanted = wanted or None
        self.selected: str | None = None
        self.names: dict[str, str] = {}          # run id -> run name (from RunInfo)
        self.others: dict[str, dict] = {}
        self.on_other = on_other                 # called with (run_id, run_name) when another run is first seen

    def _matches(self, run_id: str) -> bool:
        if self.wanted is None:
            return True
        return run_id == self.wanted or (len(self.wanted) >= 4 and run_id.startswith(self.wanted)) \
            or self.names.get(run_id) == self.wanted

    def accept(self, run_id: str, run_name: str = "") -> bool:
        """True for a message of the watched run (the first matching run becomes it)."""
        run_id = str(run_id)
        if run_name:
            self.names[run_id] = str(run_name)
        if self.selected is None and self._matches(run_id):
            self.selected = run_id
            self.others.pop(run_id, None)
        if run_id == self.selected:
            return True
        other = self.others.get(run_id)
        if other is None:
            other = self.others[run_id] = {"run_name": self.names.get(run_id, ""), "messages": 0}
            if self.on_other is not None:
                self.on_other(run_id, other["run_name"])
        if run_name:
            other["run_name"] = str(run_name)
        other["messages"] += 1
        return False

    def other_runs(self) -> list[dict]:
        return [{"run_id": r, **v} for r, v in self.others.items()]


class Watch:
    """What the monitor has seen: per-car current state, running maxima, status changes."""

    def __init__(self):
        self.cars = 0
        self.yq_now = []
        self.level_now = []
        self.car_max = []
        self.time_s = 0.0
        self.max_yq = 0.0
        self.level = 0
        self.status_seq = set()
        self.alerts = []
        self.samples = 0
        self.expected = None
        self.end_reason = None               # reason of the safety stream's EndOfStream
        self.run_end = None                  # (outcome, reason, time_s) of the launcher's RunEnd
        self.run_id = ""
        self.run_name = ""
        self.other_runs: list[dict] = []
        self.excitation = None               # RunInfo's excitation label; None until a RunInfo arrives
        self.vehicle = ""                    # RunInfo's vehicle name
        self.criteria = {}                   # criteria report of the latest status (by seq)
        self.tripped_first = None            # {"criterion", "time_s"} of the latest status
        self.criteria_now = {}               # running peaks of the latest WheelsetSafety: name -> peak
        self.latest = None                   # the status record with the highest seq
        self.pending = []                    # status records waiting for the RunInfo
        self.pending_since = None
        self.last_message = time.monotonic()

    def on_run_info(self, msg) -> None:
        self.last_message = time.monotonic()
        self.run_id, self.run_name = str(msg.run_id), str(getattr(msg, "run_name", ""))
        self.excitation = str(msg.excitation)
        self.vehicle = str(getattr(msg, "vehicle", ""))

    def ready(self, *, force: bool = False) -> list:
        """Status records to emit now, each with the run's ``excitation``: all pending once the
        RunInfo is in, RUN_INFO_WAIT_S after the first one came (or ``force``) without it."""
        if not self.pending:
            return []
        if self.excitation is None and not force and time.monotonic() - self.pending_since < RUN_INFO_WAIT_S:
            return []
        out, self.pending, self.pending_since = self.pending, [], None
        for rec in out:
            rec["excitation"] = self.excitation or ""
            rec["vehicle"] = self.vehicle
        return out

    def on_safety(self, msg) -> None:
        import numpy as np
        self.last_message = time.monotonic()
        self.samples += 1
        n = int(msg.wheelsets_per_car) or 4
        yq = np.asarray(msg.yq, dtype=float).reshape(-1, n)
        level = np.asarray(msg.level, dtype=int).reshape(-1, n)
        if self.cars != yq.shape[0]:
            self.cars = yq.shape[0]
            self.car_max = [0.0] * self.cars
        self.yq_now, self.level_now = yq, level
        self.car_max = [max(a, float(b)) for a, b in zip(self.car_max, yq.max(axis=1))]
        self.time_s = float(msg.time_s)
        self.max_yq = max(self.max_yq, float(msg.max_yq_so_far))
        self.level = max(self.level, int(msg.worst_level_so_far))
        from vrbi_ros.io.messages import wheelset_safety_criteria_from_msg
        self.criteria_now = wheelset_safety_criteria_from_msg(msg)["peak_so_far"]

    def on_status(self, msg) -> dict | None:
        """A DerailmentStatus: returns its JSON record if it is new (by seq)."""
        self.last_message = time.monotonic()
        if msg.seq in self.status_seq:
            return None
        from vrbi_ros.io.messages import criteria_report_from_msg, derailment_status_worst, tripped_first_from_msg

        self.status_seq.add(msg.seq)
        worst = derailment_status_worst(msg) or {"car": None, "wheelset": None}    # numbers from 1
        rec = {"time_s": float(msg.time_s), "level": LEVELS[min(int(msg.level), 2)], "max_yq": float(msg.max_yq),
               "car": worst["car"], "wheelset": worst["wheelset"], "current_time_s": float(msg.current_time_s),
               "jump": bool(msg.jump_detected), "seq": int(msg.seq), "run_id": msg.run_id,
               "criteria": criteria_report_from_msg(msg), "tripped_first": tripped_first_from_msg(msg)}
        before = {c for c, e in self.criteria.items() if e["exceeded"]}
        rec["newly_exceeded"] = [c for c, e in rec["criteria"].items() if e["exceeded"] and c not in before]
        if self.latest is None or rec["seq"] > self.latest["seq"]:
            self.latest = rec
            self.criteria, self.tripped_first = rec["criteria"], rec["tripped_first"]
        self.level = max(self.level, int(msg.level))
        self.max_yq = max(self.max_yq, float(msg.max_yq))
        self.alerts.append(rec)
        if not self.pending:
            self.pending_since = time.monotonic()
        self.pending.append(rec)
        return rec

    def final(self) -> dict:
        """The ``--json`` object: the latest status record, with ``samples`` and ``statuses``."""
        rec = dict(self.latest) if self.latest is not None else {
            "time_s": None, "level": LEVELS[self.level], "max_yq": self.max_yq, "car": None, "wheelset": None,
            "current_time_s": self.time_s, "jump": None, "seq": None, "run_id": "", "criteria": {},
            "tripped_first": None}
        rec.pop("newly_exceeded", None)
        rec.update(excitation=self.excitation or "", vehicle=self.vehicle, samples=self.samples,
                   statuses=len(self.status_seq), run_name=self.run_name, end_reason=self.end_reason,
                   completed=self.completed, other_runs=self.other_runs)
        if rec["run_id"] == "" and self.run_id:
            rec["run_id"] = self.run_id
        rec["run_end"] = ({"outcome": self.run_end[0], "reason": self.run_end[1], "time_s": self.run_end[2]}
                          if self.run_end else None)
        if self.completed is False:              # no safety verdict from an incomplete run
            rec.update(level=None, max_yq=None, car=None, wheelset=None, time_s=None, criteria={},
                       tripped_first=None)
        return rec

    @property
    def completed(self) -> bool | None:
        """True: the run ended complete; False: it ended otherwise (aborted); None: not ended yet."""
        if self.run_end is not None and self.run_end[0] != "completed":
            return False
        if self.end_reason is None:
            return None
        return self.end_reason == "completed"

    def criteria_table(self):
        """The criteria: limit, peak so far (the safety stream's, else the latest status's), state."""
        from rich.table import Table
        t = Table(title="running-safety criteria" + (f" — vehicle {self.vehicle}" if self.vehicle else "")
                  + (f"\ntripped first: {self.tripped_first['criterion']} at t = {self.tripped_first['time_s']:.3f} s"
                     if self.tripped_first else ""), expand=False)
        for col in ("criterion", "limit", "peak so far", "state", "first exceeded"):
            t.add_column(col, justify="right")
        for name, e in self.criteria.items():
            peak = self.criteria_now.get(name, e["peak"])
            unit = "" if e["unit"] == "-" else f" {e['unit']}"
            first = e["first_exceedance"]
            if not e["applicable"]:
                state = "n/a"
            elif e["exceeded"]:
                state = "[red]EXCEEDED[/]"
            else:
                state = "[green]within[/]"
            t.add_row(name, f"{e['limit']:g}{unit}", "—" if peak is None else f"{peak:.4g}{unit}", state,
                      f"t = {first['time_s']:.3f} s, car {first['car']}, ws {first['wheelset']}" if first else "")
        return t

    def view(self):
        """The dashboard: the cars' table, and the criteria's once a status has named them."""
        if not self.criteria:
            return self.table()
        from rich.console import Group
        return Group(self.table(), self.criteria_table())

    def table(self):
        from rich.table import Table
        t = Table(title=f"vrbi monitor — t = {self.time_s:8.3f} s   max YQ {self.max_yq:.4f}   "
                        f"level {LEVELS[self.level]}\nexcitation: {self.excitation or '?'}", expand=False)
        for col in ("car", "worst wheelset", "YQ now", "level now", "max YQ so far"):
            t.add_column(col, justify="right")
        colours = ("green", "dark_orange", "red")
        for c in range(self.cars):
            w = int(self.yq_now[c].argmax())
            lvl = int(self.level_now[c].max())
            t.add_row(str(number(c)), str(number(w)), f"{self.yq_now[c, w]:.4f}",
                      f"[{colours[lvl]}]{LEVELS[lvl]}[/]", f"{self.car_max[c]:.4f}")
        for a in self.alerts[-5:]:
            t.caption = (t.caption or "") + (f"\n{a['current_time_s']:.3f} s: {a['level']} — max YQ {a['max_yq']:.4f}"
                                             + _at(a))
        if self.run_id or self.run_name:
            t.caption = (t.caption or "") + f"\nrun {self.run_name or '?'} ({self.run_id or '?'})"
        for o in self.other_runs:
            t.caption = (t.caption or "") + (f"\nanother run on this domain, not shown: {o['run_id']} "
                                             f"{o['run_name']} (--run {o['run_id'][:8] or o['run_id']})")
        return t


def _at(rec: dict) -> str:
    """The place of a status record, " at car K, wheelset W" (numbers from 1), or "" while it has none."""
    return f" at car {rec['car']}, wheelset {rec['wheelset']}" if rec["car"] is not None else ""


def run(args: argparse.Namespace) -> int:
    if args.timeout < 0:
        raise ValueError(f"--timeout must be >= 0 s, got {args.timeout}")
    net = apply_network_options(args)
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from vrbi_ros.nodes import qos
    from vrbi_msgs.msg import DerailmentStatus, EndOfStream, RunEnd, RunInfo, WheelsetSafetyBatch

    from vrbi_ros.io.messages import BatchError, batch_samples

    def on_other(run_id, run_name):
        print(f"vrbi monitor: another run on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: "
              f"{run_id or '(no run id)'}{' ' + run_name if run_name else ''}; not shown "
              f"(watch it with --run {run_id})", file=sys.stderr, flush=True)

    watch = Watch()
    runs = RunSelector(args.run, on_other)
    state = {"end": False, "fail": False}
    fail_level = LEVELS.index(args.fail_on) if args.fail_on else None
    live = None

    def emit(force: bool = False):
        for rec in watch.ready(force=force):
            newly = rec.pop("newly_exceeded", [])
            if args.json:
                continue
            if args.json_lines:
                print(json.dumps(rec), flush=True)
            elif live is None:
                print(f"{rec['current_time_s']:.3f} s: {rec['level']} — max YQ {rec['max_yq']:.4f}{_at(rec)} "
                      f"(t = {rec['time_s']:.3f} s; {rec['excitation'] or 'excitation ?'})", flush=True)
                for c in newly:
                    e = rec["criteria"][c]
                    first = e["first_exceedance"]
                    wheel = f" {first['wheel']}" if first["wheel"] else ""
                    unit = "" if e["unit"] == "-" else f" {e['unit']}"
                    print(f"  criterion {c} exceeded at t = {first['time_s']:.3f} s (limit {e['limit']:g}{unit}) "
                          f"at car {first['car']}, wheelset {first['wheelset']}{wheel}", flush=True)


    from vrbi_ros.nodes.qos import use_fastdds_profiles

    use_fastdds_profiles()                   # quick discovery and repair (vrbi_ros.nodes.qos)
    rclpy.init(args=None)
    try:
        node = rclpy.create_node("vrbi_monitor")

        def mine(msg, run_name: str = "") -> bool:
            ok = runs.accept(msg.run_id, run_name)
            watch.other_runs = runs.other_runs()
            return ok

        def on_safety(batch):
            if not mine(batch):
                return
            try:
                samples = batch_samples(batch)
            except BatchError as exc:            # its samples stay missing: the end says how many
                print(f"vrbi monitor: {qos.WHEELSET_SAFETY}: {exc}", file=sys.stderr, flush=True)
                return
            for m in samples:
                watch.on_safety(m)

        def on_status(msg):
            if not mine(msg):
                return
            rec = watch.on_status(msg)
            if rec is None:
                return
            exceeded = any(e["exceeded"] for e in rec["criteria"].values())
            emit()
            if fail_level is not None and int(msg.level) >= fail_level:
                state["fail"] = True
            if args.fail_on_criterion and exceeded:
                state["fail"] = True

        def on_run_info(msg):
            if not mine(msg, getattr(msg, "run_name", "")):
                return
            watch.on_run_info(msg)
            emit()

        def on_end(msg):
            if not mine(msg):
                return
            watch.last_message = time.monotonic()
            if msg.topic == qos.WHEELSET_SAFETY:
                watch.expected = int(msg.total_count)
                watch.end_reason = str(msg.reason)

        def on_run_end(msg):
            if mine(msg):
                watch.run_end = (str(msg.outcome), str(msg.reason), float(msg.time_s))

        node.create_subscription(WheelsetSafetyBatch, qos.WHEELSET_SAFETY, on_safety, qos.STREAM_QOS)
        node.create_subscription(DerailmentStatus, qos.DERAILMENT_STATUS, on_status, qos.keep_all(qos.STATUS_QOS))
        node.create_subscription(EndOfStream, qos.END_OF_STREAM, on_end, qos.keep_all(qos.END_OF_STREAM_QOS))
        node.create_subscription(RunInfo, qos.RUN_INFO, on_run_info, qos.keep_all(qos.LATCHED_QOS))
        node.create_subscription(RunEnd, qos.RUN_END, on_run_end, qos.keep_all(qos.LATCHED_QOS))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # on stderr (stdout may be JSON lines): from here on a starting run is seen from its start
        print(f"vrbi monitor: listening on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}, "
              f"discovery {net.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'default'}", file=sys.stderr, flush=True)
        if not (args.json_lines or args.json) and sys.stdout.isatty():
            from rich.live import Live
            live = Live(watch.view(), refresh_per_second=5)
            live.start()
        end_seen_at = None
        while True:
            executor.spin_once(timeout_sec=0.1)
            emit()
            if live is not None and watch.cars:
                live.update(watch.view())
            if state["fail"]:
                emit(force=True)
                if args.json:
                    print(json.dumps(watch.final()), flush=True)
                return EXIT_FAIL_ON
            if watch.completed is False and watch.run_end is not None:
                emit(force=True)
                break                            # the launcher says the run was aborted
            if watch.expected is not None and end_seen_at is None:
                end_seen_at = time.monotonic()
            if end_seen_at is not None and (watch.samples >= watch.expected or time.monotonic() - end_seen_at > 5.0):
                # the final DerailmentStatus is published just before the end of stream; give it a moment
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.05)
                emit(force=True)
                break
            if args.timeout and time.monotonic() - watch.last_message > args.timeout:
                emit(force=True)
                if args.json:
                    print(json.dumps(watch.final()), flush=True)
                print(f"vrbi monitor: no message for {args.timeout:g} s (ROS_DOMAIN_ID and network options?)",
                      file=sys.stderr)
                return EXIT_TIMEOUT
        if live is not None:
            live.update(watch.view())
        if args.json:
            print(json.dumps(watch.final()), flush=True)
        if state["fail"]:
            return EXIT_FAIL_ON
        if watch.completed is False:
            why = watch.run_end[1] if watch.run_end is not None else watch.end_reason
            reached = watch.run_end[2] if watch.run_end is not None else watch.time_s
            print(f"vrbi monitor: the run did not complete ({why}); last simulated time reached {reached:.3f} s; "
                  "no safety verdict", file=sys.stderr, flush=True)
            return EXIT_ABORTED
        if not (args.json_lines or args.json):
            print(f"end of run: max YQ {watch.max_yq:.4f}, level {LEVELS[watch.level]}, "
                  f"{watch.samples} safety samples, excitation {watch.excitation or '?'}"
                  + (f", vehicle {watch.vehicle}" if watch.vehicle else ""))
            if watch.criteria:
                for line in criteria_lines(watch.criteria, watch.tripped_first):
                    print(f"  {line}")
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        emit(force=True)                         # what was seen, even without its RunInfo
        if args.json:
            print(json.dumps(watch.final()), flush=True)
        return 130
    finally:
        if live is not None:
            live.stop()
        rclpy.try_shutdown()
