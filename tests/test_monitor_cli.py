"""`vrbi monitor`'s bookkeeping (cli.monitor.Watch) without a ROS graph: statuses and safety
samples built with vrbi_ros.io.messages from a CriteriaTracker's report, exact answers."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("vrbi_msgs.msg")

from vrbi_ros.cli.monitor import Watch  # noqa: E402
from vrbi_ros.engine import safety  # noqa: E402
from vrbi_ros.engine.criteria import CriteriaConfig, CriteriaTracker  # noqa: E402
from vrbi_ros.io import messages as M  # noqa: E402

pytestmark = pytest.mark.ros


def test_watch_reports_every_criterion_and_which_tripped_first():
    """Unloading 1/7 at t = 0.01 s against a 0.1 limit: the second status names it newly
    exceeded and tripped first; the records and final() carry the report; the dashboard shows
    each criterion's peak against its limit."""
    from rich.console import Console

    V = np.full((3, 1, 4, 2), 7.0e4)
    H = np.zeros((3, 1, 4, 2))
    V[2, 0, 1, 0] = 6.0e4
    tracker = CriteriaTracker(CriteriaConfig(unloading=0.1), dt=0.005, speed=10.0, Q0=V[0], shape=(1, 4, 2))
    yq = safety.SafetyTracker(1)
    watch = Watch()
    watch.excitation, watch.vehicle = "uniform", "paper"
    reports = []
    for k in range(3):
        tracker.update_batch([0.005 * k], V[k:k + 1], H[k:k + 1])
        yq.update(0.005 * k, V[k], H[k])
        reports.append(tracker.report())
        res = safety.wheelset_yq(V[k], H[k])
        watch.on_safety(M.wheelset_safety_to_msg(k, 0.005 * k, res.yq, res.syq, res.level, 0.0, 0,
                                                 criteria_report=reports[-1]))
    first = watch.on_status(M.derailment_status_to_msg(yq.summary(), 0, 0.0, "r", reports[0]))
    second = watch.on_status(M.derailment_status_to_msg(yq.summary(), 1, 0.01, "r", reports[2]))
    assert watch.on_status(M.derailment_status_to_msg(yq.summary(), 1, 0.01, "r", reports[2])) is None  # seen
    assert first["newly_exceeded"] == [] and first["tripped_first"] is None
    assert second["newly_exceeded"] == ["unloading"] and second["criteria"] == reports[2]
    assert second["tripped_first"] == {"criterion": "unloading", "time_s": 0.01}
    assert [r["seq"] for r in watch.ready(force=True)] == [0, 1]
    final = watch.final()
    assert final["criteria"] == reports[2] and final["vehicle"] == "paper" and final["statuses"] == 2
    assert final["samples"] == 3 and "newly_exceeded" not in final
    assert watch.criteria_now["unloading"] == reports[2]["unloading"]["peak"] == 1.0e4 / 7.0e4
    console = Console(record=True, width=160)
    console.print(watch.view())
    text = console.export_text()
    assert "tripped first: unloading at t = 0.010 s" in text and "vehicle paper" in text
    assert "EXCEEDED" in text and "0.1429" in text and "n/a" not in text


def test_cars_and_wheelsets_are_numbered_from_1_in_records_and_dashboard():
    """Exact answer: 2 cars, only the right wheel of array position [1, 2] takes lateral force
    (Y/Q 0.2 at t = 0.005 s, an unloading of 0.2 against a 0.1 limit on the left wheel there):
    the status record (what --json-lines prints and --json ends with) says car 2, wheelset 3, the
    criteria's places too, and so do the dashboard's row, its alert and its criteria table; a
    status that names no place yet (0) gives null, not car 0."""
    import json

    from rich.console import Console

    V = np.full((2, 2, 4, 2), 7.0e4)
    H = np.zeros((2, 2, 4, 2))
    H[1, 1, 2, 1] = 1.4e4
    V[1, 1, 2, 0] = 5.6e4
    tracker = CriteriaTracker(CriteriaConfig(unloading=0.1), dt=0.005, speed=10.0, Q0=V[0], shape=(2, 4, 2))
    yq = safety.SafetyTracker(2)
    watch = Watch()
    none_yet = watch.on_status(M.derailment_status_to_msg(yq.summary(), 0, 0.0, "r"))
    assert (none_yet["car"], none_yet["wheelset"]) == (None, None)
    for k in range(2):
        tracker.update_batch([0.005 * k], V[k:k + 1], H[k:k + 1])
        yq.update(0.005 * k, V[k], H[k])
        res = safety.wheelset_yq(V[k], H[k])
        watch.on_safety(M.wheelset_safety_to_msg(k, 0.005 * k, res.yq, res.syq, res.level, 0.0, 0,
                                                 criteria_report=tracker.report()))
    rec = watch.on_status(M.derailment_status_to_msg(yq.summary(), 1, 0.005, "r", tracker.report()))
    assert (yq.summary().car, yq.summary().wheelset) == (1, 2)                       # the engine's indices
    assert (rec["car"], rec["wheelset"], rec["time_s"]) == (2, 3, 0.005)
    assert rec["max_yq"] == pytest.approx(0.2, rel=1e-15)                              # |H / V| of the right wheel
    first = rec["criteria"]["unloading"]["first_exceedance"]
    assert (first["car"], first["wheelset"], first["wheel"]) == (2, 3, "left")
    assert rec["criteria"]["yq"]["peak_at"]["car"] == 2 and rec["criteria"]["yq"]["peak_at"]["wheelset"] == 3
    line = json.loads(json.dumps(watch.ready(force=True)[-1]))                      # as --json-lines prints it
    assert (line["car"], line["wheelset"]) == (2, 3)
    assert (watch.final()["car"], watch.final()["wheelset"]) == (2, 3)              # --json
    console = Console(record=True, width=200)
    console.print(watch.view())
    text = console.export_text()
    rows = [[c.strip() for c in r.split("│")[1:-1]] for r in text.splitlines() if r.count("│") == 6]
    rows = [r for r in rows if r[0].isdigit()]                                       # the cars' table
    assert [r[:3] for r in rows] == [["1", "1", "0.0000"], ["2", "3", "0.2000"]], text   # car, worst wheelset, YQ
    assert "at car 2, wheelset 3" in text and "car 2, ws 3" in text and "car 0" not in text


def test_json_and_json_lines_exclude_each_other():
    from vrbi_ros.cli.main import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["monitor", "--json", "--json-lines"])
    args = build_parser().parse_args(["monitor", "--json", "--fail-on-criterion"])
    assert args.json and args.fail_on_criterion and not args.json_lines


def test_runs_are_watched_apart():
    """The first run heard of is watched (or the one --run names: id, unique prefix or run name);
    every other run's messages are refused, counted and named once."""
    from vrbi_ros.cli.monitor import RunSelector

    seen = []
    first = RunSelector(on_other=lambda rid, name: seen.append((rid, name)))
    assert first.accept("aaaa-1", "run_a") and first.selected == "aaaa-1"
    assert not first.accept("bbbb-2", "run_b") and not first.accept("bbbb-2")
    assert first.accept("aaaa-1") and seen == [("bbbb-2", "run_b")]
    assert first.other_runs() == [{"run_id": "bbbb-2", "run_name": "run_b", "messages": 2}]
    for wanted in ("bbbb-2", "bbbb", "run_b"):
        picked = RunSelector(wanted)
        assert not picked.accept("aaaa-1", "run_a") and picked.selected is None
        assert picked.accept("bbbb-2", "run_b") and picked.selected == "bbbb-2", wanted
        assert not picked.accept("aaaa-1") and picked.other_runs()[0]["messages"] == 2
    assert not RunSelector("bb").accept("bbbb-2")          # a prefix of fewer than 4 characters matches nothing


def test_an_aborted_run_gives_no_safety_verdict():
    """The safety stream ended with an abort reason (or the launcher's RunEnd said aborted): final()
    keeps the reason and the time reached, and gives no level, maximum or criteria."""
    V = np.full((1, 4, 2), 7.0e4)
    yq = safety.SafetyTracker(1)
    yq.update(0.0, V, np.zeros((1, 4, 2)))
    watch = Watch()
    watch.on_status(M.derailment_status_to_msg(yq.summary(), 0, 0.0, "r"))
    assert watch.completed is None and watch.final()["level"] == "safe"
    watch.end_reason = "aborted: derailment_monitor: SIGINT"
    watch.run_end = ("aborted", "node vrbi_solver died (killed by SIGKILL)", 1.25)
    final = watch.final()
    assert watch.completed is False and final["completed"] is False
    assert (final["level"], final["max_yq"], final["criteria"], final["tripped_first"]) == (None, None, {}, None)
    assert final["run_end"] == {"outcome": "aborted", "reason": "node vrbi_solver died (killed by SIGKILL)",
                                "time_s": 1.25}
    done = Watch()
    done.end_reason = "completed"
    assert done.completed is True and done.final()["end_reason"] == "completed"
