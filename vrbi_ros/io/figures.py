"""Figures of a run (matplotlib, Agg): contact forces, YQ histories, YQ per wheelset,
maximum YQ against PGA.  Every figure is written atomically (temporary file, rename).

Every figure states its units and has a legend entry for every line.  Titles name the
record, its PGA and the excitation model (:func:`run_title`).  Time axes of a run are run time
(0 = the static start) with the record's own time (0 = the record's first sample) on a
second axis and, for a moving train, the window in which it is on the bridge marked
(:class:`RunTiming`).  The helpers for record-time axes (:func:`record_view`,
:func:`mark_record`) and for a limit far above the data (:func:`limit_axis`) serve the
bridge and record figures too (``vrbi bridge``, ``vrbi record show``).

Each figure has a builder returning the :class:`~matplotlib.figure.Figure`
(``*_figure``, for tests and callers that want the object) and a writer returning the
path of the PNG written.
"""

from __future__ import annotations

import math
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vrbi_ros.engine.numbering import flat_place
from vrbi_ros.engine.paths import atomic_path

YQ_LINES = ((1.5, "possible derailment (1.5)", "orange"), (2.0, "derailment (2.0)", "red"))
#: [mm] DS-804: the ballast is linear for a relative horizontal displacement below 2 mm
BALLAST_LIMIT_MM = 2.0
BALLAST_LIMIT_LABEL = "2 mm linearity limit (DS-804)"
TITLE_WIDTH = 80
RUN_TIME_LABEL = "run time [s] (0 = static start)"
RECORD_TIME_LABEL = "record time [s] (0 = the record's first sample)"


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def new_figure(**kwargs):
    """A figure on the Agg canvas, outside pyplot's state (nothing to close)."""
    from matplotlib.figure import Figure
    return Figure(layout="constrained", **kwargs)


def save(fig, path: Path) -> str:
    """Write ``fig`` as PNG to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    return str(path)


_save = save


# --------------------------------------------------------------------------- titles

def wrap_title(text: str, width: int = TITLE_WIDTH) -> str:
    """``text`` in as few lines of at most ``width`` characters as it needs, the lines of about
    equal length (no word left alone on the last one); "Fig. 10", "Yang & Wu" are not split."""
    glued = re.sub(r"\b(Fig\.|Eq\.|§) (\d)", "\\1\u00a0\\2", text)
    glued = re.sub(r"(\w) & (\w)", "\\1\u00a0&\u00a0\\2", glued)
    lines = textwrap.wrap(glued, width, break_on_hyphens=False)
    if len(lines) > 1:
        for w in range(math.ceil(len(glued) / len(lines)), width + 1):
            balanced = textwrap.wrap(glued, w, break_on_hyphens=False)
            if len(balanced) == len(lines):
                lines = balanced
                break
    return "\n".join(lines).replace("\u00a0", " ")


def set_title(ax_or_fig, text: str, width: int = TITLE_WIDTH, fontsize: float = 10) -> None:
    """The (wrapped) title of an axes, or the suptitle of a figure."""
    wrapped = wrap_title(text, width)
    (ax_or_fig.suptitle if hasattr(ax_or_fig, "suptitle") else ax_or_fig.set_title)(wrapped, fontsize=fontsize)


_title = set_title


def excitation_text(direction: str, pga_lateral_gal: float, pga_vertical_gal: float | None = None) -> str:
    """"lateral PGA 80.0 gal + vertical PGA 81.5 gal (bi-directional)" or "lateral PGA 80.0 gal
    (lateral only)"."""
    if direction == "bidirectional":
        return (f"lateral PGA {pga_lateral_gal:.1f} gal + vertical PGA {pga_vertical_gal:.1f} gal "
                f"(bi-directional)")
    return f"lateral PGA {pga_lateral_gal:.1f} gal (lateral only)"


def run_title(summary: dict) -> str:
    """The figure title of a ``simulate`` run from its summary: the train, the record with its
    PGA(s) and direction, the excitation model."""
    s = summary
    what = f"{s['cars']} car{'s' if s['cars'] > 1 else ''}"
    speed = f" at {s['speed_kmh']:.0f} km/h" if s["speed_kmh"] else " at rest"
    excitation = s["excitation"]["label"] if isinstance(s.get("excitation"), dict) else s.get("excitation", "")
    return (f"{what}{speed}; record {s['record']}, "
            f"{excitation_text(s['direction'], s['pga_lateral_gal'], s.get('pga_vertical_gal'))}; "
            f"excitation model: {excitation}")


# --------------------------------------------------------------------------- limits

def _yq_axis(ax, data_max: float) -> None:
    """The 1.5 / 2.0 lines and a y range that shows the data: when the data stay far below
    the limits, the axis ends above the data and a note says where the limits are."""
    top = max(1.15 * float(data_max), 0.05)
    if top >= 1.3:
        top = max(top, 2.2)
        for y, label, color in YQ_LINES:
            ax.axhline(y, color=color, ls="--", lw=1, label=label)
    else:
        ax.text(0.01, 0.97, "limits: 1.5 possible derailment, 2.0 derailment (above this range)",
                transform=ax.transAxes, va="top", fontsize=8, color="0.3")
    ax.set_ylim(0, top)


def limit_axis(ax, data_max: float, limit: float = BALLAST_LIMIT_MM, *, unit: str = "mm",
               label: str = BALLAST_LIMIT_LABEL, show_from: float = 0.4) -> bool:
    """A y range [0, top] that shows non-negative data together with a limit far above them.

    When the data reach ``show_from`` times the limit the limit is a dashed red line (in the
    legend); below that it would squash the data into a line at zero, so the axis ends above
    the data and a note states the limit and the peak as a share of it.  Either way a right
    axis reads the values as per cent of the limit.  Returns whether the line is drawn."""
    data_max = float(max(data_max, 0.0))
    line = data_max >= show_from * limit
    top = 1.12 * max(data_max, limit) if line else 1.15 * data_max
    if not top > 0:
        top = 0.05 * limit
    if line:
        ax.axhline(limit, color="r", ls="--", lw=1, label=label)
    else:
        ax.text(0.01, 0.97, f"{label} above this range:\npeak {data_max:.3g} {unit} = "
                            f"{100 * data_max / limit:.2g} % of the limit",
                transform=ax.transAxes, va="top", fontsize=8, color="0.3",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1})
    ax.set_ylim(0, top)
    sec = ax.secondary_yaxis("right", functions=(lambda y: 100.0 * y / limit, lambda p: p * limit / 100.0))
    sec.set_ylabel(f"% of the {limit:g} {unit} limit", fontsize=8)
    sec.tick_params(labelsize=8)
    return line


# --------------------------------------------------------------------------- record time

def record_end_s(motion) -> float:
    """[s] record time of the record's last sample + dt of a processed motion: the processing
    pads the record alike before and after (:func:`vrbi_ros.engine.motion.process_record`)."""
    return float(motion.duration - 2.0 * motion.record_start)


def record_view(t_record, record_end: float, series=(), level: float = 0.02) -> tuple[float, float]:
    """The x range of a record-time plot: the record (0 to ``record_end``) widened to any
    sample of ``series`` above ``level`` times its peak (the filter's lead and a response's
    free tail), with a 2 % margin so the record's start and end lines are inside."""
    t = np.asarray(t_record, dtype=float)
    lo, hi = 0.0, float(record_end)
    for y in series:
        y = np.abs(np.asarray(y, dtype=float))
        peak = y.max() if y.size else 0.0
        if peak > 0:
            big = np.flatnonzero(y > level * peak)
            lo, hi = min(lo, t[big[0]]), max(hi, t[big[-1]])
    margin = 0.02 * (hi - lo)
    return max(lo - margin, float(t[0])), min(hi + margin, float(t[-1]))


def mark_record(ax, record_end: float, pad_s: float, view: tuple[float, float]) -> list:
    """The record's start (0) and end as dotted lines and the filter's pads outside it shaded,
    where they fall in ``view``; sets the x range to ``view``.  Returns the labelled artists
    (for a legend: :func:`record_legend`)."""
    lo, hi = view
    handles = [ax.axvline(0.0, color="0.35", ls=":", lw=1, label=f"record starts (after the {pad_s:g} s filter pad)")]
    if record_end < hi:
        handles.append(ax.axvline(record_end, color="0.35", ls="-.", lw=1,
                                  label=f"record ends (then the {pad_s:g} s filter pad)"))
    pads = [(lo, 0.0)] if lo < 0 else []
    pads += [(record_end, hi)] if record_end < hi else []
    for k, (a, b) in enumerate(pads):
        span = ax.axvspan(a, b, color="0.9", zorder=0, label="filter pad (no record: zeros before processing)")
        if k == 0:
            handles.append(span)
    ax.set_xlim(lo, hi)
    return handles


def record_legend(fig, handles) -> None:
    """The legend of the record's start, end and pads (:func:`mark_record`), below the axes."""
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)


@dataclass(frozen=True)
class RunTiming:
    """Where a run sits in its record and when its train is on the bridge.

    ``record_offset_s``: record time (0 = the record's first sample) = run time + it [s].
    ``enter_s`` / ``leave_s``: run time [s] at which the head of the train enters the bridge
    and its tail leaves it (None for cars at rest).  ``record``: the record's name."""

    record_offset_s: float
    enter_s: float | None = None
    leave_s: float | None = None
    record: str = ""

    @classmethod
    def of(cls, sim) -> "RunTiming":
        """The timing of a :class:`~vrbi_ros.engine.studies.simulate.Simulation`."""
        offset = float(sim.start_record_time_s - sim.processed_motion.record_start)
        if not sim.speed > 0:
            return cls(offset, record=sim.scenario.record)
        span = sim.tb_cfg.bridge.span
        return cls(offset, float(-sim.head0 / sim.speed), float((span + sim.train.length - sim.head0) / sim.speed),
                   record=sim.scenario.record)

    def to_record(self, t):
        return np.asarray(t) + self.record_offset_s

    def to_run(self, t):
        return np.asarray(t) - self.record_offset_s


def _time_axes(axes, timing: RunTiming | None) -> None:
    """Run time on the bottom axis, the record time on top of the first axes, the train's
    passage (head enters, tail leaves) on every axes, in a legend below the axes."""
    axes[-1].set_xlabel(RUN_TIME_LABEL if timing is not None else "time [s]")
    if timing is None:
        return
    top = axes[0].secondary_xaxis("top", functions=(timing.to_record, timing.to_run))
    top.set_xlabel(f"record time [s] (0 = the first sample of {timing.record})" if timing.record
                   else RECORD_TIME_LABEL, fontsize=9)
    top.tick_params(labelsize=8)
    if timing.enter_s is None:
        return
    handles = []
    for ax in axes:
        handles = [ax.axvspan(timing.enter_s, timing.leave_s, color="C2", alpha=0.07, zorder=0,
                              label="train on the bridge"),
                   ax.axvline(timing.enter_s, color="C2", ls="--", lw=1,
                              label=f"head enters the bridge (run {timing.enter_s:.2f} s = record "
                                    f"{timing.enter_s + timing.record_offset_s:.2f} s)"),
                   ax.axvline(timing.leave_s, color="C2", ls="-.", lw=1,
                              label=f"tail leaves the bridge (run {timing.leave_s:.2f} s = record "
                                    f"{timing.leave_s + timing.record_offset_s:.2f} s)")]
    axes[0].get_figure().legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8)


def _legend(ax, handles=None, headroom: float = 0.0, **kwargs):
    """A legend of ``handles`` (default: the axes' own lines, not the passage markers) in the
    upper right, above the data when ``headroom`` (a share of the y range) is added on top."""
    if headroom:
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + headroom * (hi - lo))
    if handles is None:
        handles = [h for h in ax.get_lines() if not h.get_label().startswith(("_", "head enters", "tail leaves"))]
    unique = {}
    for h in handles:                       # one entry per label (the other wheelsets share one)
        unique.setdefault(h.get_label(), h)
    return ax.legend(handles=list(unique.values()), loc="upper right", fontsize=8, **kwargs)


# --------------------------------------------------------------------------- run figures

def contact_forces_figure(result, title: str, timing: RunTiming | None = None):
    """V and H of the first wheelset's two wheels against time."""
    fig = new_figure(figsize=(10, 7))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    t = result.time
    filtered = getattr(result, "filtered_vertical_force", None) is not None
    for side, name in ((0, "left"), (1, "right")):
        a1.plot(t, result.vertical_force[:, 0, 0, side] / 1e3, lw=0.6, alpha=0.6, color=f"C{side}", label=f"V {name}")
        a2.plot(t, result.lateral_force[:, 0, 0, side] / 1e3, lw=0.6, alpha=0.6, color=f"C{side}", label=f"H {name}")
        if filtered:
            a1.plot(t, result.filtered_vertical_force[:, 0, 0, side] / 1e3, lw=1.2, color=f"C{side}",
                    label=f"V {name}, low-passed (used for YQ)")
            a2.plot(t, result.filtered_lateral_force[:, 0, 0, side] / 1e3, lw=1.2, color=f"C{side}",
                    label=f"H {name}, low-passed (used for YQ)")
    a1.set_ylabel("vertical contact force V [kN]")
    a2.set_ylabel("lateral contact force H [kN]")
    _time_axes((a1, a2), timing)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        _legend(ax, headroom=0.3, ncols=2)
    set_title(fig, f"Contact forces of the first wheelset (car 1, wheelset 1) — {title}")
    return fig


def contact_forces(result, title: str, path: Path, timing: RunTiming | None = None) -> str:
    """V and H of the first wheelset's two wheels against time (PNG at ``path``)."""
    return save(contact_forces_figure(result, title, timing), path)


def yq_histories_figure(result, title: str, timing: RunTiming | None = None):
    """YQ of every wheelset against time (the worst one highlighted) with the 1.5 and 2.0 levels."""
    fig = new_figure(figsize=(10, 5.5))
    ax = fig.subplots()
    n, cars, per_car = result.yq.shape[:3]
    flat = result.yq.reshape(n, -1)
    worst = int(np.argmax(flat.max(axis=0)))
    others = [j for j in range(flat.shape[1]) if j != worst]
    for j in others:
        label = f"the other {len(others)} wheelsets" if cars > 1 else f"wheelset {flat_place(j, per_car)[1]}"
        ax.plot(result.time, flat[:, j], lw=0.5, color="0.6" if cars > 1 else None, label=label)
    car, wheelset = flat_place(worst, per_car)
    ax.plot(result.time, flat[:, worst], lw=1.0, color="C0", label=f"worst: car {car}, wheelset {wheelset}")
    _yq_axis(ax, flat.max())
    ax.set_ylabel("YQ [-]")
    _time_axes((ax,), timing)
    ax.grid(alpha=0.3)
    _legend(ax)
    set_title(fig, f"Derailment index YQ — {title}")
    return fig


def yq_histories(result, title: str, path: Path, timing: RunTiming | None = None) -> str:
    """YQ of every wheelset against time (PNG at ``path``)."""
    return save(yq_histories_figure(result, title, timing), path)


def yq_per_wheelset_figure(max_yq: np.ndarray, title: str):
    """Maximum YQ of every wheelset of the train (car-major), as bars."""
    flat = np.asarray(max_yq).reshape(-1)
    fig = new_figure(figsize=(max(8, 0.18 * flat.size), 4.5))
    ax = fig.subplots()
    levels = ((flat <= 1.5, "C0", "maximum YQ of the wheelset"),
              ((flat > 1.5) & (flat <= 2.0), "orange", "above 1.5 (possible derailment)"),
              (flat > 2.0, "red", "above 2.0 (derailment)"))
    x = np.arange(1, flat.size + 1)
    for mask, color, label in levels:
        if mask.any():
            ax.bar(x[mask], flat[mask], color=color, label=label)
    _yq_axis(ax, flat.max())
    for c in range(4, flat.size, 4):
        ax.axvline(c + 0.5, color="0.85", lw=0.5)
    ax.set_xlabel("wheelset (4 per car, from the head)")
    ax.set_ylabel("maximum YQ [-]")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper right", fontsize=8)
    set_title(ax, f"Maximum YQ of every wheelset — {title}")
    return fig


def yq_per_wheelset(max_yq: np.ndarray, title: str, path: Path) -> str:
    """Maximum YQ of every wheelset of the train, as bars (PNG at ``path``)."""
    return save(yq_per_wheelset_figure(max_yq, title), path)


def yq_against_pga_figure(pga_gal: np.ndarray, curves: dict, title: str):
    """Maximum YQ against lateral PGA, one curve per record (Yang & Wu 2002 Fig. 10)."""
    fig = new_figure(figsize=(7.5, 5.2))
    ax = fig.subplots()
    for name, yq in curves.items():
        ax.plot(pga_gal, yq, marker="o", ms=3, label=name)
    _yq_axis(ax, max(np.max(v) for v in curves.values()))
    ax.set_xlabel("lateral PGA [gal]")
    ax.set_ylabel("maximum YQ [-]")
    ax.grid(alpha=0.3)
    ax.legend(title="record", fontsize=8, title_fontsize=8, loc="lower right")
    set_title(ax, title, width=90)
    return fig


def yq_against_pga(pga_gal: np.ndarray, curves: dict, title: str, path: Path) -> str:
    """Maximum YQ against lateral PGA, one curve per record (PNG at ``path``)."""
    return save(yq_against_pga_figure(pga_gal, curves, title), path)
