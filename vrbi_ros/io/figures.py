"""Figures of a run (matplotlib, Agg): contact forces, YQ histories, YQ per wheelset,
maximum YQ against PGA.  Every figure is written atomically (temporary file, rename)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vrbi_ros.engine.paths import atomic_path

YQ_LINES = ((1.5, "possible derailment (1.5)", "orange"), (2.0, "derailment (2.0)", "red"))


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> str:
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        _pyplot().close(fig)
    return str(path)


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


def _title(ax_or_fig, text: str) -> None:
    import textwrap
    wrapped = "\n".join(textwrap.wrap(text, 80))
    (ax_or_fig.suptitle if hasattr(ax_or_fig, "suptitle") else ax_or_fig.set_title)(wrapped, fontsize=10)


def contact_forces(result, title: str, path: Path) -> str:
    """V and H of the first wheelset's two wheels against time."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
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
    a2.set_xlabel("time [s]")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    _title(fig, f"Contact forces of the first wheelset — {title}")
    fig.tight_layout()
    return _save(fig, path)


def yq_histories(result, title: str, path: Path) -> str:
    """YQ of every wheelset against time (the worst one highlighted) with the 1.5 and 2.0 levels."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 5))
    n, cars = result.yq.shape[:2]
    flat = result.yq.reshape(n, -1)
    worst = int(np.argmax(flat.max(axis=0)))
    for j in range(flat.shape[1]):
        if j != worst:
            ax.plot(result.time, flat[:, j], lw=0.5, color="0.6" if cars > 1 else None,
                    label=None if cars > 1 else f"wheelset {j + 1}")
    ax.plot(result.time, flat[:, worst], lw=1.0, color="C0",
            label=f"worst: car {worst // 4 + 1}, wheelset {worst % 4 + 1}")
    _yq_axis(ax, flat.max())
    ax.set_xlabel("time [s]")
    ax.set_ylabel("YQ [-]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    _title(ax, f"Derailment index YQ — {title}")
    fig.tight_layout()
    return _save(fig, path)


def yq_per_wheelset(max_yq: np.ndarray, title: str, path: Path) -> str:
    """Maximum YQ of every wheelset of the train (car-major), as bars."""
    plt = _pyplot()
    flat = np.asarray(max_yq).reshape(-1)
    fig, ax = plt.subplots(figsize=(max(8, 0.18 * flat.size), 4.5))
    colors = np.where(flat > 2.0, "red", np.where(flat > 1.5, "orange", "C0"))
    ax.bar(np.arange(1, flat.size + 1), flat, color=colors)
    _yq_axis(ax, flat.max())
    for c in range(4, flat.size, 4):
        ax.axvline(c + 0.5, color="0.85", lw=0.5)
    ax.set_xlabel("wheelset (4 per car, from the head)")
    ax.set_ylabel("maximum YQ [-]")
    ax.grid(alpha=0.3, axis="y")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    _title(ax, f"Maximum YQ of every wheelset — {title}")
    fig.tight_layout()
    return _save(fig, path)


def yq_against_pga(pga_gal: np.ndarray, curves: dict, title: str, path: Path) -> str:
    """Maximum YQ against lateral PGA, one curve per record (Yang & Wu 2002 Fig. 10)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for name, yq in curves.items():
        ax.plot(pga_gal, yq, marker="o", ms=3, label=name)
    _yq_axis(ax, max(np.max(v) for v in curves.values()))
    ax.set_xlabel("lateral PGA [gal]")
    ax.set_ylabel("maximum YQ [-]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _title(ax, title)
    fig.tight_layout()
    return _save(fig, path)
