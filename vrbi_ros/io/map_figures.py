"""Figures of a safety map (cf. Yang & Wu 2002, Figures 12-17), matplotlib Agg.

For one record and direction, two panels over train speed [km/h] x lateral PGA [gal]:
(a) the train's maximum YQ, filled, with the 1.5 and 2.0 contour lines; (b) the three
regions (safe / possible derailment / derailment) with the safety boundary (maximum
allowable speed against PGA) and the Taiwan code levels 8 gal (Level 3) and 25 gal
(Level 4).  A map of another running-safety criterion (:func:`criterion_map`) has its peak
with the limit's contour, and two regions (within the limit / exceeded).  Written
atomically (see :func:`vrbi_ros.io.figures._save`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _pyplot, _save

REGION_COLOURS = ("#4caf50", "#ffc107", "#d32f2f")     # safe, possible derailment, derailment
REGION_NAMES = ("safe (YQ ≤ 1.5)", "possible derailment (1.5 < YQ ≤ 2.0)", "derailment (YQ > 2.0)")
CODE_LEVELS = ((8.0, "Level 3 (8 gal)"), (25.0, "Level 4 (25 gal)"))   # Taiwan seismic code zones [gal]
YQ_LIMITS = (1.5, 2.0)


def safety_map(m, title: str, path: Path) -> str:
    """Write the two-panel figure of :class:`~vrbi_ros.engine.studies.maps.SafetyMap` ``m``."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    v, p, yq = np.asarray(m.speeds_kmh), np.asarray(m.pga_gal), np.asarray(m.max_yq)
    limit = float(getattr(m, "limit", YQ_LIMITS[0]))             # the scenario's yq limit (paper: 1.5)
    limits = tuple(sorted({limit, max(limit, YQ_LIMITS[1])}))
    names = REGION_NAMES if limit == YQ_LIMITS[0] else (
        f"safe (YQ ≤ {limit:g})", f"possible derailment ({limit:g} < YQ ≤ {limits[-1]:.1f})",
        f"derailment (YQ > {limits[-1]:.1f})")
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5.2), sharey=True)
    ve, pe = _edges(v), _edges(p)
    # (a) max YQ: cells coloured by value; the scale runs to 2.5 once the map reaches 1.5 (so 1.5 and
    # 2.0 read the same in every such map; larger values, up to the huge ratios of an unloaded wheel,
    # take the colour of the top, shown by the colour bar's arrow), else to the map's maximum, with
    # thin labelled contours
    peak = float(np.nanmax(yq)) if yq.size else 0.0
    top = max(2.5, 1.25 * limits[-1]) if peak > limit else max(peak * 1.05, 1e-6)
    mesh = a1.pcolormesh(ve, pe, yq.T, cmap="viridis", vmin=0.0, vmax=top, shading="flat")
    fig.colorbar(mesh, ax=a1, label="maximum YQ [-]", extend="max" if peak > top else "neither")
    if v.size > 1 and p.size > 1:
        if peak > 0:
            cs = a1.contour(v, p, np.minimum(yq, top).T, levels=6, colors="white", linewidths=0.6, alpha=0.8)
            a1.clabel(cs, fmt="%.2g", fontsize=7)
        reached = [lv for lv in limits if lv < peak]
        if reached:
            cs = a1.contour(v, p, yq.T, levels=reached, colors=["orange", "red"][:len(reached)], linewidths=2)
            a1.clabel(cs, fmt="YQ %.1f" if limit == YQ_LIMITS[0] else "YQ %.3g", fontsize=8)
    note = "" if peak > limit else f"; YQ stays below {limit:g} everywhere"
    a1.set_title(f"(a) maximum YQ (largest {peak:.3g}{note})", fontsize=10)
    # (b) regions and the safety boundary
    cmap = ListedColormap(REGION_COLOURS)
    a2.pcolormesh(ve, pe, m.level.T, cmap=cmap, norm=BoundaryNorm([-0.5, 0.5, 1.5, 2.5], 3), shading="flat")
    allow = np.asarray(m.allowable_speed_kmh)
    ok = np.isfinite(allow)
    handles = [Patch(color=c, label=n) for c, n in zip(REGION_COLOURS, names)]
    if ok.any():
        # the boundary: at each PGA the right edge of the last safe speed cell
        xs = np.repeat(np.where(ok, allow, np.nan), 2)
        ys = np.column_stack([pe[:-1], pe[1:]]).ravel()
        (line,) = a2.plot(xs, ys, color="black", lw=2, label="maximum allowable speed")
        handles.append(line)
        if np.all(allow[ok] == v[-1]) and ok.all():
            a2.text(0.5, 0.5, f"safe everywhere: every mapped speed (up to {v[-1]:g} km/h)\nis allowed at every PGA",
                    transform=a2.transAxes, ha="center", va="center", fontsize=10,
                    bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "black"})
    for ax in (a1, a2):
        for g, label in CODE_LEVELS:
            if p[0] <= g <= p[-1]:
                ax.axhline(g, color="white" if ax is a1 else "black", ls="--", lw=1)
                ax.text(_limits(v)[0], g, f" {label}", va="bottom", ha="left", fontsize=8,
                        color="white" if ax is a1 else "black")
        ax.set_xlabel("train speed [km/h]")
        ax.set_xlim(*_limits(v))
        ax.set_ylim(*_limits(p))
    a1.set_ylabel("lateral PGA [gal]")
    a2.set_title("(b) regions and the safety boundary", fontsize=10)
    a2.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, Path(path))


def criterion_map(m, title: str, path: Path, *, label: str) -> str:
    """Write the two-panel figure of a map of a criterion other than YQ: (a) its peak over the
    run (``label``: what and unit), with the limit's contour; (b) within the limit / exceeded,
    the safety boundary and the Taiwan code levels."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    v, p, z = np.asarray(m.speeds_kmh), np.asarray(m.pga_gal), np.asarray(m.peak, dtype=float)
    limit = float(m.limit)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5.2), sharey=True)
    ve, pe = _edges(v), _edges(p)
    peak = float(np.nanmax(z)) if z.size and np.isfinite(z).any() else 0.0
    low = min(0.0, float(np.nanmin(z))) if z.size and np.isfinite(z).any() else 0.0
    # beyond the limit the scale stops at twice it (larger peaks take the top colour, the bar's arrow)
    top = (max(2.0 * limit, low + 1e-6) if limit > 0 else peak) if peak > limit else max(peak * 1.05, limit * 1e-3, 1e-6)
    mesh = a1.pcolormesh(ve, pe, z.T, cmap="viridis", vmin=low, vmax=top, shading="flat")
    fig.colorbar(mesh, ax=a1, label=label, extend="max" if peak > top else "neither")
    if v.size > 1 and p.size > 1:
        if peak > low:
            cs = a1.contour(v, p, np.minimum(z, top).T, levels=6, colors="white", linewidths=0.6, alpha=0.8)
            a1.clabel(cs, fmt="%.2g", fontsize=7)
        if low < limit < peak:
            cs = a1.contour(v, p, z.T, levels=[limit], colors=["red"], linewidths=2)
            a1.clabel(cs, fmt=f"{m.criterion} %.3g", fontsize=8)
    note = "" if peak > limit else f"; below the limit {limit:g} everywhere"
    a1.set_title(f"(a) peak of {m.criterion} (largest {peak:.3g}{note})", fontsize=10)
    colours = (REGION_COLOURS[0], REGION_COLOURS[2])
    a2.pcolormesh(ve, pe, m.level.T, cmap=ListedColormap(colours), norm=BoundaryNorm([-0.5, 0.5, 1.5], 2),
                  shading="flat")
    allow = np.asarray(m.allowable_speed_kmh)
    ok = np.isfinite(allow)
    handles = [Patch(color=colours[0], label=f"within the limit ({m.criterion} ≤ {limit:g})"),
               Patch(color=colours[1], label=f"exceeded ({m.criterion} > {limit:g})")]
    if ok.any():
        # the boundary: at each PGA the right edge of the last allowed speed's cell
        right = ve[1:][np.searchsorted(v, np.where(ok, allow, v[0]))]
        xs = np.repeat(np.where(ok, right, np.nan), 2)
        ys = np.column_stack([pe[:-1], pe[1:]]).ravel()
        (line,) = a2.plot(xs, ys, color="black", lw=2, label="maximum allowable speed")
        handles.append(line)
        if np.all(allow[ok] == v[-1]) and ok.all():
            a2.text(0.5, 0.5, f"within the limit everywhere: every mapped speed (up to {v[-1]:g} km/h)\n"
                    "is allowed at every PGA", transform=a2.transAxes, ha="center", va="center", fontsize=10,
                    bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "black"})
    for ax in (a1, a2):
        for g, text in CODE_LEVELS:
            if p[0] <= g <= p[-1]:
                ax.axhline(g, color="white" if ax is a1 else "black", ls="--", lw=1)
                ax.text(_limits(v)[0], g, f" {text}", va="bottom", ha="left", fontsize=8,
                        color="white" if ax is a1 else "black")
        ax.set_xlabel("train speed [km/h]")
        ax.set_xlim(*_limits(v))
        ax.set_ylim(*_limits(p))
    a1.set_ylabel("lateral PGA [gal]")
    a2.set_title("(b) the limit and the safety boundary", fontsize=10)
    a2.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, Path(path))


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around centres ``c`` (half-way between neighbours; a lone centre gets +-0.5)."""
    c = np.asarray(c, dtype=float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def _limits(c: np.ndarray) -> tuple[float, float]:
    """Axis limits: the grid's range (half a cell more around a lone value)."""
    return (float(c[0]), float(c[-1])) if c.size > 1 else (float(c[0]) - 0.5, float(c[0]) + 0.5)


def allowable_speed_curves(curves: dict, title: str, path: Path, *, label: str = "approach factor",
                           top_speed: float | None = None) -> str:
    """Maximum allowable speed [km/h] against lateral PGA [gal], one curve per key of
    ``curves`` ({name: (pga_gal, speeds_kmh)}; NaN where no mapped speed is safe, drawn at 0),
    with the Taiwan code levels (8 and 25 gal)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    cmap = plt.get_cmap("viridis")
    names = list(curves)
    for k, name in enumerate(names):
        p, s = (np.asarray(a, dtype=float) for a in curves[name])
        colour = cmap(k / max(1, len(names) - 1))
        ax.step(p, np.where(np.isfinite(s), s, 0.0), where="mid", color=colour, lw=1.6, label=f"{label} {name}")
    for g, text in CODE_LEVELS:
        ax.axvline(g, color="black", ls="--", lw=1)
        ax.text(g, ax.get_ylim()[1] if top_speed is None else top_speed, f" {text}", rotation=90, va="top",
                ha="left", fontsize=8)
    ax.set_xlabel("lateral PGA [gal]")
    ax.set_ylabel("maximum allowable speed [km/h] (0: none safe)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="lower left")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))
