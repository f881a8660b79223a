"""Jerk-limited rest-to-rest S-curve (7 segments), the reference of the slow-down stage.

Spec section 6: jerk ``+J, 0, -J, 0, -J, 0, +J`` over ``Tj, Ta, Tj, Tv, Tj, Ta, Tj``. Every case is solved
in closed form at plan time -- peak acceleration not reached (``Tj = sqrt(V/J)``), peak speed not reached
(short travel, with or without a constant-acceleration segment), zero travel -- and the state at the eight
knots is stored, so that :meth:`SCurve.sample_into` (called every control period) is a search over seven
segment start times plus one cubic in Horner form, without allocation.

The profile is point-symmetric about its mid-time, so the deceleration knots are the mirror of the
acceleration knots; the end knot is therefore exactly ``start + travel`` at rest.

Pure: no clock, time since the start of the profile is passed in.
"""

from __future__ import annotations

import math
import numbers
from bisect import bisect_right
from collections.abc import Mapping, MutableSequence
from dataclasses import dataclass, field, fields
from types import MappingProxyType

from pchps_daemon.core.params import param

__all__ = ["TABLE1", "RefSample", "SCurve", "SCurveLimits", "table1"]


def _check_finite(owner: str, name: str, value: object, unit: str) -> float:
    """Coerce a real number to float; refuse bools, non-numbers, NaN and infinities."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{owner}.{name} must be a real number in {unit}, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{owner}.{name} = {x!r} {unit}: must be finite")
    return x


@dataclass(frozen=True, slots=True)
class SCurveLimits:
    """Kinematic limits of one S-curve (magnitudes, SI). Defaults: Table 1 condition 1."""

    jerk: float = param(5e-3, "m/s^3", lo=0.0, lo_open=True, doc="jerk limit J", source="paper")
    accel: float = param(5e-3, "m/s^2", lo=0.0, lo_open=True, doc="acceleration limit A", source="paper")
    speed: float = param(5e-3, "m/s", lo=0.0, lo_open=True, doc="speed limit V", source="paper")

    def __post_init__(self) -> None:
        for f in fields(self):
            unit = f.metadata["unit"]
            x = _check_finite("SCurveLimits", f.name, getattr(self, f.name), unit)
            if not x > 0.0:
                raise ValueError(
                    f"SCurveLimits.{f.name} = {x!r} {unit}: allowed range is 0 < {f.name} < inf (finite, > 0)"
                )
            object.__setattr__(self, f.name, x)


@dataclass(frozen=True, slots=True)
class RefSample:
    """Reference state at one instant: x1d, dx1d, d2x1d, d3x1d of the controller (SI)."""

    pos: float
    vel: float
    acc: float
    jerk: float


def _solve(length: float, lim: SCurveLimits) -> tuple[float, float, float, float, float]:
    """Closed-form ``(Tj, Ta, Tv, v_peak, a_peak)`` for a travel of ``length >= 0``.

    Full speed: ``Tj = A/J, Ta = V/A - A/J`` if that is ``>= 0``, else ``Tj = sqrt(V/J), Ta = 0``; the
    acceleration phase then covers ``d = V (2 Tj + Ta) / 2`` and a cruise of ``(L - 2 d)/V`` exists if
    ``L >= 2 d``. Otherwise the peak speed ``v_p < V`` is chosen so that ``2 d(v_p) = L``:

    * ``L <= 2 A^3/J^2`` (peak acceleration not reached): ``L = 2 J Tj^3``, so ``Tj = cbrt(L/(2J))``,
      ``v_p = J Tj^2``;
    * otherwise ``Tj = A/J`` and ``L = A (Tj + Ta)(2 Tj + Ta)``, a quadratic in ``Ta`` whose positive root
      is taken in the cancellation-free form ``Ta = 2 (L/A - 2 Tj^2) / (3 Tj + sqrt(Tj^2 + 4 L/A))``.
    """
    J, A, V = lim.jerk, lim.accel, lim.speed
    if length == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    ta = V / A - A / J
    if ta >= 0.0:
        tj, a_peak = A / J, A
    else:
        tj, ta = math.sqrt(V / J), 0.0
        a_peak = J * tj
    d_acc = 0.5 * V * (2.0 * tj + ta)
    if length >= 2.0 * d_acc:
        return tj, ta, (length - 2.0 * d_acc) / V, V, a_peak
    tj_a = A / J
    if length <= 2.0 * A * tj_a * tj_a:
        tj = (0.5 * length / J) ** (1.0 / 3.0)
        return tj, 0.0, 0.0, J * tj * tj, J * tj
    ta = 2.0 * (length / A - 2.0 * tj_a * tj_a) / (3.0 * tj_a + math.sqrt(tj_a * tj_a + 4.0 * length / A))
    return tj_a, ta, 0.0, A * (tj_a + ta), A


@dataclass(frozen=True, slots=True)
class SCurve:
    """Rest-to-rest 7-segment jerk-limited profile from ``start`` to ``start + travel`` (travel may be < 0).

    Build with :meth:`plan` (or the constructor, same arguments). Time ``t`` of :meth:`sample` counts from
    the start of the profile; before it the reference rests at ``start``, from ``duration`` on at ``end``.
    ``peak_speed`` and ``peak_accel`` are magnitudes actually reached (``<= limits``).
    """

    start: float
    travel: float
    limits: SCurveLimits
    duration: float = field(init=False)
    peak_speed: float = field(init=False)
    peak_accel: float = field(init=False)
    segment_durations: tuple[float, ...] = field(init=False)
    # Start time of each of the 7 segments, and (t0, pos, vel, acc, acc/2, jerk, jerk/2, jerk/6) per segment.
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _segs: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)

    @classmethod
    def plan(cls, start: float, travel: float, limits: SCurveLimits) -> SCurve:
        """Plan the profile; raises ValueError on non-finite start/travel (limits validate themselves)."""
        return cls(start, travel, limits)

    def __post_init__(self) -> None:
        if not isinstance(self.limits, SCurveLimits):
            raise TypeError(f"SCurve.limits must be SCurveLimits, got {type(self.limits).__name__}")
        start = _check_finite("SCurve", "start", self.start, "m")
        travel = _check_finite("SCurve", "travel", self.travel, "m")
        length = abs(travel)
        s = 1.0 if travel >= 0.0 else -1.0
        tj, ta, tv, vp, ap = _solve(length, self.limits)
        durs = (tj, ta, tj, tv, tj, ta, tj)
        duration = 4.0 * tj + 2.0 * ta + tv
        if not all(math.isfinite(x) for x in (duration, vp, ap)):
            raise ValueError(f"SCurve: travel {travel!r} m with {self.limits} is outside the float range")
        J = self.limits.jerk if length > 0.0 else 0.0
        # Acceleration half, in the positive direction from 0 (closed form at each knot).
        v1, p1 = 0.5 * J * tj * tj, J * tj * tj * tj / 6.0
        v2, p2 = v1 + ap * ta, p1 + v1 * ta + 0.5 * ap * ta * ta
        p3 = 0.5 * vp * (2.0 * tj + ta) if tv > 0.0 else 0.5 * length
        # (pos, vel, acc) at knots 0..7; knots 4..7 mirror 3..0 about (duration/2, length/2).
        knots = (
            (0.0, 0.0, 0.0), (p1, v1, ap), (p2, v2, ap), (p3, vp, 0.0),
            (length - p3, vp, 0.0), (length - p2, v2, -ap), (length - p1, v1, -ap), (length, 0.0, 0.0),
        )
        jerks = (J, 0.0, -J, 0.0, -J, 0.0, J)
        starts: list[float] = []
        segs: list[tuple[float, ...]] = []
        t0 = 0.0
        for i in range(7):
            p, v, a = knots[i]
            j = s * jerks[i]
            starts.append(t0)
            segs.append((t0, start + s * p, s * v, s * a, 0.5 * s * a, j, 0.5 * j, j / 6.0))
            t0 += durs[i]
        set_ = object.__setattr__
        set_(self, "start", start)
        set_(self, "travel", travel)
        set_(self, "duration", duration)
        set_(self, "peak_speed", vp)
        set_(self, "peak_accel", ap)
        set_(self, "segment_durations", durs)
        set_(self, "_starts", tuple(starts))
        set_(self, "_segs", tuple(segs))

    @property
    def end(self) -> float:
        """Target position ``start + travel``."""
        return self.start + self.travel

    @property
    def knots(self) -> tuple[tuple[float, float, float, float], ...]:
        """``(t, pos, vel, acc)`` at the 7 segment starts and at the end (for plots and telemetry)."""
        out = [(seg[0], seg[1], seg[2], seg[3]) for seg in self._segs]
        out.append((self.duration, self.end, 0.0, 0.0))
        return tuple(out)

    def sample(self, t: float) -> RefSample:
        """Reference at time ``t`` [s] since the profile start (allocates a RefSample)."""
        out = [0.0, 0.0, 0.0, 0.0]
        self.sample_into(t, out)
        return RefSample(out[0], out[1], out[2], out[3])

    def sample_into(self, t: float, out: MutableSequence[float]) -> None:
        """Same as :meth:`sample`, written into ``out[0..3] = pos, vel, acc, jerk``; raises on NaN ``t``."""
        if 0.0 <= t < self.duration:
            t0, p, v, a, a2, j, j2, j6 = self._segs[bisect_right(self._starts, t) - 1]
            h = t - t0
            out[0] = p + h * (v + h * (a2 + h * j6))
            out[1] = v + h * (a + h * j2)
            out[2] = a + h * j
            out[3] = j
            return
        if t >= self.duration:
            out[0] = self.start + self.travel
        elif t < 0.0:
            out[0] = self.start
        else:
            raise ValueError(f"SCurve.sample: t must be a number of seconds, got {t!r}")
        out[1] = 0.0
        out[2] = 0.0
        out[3] = 0.0


def _mm(jerk: float, accel: float, speed: float, travel: float) -> tuple[SCurveLimits, float]:
    return SCurveLimits(jerk * 1e-3, accel * 1e-3, speed * 1e-3), travel * 1e-3


TABLE1: Mapping[int, tuple[SCurveLimits, float]] = MappingProxyType({
    1: _mm(5.0, 5.0, 5.0, 20.0),
    2: _mm(5.0, 5.0, 5.0, 35.0),
    3: _mm(5.0, 5.0, 10.0, 35.0),
    4: _mm(10.0, 10.0, 10.0, 35.0),
})
"""Table 1 of the paper (spec 6.1, reading A28): condition -> (limits in SI, travel in m). Read-only."""


def table1(condition: int) -> tuple[SCurveLimits, float]:
    """Limits and travel of a Table 1 condition; ValueError names the allowed conditions."""
    if isinstance(condition, bool) or not isinstance(condition, numbers.Integral) or condition not in TABLE1:
        allowed = ", ".join(str(k) for k in TABLE1)
        raise ValueError(f"Table 1 condition must be one of {allowed}, got {condition!r}")
    return TABLE1[int(condition)]
