"""Ground motion for the solver: a record resampled, corrected, band-passed, integrated, scaled.

Yang & Wu (2002) section 5.  :func:`process_record` turns a
:class:`~vrbi_ros.engine.records.Record` into a :class:`GroundMotion` (acceleration,
velocity and displacement in the engine frame) in five steps:

1. resample to the solver step ``dt`` (polyphase FIR, :func:`scipy.signal.resample_poly`,
   for rational step ratios; cubic spline otherwise; nothing if the steps are equal);
2. baseline correction: subtract the least-squares polynomial of order ``baseline_order``
   (1 = linear trend);
3. zero-pad ``pad`` seconds before and after (the filter is zero-phase, so its response
   starts before the record; the pads hold that lead and tail and keep the FFT's circular
   wrap-around away from the record);
4. Ormsby (trapezoidal) band-pass with corners f1 < f2 < f3 < f4 applied once, in the
   frequency domain, to the acceleration; velocity and displacement are obtained in the
   same domain with the transfer function of the trapezoidal rule, so that, sample by
   sample, ``v[k] - v[k-1] = dt/2 (a[k] + a[k-1])`` and likewise ``d`` from ``v`` to
   round-off: exactly the integration rule of the Newmark average-acceleration stepper;
5. scale every component by the one factor that makes the lateral PGA the requested value.

The returned series cover ``[pad | record | pad]``; ``record_start`` [s] says where the
record's first sample lies.  They start and end at rest (to the filter's leakage).
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
from scipy import fft

from vrbi_ros.engine.config import param
from vrbi_ros.engine.records import Record

__all__ = ["AXIS", "ProcessingConfig", "GroundMotion", "process_record", "ormsby_gain",
           "resample", "remove_baseline"]

#: record component -> engine-frame column (x along the track, y vertical up, z lateral)
AXIS = {"longitudinal": 0, "vertical": 1, "lateral": 2}


@dataclasses.dataclass(frozen=True)
class ProcessingConfig:
    """How a record becomes a ground motion (defaults: see docs/records.md)."""

    dt: float = param(0.005, unit="s", gt=0.0, doc="solver time step the record is resampled to")
    baseline_order: int = param(1, ge=0, le=3, doc="order of the least-squares polynomial removed from the acceleration")
    f1: float = param(0.05, unit="Hz", gt=0.0, doc="Ormsby corner: gain 0 below")
    f2: float = param(0.1, unit="Hz", gt=0.0, doc="Ormsby corner: gain rises linearly from f1 to 1 at f2")
    f3: float = param(25.0, unit="Hz", gt=0.0, doc="Ormsby corner: gain 1 up to f3")
    f4: float = param(30.0, unit="Hz", gt=0.0, doc="Ormsby corner: gain falls linearly to 0 at f4")
    pad: float = param(60.0, unit="s", ge=0.0, doc="quiet time added before and after the record for the filter")

    def __post_init__(self):
        if not self.f1 < self.f2 < self.f3 < self.f4:
            raise ValueError(f"Ormsby corners must satisfy f1 < f2 < f3 < f4, got "
                             f"{self.f1}, {self.f2}, {self.f3}, {self.f4} Hz")
        if self.f4 > 0.5 / self.dt:
            raise ValueError(f"f4 = {self.f4} Hz exceeds the Nyquist frequency {0.5 / self.dt:g} Hz of dt = {self.dt} s")

    @property
    def corners(self) -> tuple[float, float, float, float]:
        """(f1, f2, f3, f4) [Hz]."""
        return (self.f1, self.f2, self.f3, self.f4)


@dataclasses.dataclass(frozen=True, eq=False)
class GroundMotion:
    """Uniform support motion in the engine frame, sampled at the solver step.

    Attributes
    ----------
    record : str
        Name of the record it was made from.
    dt : float
        Time step [s].
    time : ndarray, shape (n,)
        Sample times ``k * dt`` [s].
    acc, vel, disp : ndarray, shape (n, 3)
        Ground acceleration [m/s^2], velocity [m/s], displacement [m]; columns x (along
        the track), y (vertical, up), z (lateral).
    scale_factor : float
        Factor applied to the processed record to reach the requested PGA [-].
    corners : tuple of 4 floats
        Ormsby corner frequencies f1..f4 [Hz].
    record_start : float
        Time of the record's first sample [s] (after the pad and any lead-in; negative
        after :meth:`from_time` past it).
    components : tuple of str
        Record components present (``"lateral"``, ``"vertical"``, ...); others are zero.
    note : str
        The record's caveat (e.g. that it is a substitute), for display.
    """

    record: str
    dt: float
    time: np.ndarray
    acc: np.ndarray
    vel: np.ndarray
    disp: np.ndarray
    scale_factor: float
    corners: tuple
    record_start: float
    components: tuple
    note: str = ""

    def __post_init__(self):
        for name in ("time", "acc", "vel", "disp"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def npts(self) -> int:
        """Number of samples."""
        return self.time.size

    @property
    def duration(self) -> float:
        """npts * dt [s]."""
        return self.npts * self.dt

    @property
    def pga(self) -> np.ndarray:
        """Peak absolute acceleration per axis (x, y, z) [m/s^2]."""
        return np.max(np.abs(self.acc), axis=0)

    @property
    def pgv(self) -> np.ndarray:
        """Peak absolute velocity per axis (x, y, z) [m/s]."""
        return np.max(np.abs(self.vel), axis=0)

    @property
    def pgd(self) -> np.ndarray:
        """Peak absolute displacement per axis (x, y, z) [m]."""
        return np.max(np.abs(self.disp), axis=0)

    def peaks(self) -> dict[str, dict[str, float]]:
        """{component: {"pga": [m/s^2], "pgv": [m/s], "pgd": [m]}} for the components present."""
        return {c: {"pga": float(self.pga[AXIS[c]]), "pgv": float(self.pgv[AXIS[c]]),
                    "pgd": float(self.pgd[AXIS[c]])} for c in self.components}

    def sample(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(acc [m/s^2], vel [m/s], disp [m]) at step ``i``, each shape (3,).

        Past the end the ground is at rest (zeros): the series end in the quiet tail pad.
        """
        if i < 0:
            raise IndexError(f"ground-motion step {i} < 0")
        if i >= self.npts:
            zero = np.zeros(3)
            return zero, zero.copy(), zero.copy()
        return self.acc[i].copy(), self.vel[i].copy(), self.disp[i].copy()

    def arias_onset(self, fraction: float = 0.05, component: str = "lateral") -> float:
        """Time [s] at which the Arias intensity of ``component`` first reaches ``fraction``
        of its total (cumulative integral of a^2, trapezoidal rule)."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"Arias fraction {fraction}: expected a value in [0, 1]")
        a2 = self.acc[:, AXIS[component]] ** 2
        cumulative = np.concatenate(([0.0], np.cumsum(0.5 * (a2[1:] + a2[:-1]))))
        if cumulative[-1] == 0.0:
            return self.record_start
        return float(self.time[np.searchsorted(cumulative, fraction * cumulative[-1])])

    def with_lead_in(self, seconds: float) -> "GroundMotion":
        """The same motion preceded by ``seconds`` [s] of rest (rounded to whole steps)."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"lead-in {seconds!r} s: expected a non-negative number")
        m = int(round(seconds / self.dt))
        pad = lambda a: np.concatenate((np.zeros((m, 3)), a))  # noqa: E731
        return dataclasses.replace(self, time=np.arange(self.npts + m) * self.dt, acc=pad(self.acc),
                                   vel=pad(self.vel), disp=pad(self.disp),
                                   record_start=self.record_start + m * self.dt)

    def from_time(self, start: float) -> "GroundMotion":
        """The motion from ``start`` [s] on, re-based to start at rest: the acceleration is
        unchanged, ``v - v(start)`` and ``d - d(start) - v(start) (t - start)`` remain its
        exact trapezoidal integrals.  The difference is a rigid translation at constant
        velocity, which loads no part of the linear model; use it to
        begin a run shortly before the strong motion instead of at the first sample."""
        i = int(round(start / self.dt))
        if not 0 <= i < self.npts:
            raise ValueError(f"start {start!r} s is outside the motion [0, {self.duration:g}) s")
        t = self.time[i:] - self.time[i]
        return dataclasses.replace(self, time=t, acc=self.acc[i:], vel=self.vel[i:] - self.vel[i],
                                   disp=self.disp[i:] - self.disp[i] - np.outer(t, self.vel[i]),
                                   record_start=self.record_start - i * self.dt)

    def scaled_to(self, pga: float) -> "GroundMotion":
        """The same motion rescaled so that the lateral PGA is ``pga`` [m/s^2]."""
        factor = _factor(pga, self.pga[AXIS["lateral"]])
        return dataclasses.replace(self, acc=self.acc * factor, vel=self.vel * factor,
                                   disp=self.disp * factor, scale_factor=self.scale_factor * factor)

    def scaled_by(self, factor: float) -> "GroundMotion":
        """The same motion times ``factor`` [-] (acceleration, velocity, displacement)."""
        if not math.isfinite(factor):
            raise ValueError(f"scale factor {factor!r}: expected a finite number")
        return dataclasses.replace(self, acc=self.acc * factor, vel=self.vel * factor, disp=self.disp * factor,
                                   scale_factor=self.scale_factor * factor)

    def lateral_only(self) -> "GroundMotion":
        """The same motion without its vertical component (lateral-only runs)."""
        keep = np.ones(3)
        keep[AXIS["vertical"]] = 0.0
        return dataclasses.replace(self, acc=self.acc * keep, vel=self.vel * keep, disp=self.disp * keep,
                                   components=tuple(c for c in self.components if c != "vertical"))


def process_record(record: Record, pga: float | None = None,
                   config: ProcessingConfig = ProcessingConfig()) -> GroundMotion:
    """Resample, baseline-correct, band-pass, integrate and scale a record.

    Parameters
    ----------
    record : Record
        Accelerations [m/s^2] by component.
    pga : float, optional
        Requested lateral peak ground acceleration [m/s^2]; ``None`` keeps the record's
        own amplitude (scale factor 1).
    config : ProcessingConfig
        Solver step, baseline order, Ormsby corners, pad.

    Returns
    -------
    GroundMotion
    """
    dt = config.dt
    series = {c: remove_baseline(resample(a, record.dt, dt), config.baseline_order)
              for c, a in record.components.items()}
    n = next(iter(series.values())).size
    pad = int(math.ceil(config.pad / dt))
    nfft = fft.next_fast_len(n + 2 * pad, real=True)
    buffer = np.zeros((nfft, 3))
    for c, a in series.items():
        buffer[pad:pad + n, AXIS[c]] = a
    freq = fft.rfftfreq(nfft, dt)
    # Yang & Wu (2002) section 5: Ormsby band-pass; applied once, so that a, v, d stay consistent
    spectrum = fft.rfft(buffer, axis=0) * ormsby_gain(freq, config.corners)[:, None]
    integrator = _trapezoid_transfer(freq, dt)[:, None]
    out = slice(0, n + 2 * pad)
    acc, vel, disp = (fft.irfft(spectrum * integrator ** k, nfft, axis=0)[out] for k in range(3))
    # the lateral PGA is the requested one; every component by the same factor
    factor = 1.0 if pga is None else _factor(pga, np.max(np.abs(acc[:, AXIS["lateral"]])))
    return GroundMotion(record=record.name, dt=dt, time=np.arange(n + 2 * pad) * dt,
                        acc=acc * factor, vel=vel * factor, disp=disp * factor, scale_factor=factor,
                        corners=config.corners, record_start=pad * dt,
                        components=tuple(series), note=record.note)


def ormsby_gain(freq, corners) -> np.ndarray:
    """Ormsby (trapezoidal) band-pass gain [-] at frequencies ``freq`` [Hz]: 0 below f1,
    linear up to 1 at f2, 1 to f3, linear down to 0 at f4, 0 above (corners [Hz])."""
    f1, f2, f3, f4 = corners
    return np.interp(np.abs(freq), [f1, f2, f3, f4], [0.0, 1.0, 1.0, 0.0], left=0.0, right=0.0)


def resample(a: np.ndarray, dt_in: float, dt_out: float) -> np.ndarray:
    """Series ``a`` sampled every ``dt_in`` [s], resampled every ``dt_out`` [s] from the same
    first sample: unchanged if the steps are equal, polyphase FIR (anti-aliased,
    zero-phase) if their ratio is a fraction with denominator <= 1000, else a cubic spline."""
    ratio = Fraction(dt_in / dt_out).limit_denominator(1000)
    if abs(float(ratio) - dt_in / dt_out) > 1e-9 * dt_in / dt_out:
        from scipy import interpolate                    # here: scipy.interpolate and .signal take long to import
        t_out = np.arange(0.0, (a.size - 1) * dt_in + 0.5 * dt_out, dt_out)
        return interpolate.CubicSpline(np.arange(a.size) * dt_in, a)(t_out)
    if ratio == 1:
        return np.asarray(a, dtype=float).copy()
    from scipy import signal
    return signal.resample_poly(a, ratio.numerator, ratio.denominator)


def remove_baseline(a: np.ndarray, order: int = 1) -> np.ndarray:
    """``a`` minus its least-squares polynomial of degree ``order`` in time (0 = mean)."""
    x = np.linspace(-1.0, 1.0, a.size)
    return a - np.polynomial.Polynomial.fit(x, a, min(order, a.size - 1), domain=[-1, 1])(x)


def _trapezoid_transfer(freq: np.ndarray, dt: float) -> np.ndarray:
    """Transfer function of the trapezoidal rule y[k] = y[k-1] + dt/2 (x[k] + x[k-1]) [s]:
    dt/2 (1 + z^-1) / (1 - z^-1) with z = exp(2i pi f dt); 0 at f = 0 (no DC to integrate)."""
    z_inv = np.exp(-2j * np.pi * freq * dt)
    out = np.zeros_like(z_inv)
    nonzero = freq > 0
    out[nonzero] = 0.5 * dt * (1 + z_inv[nonzero]) / (1 - z_inv[nonzero])
    return out


def _factor(pga: float, peak: float) -> float:
    if not (math.isfinite(pga) and pga >= 0):
        raise ValueError(f"requested PGA {pga!r} m/s^2: expected a non-negative number")
    if peak == 0.0:
        raise ValueError("the record's lateral acceleration is zero after processing: cannot scale it")
    return pga / peak
