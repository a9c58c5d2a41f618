"""Running-safety indices of Yang & Wu (2002) section 6.2 and the validity check.

- Wheelset derailment index YQ_i = |H_L/V_L| + |H_R/V_R| and single-wheel ratio SYQ = |H/V|.
- Levels: YQ <= 1.5 safe (0); 1.5 < YQ <= 2.0 possible derailment (1); YQ > 2.0 or any
  V <= 0 (wheel unloaded: a jump) derailment (2).  For a jump, YQ is reported as 2.0 so that
  plots separate the three regions.
- :class:`SafetyTracker`: the running maxima over a run (train index = max YQ over all
  wheelsets of all cars over time), fed step by step or in batches with identical results.
- :func:`linear_validity`: the relative rail-deck / rail-ground displacement through the ballast
  must stay under 2 mm (Provision DS-804) for the linear model to hold.

Force arrays have the wheel pair on the last axis: ``(..., 2)`` = (left, right), forces in [N],
V > 0 compression, H along +z (see :meth:`vrbi_ros.engine.vehicle.Car.contact_forces`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "SAFE", "POSSIBLE_DERAILMENT", "DERAILMENT", "LEVEL_NAMES", "YQ_SAFE_LIMIT",
    "YQ_DERAILMENT_LIMIT", "SYQ_LIMIT", "BALLAST_DISPLACEMENT_LIMIT", "YQResult", "wheelset_yq",
    "level_name", "SafetySummary", "SafetyTracker", "linear_validity",
]

SAFE, POSSIBLE_DERAILMENT, DERAILMENT = 0, 1, 2
LEVEL_NAMES = ("safe", "possible_derailment", "derailment")
YQ_SAFE_LIMIT = 1.5          # [-] Yang & Wu (2002) section 6.2
YQ_DERAILMENT_LIMIT = 2.0    # [-] Yang & Wu (2002) section 6.2
SYQ_LIMIT = 1.0              # [-] single-wheel climb limit
BALLAST_DISPLACEMENT_LIMIT = 0.002   # [m] DS-804 limit on the relative displacement through the ballast


class YQResult(NamedTuple):
    yq: np.ndarray      # (...,) wheelset index, 2.0 where a wheel is unloaded [-]
    level: np.ndarray   # (...,) int: SAFE, POSSIBLE_DERAILMENT or DERAILMENT
    syq: np.ndarray     # (..., 2) |H/V| per wheel, inf where V <= 0 [-]
    jump: np.ndarray    # (...,) bool: some wheel of the wheelset has V <= 0


def wheelset_yq(V, H) -> YQResult:
    """YQ, level, SYQ and jump flag of every wheelset.

    Parameters
    ----------
    V, H : array_like (..., 2)
        Vertical (compression > 0) and lateral contact forces of the (left, right) wheels [N].
    """
    V, H = _checked_forces(V, H)
    jump = np.any(V <= 0.0, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        syq = np.where(V > 0.0, np.abs(H) / np.where(V > 0.0, V, 1.0), np.inf)
    yq_raw = np.sum(np.where(V > 0.0, syq, 0.0), axis=-1)                    # Yang & Wu (2002) §6.2
    yq = np.where(jump, YQ_DERAILMENT_LIMIT, yq_raw)
    level = np.where(jump | (yq_raw > YQ_DERAILMENT_LIMIT), DERAILMENT,
                     np.where(yq_raw > YQ_SAFE_LIMIT, POSSIBLE_DERAILMENT, SAFE)).astype(int)
    return YQResult(yq, level, syq, jump)


def level_name(level: int) -> str:
    """'safe', 'possible_derailment' or 'derailment'."""
    return LEVEL_NAMES[int(level)]


class SafetySummary(NamedTuple):
    max_yq: float                 # train index: max YQ over all wheelsets and times [-]
    car: int | None               # 0-based car of the maximum (first occurrence)
    wheelset: int | None          # 0-based wheelset of that car
    time: float | None            # time of the maximum [s]
    level: int                    # worst level reached
    level_name: str
    jump: bool                    # some wheel had V <= 0 at some time
    jump_time: float | None       # first time of a jump [s]
    max_syq: float                # max single-wheel |H/V| over loaded wheels [-]
    wheelset_max_yq: np.ndarray   # (n_cars, n_wheelsets) max YQ of every wheelset [-]


class SafetyTracker:
    """Running maxima of the safety indices of a train over a run.

    ``update(t, V, H)`` takes one time step, ``V, H`` of shape (n_cars, n_wheelsets, 2);
    ``update_batch(times, V, H)`` takes (n_steps, n_cars, n_wheelsets, 2).  Any mix of the two,
    in time order, gives the same :meth:`summary`; ties keep the first occurrence in
    (time, car, wheelset) order.
    """

    def __init__(self, n_cars: int, n_wheelsets: int = 4):
        self.shape = (int(n_cars), int(n_wheelsets))
        self._max_yq, self._where = -np.inf, (None, None, None)
        self._level, self._jump_time, self._max_syq = SAFE, None, 0.0
        self._wheelset_max = np.zeros(self.shape)

    def update(self, t: float, V, H) -> None:
        """Add one time step ``t`` [s]."""
        self.update_batch(np.array([t], dtype=float), np.asarray(V)[None], np.asarray(H)[None])

    def update_batch(self, times, V, H) -> None:
        """Add ``len(times)`` consecutive time steps [s]."""
        times = np.asarray(times, dtype=float).reshape(-1)
        V, H = _checked_forces(V, H)
        expected = (times.size,) + self.shape + (2,)
        if V.shape != expected:
            raise ValueError(f"V, H: expected shape {expected}, got {V.shape}")
        if times.size == 0:
            return
        res = wheelset_yq(V, H)
        k = int(np.argmax(res.yq))                       # first occurrence in C order
        step, car, ws = np.unravel_index(k, res.yq.shape)
        if res.yq.flat[k] > self._max_yq:
            self._max_yq, self._where = float(res.yq.flat[k]), (int(car), int(ws), float(times[step]))
        self._level = max(self._level, int(res.level.max()))
        jumped = np.flatnonzero(res.jump.reshape(times.size, -1).any(axis=1))
        if self._jump_time is None and jumped.size:
            self._jump_time = float(times[jumped[0]])
        loaded = np.where(np.isfinite(res.syq), res.syq, 0.0)
        self._max_syq = max(self._max_syq, float(loaded.max()))
        self._wheelset_max = np.maximum(self._wheelset_max, res.yq.max(axis=0))

    def summary(self) -> SafetySummary:
        car, ws, t = self._where
        return SafetySummary(max(self._max_yq, 0.0), car, ws, t, self._level, level_name(self._level),
                             self._jump_time is not None, self._jump_time, self._max_syq,
                             self._wheelset_max.copy())


def linear_validity(relative_displacement, limit: float = BALLAST_DISPLACEMENT_LIMIT) -> tuple[float, bool]:
    """Max |relative displacement through the ballast| [m] and whether it is <= ``limit`` [m] (DS-804)."""
    d = np.asarray(relative_displacement, dtype=float)
    if not np.all(np.isfinite(d)):
        raise ValueError("relative_displacement: contains NaN or infinite values")
    peak = float(np.max(np.abs(d))) if d.size else 0.0
    return peak, peak <= limit


def _checked_forces(V, H) -> tuple[np.ndarray, np.ndarray]:
    V, H = np.asarray(V, dtype=float), np.asarray(H, dtype=float)
    if V.shape != H.shape or V.shape[-1:] != (2,):
        raise ValueError(f"V, H: expected equal shapes (..., 2), got {V.shape} and {H.shape}")
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(H))):
        raise ValueError("V, H: contain NaN or infinite values")
    return V, H


def butterworth_sos(order: int, cutoff_hz: float, dt: float, *, disk: bool | None = None) -> np.ndarray:
    """``scipy.signal.butter(order, cutoff_hz, fs=1 / dt, output="sos")``, the very numbers,
    remembered in the set-up cache (:func:`vrbi_ros.engine.studies.setup_cache.remembered`,
    keyed by the arguments and scipy's version): importing scipy.signal takes longer than a
    cached run's whole set-up.  ``disk``: use the cache directory (None: unless VRBI_NO_CACHE is set)."""
    from .studies.setup_cache import remembered

    def compute():
        from scipy import signal
        return signal.butter(order, cutoff_hz, fs=1.0 / dt, output="sos")

    return remembered("butterworth_sos", [int(order), repr(float(cutoff_hz)), repr(float(dt))], compute, disk=disk)


class ContactForceFilter:
    """Causal low-pass filter of the wheel forces before the safety indices are evaluated.

    Derailment quotients are judged on low-pass filtered wheel forces in practice (EN 14363
    filters Y and Q at 20 Hz); here the filter also removes the element-passing excitation
    of the moving contact (v / element length: 55.6 Hz at 200 km/h on 1 m elements), a
    discretisation artefact.  A Butterworth filter (``order``, ``cutoff_hz``) in second-order
    sections runs step by step or on whole histories with identical results; it starts at
    rest at the initial forces ``V0, H0`` (the static state), i.e. it filters V - V0.

    Parameters
    ----------
    dt : float
        Time step [s].
    cutoff_hz : float
        -3 dB frequency [Hz]; 0 disables the filter (indices from the raw forces).
    shape : tuple
        Shape of one step's forces, e.g. (cars, 4, 2) or (k, cars, 4, 2).
    V0, H0 : array of ``shape``
        Forces at the start [N].
    """

    def __init__(self, dt: float, cutoff_hz: float, V0, H0, order: int = 2, *, disk_cache: bool | None = None):
        self.enabled = cutoff_hz > 0
        self.V0, self.H0 = np.asarray(V0, dtype=float), np.asarray(H0, dtype=float)
        if self.enabled:
            if not cutoff_hz < 0.5 / dt:
                raise ValueError(f"filter cutoff {cutoff_hz} Hz must be below the Nyquist frequency {0.5 / dt:g} Hz")
            self.sos = butterworth_sos(order, cutoff_hz, dt, disk=disk_cache)
            zshape = (self.sos.shape[0], 2) + self.V0.shape
            self._zv, self._zh = np.zeros(zshape), np.zeros(zshape)

    def step(self, V, H) -> tuple[np.ndarray, np.ndarray]:
        """Filtered forces of one step (call once per step, in time order)."""
        if not self.enabled:
            return np.asarray(V, dtype=float), np.asarray(H, dtype=float)
        # the same second-order-section recursion as scipy.signal.sosfilt (transposed direct form II)
        out = []
        for x, z, x0 in ((np.asarray(V, dtype=float) - self.V0, self._zv, self.V0),
                         (np.asarray(H, dtype=float) - self.H0, self._zh, self.H0)):
            for i, (b0, b1, b2, _, a1, a2) in enumerate(self.sos):
                y = b0 * x + z[i, 0]
                z[i, 0] = b1 * x - a1 * y + z[i, 1]
                z[i, 1] = b2 * x - a2 * y
                x = y
            out.append(x + x0)
        return out[0], out[1]

    def batch(self, V, H) -> tuple[np.ndarray, np.ndarray]:
        """Filtered forces of consecutive steps (n, ...shape) continuing from the previous call."""
        from scipy import signal

        V, H = np.asarray(V, dtype=float), np.asarray(H, dtype=float)
        if not self.enabled:
            return V, H
        fv, self._zv = signal.sosfilt(self.sos, V - self.V0, axis=0, zi=self._zv)
        fh, self._zh = signal.sosfilt(self.sos, H - self.H0, axis=0, zi=self._zh)
        return fv + self.V0, fh + self.H0
