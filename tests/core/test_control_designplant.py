"""A small simulation of the spec's design model (E2)-(E3) for the controller tests, and its own checks.

Mechanics (E2) with gravity and a smooth Stribeck friction 25 % above what the controller believes.
Chambers: ``circuit="closed"`` is spec 1.2 exactly (pump between the chambers, so (E3) holds term by term);
``circuit="open"`` (default) feeds only the cap chamber through the pump's check valve and lets the rod
chamber out through a counterbalance valve ``K_bv max(p2 - p_cr, 0)``, the 1DT state of spec 1.4 in its
simplest form -- the mismatch the Variant S controller meets on the press. Sensors quantised to 1 um
with 0.5 um noise and 5 kPa pressure noise, u held over each 1 ms period (ZOH), RK4 with 5 sub-steps.
No bus, no motor lag. Imported by the other ``test_control_*`` modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pchps_daemon.core.control import (
    CommandLimits,
    ControlInput,
    NominalModel,
    PositionController,
    make_controller,
)
from pchps_daemon.core.model import GRAVITY
from pchps_daemon.core.trajectory import SCurve, SCurveLimits

TS = 1e-3
NOM = NominalModel()


@dataclass(frozen=True)
class DesignPlantParams:
    mass: float = 1000.0
    a1: float = NOM.area_cap
    a2: float = NOM.area_rod
    stroke: float = NOM.stroke
    v01: float = NOM.dead_volume_cap
    v02: float = NOM.dead_volume_rod
    viscous: float = 2.0e4
    fc: float = 2000.0
    fs: float = 3000.0
    vs: float = 2e-3
    eps_v: float = 5e-4
    dpe: float = 2.2e-5  # m^3/rev
    beta: float = 1.24e9
    ci: float = 2.0e-14
    dead_zone: float = 0.0  # rev/s
    circuit: str = "open"
    check_valve: bool = True  # open circuit: False = 4-quadrant pump that can also draw from the cap
    k_bv: float = 3.5e-10  # m^3/(s Pa)
    p_cr: float = 1.2e6  # Pa
    p1_0: float | None = None  # None: the pressure that holds the slide with p2 = p_cr


class DesignPlant:
    """State y, v, p1, p2; ``step(u)`` advances one control period with u held (ZOH)."""

    def __init__(self, prm: DesignPlantParams, y0: float, substeps: int = 5) -> None:
        self.p = prm
        self.h = TS / substeps
        self.n = substeps
        if prm.p1_0 is None:
            p1 = (prm.a2 * prm.p_cr - prm.mass * GRAVITY) / prm.a1
        else:
            p1 = prm.p1_0
        p2 = (prm.a1 * p1 + prm.mass * GRAVITY) / prm.a2  # at rest: A1 P1 + m g = A2 P2
        self.open = prm.circuit == "open"
        self.x = [y0, 0.0, p1, p2]

    def _f(self, x: list[float], q: float) -> tuple[float, float, float, float]:
        p = self.p
        y, v, p1, p2 = x
        v1 = p.v01 + p.a1 * y
        v2 = p.v02 + p.a2 * (p.stroke - y)
        pl = p1 - p2
        qv = math.exp(-((v / p.vs) ** 2))
        ff = (p.fc + (p.fs - p.fc) * qv) * math.tanh(v / p.eps_v)
        acc = (p.a1 * p1 - p.a2 * p2) / p.mass - p.viscous / p.mass * v + GRAVITY - ff / p.mass
        dp1 = p.beta / v1 * (q - p.a1 * v - p.ci * pl)
        if self.open:
            dp2 = p.beta / v2 * (p.a2 * v + p.ci * pl - p.k_bv * max(p2 - p.p_cr, 0.0))
        else:
            dp2 = p.beta / v2 * (-q + p.a2 * v + p.ci * pl)
        return v, acc, dp1, dp2

    def step(self, u: float) -> None:
        p = self.p
        n_eff = math.copysign(max(abs(u) - p.dead_zone, 0.0), u)
        q = p.dpe * n_eff
        if self.open and p.check_valve:
            q = max(q, 0.0)  # outlet check valve
        h = self.h
        x = self.x
        for _ in range(self.n):
            k1 = self._f(x, q)
            k2 = self._f([x[i] + 0.5 * h * k1[i] for i in range(4)], q)
            k3 = self._f([x[i] + 0.5 * h * k2[i] for i in range(4)], q)
            k4 = self._f([x[i] + h * k3[i] for i in range(4)], q)
            x = [x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(4)]
        self.x = x


@dataclass
class Run:
    y: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    sat: np.ndarray
    t_motion_end: float

    @property
    def err(self) -> np.ndarray:
        return self.y - self.ref


def simulate(ctrl_name: str, gains: object | None = None, *, travel: float = 0.01,
             limits: SCurveLimits | None = None, hold_s: float = 1.0, y0: float = 0.27,
             prm: DesignPlantParams | None = None, ulim: CommandLimits | None = None, seed: int = 0,
             controller: PositionController | None = None, u_prev: float = 0.0) -> Run:
    """Rest at y0, then the S-curve, then a hold; controller at 1 kHz on noisy quantised sensors."""
    prm = prm or DesignPlantParams()
    ulim = ulim or CommandLimits()
    lim = limits or SCurveLimits(10e-3, 10e-3, 10e-3)
    ctrl = controller or make_controller(ctrl_name, gains, NOM, ulim, TS)
    plant = DesignPlant(prm, y0)
    curve = SCurve.plan(y0, travel, lim)
    n = round((curve.duration + hold_s) / TS)
    rng = np.random.default_rng(seed)
    ny = rng.normal(0.0, 0.5e-6, n)
    npr = rng.normal(0.0, 5e3, (n, 2))
    out = [0.0, 0.0, 0.0, 0.0]
    inp = ControlInput()
    ys, refs, us, sats = np.empty(n), np.empty(n), np.empty(n), np.empty(n)

    def measure(k: int) -> None:
        x = plant.x
        inp.y = round((x[0] + ny[k]) * 1e6) * 1e-6
        inp.p1 = x[2] + npr[k, 0]
        inp.p2 = x[3] + npr[k, 1]

    measure(0)
    curve.sample_into(0.0, out)
    inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = out
    ctrl.start(inp, u_prev)
    for k in range(n):
        measure(k)
        curve.sample_into(k * TS, out)
        inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = out
        u = ctrl.step(inp)
        ys[k], refs[k], us[k] = plant.x[0], out[0], u
        sats[k] = ctrl.telemetry()["saturated"]
        plant.step(u)
    return Run(ys, refs, us, sats, curve.duration)


def test_design_plant_rests_without_flow() -> None:
    plant = DesignPlant(DesignPlantParams(), 0.27)
    for _ in range(200):
        plant.step(0.0)
    assert abs(plant.x[0] - 0.27) < 1e-6
    assert abs(plant.x[1]) < 1e-5


def test_design_plant_speed_follows_flow() -> None:
    """Open circuit: at steady speed the pump flow fills the cap chamber, v ~ D u / A1."""
    prm = DesignPlantParams(fc=0.0, fs=0.0)
    plant = DesignPlant(prm, 0.27)
    u = 5.0
    y_a = 0.0
    for k in range(1500):
        plant.step(u)
        if k == 999:
            y_a = plant.x[0]
    v = (plant.x[0] - y_a) / 0.5
    assert abs(v - prm.dpe * u / prm.a1) / (prm.dpe * u / prm.a1) < 0.02
