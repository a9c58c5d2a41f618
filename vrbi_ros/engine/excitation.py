"""Non-uniform support motion: the ground under each zone of the track-bridge line.

The ground under the line is split into four zones (:data:`ZONES`, left to right): the
left roadbed (the approach embankment under the left approach tracks and the left
semi-infinite rails), the left bearing, the right bearing and the right roadbed.  Each
zone's motion is the scenario's processed record scaled by a factor and delayed by a time,

    u_z(t) = f_z u_g(t - tau_z),

or a record of its own processed alike (same filter, integration and scale factor).  Both
tracks move alike.  The named models (:data:`MODELS`):

* ``uniform`` — every zone moves with the record (synchronous supports, Yang & Wu 2002);
* ``fixed-approaches`` — the bearings move, the roadbed ground stays at rest: the paper's
  semi-infinite approach rails read literally ("directly affected by motion of the ground
  on which it lies", section 3.3, a field that decays to rest away from the bridge);
* ``wave-passage`` — a wave travelling along the track at an apparent velocity c [m/s]:
  each zone is delayed by the distance of its reference point from the left abutment
  over c (left roadbed and left bearing at x = 0, right bearing and right roadbed at
  x = L), so the two bearings move differently;
* ``zones`` — the general form: factor, delay or record per zone.

How the zones enter the equations is in
:meth:`vrbi_ros.engine.track_bridge.system.TrackBridgeSystem._zoned_seismic_matrices`.

The start from rest (:func:`start_from_rest`), the same rule for every model: every zone's
motion is split into the scenario record's motion u(t), common to all zones, and the zone's
difference from it, e_z = u_z - u.

* The common part is re-based, u(t) - u(t0) - u'(t0) (t - t0), subtracted from every zone
  alike (the zones at rest included): a rigid translation of the whole line at constant
  velocity, which loads no part of the linear model (structure, ballast and train move
  together, no acceleration), so it is exact.  Under ``uniform`` this is the whole story, and
  the motion is today's bit for bit.
* Each zone's difference e_z is faded in over the pre-roll by a raised cosine on the
  displacement, velocity and acceleration being the exact derivatives (:func:`fade_in`), so
  the zones start at rest relative to each other and their true relative motion holds from
  the end of the fade on: no spurious drift between zones.

Fading the whole motion in instead (no re-basing) was measured and rejected: when the run
starts inside the strong motion, as it does for the near-fault TCU068 (0.23 m of ground
displacement one second before the 5 % Arias onset at 80 gal), the window's w'' d term
imposes a rigid ground acceleration larger than the record's own PGA (115 gal against 80)
and raised the default scenario's maximum YQ by 36 % under uniform motion.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
from scipy import fft

from .config import param
from .motion import GroundMotion
from .results import ZONES
#: the named excitation models
MODELS = ("uniform", "fixed-approaches", "wave-passage", "zones")


@dataclasses.dataclass(frozen=True)
class ZoneMotionConfig:
    """The ground motion of one zone, for the general model (``zones``)."""

    factor: float = param(1.0, doc="factor on the motion (0: the zone's ground is at rest) [-]")
    delay_s: float = param(0.0, unit="s", doc="delay of the motion (> 0: the zone moves later)")
    record: str = param("", doc="a record of its own (bundled name or path); empty: the scenario's record")

    def __post_init__(self):
        for name in ("factor", "delay_s"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")


@dataclasses.dataclass(frozen=True)
class ExcitationConfig:
    """How the ground moves under the zones of the line (see the module's docstring)."""

    model: str = param("uniform", choices=MODELS, doc="excitation model")
    apparent_velocity_m_s: float = param(0.0, unit="m/s", ge=0.0,
                                         doc="wave-passage: apparent velocity of the wave along the track")
    left_roadbed: ZoneMotionConfig = param(ZoneMotionConfig(), doc="zones: the left approach's ground")
    left_bearing: ZoneMotionConfig = param(ZoneMotionConfig(), doc="zones: the ground under the left bearing")
    right_bearing: ZoneMotionConfig = param(ZoneMotionConfig(), doc="zones: the ground under the right bearing")
    right_roadbed: ZoneMotionConfig = param(ZoneMotionConfig(), doc="zones: the right approach's ground")

    def __post_init__(self):
        if self.model == "wave-passage" and not (self.apparent_velocity_m_s > 0
                                                 and math.isfinite(self.apparent_velocity_m_s)):
            raise ValueError(f"wave-passage needs apparent_velocity_m_s > 0 m/s, got {self.apparent_velocity_m_s!r}")
        if self.model != "wave-passage" and self.apparent_velocity_m_s != 0:
            raise ValueError(f"apparent_velocity_m_s is for model wave-passage (model is {self.model!r})")
        if self.model != "zones":
            custom = [z for z in ZONES if getattr(self, z) != ZoneMotionConfig()]
            if custom:
                raise ValueError(f"zone settings ({', '.join(custom)}) are for model zones (model is {self.model!r})")

    def resolve(self, span: float) -> tuple["ZoneMotionConfig", ...]:
        """(factor, delay, record) of every zone, in :data:`ZONES` order, for a span of
        ``span`` [m]."""
        one, rest = ZoneMotionConfig(), ZoneMotionConfig(factor=0.0)
        if self.model == "uniform":
            return (one,) * 4
        if self.model == "fixed-approaches":
            return (rest, one, one, rest)
        if self.model == "wave-passage":
            far = ZoneMotionConfig(delay_s=span / self.apparent_velocity_m_s)
            return (one, one, far, far)
        return tuple(getattr(self, z) for z in ZONES)

    def with_approach_factor(self, factor: float, span: float) -> "ExcitationConfig":
        """The same model with the approaches' (both roadbed zones') factor set to ``factor``
        [-]: the general form, the bearings as resolved, each roadbed keeping its delay and
        record (for fixed-approaches: the record, undelayed)."""
        zones = list(self.resolve(span))
        for j in (0, 3):
            zones[j] = dataclasses.replace(zones[j], factor=float(factor))
        return ExcitationConfig(model="zones", **dict(zip(ZONES, zones)))

    @property
    def is_uniform(self) -> bool:
        """Every zone moves with the scenario's record, undelayed."""
        return all(z == ZoneMotionConfig() for z in self.resolve(1.0))

    def describe(self, span: float) -> dict:
        """The model and its per-zone parameters (JSON summaries, RunInfo)."""
        out = {"model": self.model}
        if self.model == "wave-passage":
            out["apparent_velocity_m_s"] = self.apparent_velocity_m_s
        out["zones"] = {name: {"factor": z.factor, "delay_s": z.delay_s, **({"record": z.record} if z.record else {})}
                        for name, z in zip(ZONES, self.resolve(span))}
        return out

    def label(self) -> str:
        """A short name for figures and the dashboard: the model and its parameters."""
        if self.model == "wave-passage":
            return f"wave-passage {self.apparent_velocity_m_s:g} m/s"
        if self.model != "zones":
            return self.model
        parts = []
        for name in ZONES:
            z = getattr(self, name)
            if z != ZoneMotionConfig():
                bits = [f"x{z.factor:g}"] if z.factor != 1 else []
                bits += [f"+{z.delay_s:g} s"] if z.delay_s else []
                bits += [z.record] if z.record else []
                parts.append(f"{name} {' '.join(bits)}")
        return "zones: " + (", ".join(parts) if parts else "uniform")


def file_tag(excitation: ExcitationConfig) -> str:
    """A file-name-safe tag of the model and its parameters ('' for uniform), e.g.
    ``_fixed-approaches`` or ``_wave-passage-500mps``, for output names."""
    if excitation.is_uniform and excitation.model == "uniform":
        return ""
    text = excitation.label().replace(" m/s", "mps").replace(" s", "s")
    safe = "".join(ch if ch.isalnum() or ch in ".-" else "-" for ch in text)
    return "_" + re.sub("-+", "-", safe).strip("-")


def approach_excitation(factor: float | None = None, delay_s: float | None = None,
                        record: str | None = None) -> ExcitationConfig:
    """The general model with both roadbed zones set alike (``--approach-factor``,
    ``--approach-delay``, ``--approach-record``) and the bearings with the record."""
    z = ZoneMotionConfig(factor=1.0 if factor is None else factor, delay_s=0.0 if delay_s is None else delay_s,
                         record=record or "")
    return ExcitationConfig(model="zones", left_roadbed=z, right_roadbed=z)


def delayed(motion: GroundMotion, delay_s: float) -> GroundMotion:
    """``motion`` delayed by ``delay_s`` [s] (> 0: later), on the same time axis.

    The delay is applied in the frequency domain (a linear phase, exact for the band-limited
    processed motion and for fractions of a step), to acceleration, velocity and
    displacement alike, so the three stay consistent.  The series are zero-extended by more
    than the delay, so nothing wraps around.  A zero delay returns ``motion`` itself."""
    if not math.isfinite(delay_s):
        raise ValueError(f"delay {delay_s!r} s: expected a finite number")
    if delay_s == 0.0:
        return motion
    n = motion.npts
    m = int(math.ceil(abs(delay_s) / motion.dt)) + 8
    nfft = fft.next_fast_len(n + 2 * m, real=True)
    phase = np.exp(-2j * np.pi * fft.rfftfreq(nfft, motion.dt) * delay_s)[:, None]

    def shift(a):
        buffer = np.zeros((nfft, a.shape[1]))
        buffer[m:m + n] = a                       # room for the shift at both ends
        return fft.irfft(fft.rfft(buffer, axis=0) * phase, nfft, axis=0)[m:m + n]

    return dataclasses.replace(motion, acc=shift(motion.acc), vel=shift(motion.vel), disp=shift(motion.disp))


def fade_in(motion: GroundMotion, start: float, duration: float) -> GroundMotion:
    """The motion from ``start`` [s] on, faded in over ``duration`` [s] from rest.

    The displacement is multiplied by the raised cosine w(t) = (1 - cos(pi t / T)) / 2 for
    t < T = ``duration`` (1 after), t counted from ``start``; velocity and acceleration are
    the exact derivatives, v_w = w v + w' d and a_w = w a + 2 w' v + w'' d, so that the faded
    motion starts at rest (d = v = 0) and equals the processed motion from T on.  Unlike
    subtracting d(start) + v(start) t, it adds no drift: zones that move differently keep
    their true relative displacement.  ``duration`` 0 starts the motion as it is at
    ``start``."""
    if not (math.isfinite(duration) and duration >= 0):
        raise ValueError(f"fade-in {duration!r} s: expected a non-negative duration")
    i = int(round(start / motion.dt))
    if not 0 <= i < motion.npts:
        raise ValueError(f"start {start!r} s is outside the motion [0, {motion.duration:g}) s")
    t = motion.time[i:] - motion.time[i]
    acc, vel, disp = motion.acc[i:], motion.vel[i:], motion.disp[i:]
    if duration > 0:
        w, w1, w2 = raised_cosine(t, duration)
        acc = w[:, None] * acc + 2 * w1[:, None] * vel + w2[:, None] * disp
        vel = w[:, None] * vel + w1[:, None] * disp
        disp = w[:, None] * disp
    return dataclasses.replace(motion, time=t, acc=acc, vel=vel, disp=disp,
                               record_start=motion.record_start - i * motion.dt)


def start_from_rest(support: "SupportMotion", start: float, duration: float) -> "SupportMotion":
    """Every zone's motion from ``start`` [s] on, starting at rest (see the module docstring):
    the scenario record's motion re-based (a rigid translation common to every zone), plus
    each zone's difference from it faded in over ``duration`` [s]."""
    common = support.common.from_time(start)
    zones = []
    for z in support.zones:
        if z is support.common:
            zones.append(common)
            continue
        diff = dataclasses.replace(z, acc=z.acc - support.common.acc, vel=z.vel - support.common.vel,
                                   disp=z.disp - support.common.disp)
        diff = fade_in(diff, start, duration)
        zones.append(dataclasses.replace(common, acc=common.acc + diff.acc, vel=common.vel + diff.vel,
                                         disp=common.disp + diff.disp, record=z.record))
    return dataclasses.replace(support, zones=tuple(zones), common=common)


def raised_cosine(t: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w, w', w'' [1, 1/s, 1/s^2] of the raised-cosine window over [0, ``duration``] [s]."""
    t = np.asarray(t, dtype=float)
    inside = t < duration
    x = np.pi * np.where(inside, t, duration) / duration
    k = np.pi / duration
    w = np.where(inside, 0.5 * (1 - np.cos(x)), 1.0)
    w1 = np.where(inside, 0.5 * k * np.sin(x), 0.0)
    w2 = np.where(inside, 0.5 * k * k * np.cos(x), 0.0)
    return w, w1, w2


@dataclasses.dataclass(frozen=True, eq=False)
class SupportMotion:
    """The ground motion of every zone on one time axis.

    Attributes
    ----------
    zones : tuple of GroundMotion, one per zone of :data:`ZONES`
        Each on the time axis of the scenario's motion (same dt, start, length).
    excitation : ExcitationConfig
    common : GroundMotion
        The scenario record's motion, which the zones' motions are made from (a zone with
        factor 1 and no delay or record of its own is this object itself).
    """

    zones: tuple
    excitation: ExcitationConfig
    common: GroundMotion = None

    @property
    def reference(self) -> GroundMotion:
        """The scenario record's motion (common to the zones; every zone's under ``uniform``)."""
        return self.common

    @property
    def npts(self) -> int:
        return self.zones[0].npts

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """acc, vel, disp, each (n, 4, 3): zone, then x, y, z [SI]."""
        return tuple(np.stack([getattr(z, q) for z in self.zones], axis=1) for q in ("acc", "vel", "disp"))

    def sample(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(acc, vel, disp) of every zone at step ``i``, each (4, 3); at rest past the end."""
        return tuple(np.stack(s) for s in zip(*(z.sample(i) for z in self.zones)))



def support_motion(reference: GroundMotion, excitation: ExcitationConfig, span: float,
                   own_record=None) -> SupportMotion:
    """Every zone's motion from the scenario's processed ``reference`` motion.

    ``own_record(name)`` returns the processed motion of a zone's own record (same
    processing and scale factor as ``reference``); it is called only for zones that name
    one.  Zones are f_z u(t - tau_z) of their motion; a zone with factor 1 and delay 0 is
    ``reference`` itself (bit for bit)."""
    zones = []
    pad = reference.record_start
    for name, z in zip(ZONES, excitation.resolve(span)):
        base = reference
        if z.record:
            if own_record is None:
                raise ValueError(f"zone {name}: record {z.record!r} given but no reader for it")
            base = _on_axis(own_record(z.record), reference, name)
        if abs(z.delay_s) > 0:
            limit = min(pad, reference.duration - 2 * pad)
            if abs(z.delay_s) >= limit:
                raise ValueError(f"zone {name}: delay {z.delay_s:g} s is longer than the record allows "
                                 f"(|delay| < {limit:g} s: the record's length and the {pad:g} s processing pad)")
            base = delayed(base, z.delay_s)
        if z.factor != 1.0:
            base = dataclasses.replace(base, acc=base.acc * z.factor, vel=base.vel * z.factor,
                                       disp=base.disp * z.factor)
        zones.append(base)
    return SupportMotion(tuple(zones), excitation, reference)


def _on_axis(motion: GroundMotion, reference: GroundMotion, zone: str) -> GroundMotion:
    """A zone's own processed motion on the reference's time axis (records aligned at their
    first samples; zero-padded or cut to the reference's length)."""
    if abs(motion.dt - reference.dt) > 1e-12 or abs(motion.record_start - reference.record_start) > 1e-9:
        raise ValueError(f"zone {zone}: record {motion.record!r} is not processed like {reference.record!r}")
    n = reference.npts

    def fit(a):
        out = np.zeros((n, 3))
        m = min(n, a.shape[0])
        out[:m] = a[:m]
        return out

    return dataclasses.replace(motion, time=reference.time, acc=fit(motion.acc), vel=fit(motion.vel),
                               disp=fit(motion.disp))
