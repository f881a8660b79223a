"""Adaptive integral robust control (AIRC) of the pump-driven cylinder, as restated in airc-spec.md
sections 2-3 (the seed paper's section 3 with its signs restored).

States (E1): x1 = y, x2 = dy/dt, x3 = (A1 P1 - A2 P2)/m. Per period (pseudocode 3.8):

* ESO (E22) gives x2 = v_hat from the quantised position and the pressure-based model acceleration;
* errors (E10)-(E12): e1 = y - x1d, e2 = x2 - (dx1d - k1 e1), alpha2 = alpha2a - kr e2 + I_s,
  e3 = x3 - alpha2;
* RISE term (E13/E24): I_s -= Ts (kr k2 e2 + beta sgn e2), conditional integration, clamp +-I_max;
* u = ua + us (E16-E17): ua = (th2 f2 + th3 f3 + dalpha2c/dt)/(th1 f1), us = -k3 e3/(th1 f1)
  (or the seed's literal -k3 e3/f1 for the "paper" preset);
* anti-windup: (E24) conditional integration of I_s, its clamp, plus a directional hold-off: after the raw
  command exceeded u_max (or a negative u_min; slew clipping does not count), I_s may not move that way
  again until the command has been inside the limits for ``aw_holdoff_s``. Without it a catch-up after a
  long saturation, where the loop keeps touching the limit through the oil-column oscillation, integrated
  I_s to 3x its steady value and overshot 0.19 mm (tests/core/test_control_common.py); the lower limit 0
  of a one-quadrant pump is its normal holding point and gets plain conditional integration only;
* adaptation (E25-E26): theta += Ts sat(Gamma phi (r_hat + e3)), clipped to the box (discrete Proj),
  frozen while the command is limited.

Options: desired compensation (spec 3.6: velocity-carrying model terms on the reference), Variant "S"
(closed-circuit regressors) or "O" (cap chamber only), the ESO disturbance estimate in dalpha2c/dt, a
smoothed sign, a low-pass on dalpha2c/dt, the ESO's disturbance started at the value that makes the model
acceleration zero. Defaults: the spec 4.4 gains except k1 = 60 and w_o = 300 rad/s, with the ESO
disturbance, the 2 ms filter and the ESO start on; each measured in ``pchps eval`` on the built-in plant
(worst max |e| over Table 1: spec preset 0.072 mm -> 0.012 mm). Preset "spec" is spec 4.4/3.x as written,
"paper" the seed's printed gains (a relay: u at a limit 100 % of the time).
Bumpless start: the first step after ``start`` chooses I_s so the output equals ``u_prev`` ("output",
default) or so alpha2 = x3 ("state", spec 3.4).
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pchps_daemon.core.control.base import CommandLimits, ControlInput, NominalModel, PositionController
from pchps_daemon.core.control.observer import ESO
from pchps_daemon.core.model import GRAVITY
from pchps_daemon.core.params import param

_TH1_0 = 26990.0  # seed theta_hat0 (spec 4.2: D beta_e, u in rev/s)
_TH2_0 = 1.24e9
_TH3_0 = 0.005


@dataclass(frozen=True)
class AIRCGains:
    """AIRC gains; defaults are the spec 4.4 recommended 1 kHz set with the spec 3.5 adaptation."""

    k1: float = param(60.0, "1/s", 0.0, 1e4, "position error gain (e2 = de1 + k1 e1); spec 30, 60 measured "
                      "better in pchps eval (worst max|e| 0.016 -> 0.012 mm)", "assumption", lo_open=True)
    k2: float = param(40.0, "1/s", 0.0, 1e4, "e2 gain in alpha2a", "spec", lo_open=True)
    kr: float = param(80.0, "1/s", 0.0, 1e4, "linear robust gain on e2 (and kr k2 in the RISE term)", "spec",
                      lo_open=True)
    k3: float = param(100.0, "1/s", 0.0, 1e6, "e3 gain of us", "spec", lo_open=True)
    beta: float = param(20.0, "m/s^3", 0.0, 1e5, "RISE integral-of-sign gain", "spec")
    w_o: float = param(300.0, "rad/s", 0.0, 500.0, "ESO bandwidth (poles at -w_o); spec 150, 300 measured "
                       "better in pchps eval (worst tracking error 0.105 -> 0.041 mm)", "spec", lo_open=True)
    gamma1: float = param(1e-4, "normalised", 0.0, None, "adaptation gain, Gamma1 = gamma1 theta1_0^2",
                          "spec")
    gamma2: float = param(1e-4, "normalised", 0.0, None, "adaptation gain, Gamma2 = gamma2 theta2_0^2",
                          "spec")
    gamma3: float = param(1e-7 / _TH3_0**2, "normalised", 0.0, None,
                          "adaptation gain, Gamma3 = gamma3 theta3_0^2 (spec: Gamma3 = 1e-7 absolute)",
                          "spec")
    rate_limit1: float = param(0.1, "1/s", 0.0, None, "max |dtheta1/dt| as a fraction of theta1_0 per s",
                               "spec", lo_open=True)
    rate_limit2: float = param(0.1, "1/s", 0.0, None, "max |dtheta2/dt| / theta2_0", "spec", lo_open=True)
    rate_limit3: float = param(0.1, "1/s", 0.0, None, "max |dtheta3/dt| / theta3_0", "spec", lo_open=True)
    theta1_0: float = param(_TH1_0, "Pa m^3/rev", 0.0, None, "initial theta1 = Dpe beta_e", "paper",
                            lo_open=True)
    theta2_0: float = param(_TH2_0, "Pa", 0.0, None, "initial theta2 = beta_e", "paper", lo_open=True)
    theta3_0: float = param(_TH3_0, "m^3/s", 0.0, None, "initial theta3 = Ci beta_e", "paper")
    theta1_min: float = param(0.3 * _TH1_0, "Pa m^3/rev", 0.0, None, "projection box", "spec", lo_open=True)
    theta1_max: float = param(1.5 * _TH1_0, "Pa m^3/rev", 0.0, None, "projection box", "spec", lo_open=True)
    theta2_min: float = param(0.4e9, "Pa", 0.0, None, "projection box", "spec", lo_open=True)
    theta2_max: float = param(1.6e9, "Pa", 0.0, None, "projection box", "spec", lo_open=True)
    theta3_min: float = param(0.0, "m^3/s", 0.0, None, "projection box", "spec")
    theta3_max: float = param(0.02, "m^3/s", 0.0, None, "projection box", "spec")
    i_max: float = param(600.0, "m/s^2", 0.0, None, "clamp on the RISE integral I_s ((F_max + m g)/m)",
                         "spec", lo_open=True)
    desired_compensation: bool = param(True, "", doc="velocity-carrying model terms on the reference (3.6)",
                                       choices=(False, True))
    sign_eps: float = param(0.0, "m/s", 0.0, 1.0, "tanh(e2/eps) instead of sgn(e2); 0 = exact sign", "spec")
    variant: str = param("S", "", doc="design model: 'S' closed circuit (seed), 'O' cap chamber only",
                         choices=("S", "O"))
    use_eso_disturbance: bool = param(True, "", doc="use a_hat + d_hat (ESO) in dalpha2c/dt (spec 3.3 option; "
                                      "on by default: 0.15 -> 0.11 mm worst tracking error in pchps eval)",
                                      choices=(False, True))
    eso_bumpless: bool = param(True, "", doc="start the ESO disturbance at the value that makes the model "
                               "acceleration zero (else 0, spec E22)", choices=(False, True))
    dead_zone_inverse: bool = param(False, "", doc="add n_dz tanh(dx1d/eps) to ua: the pump dead zone of the "
                                    "nominal model, inverted while the reference moves (measured, no disturbance: "
                                    "worst final 0.0087 -> 0.0064 mm with eps 1 mm/s; no change with the sine)",
                                    choices=(False, True))
    dead_zone_eps: float = param(2.0e-4, "m/s", 0.0, 0.1, "smoothing speed of the dead-zone inverse",
                                 "assumption", lo_open=True)
    literal_us: bool = param(False, "", doc="seed's us = -k3 e3/f1 instead of -k3 e3/(th1 f1) (E17)",
                             choices=(False, True))
    a2dot_filter_tau: float = param(0.002, "s", 0.0, 0.1, "low-pass on dalpha2c/dt (spec 3.3 option); 0 = none",
                                    "spec")
    aw_holdoff_s: float = param(0.1, "s", 0.0, 10.0,
                                "the RISE integral also holds until the command has been inside its limits "
                                "for this long (a catch-up after saturation, where the loop keeps touching "
                                "the limit, must not integrate into an overshoot; 0 = spec E24 only)",
                                "assumption")
    bumpless: str = param("output", "", doc="'output': first u = u_prev; 'state': alpha2(0) = x3(0) (3.4)",
                          choices=("output", "state"))

    def __post_init__(self) -> None:
        for i in (1, 2, 3):
            lo, hi, th0 = (getattr(self, f"theta{i}_{s}") for s in ("min", "max", "0"))
            if not lo <= th0 <= hi:
                raise ValueError(f"theta{i}_0 = {th0} outside [theta{i}_min, theta{i}_max] = [{lo}, {hi}]")


AIRC_PRESETS: Mapping[str, AIRCGains] = types.MappingProxyType({
    # spec 4.4 recommended 1 kHz set, spec 3.5 slow adaptation, desired compensation, Variant S, and only the
    # spec's anti-windup (E24 conditional integration); the class defaults add the ESO disturbance in
    # dalpha2c/dt, the 2 ms filter on it and the saturation hold-off (measured by pchps eval)
    "spec": AIRCGains(k1=30.0, w_o=150.0, use_eso_disturbance=False, a2dot_filter_tau=0.0, aw_holdoff_s=0.0,
                      eso_bumpless=False),
    # spec 4.4 "stiffer set" (k1, k2, kr, k3, beta) = (100, 80, 150, 200, 100)
    "stiff": AIRCGains(k1=100.0, k2=80.0, kr=150.0, k3=200.0, beta=100.0),
    # the seed's printed values, taken literally: gains, Gamma = diag(6e5, 1.8e9, 1e10) (converted to the
    # normalised form), no rate limit, exact sign, literal us = -k3 e3/f1, no desired compensation. The ESO,
    # box bounds and I_max are the spec's (the seed does not give any). Expect a relay (spec 4.4, 8).
    "paper": AIRCGains(k1=1200.0, k2=200.0, kr=300.0, k3=50.0, beta=300.0,
                       gamma1=6e5 / _TH1_0**2, gamma2=1.8e9 / _TH2_0**2, gamma3=1e10 / _TH3_0**2,
                       rate_limit1=math.inf, rate_limit2=math.inf, rate_limit3=math.inf,
                       desired_compensation=False, literal_us=True, use_eso_disturbance=False,
                       a2dot_filter_tau=0.0, aw_holdoff_s=0.0, eso_bumpless=False, w_o=150.0),
})


def gain_matrix(k1: float, k2: float, kr: float, kappa: float) -> np.ndarray:
    """Lambda of (E21); the Lyapunov argument needs it positive definite."""
    return np.array([[k1, -0.5, 0.0, 0.0],
                     [-0.5, k2, -0.5, 0.0],
                     [0.0, -0.5, kr, 0.5 * kappa],
                     [0.0, 0.0, 0.5 * kappa, kappa]])


def lambda_min(gains: AIRCGains, theta1_ratio: float = 1.0) -> float:
    """Smallest eigenvalue of Lambda for a true/estimated ratio theta1/theta1_hat.

    kappa = k3 theta1/theta1_hat with (E17); k3 theta1 (theta1 = ratio theta1_0) with the literal us.
    Positive means the gain condition of spec 2.5 holds.
    """
    kappa = gains.k3 * theta1_ratio * (gains.theta1_0 if gains.literal_us else 1.0)
    return float(np.linalg.eigvalsh(gain_matrix(gains.k1, gains.k2, gains.kr, kappa))[0])


class AIRC(PositionController):
    """The AIRC law of spec 3.8 with anti-windup, projection, bumpless start and telemetry."""

    name: ClassVar[str] = "airc"
    gains_type: ClassVar[type] = AIRCGains
    TELEMETRY_KEYS: ClassVar[tuple[str, ...]] = (
        "e1", "e2", "e3", "y_hat", "v_hat", "d_hat", "x3", "f0_hat", "f1", "f2", "f3",
        "alpha2", "alpha2a", "alpha2s1", "alpha2s2", "a2dot", "r_hat", "ua", "us", "u_unsat", "u",
        "saturated", "theta1", "theta2", "theta3", "input_ok")

    def __init__(self, gains: AIRCGains | None, model: NominalModel, limits: CommandLimits,
                 period_s: float) -> None:
        super().__init__(gains, model, limits, period_s)
        g: AIRCGains = self.gains
        self._eso = ESO(g.w_o, period_s)
        self._gam = (g.gamma1 * g.theta1_0**2, g.gamma2 * g.theta2_0**2, g.gamma3 * g.theta3_0**2)
        self._rate = (g.rate_limit1 * g.theta1_0, g.rate_limit2 * g.theta2_0, g.rate_limit3 * g.theta3_0)
        self._th_lo = (g.theta1_min, g.theta2_min, g.theta3_min)
        self._th_hi = (g.theta1_max, g.theta2_max, g.theta3_max)
        self._a2f = (1.0 - math.exp(-period_s / g.a2dot_filter_tau)) if g.a2dot_filter_tau > 0.0 else 1.0
        self._b = model.viscous / model.mass
        self._holdoff_n = round(g.aw_holdoff_s / period_s)
        self._dz = model.pump_dead_zone if g.dead_zone_inverse else 0.0
        # a one-quadrant pump rests at u_min = 0 whenever it holds: that is no saturation episode
        self._holdoff_lo = self._holdoff_n if limits.u_min < 0.0 else 0
        self._hold_hi = self._hold_lo = 0
        self.th1, self.th2, self.th3 = g.theta1_0, g.theta2_0, g.theta3_0
        self._is = 0.0
        self._a2dot_f = 0.0
        self._init_pending = False
        self._u_start = 0.0
        self._tel.update(dict.fromkeys(self.TELEMETRY_KEYS, 0.0))
        self._publish_theta()

    @property
    def theta(self) -> tuple[float, float, float]:
        return (self.th1, self.th2, self.th3)

    @property
    def rise_integral(self) -> float:
        """I_s = alpha2s2, m/s^2."""
        return self._is

    def _publish_theta(self) -> None:
        self._tel["theta1"], self._tel["theta2"], self._tel["theta3"] = self.th1, self.th2, self.th3

    def fill_telemetry(self, row: list[float], start: int) -> None:
        t = self._tel  # ROW_KEYS, every one an AIRC key
        row[start:start + 10] = (t["saturated"], t["u_unsat"], t["ua"], t["us"], t["alpha2s2"], t["v_hat"],
                                 t["d_hat"], t["theta1"], t["theta2"], t["theta3"])

    def reset_adaptation(self) -> None:
        g: AIRCGains = self.gains
        self.th1, self.th2, self.th3 = g.theta1_0, g.theta2_0, g.theta3_0
        self._publish_theta()

    def start(self, inp: ControlInput, u_prev: float, *, v0: float = 0.0) -> None:
        self._eso.reset(inp.y, v0, 0.0)
        self._u_start = min(max(u_prev, self.limits.u_min), self.limits.u_max)
        self._u_last = self._u_start
        self._a2dot_f = 0.0
        self._init_pending = True
        self._started = True

    def step(self, inp: ControlInput) -> float:
        # 1 kHz path: min/max of two floats are written as conditional expressions (same result, including
        # NaN and signed zeros; a builtin call costs ~90 ns in CPython 3.11)
        if not self._started:
            self._check_started()
        g: AIRCGains = self.gains
        md = self.model
        m = md.mass
        a1, a2 = md.area_cap, md.area_rod
        b = self._b
        k1, k2, kr, k3, beta = g.k1, g.k2, g.kr, g.k3, g.beta
        y, p1, p2 = inp.y, inp.p1, inp.p2
        xd, vd, ad, jd = inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk
        if not math.isfinite(y + p1 + p2 + xd + vd + ad + jd):
            return self._hold_on_bad_input()
        x3 = (a1 * p1 - a2 * p2) / m
        eso = self._eso
        dc = g.desired_compensation
        # friction estimate: on the reference (desired compensation) or on the previous velocity estimate
        f_hat, df_hat = md.friction(vd if dc else eso.v)
        f0 = GRAVITY - f_hat / m
        if self._init_pending and g.eso_bumpless:
            # the slide enters at (nearly) constant speed: the lumped disturbance is what makes the model
            # acceleration zero, so d_hat starts there instead of at 0 (no 50-100 ms wrong velocity)
            eso.d = -(x3 - b * eso.v + f0)
        x2 = eso.update(y, x3 - b * eso.v + f0)
        if not dc:
            f_hat, df_hat = md.friction(x2)
            f0 = GRAVITY - f_hat / m
        # regressors, volumes from the measured position
        yc = 0.0 if y < 0.0 else y  # min(max(y, 0.0), stroke)
        yc = md.stroke if md.stroke < yc else yc
        v1 = md.dead_volume_cap + a1 * yc
        v2f = vd if dc else x2
        if g.variant == "S":
            v2 = md.dead_volume_rod + a2 * (md.stroke - yc)
            c = a1 / v1 + a2 / v2
            f1 = c / m
            f2 = (a1 * a1 / v1 + a2 * a2 / v2) * v2f / m
            f3 = (p1 - p2) * c / m
        else:
            f1 = a1 / (m * v1)
            f2 = a1 * a1 * v2f / (m * v1)
            f3 = a1 * max(p1, 0.0) / (m * v1)
        # errors (E10)-(E12)
        e1 = y - xd
        x2eq = vd - k1 * e1
        e2 = x2 - x2eq
        x2eq_d = ad - k1 * (x2 - vd)
        a2a = x2eq_d - k2 * e2 + b * x2 - f0
        a2s1 = -kr * e2
        s = (math.tanh(e2 / g.sign_eps) if g.sign_eps > 0.0
             else (1.0 if e2 > 0.0 else (-1.0 if e2 < 0.0 else 0.0)))
        ah = x3 - b * x2 + f0
        if g.use_eso_disturbance:
            ah += eso.d
        f0dot = -df_hat * (ad if dc else ah) / m
        a2dot = (jd - k1 * (ah - ad) - (k2 + kr) * (ah - x2eq_d) + b * ah - f0dot
                 - kr * k2 * e2 - beta * s)  # (E23), computable part
        self._a2dot_f += self._a2f * (a2dot - self._a2dot_f)
        a2dot = self._a2dot_f
        th1, th2, th3 = self.th1, self.th2, self.th3
        den = th1 * f1
        ua = (th2 * f2 + th3 * f3 + a2dot) / den
        if self._dz > 0.0:  # pump dead-zone inverse, feed-forward on the reference speed
            ua += self._dz * math.tanh(vd / g.dead_zone_eps)
        kus = k3 / f1 if g.literal_us else k3 / den
        i_max = g.i_max
        if self._init_pending:  # bumpless entry: choose I_s (the RISE integral) once
            i0 = x3 - a2a - a2s1
            if g.bumpless == "output":
                i0 += (self._u_start - ua) / kus
            self._is = min(max(i0, -i_max), i_max)
            self._init_pending = False
        alpha2 = a2a + a2s1 + self._is
        e3 = x3 - alpha2
        us = -kus * e3
        u = ua + us
        u_app = self._limit(u)
        ok = math.isfinite(u)
        if ok:
            d_i = -self.ts * (kr * k2 * e2 + beta * s)  # (E24) conditional integration
            # directional hold-off: after the command was pushed down at the upper limit (or up at the
            # lower), the integral may not move further that way until the limit has been clear this long
            # (range limits only: the slew limit clips for a period or two in ordinary transients)
            lim = self.limits
            hold_hi, hold_lo = self._hold_hi, self._hold_lo  # counted down to 0: max(hold - 1, 0)
            self._hold_hi = hold_hi = self._holdoff_n if u > lim.u_max else (hold_hi - 1 if hold_hi > 0 else 0)
            self._hold_lo = hold_lo = self._holdoff_lo if u < lim.u_min else (hold_lo - 1 if hold_lo > 0 else 0)
            block_up = self._hi or hold_hi > 0
            block_down = self._lo or hold_lo > 0
            i_s = self._is
            if not ((block_up and d_i > 0.0) or (block_down and d_i < 0.0)):
                i_s += d_i
            i_s = -i_max if -i_max > i_s else i_s  # min(max(i_s, -i_max), i_max)
            self._is = i_max if i_max < i_s else i_s
        r_hat = x3 - a2a  # (E25)
        sat = self._hi or self._lo
        if ok and not sat:  # (E26), frozen while limited
            w = r_hat + e3
            ts = self.ts
            lo, hi, gam, rmax = self._th_lo, self._th_hi, self._gam, self._rate
            # each: rate clipped to +-rmax, then th = min(max(th + ts rate, lo), hi)
            rate = gam[0] * f1 * ua * w
            rate = rmax[0] if rate > rmax[0] else (-rmax[0] if rate < -rmax[0] else rate)
            th = th1 + ts * rate
            th = lo[0] if lo[0] > th else th
            self.th1 = hi[0] if hi[0] < th else th
            rate = -gam[1] * f2 * w
            rate = rmax[1] if rate > rmax[1] else (-rmax[1] if rate < -rmax[1] else rate)
            th = th2 + ts * rate
            th = lo[1] if lo[1] > th else th
            self.th2 = hi[1] if hi[1] < th else th
            rate = -gam[2] * f3 * w
            rate = rmax[2] if rate > rmax[2] else (-rmax[2] if rate < -rmax[2] else rate)
            th = th3 + ts * rate
            th = lo[2] if lo[2] > th else th
            self.th3 = hi[2] if hi[2] < th else th
        t = self._tel
        t["e1"] = e1
        t["e2"] = e2
        t["e3"] = e3
        t["y_hat"] = eso.y
        t["v_hat"] = x2
        t["d_hat"] = eso.d
        t["x3"] = x3
        t["f0_hat"] = f0
        t["f1"] = f1
        t["f2"] = f2
        t["f3"] = f3
        t["alpha2"] = alpha2
        t["alpha2a"] = a2a
        t["alpha2s1"] = a2s1
        t["alpha2s2"] = self._is
        t["a2dot"] = a2dot
        t["r_hat"] = r_hat
        t["ua"] = ua
        t["us"] = us
        t["u_unsat"] = u
        t["u"] = u_app
        t["saturated"] = 1.0 if sat else 0.0
        t["theta1"] = self.th1
        t["theta2"] = self.th2
        t["theta3"] = self.th3
        t["input_ok"] = 1.0
        return u_app

