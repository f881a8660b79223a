"""Baselines: the conventional PID of the paper's comparison, and PID with flow feed-forward.

    pid:    u = Kp e + Ki int(e) + Kd de_f                          e = ref_pos - y  (m), u in rev/s
    pidff:  u = ff A1 ref_vel / D (+ n_dz tanh(ref_vel/eps)) + the same PID

``de_f`` is the derivative of the error with the reference part taken analytically (``ref_vel``) and the
measured part from a first-order low-pass filtered backward difference of the measured position (the
textbook filtered-derivative PID) or from a kinematic observer. Anti-windup by conditional integration: the
integrator does not move in the direction that pushed the raw command past a limit (range or slew), and
is clamped to +-``integral_limit``. Bumpless entry: the first step sets the integrator so the output equals
the ``u_prev`` passed to ``start``.

How the gains were chosen (on the nominal plant, not to flatter the AIRC): the pump drive from ``u`` to
``y`` is close to an integrator ``D/(A1 s)`` (1.09e-3 m/rev) behind the speed loop (188 rad/s) and the
cap-side oil column (~260 rad/s, lightly damped). Starting point: spec section 8 (Kp = 2e4 rev/s per m,
open-loop crossover Kp D/A1 = 22 rad/s, Ki = 4e4, Kd = 50, 20 Hz derivative filter). Then a grid search
with ``bench/tune_baselines.py``: the built-in ``pchps eval`` plant (one-quadrant pump, 500 N 0.5 Hz sine
disturbance), Table 1 conditions 1-4, cost = mean over conditions of (max |tracking error| + 10 x final
error) in mm; among the gain sets within 2 % of the best cost the lowest Kp, then the lowest Ki; the
result must also pass the controller contract tests (no windup, no hunting after saturation). Pass 1
(Kp 1e4..8e4, Ki 0..2e5, Kd 0..100) put both optima on the grid's edge, pass 2 extended it:

    pid:   bench/tune_baselines.py --controller pid --kp 5e3 1e4 2e4 --ki 2e5 4e5 8e5 1.6e6 --kd 0 50
           -> Kp 2e4, Ki 4e5, Kd 50: cost 0.209, worst max|e| 0.024 mm, worst final 0.025 mm, but it hunts
              +-0.02 mm against stick-slip after a saturation (4-quadrant contract test
              tests/core/test_control_common.py::test_settles_after_long_saturation), so one step back:
           -> Kp 2e4, Ki 3e5, Kd 50: cost 0.211, worst max|e| 0.031 mm, worst final 0.026 mm (default)
              (spec 8 start point Ki 4e4: worst max|e| 0.16 mm; Kd changes the cost by < 0.5 %)
    pidff: bench/tune_baselines.py --controller pidff --kp 8e4 1.6e5 3.2e5 --ki 0 1e5 4e5 --kd 0 50 100
           -> Kp 8e4, Ki 1e5, Kd 100: cost 0.201, worst max|e| 0.009 mm, worst final 0.024 mm

The high Ki of ``pid`` (integral corner Ki/Kp = 20 rad/s, at the crossover) is what a tuner ends up with
on a pump drive without feed-forward: the integrator has to supply the cruise speed. The final error of
both is set by the one-quadrant pump (the slide creeps on the counterbalance valve after the stop and the
pump cannot take oil out of the cap), not by the gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from pchps_daemon.core.control.base import CommandLimits, ControlInput, NominalModel, PositionController
from pchps_daemon.core.control.observer import ESO
from pchps_daemon.core.params import param


@dataclass(frozen=True)
class PIDGains:
    """Conventional PID (no feed-forward)."""

    kp: float = param(2.0e4, "rev/s per m", 0.0, 1e7, "proportional gain (tuned, see module doc)", "spec")
    ki: float = param(3.0e5, "rev/s per (m s)", 0.0, 1e8, "integral gain (tuned; spec 8: 4e4)", "assumption")
    kd: float = param(50.0, "rev/s per (m/s)", 0.0, 1e5, "derivative gain (tuned)", "spec")
    derivative_filter_hz: float = param(20.0, "Hz", 0.0, 400.0, "first-order low-pass on the derivative",
                                        "spec", lo_open=True)
    derivative_on: str = param("error", "", doc="'error': d(ref - y)/dt with analytic ref_vel; "
                               "'measurement': -dy/dt only (no reference term)",
                               choices=("error", "measurement"))
    derivative_source: str = param("difference", "", doc="'difference': filtered backward difference of y; "
                                   "'observer': kinematic 3rd-order observer (then filtered)",
                                   choices=("difference", "observer"))
    observer_bandwidth: float = param(150.0, "rad/s", 0.0, 500.0, "kinematic observer poles (if used)",
                                      "spec", lo_open=True)
    integral_limit: float = param(2000.0 / 60.0, "rev/s", 0.0, 1000.0, "clamp on the integral term",
                                  "assumption", lo_open=True)


@dataclass(frozen=True)
class PIDFFGains(PIDGains):
    """PID plus flow feed-forward u_ff = ff A1 ref_vel / D (optionally plus the pump dead-zone inverse)."""

    kp: float = param(8.0e4, "rev/s per m", 0.0, 1e7, "proportional gain (tuned, see module doc)", "assumption")
    ki: float = param(1.0e5, "rev/s per (m s)", 0.0, 1e8, "integral gain (tuned)", "assumption")
    kd: float = param(100.0, "rev/s per (m/s)", 0.0, 1e5, "derivative gain (tuned)", "assumption")

    feedforward: float = param(1.0, "", 0.0, 2.0, "fraction of the flow feed-forward A1 ref_vel / D", "spec")
    dead_zone_inverse: bool = param(False, "", doc="add n_dz tanh(ref_vel/eps) to the feed-forward",
                                    choices=(False, True))
    dead_zone_eps: float = param(2.0e-4, "m/s", 0.0, 0.1, "smoothing speed of the dead-zone inverse",
                                 "assumption", lo_open=True)


class PID(PositionController):
    """Conventional PID on the position error; output in rev/s."""

    name: ClassVar[str] = "pid"
    gains_type: ClassVar[type] = PIDGains
    TELEMETRY_KEYS: ClassVar[tuple[str, ...]] = (
        "e", "v_meas", "de_f", "p_term", "i_term", "d_term", "fb_term", "ff_term", "u_unsat", "u", "saturated",
        "input_ok")

    def __init__(self, gains: PIDGains | None, model: NominalModel, limits: CommandLimits,
                 period_s: float) -> None:
        super().__init__(gains, model, limits, period_s)
        g: PIDGains = self.gains
        self._kp, self._ki, self._kd = g.kp, g.ki, g.kd
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * g.derivative_filter_hz * period_s)
        self._on_error = g.derivative_on == "error"
        self._eso = ESO(g.observer_bandwidth, period_s) if g.derivative_source == "observer" else None
        self._ilim = g.integral_limit
        self._i = 0.0
        self._df = 0.0
        self._y_prev = 0.0
        self._init_pending = False
        self._u_start = 0.0
        self._tel.update(dict.fromkeys(self.TELEMETRY_KEYS, 0.0))

    def _feedforward(self, inp: ControlInput) -> float:
        return 0.0

    def fill_telemetry(self, row: list[float], start: int) -> None:
        t = self._tel  # ROW_KEYS: the PID keys; no ESO disturbance, no theta
        row[start:start + 10] = (t["saturated"], t["u_unsat"], t["ff_term"], t["fb_term"], t["i_term"],
                                 t["v_meas"], 0.0, 0.0, 0.0, 0.0)

    def start(self, inp: ControlInput, u_prev: float, *, v0: float = 0.0) -> None:
        self._y_prev = inp.y - v0 * self.ts
        if self._eso is not None:
            self._eso.reset(inp.y, v0)
        self._df = (inp.ref_vel - v0) if self._on_error else -v0
        self._u_start = min(max(u_prev, self.limits.u_min), self.limits.u_max)
        self._u_last = self._u_start
        self._init_pending = True
        self._started = True

    def step(self, inp: ControlInput) -> float:
        if not self._started:
            self._check_started()
        y = inp.y
        if not math.isfinite(y + inp.ref_pos + inp.ref_vel):
            return self._hold_on_bad_input()
        e = inp.ref_pos - y
        if self._eso is not None:
            v = self._eso.update(y, 0.0)
        else:
            v = (y - self._y_prev) / self.ts
            self._y_prev = y
        raw = (inp.ref_vel - v) if self._on_error else -v
        self._df += self._alpha * (raw - self._df)
        p = self._kp * e
        d = self._kd * self._df
        ff = self._feedforward(inp)
        if self._init_pending:  # bumpless: the integrator takes up the difference to u_prev
            self._i = min(max(self._u_start - p - d - ff, -self._ilim), self._ilim)
            self._init_pending = False
        u = p + self._i + d + ff
        ua = self._limit(u)
        di = self._ki * e * self.ts
        if math.isfinite(di) and not ((self._hi and di > 0.0) or (self._lo and di < 0.0)):
            i, ilim = self._i + di, self._ilim  # min(max(i, -ilim), ilim) without the builtin calls (every cycle)
            i = -ilim if -ilim > i else i
            self._i = ilim if ilim < i else i
        t = self._tel
        t["e"] = e
        t["v_meas"] = v
        t["de_f"] = self._df
        t["p_term"] = p
        t["i_term"] = self._i
        t["d_term"] = d
        t["fb_term"] = p + d
        t["ff_term"] = ff
        t["u_unsat"] = u
        t["u"] = ua
        t["saturated"] = 1.0 if (self._hi or self._lo) else 0.0
        t["input_ok"] = 1.0
        return ua


class PIDFF(PID):
    """PID plus the flow feed-forward of a pump drive (a stiff flow source): u_ff = A1 ref_vel / D."""

    name: ClassVar[str] = "pidff"
    gains_type: ClassVar[type] = PIDFFGains

    def __init__(self, gains: PIDFFGains | None, model: NominalModel, limits: CommandLimits,
                 period_s: float) -> None:
        super().__init__(gains, model, limits, period_s)
        g: PIDFFGains = self.gains
        self._kff = g.feedforward * model.area_cap / model.pump_displacement
        self._dz = model.pump_dead_zone if g.dead_zone_inverse else 0.0
        self._dz_eps = g.dead_zone_eps

    def _feedforward(self, inp: ControlInput) -> float:
        v = inp.ref_vel
        if self._dz == 0.0:
            return self._kff * v
        return self._kff * v + self._dz * math.tanh(v / self._dz_eps)
