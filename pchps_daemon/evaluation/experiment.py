"""The paper's Table 1 experiment as a pure, offline runner: slow-down S-curve + position hold.

Offline path (``run_offline``): the daemon's controller code (:func:`core.control.make_controller`, built
from the same :class:`settings.ControlSettings` as :class:`core.cycle.ControlCore`) closes the loop around
the virtual press's truth plant (:class:`core.plant.Plant`) and transducer models (:mod:`core.sensors`)
directly: no bus, no pacing. Each stroke starts the way the sequencer hands over to the slow-down stage:
slide at rest 3 mm above the changeover point, 1DT energised (spool settled for 0.3 s), then the
sequencer's transfer law (creep at ``transfer_gain_rps_m`` x distance, at most ``transfer_speed_rps``)
until the slide is within ``transfer_tolerance_m`` and slower than ``transfer_settled_speed_m_s``; the
controller starts bumplessly from the last transfer command, the S-curve is planned from the measured
position to ``changeover + travel`` and then held for ``cycle.hold_time_s``. The command computed from
the samples taken after plant step k is held during step k+1 (ZOH), the timing of the lockstep bus bench.
``--cycles N`` repeats the stroke on a fresh plant (new noise seed), with the same controller instance,
so adaptation carries over.

The bus path (``eval_cli``) runs whole press cycles through :class:`runtime.simulated.SimulatedBench` and
reduces the slow-down/hold telemetry rows with the same :func:`metrics`.

Figures per run (measured position, as a press's own transducer reports it):
``max_tracking_error_mm`` max |y - x1d| during the S-curve; ``rms_tracking_error_mm`` its RMS;
``final_error_mm`` mean |y - target| over the last 0.5 s of the hold; ``overshoot_mm`` max(y - target, 0)
(pressing is +y); ``settling_time_s`` from the end of the S-curve until |y - target| stays within 5 um
(None if it never does); ``peak_p1_mpa``; ``saturated_fraction`` share of periods in which the raw
command was clipped (range or slew).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.control.airc import AIRC_PRESETS
from ..core.control.base import CommandLimits, ControlInput, PositionController
from ..core.control.registry import make_controller
from ..core.estimation import KinematicObserver
from ..core.plant import Plant, PlantInputs
from ..core.sensors import PositionSensor, PressureSensor
from ..core.sequencer import profile_for
from ..core.trajectory import SCurve
from ..settings import DaemonConfig
from ..virtual_press.settings import VirtualPressConfig

CONDITIONS = (1, 2, 3, 4)
CONTROLLER_ORDER = ("pid", "pidff", "airc")
SETTLE_BAND_M = 5e-6
FINAL_WINDOW_S = 0.5
SETTLE_S = 0.3  # 1DT spool opening before the transfer (tau_on = 30 ms)
TRANSFER_START_M = 3e-3  # the transfer starts at rest this far above the changeover (braking done)

METRIC_KEYS = ("max_tracking_error_mm", "rms_tracking_error_mm", "final_error_mm", "overshoot_mm",
               "settling_time_s", "peak_p1_mpa", "saturated_fraction")

# The paper's claims (seed section 3.2/4, spec section 7) and the targets, in mm.
PAPER_CLAIM = {"max_tracking_error_mm": 0.2, "final_error_mm": 0.005}
TARGET_NOMINAL = {"max_tracking_error_mm": 0.05, "final_error_mm": 0.002}
TARGET_OFFNOMINAL = {"max_tracking_error_mm": 0.1, "final_error_mm": 0.005}


DISTURBANCES = ("sine", "random_walk", "none")


def with_disturbance(plant_cfg: VirtualPressConfig, kind: str) -> VirtualPressConfig:
    """The eval's "unknown disturbance force" on the slide (downward positive), 500 N = 5 % of the slide
    weight, 0.5 Hz: ``sine`` a smooth force the controllers do not know; ``random_walk`` a Gauss-Markov
    force (1 sigma 500 N, 0.5 Hz corner) whose per-period increments also excite the lightly damped oil
    column; ``none``."""
    if kind not in DISTURBANCES:
        raise ValueError(f"disturbance {kind!r} is not allowed; expected one of {', '.join(DISTURBANCES)}")
    d = plant_cfg.plant.disturbance
    if kind == "none":
        d = dataclasses.replace(d, kind="none", amplitude_n=0.0)
    else:
        d = dataclasses.replace(d, kind=kind, amplitude_n=500.0, frequency_hz=0.5, start_s=0.0)
    return dataclasses.replace(plant_cfg, plant=dataclasses.replace(plant_cfg.plant, disturbance=d))


def eval_plant(base: VirtualPressConfig | None = None, disturbance: str = "sine") -> VirtualPressConfig:
    """The built-in plant of ``pchps eval``: the virtual press defaults (pump dead zone 15 rpm, outlet
    check valve = one-quadrant pump, 1 um transducer, LuGre friction 25 % above the controller's model,
    pressure-dependent bulk modulus, counterbalance valve) plus the paper's "unknown disturbance"
    (:func:`with_disturbance`, default a 500 N, 0.5 Hz sine)."""
    return with_disturbance(base or VirtualPressConfig(), disturbance)


@dataclass
class Trace:
    """One stroke, sampled every period (SI)."""

    t: np.ndarray  # s since the start of the S-curve
    ref: np.ndarray
    y: np.ndarray  # measured
    u: np.ndarray  # applied command, rev/s
    p1: np.ndarray  # measured, Pa
    sat: np.ndarray  # 1 where the raw command was clipped
    t_motion: float
    target: float
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class RunResult:
    condition: int
    controller: str
    cycle: int
    metrics: dict[str, float | None]
    path: str = "offline"
    trace: Trace | None = None

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"condition": self.condition, "controller": self.controller, "cycle": self.cycle,
                             "path": self.path}
        d.update(self.metrics)
        return d


def metrics(t: np.ndarray, ref: np.ndarray, y: np.ndarray, p1: np.ndarray, sat: np.ndarray,
            t_motion: float, target: float) -> dict[str, float | None]:
    """The issue's figures for one stroke (see the module docstring); lengths in mm."""
    if len(t) == 0:
        raise ValueError("empty run: no samples in slow-down/hold")
    e = y - ref
    moving = t < t_motion
    em = e[moving] if moving.any() else e[:1]
    hold_end = float(t[-1])
    final = np.abs(y[t >= hold_end - FINAL_WINDOW_S] - target)
    outside = np.flatnonzero(np.abs(y - target) > SETTLE_BAND_M)
    settle: float | None
    if len(outside) and outside[-1] == len(y) - 1:
        settle = None
    else:
        last = float(t[outside[-1]]) if len(outside) else float(t[0])
        settle = max(0.0, last + (float(t[1] - t[0]) if len(t) > 1 else 0.0) - t_motion)
    return {
        "max_tracking_error_mm": float(np.max(np.abs(em))) * 1e3,
        "rms_tracking_error_mm": float(np.sqrt(np.mean(em * em))) * 1e3,
        "final_error_mm": float(np.mean(final)) * 1e3,
        "overshoot_mm": max(0.0, float(np.max(y - target))) * 1e3,
        "settling_time_s": settle,
        "peak_p1_mpa": float(np.max(p1)) / 1e6,
        "saturated_fraction": float(np.mean(sat)),
    }


def controller_for(cfg: DaemonConfig, name: str) -> PositionController:
    """The controller exactly as :meth:`core.cycle.ControlCore.controller` builds it."""
    ctl = cfg.control
    gains: object = {"pid": ctl.pid, "pidff": ctl.pidff, "airc": ctl.airc}[name]
    if name == "airc" and ctl.airc_preset != "custom":
        gains = AIRC_PRESETS[ctl.airc_preset]
    limits = CommandLimits(u_min=ctl.u_min_rps, u_max=ctl.u_max_rps, slew=ctl.slew_rps_per_s)
    return make_controller(name, gains, ctl.model, limits, cfg.loop.period_s)


_TEL_KEYS = ("theta1", "theta2", "theta3", "alpha2s2", "i_term", "ua", "us", "ff_term", "v_hat", "d_hat")


def run_stroke(ctl: PositionController, condition: int, plant_cfg: VirtualPressConfig, cfg: DaemonConfig,
               seed: int, keep_trace: bool = False) -> tuple[dict[str, float | None], Trace | None]:
    """One slow-down + hold stroke on a fresh plant at rest at the changeover point."""
    ts = cfg.loop.period_s
    if abs(plant_cfg.period_s - ts) > 1e-12:
        raise ValueError(f"plant period {plant_cfg.period_s:g} s differs from the loop period {ts:g} s")
    cy = cfg.cycle
    y_sd = cy.slow_down_start_m
    limits, travel = profile_for(cy, condition)
    target = y_sd + travel
    plant = Plant(plant_cfg.plant, y0=y_sd - TRANSFER_START_M, seed=seed)
    rng = np.random.default_rng((plant_cfg.seed, seed))
    s = plant_cfg.sensors
    pos, ps1, ps2 = (PositionSensor.from_params(s, rng), PressureSensor.from_params(s, rng),
                     PressureSensor.from_params(s, rng))
    pin = PlantInputs(0.0, True, (True, False, False, False))
    for _ in range(round(SETTLE_S / ts)):
        plant.step(pin, ts)
    inp = ControlInput()
    inp.y, inp.p1, inp.p2 = pos.measure(plant.y), ps1.measure(plant.p1), ps2.measure(plant.p2)
    # the sequencer's transfer stage (core.sequencer): creep onto the changeover point, speed proportional to
    # the distance still to go, until the slide is there and settled (same parameters, same observer)
    obs = KinematicObserver(20.0, ts)
    u_tr = 0.0
    for k in range(round(cy.stage_timeout_s / ts)):
        v = obs.update(inp.y)
        if (inp.y >= y_sd - cy.transfer_tolerance_m and abs(v) < cy.transfer_settled_speed_m_s
                and k * ts > 0.05) or inp.y >= y_sd:
            break
        togo = y_sd - inp.y
        u_tr = min(cy.transfer_speed_rps, cy.transfer_gain_rps_m * togo) if togo > 0.0 else 0.0
        pin.speed_cmd_rps = u_tr
        plant.step(pin, ts)
        inp.y, inp.p1, inp.p2 = pos.measure(plant.y), ps1.measure(plant.p1), ps2.measure(plant.p2)
    else:
        raise RuntimeError(f"transfer onto the changeover did not finish within {cy.stage_timeout_s} s")
    curve = SCurve.plan(inp.y, target - inp.y, limits)
    n = round((curve.duration + cfg.cycle.hold_time_s) / ts)
    ref = [0.0, 0.0, 0.0, 0.0]
    curve.sample_into(0.0, ref)
    inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = ref
    ctl.start(inp, u_tr, v0=v)
    tel = ctl.telemetry()
    keys = [k for k in _TEL_KEYS if k in tel] if keep_trace else []
    tt, rr, yy, uu, pp, ss = (np.empty(n) for _ in range(6))
    tv = {k: np.empty(n) for k in keys}
    t_end = curve.duration
    for k in range(n):
        t = k * ts
        curve.sample_into(t if t < t_end else t_end, ref)
        inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = ref
        u = ctl.step(inp)
        tt[k], rr[k], yy[k], uu[k], pp[k] = t, ref[0], inp.y, u, inp.p1
        ss[k] = tel.get("saturated", 0.0)
        for key in keys:
            tv[key][k] = tel[key]
        pin.speed_cmd_rps = u
        plant.step(pin, ts)
        inp.y, inp.p1, inp.p2 = pos.measure(plant.y), ps1.measure(plant.p1), ps2.measure(plant.p2)
    m = metrics(tt, rr, yy, pp, ss, t_end, target)
    trace = Trace(tt, rr, yy, uu, pp, ss, t_end, target, tv) if keep_trace else None
    return m, trace


def run_offline(controller: str, condition: int, plant_cfg: VirtualPressConfig, cfg: DaemonConfig,
                cycles: int = 1, keep_trace: bool = False) -> list[RunResult]:
    """``cycles`` strokes with one controller instance (adaptation carried over); trace of the last kept."""
    if cycles < 1:
        raise ValueError(f"cycles must be >= 1, got {cycles}")
    ctl = controller_for(cfg, controller)
    out = []
    for cyc in range(1, cycles + 1):
        m, tr = run_stroke(ctl, condition, plant_cfg, cfg, seed=cyc, keep_trace=keep_trace and cyc == cycles)
        out.append(RunResult(condition, controller, cyc, m, "offline", tr))
    return out


def _offline_job(args: tuple[str, int, VirtualPressConfig, DaemonConfig, int, bool]) -> list[RunResult]:
    return run_offline(*args)


def run_matrix(controllers: Sequence[str], conditions: Sequence[int], plant_cfg: VirtualPressConfig,
               cfg: DaemonConfig, cycles: int = 1, keep_trace: bool = False, jobs: int | None = None
               ) -> list[RunResult]:
    """Every (controller, condition) pair, in parallel processes when there is more than one."""
    pairs = [(c, k, plant_cfg, cfg, cycles, keep_trace) for k in conditions for c in controllers]
    if jobs == 1 or len(pairs) == 1:
        res = [_offline_job(p) for p in pairs]
    else:
        import concurrent.futures as cf
        import os

        n = min(len(pairs), jobs or os.cpu_count() or 1)
        with cf.ProcessPoolExecutor(max_workers=n) as ex:
            res = list(ex.map(_offline_job, pairs))
    return [r for rs in res for r in rs]


def hold_compliance_limit_mm(plant_cfg: VirtualPressConfig, cfg: DaemonConfig, condition: int,
                             p1_hold_pa: float = 0.2e6) -> float:
    """What a one-quadrant pump cannot correct in hold: a downward force of the disturbance amplitude lets the
    trapped cap oil expand by ``dF V1 / (beta(p1) A1^2)`` of slide travel (the counterbalance valve lets the
    rod side go, the pump's check valve stops it taking oil back out of the cap). mm, at the target."""
    from ..core.hydraulics import bulk_modulus
    from ..core.plant_params import coefficients

    c = coefficients(plant_cfg.plant)
    _, travel = profile_for(cfg.cycle, condition)
    v1 = c.v01 + c.a1 * (cfg.cycle.slow_down_start_m + travel)
    amp = abs(plant_cfg.plant.disturbance.amplitude_n) if plant_cfg.plant.disturbance.kind != "none" else 0.0
    return amp * v1 / (bulk_modulus(c, p1_hold_pa) * c.a1 * c.a1) * 1e3


def cost(results: Sequence[RunResult]) -> float:
    """Tuning cost: mean over conditions of max tracking error + 10 x final error (mm)."""
    vals = []
    for r in results:
        mx, fin = r.metrics["max_tracking_error_mm"], r.metrics["final_error_mm"]
        assert mx is not None and fin is not None
        vals.append(mx + 10.0 * fin)
    return float(np.mean(vals)) if vals else math.inf
