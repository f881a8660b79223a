"""The truth plant against references nobody here wrote: SciPy's stiff integrators, the textbook hydraulic
natural frequency, and hand-derived steady states (leakage, relief, counterbalance hold).

Tolerances and why:
* solve_ivp comparison (same f, same held inputs, each integration sees its own y): position 2 um over the
  stroke and 1 um in the hold (the transducer resolves 1 um and the paper claims 5 um positioning: the
  integration error must stay below what is measured), velocity 0.05 mm/s (1 % of the 5 mm/s stroke speed),
  pressures 5 kPa (the transducer noise, 1 sigma). Measured at the default 0.25 ms substep: 0.6 um,
  0.012 mm/s, 0.4 / 0.7 kPa.
* natural frequency: 1 % (the issue asks 5 %; measured < 0.2 %).
* steady states: 1 % on flows and the pressure rise above the relief setting.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pchps_daemon.core.hydraulics import bulk_modulus
from pchps_daemon.core.plant import Plant, PlantInputs, PlantParams
from pchps_daemon.core.plant_params import coefficients
from pchps_daemon.evaluation.plant_bench import CYCLE_PHASES, SlowDownScenario, cycle_comparison, reference_comparison

pytest.importorskip("scipy")

DOWN = (True, False, False, False)


def _replace(p: PlantParams, **groups: dict[str, object]) -> PlantParams:
    return dataclasses.replace(p, **{g: dataclasses.replace(getattr(p, g), **kw) for g, kw in groups.items()})


def _check(r: dict[str, object], y_stroke: float = 2e-6, y_hold: float = 1e-6) -> None:
    s, h = r["max_err_stroke"], r["max_err_hold"]
    assert isinstance(s, dict) and isinstance(h, dict)
    assert s["y_m"] < y_stroke and h["y_m"] < y_hold, r
    assert s["v_m_s"] < 5e-5 and h["v_m_s"] < 5e-5, r
    assert max(s["p1_pa"], s["p2_pa"], h["p1_pa"], h["p2_pa"]) < 5e3, r
    drift = r["hold_drift_m"]
    assert isinstance(drift, dict)
    assert abs(drift["plant"] - drift["reference"]) < max(0.05 * abs(drift["reference"]), 1e-7), r


def test_fixed_step_plant_matches_solve_ivp_over_slow_down_and_hold() -> None:
    r = reference_comparison()  # Table 1 condition 1: 20 mm at 5 mm/s, then 2 s hold; LSODA, rtol 1e-8
    _check(r)
    final = r["final_y_m"]
    assert isinstance(final, dict) and abs(final["reference"] - 0.29) < 0.1e-3  # the stroke was really done


@pytest.mark.slow
@pytest.mark.parametrize("condition", [2, 3, 4])
def test_plant_matches_radau_on_the_other_table1_strokes(condition: int) -> None:
    r = reference_comparison(scenario=SlowDownScenario(condition=condition), method="Radau", rtol=1e-9)
    _check(r)


@pytest.mark.slow
def test_plant_converges_to_the_reference_as_the_substep_shrinks() -> None:
    base = PlantParams()
    errs = []
    for h in (5e-4, 2.5e-4, 1.25e-4):
        p = _replace(base, integration={"substep_s": h})
        errs.append(reference_comparison(p)["max_err_stroke"]["y_m"])
    assert errs[0] > errs[1] > errs[2], errs


@pytest.mark.slow
def test_plant_matches_solve_ivp_through_the_valve_switching_stages() -> None:
    """Fast-down (4DT fall, prefill suction), braking, all off, fast-up (2DT, prefill exhaust), open loop.
    Switching transients are where the fixed step is weakest: 50 um is half a control period at the 95 mm/s
    fall, 2 mm/s and 50 kPa about 3 % of the fast-up speed and pressure (measured: 23 um, 0.9 mm/s, 29 kPa)."""
    r = cycle_comparison()
    assert r["peak_speed_m_s"] > 0.09 and r["y_range_m"][1] > 0.2  # the stages really ran
    for name, *_ in CYCLE_PHASES:
        e = r[f"max_err_{name}"]
        assert e["y_m"] < 50e-6 and e["v_m_s"] < 2e-3, (name, e)
        assert max(e["p0_pa"], e["p1_pa"], e["p2_pa"]) < 50e3, (name, e)


# --------------------------------------------------------------------------------- natural frequency
@pytest.mark.parametrize(("y0", "aerated"), [(0.05, False), (0.25, False), (0.45, False), (0.25, True)])
def test_oil_column_rings_at_the_textbook_natural_frequency(y0: float, aerated: bool) -> None:
    """Both chambers closed (valves.locked: pump straight into the cap), friction, leakage and the pump's case
    leakage off, constant beta: a step in pump flow at rest makes the slide ring at
    omega_h = sqrt(beta_e / m (A1^2/V1 + A2^2/V2)) around v_ss = Q (A1/V1) / (A1^2/V1 + A2^2/V2).
    With the aerated beta(p) of E8 each chamber has its own stiffness at its operating pressure:
    omega_h^2 = (beta(p1) A1^2/V1 + beta(p2) A2^2/V2) / m."""
    p0 = PlantParams()
    p = _replace(p0, friction={"enabled": False}, fluid={"pressure_dependent_bulk": aerated},
                 valves={"locked": True}, pump={"case_leakage_m3_s_pa": 0.0},
                 leakage={"internal_m3_s_pa": 0.0, "external_m3_s_pa": 0.0})
    c = coefficients(p)
    plant = Plant(p, y0=y0)
    x = plant.state_vector()
    p1 = 2e6  # preloaded, far from cavitation
    x[3], x[4] = p1, (c.a1 * p1 + c.mg) / c.a2
    n0 = 3.0
    x[5] = x[6] = n0  # the pump already turns: the flow steps from 0 (slide at rest) to D (n0 - n_dz)
    plant.set_state(x)
    u = PlantInputs(speed_cmd_rps=n0, drive_enabled=True)
    dt = 1e-4
    v = np.empty(1500)
    for k in range(v.size):
        plant.step(u, dt)
        v[k] = plant.v
    v1, v2 = c.v01 + c.a1 * y0, c.v02 + c.a2 * (c.stroke - y0)
    b1, b2 = bulk_modulus(c, x[3]), bulk_modulus(c, x[4])  # = beta_const_pa unless aerated
    w_h = math.sqrt((b1 * c.a1**2 / v1 + b2 * c.a2**2 / v2) / c.mass)
    v_ss = c.disp * (n0 - c.n_dz) * (b1 * c.a1 / v1) / (b1 * c.a1**2 / v1 + b2 * c.a2**2 / v2)
    e = v - v_ss
    t = (np.arange(v.size) + 1) * dt
    up = [t[i] - e[i] * dt / (e[i + 1] - e[i]) for i in range(v.size - 1) if e[i] < 0.0 <= e[i + 1]]
    assert len(up) >= 5
    w = 2.0 * math.pi / float(np.mean(np.diff(up[:6])))
    assert w == pytest.approx(w_h, rel=0.01), (w, w_h)
    assert abs(e[-300:]).max() < 0.5 * abs(e[:300]).max()  # it rings down (viscous B), it does not grow


# -------------------------------------------------------------------------------------- steady states
def _on_bottom_stop(p: PlantParams, n: float, seconds: float) -> Plant:
    plant = Plant(p, y0=p.cylinder.stroke_m)
    u = PlantInputs(speed_cmd_rps=n, drive_enabled=True, sol=DOWN)
    for _ in range(round(seconds / 1e-3)):
        plant.step(u, 1e-3)
    return plant


def test_leakage_flow_at_a_held_pressure() -> None:
    """Slide on the bottom stop, 1DT open, pump at a small constant speed: the pump's delivery ends up equal
    to the cross-piston leakage, which leaves through the counterbalance valve; the held pressure solves
    D (n - n_dz) = C_p p1 + C_i (p1 - p2), p2 = p_cr + C_i (p1 - p2) / K_bv."""
    p = _replace(PlantParams(), leakage={"internal_m3_s_pa": 1e-12})
    c = coefficients(p)
    n = c.n_dz + 1.0
    plant = _on_bottom_stop(p, n, 20.0)
    q_leak = c.c_i * (plant.p1 - plant.p2)
    assert plant.pump_flow_m3_s == pytest.approx(q_leak, rel=0.01)
    assert plant.balance_flow_m3_s == pytest.approx(q_leak, rel=0.01)
    # the analytic held pressure (two linear equations)
    a = np.array([[c.c_p + c.c_i, -c.c_i], [-c.c_i, c.c_i + c.k_bv]])
    b = np.array([c.disp * (n - c.n_dz), c.k_bv * c.p_cr])
    p1, p2 = np.linalg.solve(a, b)
    assert plant.p1 == pytest.approx(p1, rel=0.01) and plant.p2 == pytest.approx(p2, rel=0.01)
    assert abs(plant.v) < 1e-6


def test_relief_valve_cracks_at_its_setting() -> None:
    p = PlantParams()
    c = coefficients(p)
    n = 10.0
    plant = Plant(p, y0=p.cylinder.stroke_m)
    u = PlantInputs(speed_cmd_rps=n, drive_enabled=True, sol=DOWN)
    seen_below = False
    for _ in range(3000):
        plant.step(u, 1e-3)
        if 0.5 * c.p_rv < plant.p0 < 0.98 * c.p_rv:
            seen_below = True
            assert plant.relief_flow_m3_s == 0.0  # closed below its setting
    assert seen_below
    q_pump = c.disp * (n - c.n_dz) - c.c_p * plant.p0
    assert plant.relief_flow_m3_s == pytest.approx(q_pump, rel=0.01)  # the whole delivery, slide on its stop
    assert plant.p0 - c.p_rv == pytest.approx(q_pump / c.k_rv, rel=0.01)
    assert plant.motor_torque_nm < p.motor.torque_max_nm


@pytest.mark.parametrize("leak", [0.0, 2e-14])
def test_counterbalance_valve_holds_the_slide_against_gravity_with_the_pump_stopped(leak: float) -> None:
    """Friction off, every solenoid off, pump stopped: the rod chamber carries the weight below the cracking
    pressure; the only motion left is the cross-piston leakage creep v = C_i (p2 - p1) / A2."""
    p = _replace(PlantParams(), friction={"enabled": False}, leakage={"internal_m3_s_pa": leak})
    c = coefficients(p)
    plant = Plant(p, y0=0.25)
    u = PlantInputs()
    for _ in range(1000):
        plant.step(u, 1e-3)
    y0 = plant.y
    for _ in range(4000):
        plant.step(u, 1e-3)
    creep = (plant.y - y0) / 4.0
    assert plant.p2 < c.p_cr and plant.balance_flow_m3_s == 0.0
    assert plant.p2 * c.a2 == pytest.approx(plant.p1 * c.a1 + c.mg, rel=1e-3)
    expect = leak * (plant.p2 - plant.p1) / c.a2
    if leak == 0.0:
        assert abs(creep) < 1e-9
    else:
        assert creep == pytest.approx(expect, rel=0.05)
