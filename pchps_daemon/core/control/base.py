"""What every position controller shares: its inputs, the nominal press model, the command limits, and
the saturation / slew layer that all of them apply to their raw command.

Pure: no clock, no I/O. The caller owns one :class:`ControlInput` and mutates it in place every period,
so the 1 kHz path allocates nothing but the floats it computes. Telemetry is one dict per controller,
updated in place (``telemetry()`` returns the same object each call); ``fill_telemetry`` copies the terms
the daemon logs straight into its telemetry row.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any, ClassVar

from pchps_daemon.core.params import param

ROW_KEYS = (("saturated", "saturated"), ("u_unsat", "u_unsat"), ("ua", "ff_term"), ("us", "fb_term"),
            ("alpha2s2", "i_term"), ("v_hat", "v_meas"), ("d_hat", ""), ("theta1", ""), ("theta2", ""),
            ("theta3", ""))
"""Telemetry keys of the core's ``ctl_*`` and theta row columns (cycle.TELEMETRY_FIELDS, from ctl_saturated
on), in column order: the AIRC key, else the PID key, else 0."""


@dataclass(slots=True)
class ControlInput:
    """One period's measurements and reference, mutated in place by the caller (no per-cycle allocation)."""

    y: float = 0.0  # measured position, m (quantised 1 um, noisy)
    p1: float = 0.0  # measured cap pressure, Pa
    p2: float = 0.0  # measured rod pressure, Pa
    ref_pos: float = 0.0  # m, from the planner (analytic)
    ref_vel: float = 0.0  # m/s
    ref_acc: float = 0.0  # m/s^2
    ref_jerk: float = 0.0  # m/s^3


@dataclass(frozen=True)
class NominalModel:
    """The controller's belief about the press (spec 4.1 "nominal controller model"): same geometry and
    mass as the press, friction deliberately 20 % low."""

    mass: float = param(1000.0, "kg", 1.0, 1e6, "total moving mass m", "spec", lo_open=True)
    area_cap: float = param(0.020106, "m^2", 0.0, 1.0, "cap (rodless) piston area A1", "spec", lo_open=True)
    area_rod: float = param(0.010603, "m^2", 0.0, 1.0, "rod-side annulus area A2", "spec", lo_open=True)
    stroke: float = param(0.50, "m", 0.0, 10.0, "stroke S (y in [0, S], downward from TDC)", "spec",
                          lo_open=True)
    dead_volume_cap: float = param(1.5e-3, "m^3", 0.0, 1.0, "cap-side dead volume V01", "spec", lo_open=True)
    dead_volume_rod: float = param(1.0e-3, "m^3", 0.0, 1.0, "rod-side dead volume V02", "spec", lo_open=True)
    viscous: float = param(2.0e4, "N s/m", 0.0, 1e8, "viscous friction B (b = B/m)", "spec")
    coulomb: float = param(1600.0, "N", 0.0, 1e6, "Coulomb friction Fc_hat (20 % below the press)", "spec")
    static: float = param(2400.0, "N", 0.0, 1e6, "static (breakaway) friction Fs_hat", "spec")
    stribeck_speed: float = param(2.0e-3, "m/s", 0.0, 1.0, "Stribeck speed vs_hat", "spec", lo_open=True)
    friction_smoothing: float = param(5.0e-4, "m/s", 0.0, 0.1, "eps_v of tanh(v/eps_v) in F_hat (spec 3.6)",
                                      "spec", lo_open=True)
    pump_displacement: float = param(2.2e-5, "m^3/rev", 0.0, 1e-2, "pump displacement D", "spec",
                                     lo_open=True)
    bulk_modulus: float = param(1.24e9, "Pa", 0.0, 1e10, "effective bulk modulus beta_e (theta2_hat0)",
                                "paper", lo_open=True)
    leakage: float = param(4.0e-12, "m^3/(s Pa)", 0.0, 1e-9,
                           "lumped leakage Ci (theta3_hat0/theta2_hat0 of the seed)", "paper")
    pump_dead_zone: float = param(0.25, "rev/s", 0.0, 10.0, "pump low-speed dead zone n_dz (15 rpm)", "spec")

    def friction(self, v: float) -> tuple[float, float]:
        """Smooth Stribeck friction F_hat(v) (spec 3.6) and its slope dF_hat/dv; N and N s/m."""
        fc, vs, eps = self.coulomb, self.stribeck_speed, self.friction_smoothing
        q = v / vs
        ex = math.exp(-q * q)
        g = fc + (self.static - fc) * ex
        th = math.tanh(v / eps)
        dg = (self.static - fc) * ex * (-2.0 * q / vs)
        return g * th, dg * th + g * (1.0 - th * th) / eps


@dataclass(frozen=True)
class CommandLimits:
    """Limits on the pump speed command, applied by every controller (and seen by its anti-windup)."""

    u_min: float = param(0.0, "rev/s", -1000.0, 1000.0,
                         "lowest command: 0 = one-quadrant pump with outlet check valve; -u_max 4-quadrant",
                         "spec")
    u_max: float = param(2000.0 / 60.0, "rev/s", 0.0, 1000.0, "highest command (n_max/60)", "spec",
                         lo_open=True)
    slew: float = param(1000.0, "rev/s^2", 0.0, 1e7, "slew limit (the drive's accel limit a_n)", "spec",
                        lo_open=True)

    def __post_init__(self) -> None:
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min ({self.u_min}) must be below u_max ({self.u_max}) rev/s")


class PositionController(abc.ABC):
    """Same step() shape for every law.

    ``start(inp, u_prev)`` enters closed loop bumplessly (integrator states chosen so that the first output
    equals ``u_prev``); adaptation estimates survive ``start`` and are only cleared by
    ``reset_adaptation()``. ``step(inp)`` returns the applied command: clipped to [u_min, u_max] and
    slew-limited. The subclass computes the raw command with :meth:`_limit`, which records whether the
    command was pushed down (``_hi``) or up (``_lo``) so the anti-windup can refuse to wind further.
    A non-finite input leaves every state untouched and repeats the last output (telemetry
    ``input_ok = 0``); the interlock layer decides what to do about it.
    """

    name: ClassVar[str]
    gains_type: ClassVar[type]

    def __init__(self, gains: Any, model: NominalModel, limits: CommandLimits, period_s: float) -> None:
        if gains is None:
            gains = self.gains_type()
        if not isinstance(gains, self.gains_type):
            raise TypeError(f"{type(self).__name__} needs {self.gains_type.__name__}, "
                            f"got {type(gains).__name__}")
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be a positive finite number of seconds, got {period_s!r}")
        self.gains: Any = gains
        self.model = model
        self.limits = limits
        self.ts = period_s
        self._du_max = limits.slew * period_s
        self._u_last = 0.0
        self._hi = False
        self._lo = False
        self._started = False
        self._tel: dict[str, float] = {}

    def _limit(self, u: float) -> float:
        """Clip to the slew window around the last output and to [u_min, u_max]; flag which side bit."""
        # every cycle: max(u_min, u_last - du) and min(u_max, u_last + du) as conditional expressions
        lim, u_last, du = self.limits, self._u_last, self._du_max
        lo = u_last - du
        lo = lo if lo > lim.u_min else lim.u_min
        hi = u_last + du
        hi = hi if hi < lim.u_max else lim.u_max
        if lo > hi:  # last output outside the range (limits just tightened): go to the range
            lo = hi = min(max(self._u_last, self.limits.u_min), self.limits.u_max)
        ua = hi if u > hi else (lo if u < lo else u)
        if not math.isfinite(ua):
            ua = min(max(0.0, self.limits.u_min), self.limits.u_max)
        self._hi = u > ua
        self._lo = u < ua
        self._u_last = ua
        return ua

    def _check_started(self) -> None:
        if not self._started:
            raise RuntimeError(f"{type(self).__name__}.step() before start()")

    def _hold_on_bad_input(self) -> float:
        """A non-finite input: keep every state, repeat the last output, flag it in telemetry."""
        self._tel["input_ok"] = 0.0
        return self._u_last

    @property
    def saturated(self) -> bool:
        """Whether the last raw command was clipped (range or slew)."""
        return self._hi or self._lo

    @abc.abstractmethod
    def start(self, inp: ControlInput, u_prev: float, *, v0: float = 0.0) -> None:
        """Bumpless entry into closed loop; ``v0`` is the slide velocity at entry if known (m/s)."""

    @abc.abstractmethod
    def step(self, inp: ControlInput) -> float:
        """One period; the applied (saturated, slew-limited) pump speed command in rev/s."""

    def telemetry(self) -> dict[str, float]:
        """Terms of the law, estimates, saturation flag; the same dict object every call."""
        return self._tel

    def fill_telemetry(self, row: list[float], start: int) -> None:
        """Write the :data:`ROW_KEYS` columns into ``row[start:start + 10]`` (the daemon's telemetry row).

        Generic form through ``telemetry()``; the controllers override it with direct reads of their own keys
        (it runs every cycle)."""
        tel = self.telemetry()
        for i, (ka, kb) in enumerate(ROW_KEYS, start):
            row[i] = tel.get(ka, tel.get(kb, 0.0))

    def reset_adaptation(self) -> None:  # noqa: B027 - deliberately a no-op for non-adaptive laws
        """Return adapted estimates to their initial values (no-op for fixed-gain laws)."""
