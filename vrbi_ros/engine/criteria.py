"""Running-safety criteria beside the paper's YQ: per-wheel derailment quotients with a duration
rule, wheel unloading, wheel lift-off.

Yang & Wu (2002, section 6.2) judge a run by the peak of the wheelset index
YQ = |H_L/V_L| + |H_R/V_R| against 1.5 and 2.0 (:mod:`vrbi_ros.engine.safety`), and note that
this is conservative: a derailment also needs the exceedance to last.  Engineers judge running
safety per wheel, with rules that account for duration and for unloading.  Each criterion here
turns the (filtered) wheel forces into a signal s(t) per wheel or wheelset, and is exceeded
when s(t) > limit at some time.

=============  ===================================================  =================  =======
name           signal s(t)                                          standard           limit
=============  ===================================================  =================  =======
``yq``         YQ of each wheelset (2.0 when a wheel has V <= 0)     Yang & Wu 2002     1.5
``wheel_yq``   Y/Q of each wheel, mean over the last 2 m of running  EN 14363:2016      0.8
``yq_duration``  Y/Q of each wheel, duration-weighted:               JNR / RTRI,        0.8
               max_k min(last k samples) * min(k dt / T, 1)          GB 5599-85
``unloading``  wheel-unloading ratio (Q0 - Q) / Q0 of each wheel     GB 5599-85,        0.6
                                                                     EN 14363 (twist)
``lift_off``   time [s] each wheel has been off the rail (V <= 0)    (any lift-off)     0 s
=============  ===================================================  =================  =======

``yq_duration`` is the time-dependent limit of the derailment quotient used on Japanese and
Chinese lines: Q/P may exceed 0.8 only for a pulse shorter than T = 0.05 s, and then up to
0.04 / t for a pulse of duration t.  A level L held for k samples (t = k dt) is therefore
within the rule if L <= 0.8 T / t, i.e. if L min(t / T, 1) <= 0.8: the signal is the largest
such product over the levels held by the last samples, and it equals Y/Q itself for any
exceedance held for T or longer.

A wheel's quotient Y/Q = |H| / V is undefined when V <= 0 (the wheel is off the rail) and
unbounded as V -> 0: it is recorded as at most ``QUOTIENT_CAP`` = 10, far above every limit, so
that a window holding a lift-off exceeds while every value stays finite; ``lift_off`` and
``unloading`` report the unloading itself.

Forces: V > 0 compression, H along +z, shape (n, cars, 4, 2) (time, car, wheelset,
(left, right)), in N; the safety filter (20 Hz by default) is applied before, as for YQ.
:class:`CriteriaTracker` takes the steps in batches of any size with identical results to
round-off (what the derailment monitor does live); :func:`criterion_signals` is the whole-run
form.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import numbering
from .config import param
from .safety import YQ_DERAILMENT_LIMIT, YQ_SAFE_LIMIT, wheelset_yq

__all__ = ["CRITERIA", "STANDARDS", "QUOTIENT_CAP", "CriteriaConfig", "wheel_quotient", "criterion_signals",
           "CriteriaTracker", "first_tripped", "peaks_against_levels"]

#: the criteria, in report order
CRITERIA = ("yq", "wheel_yq", "yq_duration", "unloading", "lift_off")
#: the standard each criterion follows
STANDARDS = {
    "yq": "Yang & Wu (2002), J. Sound Vib. 251(1), section 6.2: YQ = |H1/V1| + |H2/V2| <= 1.5 "
          "(possible derailment above, derailment above 2.0 or when a wheel unloads)",
    "wheel_yq": "EN 14363:2016 running safety: (Y/Q)lim = 0.8 on the 2 m sliding mean of each wheel's "
                "Y/Q (forces low-pass filtered at 20 Hz)",
    "yq_duration": "derailment quotient Q/P <= 0.8 for pulses of 0.05 s or longer, 0.04/t for a pulse of "
                   "duration t < 0.05 s (JNR / RTRI practice, Ishida & Matsuo, RTRI Quarterly Report; GB 5599-85)",
    "unloading": "wheel-unloading ratio dQ/Q0 <= 0.6 (GB 5599-85 allowable value, Japanese target value; "
                 "EN 14363:2016 uses 0.6 in its twisted-track test)",
    "lift_off": "a wheel off the rail (V <= 0) for longer than the limit (default: any lift-off)",
}
UNITS = {"yq": "-", "wheel_yq": "-", "yq_duration": "-", "unloading": "-", "lift_off": "s"}
#: [-] largest recorded per-wheel quotient (a wheel with V <= 0 is recorded at this value)
QUOTIENT_CAP = 10.0
_PER_WHEEL = {"yq": False, "wheel_yq": True, "yq_duration": True, "unloading": True, "lift_off": True}


@dataclasses.dataclass(frozen=True)
class CriteriaConfig:
    """Limits of the running-safety criteria (the scenario's ``criteria:`` section)."""
    yq: float = param(YQ_SAFE_LIMIT, unit="-", gt=0.0,
                      doc="paper's YQ: possible derailment above it (derailment above 2.0, Yang & Wu 2002)")
    wheel_yq: float = param(0.8, unit="-", gt=0.0, doc="per-wheel Y/Q on its sliding mean (EN 14363)")
    wheel_yq_window_m: float = param(2.0, unit="m", gt=0.0, doc="running distance of the sliding mean (EN 14363: 2 m)")
    yq_duration: float = param(0.8, unit="-", gt=0.0, doc="per-wheel Y/Q held for yq_duration_time_s or longer")
    yq_duration_time_s: float = param(0.05, unit="s", gt=0.0,
                                      doc="pulse duration T below which the limit rises as limit * T / t")
    unloading: float = param(0.6, unit="-", gt=0.0, le=1.0, doc="wheel-unloading ratio (Q0 - Q) / Q0")
    lift_off: float = param(0.0, unit="s", ge=0.0, doc="time a wheel may stay off the rail (V <= 0)")

    def limit(self, name: str) -> float:
        if name not in CRITERIA:
            raise ValueError(f"unknown criterion {name!r} (known: {', '.join(CRITERIA)})")
        return float(getattr(self, name))


def wheel_quotient(V, H) -> np.ndarray:
    """|H| / V of every wheel [-], ``QUOTIENT_CAP`` where V <= 0 and capped there."""
    V, H = np.asarray(V, dtype=float), np.asarray(H, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(V > 0.0, np.abs(H) / np.where(V > 0.0, V, 1.0), QUOTIENT_CAP)
    return np.minimum(q, QUOTIENT_CAP)


def window_samples(cfg: CriteriaConfig, dt: float, speed: float) -> tuple[int | None, int]:
    """(samples of the sliding mean, or None at speed 0; samples K of the duration rule)."""
    n_mean = None if speed <= 0 else max(1, int(round(cfg.wheel_yq_window_m / (speed * dt))))
    return n_mean, max(1, int(math.ceil(cfg.yq_duration_time_s / dt - 1e-9)))


def _sliding_mean(q: np.ndarray, n: int, n_new: int) -> np.ndarray:
    """Trailing mean over n samples of the last ``n_new`` rows of q (q holds >= n - 1 rows before)."""
    windows = np.lib.stride_tricks.sliding_window_view(q, n, axis=0)       # (rows - n + 1, ..., n)
    return windows[-n_new:].sum(axis=-1) / n


def _duration_weighted(q: np.ndarray, K: int, dt: float, T: float, n_new: int) -> np.ndarray:
    """max_k min(q over the last k samples) * min(k dt / T, 1), k = 1..K, for the last n_new rows."""
    out = running = q[-n_new:]
    out = running * min(dt / T, 1.0)
    for k in range(2, K + 1):
        running = np.minimum(running, q[q.shape[0] - n_new - k + 1: q.shape[0] - k + 1])
        out = np.maximum(out, running * min(k * dt / T, 1.0))
    return out


def criterion_signals(V, H, *, cfg: CriteriaConfig, dt: float, speed: float, Q0) -> dict:
    """The signal of every criterion over a whole run: name -> array (n, cars, 4[, 2]) or None.

    ``V, H`` (n, cars, 4, 2) filtered wheel forces [N] from the start of the run, ``Q0`` the
    static wheel loads (broadcast to (cars, 4, 2)) [N], ``speed`` [m/s], ``dt`` [s].  The
    sliding windows start filled with the first sample (the static state)."""
    tracker = CriteriaTracker(cfg, dt=dt, speed=speed, Q0=Q0, shape=np.shape(V)[1:])
    return tracker.signals(V, H)


class CriteriaTracker:
    """Running peaks and first exceedances of every criterion, fed in batches of steps.

    Parameters
    ----------
    cfg : CriteriaConfig
    dt : float
        Time step [s].
    speed : float
        Train speed [m/s] (0: the sliding mean over a running distance does not apply).
    Q0 : array_like
        Static wheel load [N], broadcast to ``shape`` (cars, 4, 2).
    shape : tuple
        Shape of one step's forces (cars, 4, 2).
    """

    def __init__(self, cfg: CriteriaConfig, *, dt: float, speed: float, Q0, shape):
        self.cfg, self.dt, self.speed = cfg, float(dt), float(speed)
        self.shape = tuple(shape)
        self.Q0 = np.broadcast_to(np.asarray(Q0, dtype=float), self.shape)
        if np.any(self.Q0 <= 0):
            raise ValueError("Q0: static wheel loads must be > 0 N")
        self.n_mean, self.K = window_samples(cfg, self.dt, self.speed)
        self._tail = None                        # the last quotients (rows) the windows need
        self._off = np.zeros(self.shape)         # [s] time each wheel has been off the rail
        self._steps = 0
        self._peak = {c: (-np.inf, None, None) for c in CRITERIA}   # value, flat index, time
        self._first = {c: None for c in CRITERIA}                   # (time, flat index)
        self._x = {}

    @property
    def tail_rows(self) -> int:
        return max(self.K, self.n_mean or 1) - 1

    def signals(self, V, H) -> dict:
        """Signals of the next ``len(V)`` steps (and the tracker advanced over them)."""
        V, H = np.asarray(V, dtype=float), np.asarray(H, dtype=float)
        if V.shape != H.shape or V.shape[1:] != self.shape:
            raise ValueError(f"V, H: expected shape (n,) + {self.shape}, got {V.shape} and {H.shape}")
        n = V.shape[0]
        if n == 0:
            return {c: np.zeros((0,) + (self.shape if _PER_WHEEL[c] else self.shape[:-1])) for c in CRITERIA}
        q = wheel_quotient(V, H)
        pad = self.tail_rows
        if self._tail is None:
            self._tail = np.repeat(q[:1], pad, axis=0)
        hist = np.concatenate([self._tail, q], axis=0)
        out = {"yq": wheelset_yq(V, H).yq}
        out["wheel_yq"] = None if self.n_mean is None else _sliding_mean(hist, self.n_mean, n)
        out["yq_duration"] = _duration_weighted(hist, self.K, self.dt, self.cfg.yq_duration_time_s, n)
        out["unloading"] = (self.Q0 - V) / self.Q0
        off = np.empty_like(V)
        run = self._off
        for i in range(n):                        # time off the rail, reset when the wheel is back
            run = np.where(V[i] <= 0.0, run + self.dt, 0.0)
            off[i] = run
        self._off = run
        out["lift_off"] = off
        self._tail = hist[hist.shape[0] - pad:] if pad else hist[:0]
        return out

    def update_batch(self, times, V, H, x=None) -> dict:
        """Add ``len(times)`` consecutive steps: times [s], forces (n, cars, 4, 2) [N],
        optionally the wheelsets' positions x (n, cars, 4) [m] for the report.  Returns those
        steps' signals (:meth:`signals`: computed once, for the peaks and for the caller)."""
        return self.absorb(times, self.signals(V, H), x)

    def absorb(self, times, sig: dict, x=None) -> dict:
        """Add the steps whose signals :meth:`signals` returned (all of them, or a leading part
        of every array; the parts in order): the peaks and first exceedances.  Returns ``sig``.
        :meth:`update_batch` is :meth:`signals` then this."""
        times = np.asarray(times, dtype=float).reshape(-1)
        for c, s in sig.items():
            if s is None or s.size == 0:
                continue
            flat = s.reshape(times.size, -1)
            k = int(np.argmax(flat))
            step, idx = divmod(k, flat.shape[1])
            if flat[step, idx] > self._peak[c][0]:
                self._peak[c] = (float(flat[step, idx]), idx, float(times[step]))
                self._x[c, "peak"] = None if x is None else float(self._wheelset_x(x, step, idx, c))
            if self._first[c] is None:
                hit = flat > self.cfg.limit(c)
                rows = np.flatnonzero(hit.any(axis=1))
                if rows.size:
                    r = int(rows[0])
                    j = int(np.flatnonzero(hit[r])[0])
                    self._first[c] = (float(times[r]), j)
                    self._x[c, "first"] = None if x is None else float(self._wheelset_x(x, r, j, c))
        self._steps += times.size
        return sig

    def running_peaks(self, sig: dict) -> list[dict]:
        """For each row of ``sig`` (the signals of the next steps, from :meth:`signals`, not yet
        absorbed): :meth:`peaks` as it will be once the steps up to that row are absorbed."""
        n = next(len(s) for s in sig.values() if s is not None)
        rows = [{} for _ in range(n)]
        for c in CRITERIA:
            value, idx = self._peak[c][0], self._peak[c][1]
            before = self._first[c] is not None
            s = sig.get(c)
            if s is None:
                for row in rows:
                    row[c] = {"peak": None if idx is None else value, "exceeded": before}
                continue
            flat = s.reshape(n, -1)
            peak = np.maximum.accumulate(np.maximum(flat.max(axis=1), value))
            hit = np.logical_or.accumulate((flat > self.cfg.limit(c)).any(axis=1)) | before
            for row, p, h in zip(rows, peak.tolist(), hit.tolist()):
                row[c] = {"peak": None if p == -np.inf else p, "exceeded": h}
        return rows

    def peaks(self) -> dict:
        """Every criterion's running peak (None before it has one) and whether it has been
        exceeded: the part of :meth:`report` a live stream carries with each step, without
        building the places and first exceedances."""
        return {c: {"peak": None if self._peak[c][1] is None else self._peak[c][0],
                    "exceeded": self._first[c] is not None} for c in CRITERIA}

    def _wheelset_x(self, x, step, idx, c):
        x = np.asarray(x, dtype=float).reshape(np.shape(x)[0], -1)
        return x[step, idx // 2 if _PER_WHEEL[c] else idx]

    def _where(self, c, idx) -> dict:
        """The place of flat signal index ``idx``: car and wheelset numbers (from 1), the wheel."""
        if _PER_WHEEL[c]:
            car, ws, side = np.unravel_index(idx, self.shape)
            return {**numbering.place(car, ws), "wheel": ("left", "right")[int(side)]}
        car, ws = np.unravel_index(idx, self.shape[:-1])
        return {**numbering.place(car, ws), "wheel": None}

    def report(self) -> dict:
        """Every criterion: its limit, standard, peak (where and when) and first exceedance.

        A place (``peak_at``, ``first_exceedance``) names its car and wheelset by number, from 1
        (:mod:`~vrbi_ros.engine.numbering`), its wheel ``left`` / ``right`` (None: the wheelset)."""
        out = {}
        for c in CRITERIA:
            value, idx, t = self._peak[c]
            entry = {"limit": self.cfg.limit(c), "unit": UNITS[c], "standard": STANDARDS[c]}
            if c == "wheel_yq":
                entry["window_m"] = self.cfg.wheel_yq_window_m
            if c == "yq_duration":
                entry["duration_s"] = self.cfg.yq_duration_time_s
            if c == "yq":
                entry["derailment_limit"] = YQ_DERAILMENT_LIMIT
            if idx is None:
                entry.update(applicable=c != "wheel_yq" or self.n_mean is not None, peak=None, exceeded=False,
                             first_exceedance=None)
                if c == "wheel_yq" and self.n_mean is None:
                    entry["note"] = "a sliding mean over a running distance needs a running train (speed 0)"
                out[c] = entry
                continue
            entry.update(applicable=True, peak=value, exceeded=self._first[c] is not None,
                         peak_at=None if value <= 0 and c == "lift_off" else
                         {**self._where(c, idx), "time_s": t, "x_m": self._x.get((c, "peak"))})
            first = self._first[c]
            entry["first_exceedance"] = None if first is None else {
                **self._where(c, first[1]), "time_s": first[0], "x_m": self._x.get((c, "first"))}
            out[c] = entry
        return out


def first_tripped(report: dict) -> dict | None:
    """The criterion exceeded first ({"criterion", "time_s"}; ties in report order), or None."""
    hits = [(e["first_exceedance"]["time_s"], i, c) for i, (c, e) in enumerate(report.items())
            if e.get("first_exceedance")]
    if not hits:
        return None
    t, _, c = min(hits)
    return {"criterion": c, "time_s": t}


# ------------------------------------------------------------------ many levels of one linear run

#: samples per block of :func:`peaks_against_levels`
LEVEL_BLOCK = 64
#: bytes of the bound arrays of the levels evaluated together (the levels are taken in chunks)
LEVEL_CHUNK_BYTES = 32 << 20
#: pruning keeps every block whose bound reaches the largest value found less this fraction of it
#: (the exact sums' round-off is far below)
_ROUND_OFF = 1e-12


def peaks_against_levels(name: str, V0, H0, Vd, Hd, levels, *, cfg: CriteriaConfig, dt: float, speed: float,
                         Q0=None, block: int = LEVEL_BLOCK, prune: bool = True) -> np.ndarray:
    """The peak of criterion ``name`` over a whole run at each level a of linear forces.

    The forces at level a >= 0 are ``V = V0 + a Vd`` and ``H = H0 + a Hd`` (each (n, cars, 4, 2)
    [N], filtered, from the start of the run): what a safety map's superposition gives at a
    lateral PGA of a gal.  Returns (levels,) the peak that :class:`CriteriaTracker` reports for
    those forces (``report()[name]["peak"]``), to round-off; NaN where the criterion does not
    apply (``wheel_yq`` at speed 0).  ``Q0`` (the static wheel loads of ``unloading``) defaults
    to each level's first sample ``V0[0] + a Vd[0]``, as :meth:`Simulation.criteria_report`
    takes the run's own.

    Exact, and much cheaper than evaluating every sample at every level: the samples of each
    wheel are cut into blocks of ``block`` steps; over a block, for a >= 0,

        |H0 + a Hd| <= max(max H0 + a max Hd, -(min H0 + a min Hd)),   V0 + a Vd >= min V0 + a min Vd

    bound the wheel's quotient |H|/V (``QUOTIENT_CAP`` where the bound of V is <= 0) and its
    unloading from above.  Each signal is at most the largest quotient of its window (the 2 m
    sliding mean: of the last ``n_mean`` samples; the duration rule: of its own sample), so each
    block of each wheel has an upper bound of the signal's peak in it.  The blocks are evaluated
    exactly (with the samples before them that their windows hold: before the start, the first
    sample, as the tracker fills its windows), first the block of the highest bound and the one
    that held the previous level's peak, then every block whose bound reaches the largest value
    found: the result is the maximum over all samples (``prune=False`` evaluates every block).
    The sliding mean is evaluated with cumulative sums (the tracker sums each window: the two
    differ by round-off).  ``lift_off`` evaluates the whole run of the wheels whose bounds allow
    V <= 0 (none, as a rule).  The bounds of several levels are computed at once, in chunks of
    about ``LEVEL_CHUNK_BYTES``; ``yq`` is evaluated at every sample, in chunks (a map uses the
    pruned :func:`vrbi_ros.engine.studies.maps.max_yq_rows`).
    """
    if name not in CRITERIA:
        raise ValueError(f"unknown criterion {name!r} (known: {', '.join(CRITERIA)})")
    V0, H0, Vd, Hd = (np.asarray(x, dtype=float) for x in (V0, H0, Vd, Hd))
    if not V0.shape == H0.shape == Vd.shape == Hd.shape or V0.ndim < 2 or V0.shape[-1] != 2 or V0.shape[0] == 0:
        raise ValueError(f"V0, H0, Vd, Hd: expected equal shapes (n, ..., 2) with n >= 1, got "
                         f"{V0.shape}, {H0.shape}, {Vd.shape}, {Hd.shape}")
    levels = np.atleast_1d(np.asarray(levels, dtype=float))
    if levels.ndim != 1 or not np.all(np.isfinite(levels)) or np.any(levels < 0):
        raise ValueError(f"levels: expected finite levels >= 0, got {np.asarray(levels).tolist()}")
    if int(block) < 1:
        raise ValueError(f"block: expected >= 1 samples, got {block}")
    if name == "yq":
        return _yq_levels(V0, H0, Vd, Hd, levels)
    n = V0.shape[0]
    n_mean, K = window_samples(cfg, float(dt), float(speed))
    if name == "wheel_yq" and n_mean is None:
        return np.full(levels.size, np.nan)
    flat = [np.ascontiguousarray(x.reshape(n, -1)) for x in (V0, H0, Vd, Hd)]
    if name == "unloading":
        if Q0 is None:
            Q0 = flat[0][0] + levels[:, None] * flat[2][0]                        # (levels, wheels)
        else:
            Q0 = np.broadcast_to(np.broadcast_to(np.asarray(Q0, dtype=float), V0.shape[1:]).reshape(-1),
                                 (levels.size, flat[0].shape[1]))
        if np.any(Q0 <= 0):
            raise ValueError("Q0: static wheel loads must be > 0 N")
    ev = _LevelBlocks(name, *flat, cfg=cfg, dt=float(dt), n_mean=n_mean, K=K, block=int(block))
    out = np.empty(levels.size)
    chunk = max(1, int(LEVEL_CHUNK_BYTES // (8 * 6 * ev.v0_min.size)))
    for i0 in range(0, levels.size, chunk):
        sl = slice(i0, min(levels.size, i0 + chunk))
        if name == "lift_off":
            out[sl] = [ev.lift_off(a) for a in levels[sl]]
            continue
        q0 = Q0[sl] if name == "unloading" else None
        bounds = ev.bounds(levels[sl], q0)                                       # (chunk, blocks, wheels)
        for k, a in enumerate(levels[sl]):
            out[i0 + k] = ev.peak(a, bounds[k], None if q0 is None else q0[k], prune)
    return out


def _yq_levels(V0, H0, Vd, Hd, levels) -> np.ndarray:
    """Max YQ (:func:`~vrbi_ros.engine.safety.wheelset_yq`) at each level over every sample."""
    rows = max(1, int(LEVEL_CHUNK_BYTES // (8 * 8 * max(1, V0[0].size))))
    out = np.full(levels.size, -np.inf)
    for k, a in enumerate(levels):
        for t0 in range(0, V0.shape[0], rows):
            sl = slice(t0, t0 + rows)
            out[k] = max(out[k], float(wheelset_yq(V0[sl] + a * Vd[sl], H0[sl] + a * Hd[sl]).yq.max()))
    return out


def _sub_block(n_mean, block) -> int | None:
    """Sub-block length for the window sums of the 2 m sliding mean: about an eighth of the
    window, a power of two dividing ``block``; None for windows too short to need them."""
    if not n_mean or n_mean < 32 or block % 2:
        return None
    s = 1
    while s * 2 <= n_mean // 8 and block % (s * 2) == 0:
        s *= 2
    return s if s < block else None


class _LevelBlocks:
    """The blocks' bounds and their exact evaluation for :func:`peaks_against_levels`; forces
    flattened to (n, wheels)."""

    def __init__(self, name, V0, H0, Vd, Hd, *, cfg, dt, n_mean, K, block):
        self.name, self.cfg, self.dt, self.n_mean, self.K = name, cfg, dt, n_mean, K
        self.V0, self.H0, self.Vd, self.Hd = V0, H0, Vd, Hd
        self.n, self.W = V0.shape
        self.B = block
        self.nb = -(-self.n // block)
        # samples before a sample that its signal needs (its window less itself)
        self.context = {"wheel_yq": (n_mean or 1) - 1, "yq_duration": K - 1}.get(name, 0)
        self._previous = None                      # the block that held the last level's peak

        def blocks(X, reduce):                     # (n, W) -> (blocks, W), the last block partial
            full = (self.n // block) * block
            out = reduce(X[:full].reshape(-1, block, self.W), axis=1)
            return out if full == self.n else np.concatenate([out, reduce(X[full:], axis=0)[None]])

        self.v0_min, self.vd_min = blocks(V0, np.min), blocks(Vd, np.min)
        if name in ("wheel_yq", "yq_duration"):
            self.h0_max, self.h0_min = blocks(H0, np.max), blocks(H0, np.min)
            self.hd_max, self.hd_min = blocks(Hd, np.max), blocks(Hd, np.min)
        self.sub = _sub_block(n_mean, block) if name == "wheel_yq" else None
        self._windows = self._sums = None

    def windows(self):
        """Views (W, blocks, context + B) of each block's samples with those before it, per force
        (before the start: the first sample; past the end: the last), made on first use."""
        if self._windows is None:
            c, end = self.context, self.nb * self.B - self.n
            out = []
            for X in ((self.V0, self.Vd) if self.name == "unloading" else (self.V0, self.H0, self.Vd, self.Hd)):
                P = np.concatenate([np.repeat(X[:1], c, axis=0), X, np.repeat(X[-1:], end, axis=0)]).T.copy()
                out.append(np.lib.stride_tricks.as_strided(
                    P, shape=(self.W, self.nb, c + self.B), strides=(P.strides[0], self.B * P.strides[1], P.strides[1]),
                    writeable=False))
            self._windows = out
        return self._windows

    def sub_blocks(self):
        """For a long sliding mean: views (W, blocks, M + B/s) of the stats of the sub-blocks (s
        samples) that the windows ending in each block touch, M = ceil(context / s) of them before
        the block (before the start: sub-blocks of the first sample; past the end: empty ones):
        min V0, min Vd, sum |H0|, sum |Hd| and the number of samples, made on first use."""
        if self._sums is None:
            s, M = self.sub, -(-self.context // self.sub)
            ns = self.nb * (self.B // s)
            real = np.arange(ns * s) < self.n

            def stat(X, fill, reduce, first):
                Y = np.concatenate([X, np.full((ns * s - self.n, self.W), fill)]).reshape(ns, s, self.W)
                P = np.concatenate([np.repeat(first[None], M, axis=0), reduce(Y, axis=1)]).T.copy()
                return np.lib.stride_tricks.as_strided(
                    P, shape=(self.W, self.nb, M + self.B // s),
                    strides=(P.strides[0], (self.B // s) * P.strides[1], P.strides[1]), writeable=False)

            absum = lambda Y, axis: np.abs(Y).sum(axis=axis)                    # noqa: E731
            count = np.concatenate([np.full(M, float(s)), real.reshape(ns, s).sum(axis=1)])
            self._sums = (stat(self.V0, np.inf, np.min, self.V0[0]), stat(self.Vd, 0.0, np.min, self.Vd[0]),
                          stat(self.H0, 0.0, absum, s * np.abs(self.H0[0])),
                          stat(self.Hd, 0.0, absum, s * np.abs(self.Hd[0])),
                          np.lib.stride_tricks.as_strided(count, shape=(self.nb, M + self.B // s),
                                                          strides=((self.B // s) * count.strides[0], count.strides[0])))
        return self._sums

    def sum_bounds(self, a, cells) -> np.ndarray:
        """Upper bounds of the 2 m sliding mean in the cells (flat block * W + wheel) at level a:
        the sums of the quotients' bounds over the sub-blocks each window touches, by the window's
        length (tighter than the largest quotient when the window is long)."""
        blk, w = np.divmod(np.asarray(cells), self.W)
        v0, vd, h0, hd, count = self.sub_blocks()
        M = -(-self.context // self.sub)
        vb = v0[w, blk] + a * vd[w, blk]                                       # (cells, M + B/s)
        cap = QUOTIENT_CAP * count[blk]
        ok = vb > 0.0                                       # (an empty sub-block: V = inf, sum 0)
        with np.errstate(invalid="ignore"):
            sums = np.where(ok, np.minimum((h0[w, blk] + a * hd[w, blk]) / np.where(ok, vb, 1.0), cap), cap)
        total = sums[:, M:].copy()
        for j in range(1, M + 1):
            total += sums[:, M - j: sums.shape[1] - j]
        return total.max(axis=1) / self.n_mean

    def bounds(self, levels, Q0=None) -> np.ndarray:
        """(levels, blocks, W): upper bounds of the signal in each block of each wheel."""
        a = levels[:, None, None]
        vb = self.v0_min + a * self.vd_min                                     # V >= vb over the block
        if self.name == "unloading":
            return (Q0[:, None, :] - vb) / Q0[:, None, :]
        hb = np.maximum(self.h0_max + a * self.hd_max, -(self.h0_min + a * self.hd_min))
        loaded = vb > 0.0
        with np.errstate(over="ignore"):
            bound = np.where(loaded, np.minimum(hb / np.where(loaded, vb, 1.0), QUOTIENT_CAP), QUOTIENT_CAP)
        if self.name == "wheel_yq":
            # a window ending in block b reaches back m blocks (before the start: the first sample, of block 0)
            m = -(-self.context // self.B)
            windows = bound.copy()
            for j in range(1, min(m, self.nb - 1) + 1):
                np.maximum(windows[:, j:], bound[:, :-j], out=windows[:, j:])
            bound = windows
        return bound

    def peak(self, a, bounds, Q0, prune) -> float:
        """The exact peak at level a, given the blocks' bounds (blocks, W)."""
        flat = bounds.ravel()
        if not prune:
            return self._exact(a, np.arange(flat.size), Q0)[0]
        first = np.unique([int(np.argmax(flat))] + ([] if self._previous is None else [self._previous]))
        best, where = self._exact(a, first, Q0)
        floor = best - _ROUND_OFF * abs(best)
        rest = np.flatnonzero(flat >= floor)
        rest = rest[~np.isin(rest, first)]
        if self.sub and rest.size:
            rest = rest[self.sum_bounds(a, rest) >= floor]
        if rest.size:
            value, at = self._exact(a, rest, Q0)
            if value > best:
                best, where = value, at
        self._previous = where
        return best

    def _exact(self, a, cells, Q0) -> tuple[float, int | None]:
        """Max of the signal at level a over the cells (flat indices block * W + wheel), and the
        cell that holds it."""
        cells = np.asarray(cells)
        blk, wheel = np.divmod(cells, self.W)
        c, B = self.context, self.B
        X = self.windows()
        best, where = -np.inf, None
        rows = max(1, (1 << 20) // (B + c))                                    # cells per gather
        for i0 in range(0, cells.size, rows):
            b, w = blk[i0:i0 + rows], wheel[i0:i0 + rows]
            if self.name == "unloading":
                q0 = Q0[w][:, None]
                sig = (q0 - (X[0][w, b, c:] + a * X[1][w, b, c:])) / q0
            else:
                q = wheel_quotient(X[0][w, b] + a * X[2][w, b], X[1][w, b] + a * X[3][w, b])   # (cells, c + B)
                if self.name == "wheel_yq":
                    cs = np.cumsum(np.concatenate([np.zeros((q.shape[0], 1)), q], axis=1), axis=1)
                    sig = (cs[:, c + 1:] - cs[:, :B]) / self.n_mean
                else:
                    sig = _duration_weighted(q.T, self.K, self.dt, self.cfg.yq_duration_time_s, B).T
            sig = np.where(b[:, None] * B + np.arange(B) < self.n, sig, -np.inf)    # not past the end
            k = int(np.argmax(sig))
            if sig.flat[k] > best:
                best, where = float(sig.flat[k]), int(cells[i0 + k // B])
        return best, where

    def lift_off(self, a) -> float:
        """Longest time off the rail at level a [s] (as the tracker: dt added per step off)."""
        vb = self.v0_min + a * self.vd_min
        wheels = np.flatnonzero((vb <= 0.0).any(axis=0))
        if wheels.size == 0:
            return 0.0
        off = (self.V0[:, wheels] + a * self.Vd[:, wheels]) <= 0.0             # (n, wheels)
        idx = np.arange(self.n)[:, None]
        last_on = np.maximum.accumulate(np.where(off, -1, idx), axis=0)          # last step on the rail
        longest = int(np.where(off, idx - last_on, 0).max())
        return float(np.cumsum(np.full(longest, self.dt))[-1]) if longest else 0.0
