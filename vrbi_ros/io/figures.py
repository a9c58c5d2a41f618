"""Figures of a run (matplotlib, Agg): contact forces, YQ histories, YQ per wheelset,
maximum YQ against PGA.  Every figure is written atomically (temporary file, rename)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

YQ_LINES = ((1.5, "possible derailment (1.5)", "orange"), (2.0, "derailment (2.0)", "red"))


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120, format="png")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        _pyplot().close(fig)
    return str(path)


def _yq_lines(ax) -> None:
    for y, label, color in YQ_LINES:
        ax.axhline(y, color=color, ls="--", lw=1, label=label)


def contact_forces(result, title: str, path: Path) -> str:
    """V and H of the first wheelset's two wheels against time."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    t = result.time
    for side, name in ((0, "left"), (1, "right")):
        a1.plot(t, result.vertical_force[:, 0, 0, side] / 1e3, lw=0.8, label=f"V {name}")
        a2.plot(t, result.lateral_force[:, 0, 0, side] / 1e3, lw=0.8, label=f"H {name}")
    a1.set_ylabel("vertical contact force V [kN]")
    a2.set_ylabel("lateral contact force H [kN]")
    a2.set_xlabel("time [s]")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Contact forces of the first wheelset — {title}")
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
    _yq_lines(ax)
    ax.set_ylim(0, max(2.2, 1.1 * flat.max()))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("YQ [-]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"Derailment index YQ — {title}")
    fig.tight_layout()
    return _save(fig, path)


def yq_per_wheelset(max_yq: np.ndarray, title: str, path: Path) -> str:
    """Maximum YQ of every wheelset of the train (car-major), as bars."""
    plt = _pyplot()
    flat = np.asarray(max_yq).reshape(-1)
    fig, ax = plt.subplots(figsize=(max(8, 0.18 * flat.size), 4.5))
    colors = np.where(flat > 2.0, "red", np.where(flat > 1.5, "orange", "C0"))
    ax.bar(np.arange(1, flat.size + 1), flat, color=colors)
    _yq_lines(ax)
    for c in range(4, flat.size, 4):
        ax.axvline(c + 0.5, color="0.85", lw=0.5)
    ax.set_xlabel("wheelset (4 per car, from the head)")
    ax.set_ylabel("maximum YQ [-]")
    ax.set_ylim(0, max(2.2, 1.1 * flat.max()))
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"Maximum YQ of every wheelset — {title}")
    fig.tight_layout()
    return _save(fig, path)


def yq_against_pga(pga_gal: np.ndarray, curves: dict, title: str, path: Path) -> str:
    """Maximum YQ against lateral PGA, one curve per record (Yang & Wu 2002 Fig. 10)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for name, yq in curves.items():
        ax.plot(pga_gal, yq, marker="o", ms=3, label=name)
    _yq_lines(ax)
    ax.set_xlabel("lateral PGA [gal]")
    ax.set_ylabel("maximum YQ [-]")
    ax.set_ylim(0, max(2.2, 1.1 * max(np.max(v) for v in curves.values())))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)
