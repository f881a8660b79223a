"""The plant's components one by one, each against a number worked out by hand from its law."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pchps_daemon.core.hydraulics import bulk_modulus, pump_flow
from pchps_daemon.core.plant import Plant, PlantInputs, PlantParams
from pchps_daemon.core.plant_params import coefficients
from pchps_daemon.core.sensors import PositionSensor, PressureSensor, SensorParams
from pchps_daemon.virtual_press.nodes import ValveNode
from pchps_daemon.virtual_press.settings import ValveNodeParams

DOWN = (True, False, False, False)


def _replace(p: PlantParams, **groups: dict[str, object]) -> PlantParams:
    return dataclasses.replace(p, **{g: dataclasses.replace(getattr(p, g), **kw) for g, kw in groups.items()})


def _run(plant: Plant, u: PlantInputs, seconds: float, dt: float = 1e-3) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(u, dt)


@pytest.mark.parametrize(("p_pa", "beta_gpa"), [(0.1e6, 0.35), (0.2e6, 0.57), (0.5e6, 1.0), (1.2e6, 1.33),
                                                 (10e6, 1.49)])
def test_aerated_bulk_modulus_matches_the_spec_table(p_pa: float, beta_gpa: float) -> None:
    assert bulk_modulus(coefficients(PlantParams()), p_pa) / 1e9 == pytest.approx(beta_gpa, abs=0.01)


def test_pump_dead_zone_and_outlet_check() -> None:
    c = coefficients(PlantParams())
    assert pump_flow(c, 0.9 * c.n_dz, 0.0)[0] == 0.0
    assert pump_flow(c, c.n_dz + 1.0, 1e6)[0] == pytest.approx(c.disp * 1.0 - c.c_p * 1e6)
    assert pump_flow(c, c.n_dz + 0.01, 20e6)[0] == 0.0  # leakage would reverse it: the check closes
    assert pump_flow(c, -5.0, 1e6)[0] == 0.0


def test_drive_speed_loop_limits_acceleration_and_torque() -> None:
    """Slide on the bottom stop, 1DT open, a torque limit below what the relief setting needs: the speed
    reference ramps at the acceleration limit, then the pressure rises until the pump torque
    D p / (2 pi eta_hm) meets the torque limit, which stops it well short of the relief valve."""
    p = _replace(PlantParams(), motor={"torque_max_nm": 50.0})
    c = coefficients(p)
    plant = Plant(p, y0=p.cylinder.stroke_m)
    x = plant.state_vector()
    x[9] = 1.0  # valve 10 already open to the cap side
    plant.set_state(x)
    u = PlantInputs(speed_cmd_rps=20.0, drive_enabled=True, sol=DOWN)
    n_prev, a_max, t_max, p_max = 0.0, 0.0, 0.0, 0.0
    for _ in range(15):  # while the pressure is still low
        plant.step(u, 1e-3)
        a_max = max(a_max, (plant.motor_speed_rps - n_prev) / 1e-3)
        n_prev = plant.motor_speed_rps
    # 1000 rev/s^2 would need 2 pi J a = 75 N m: the torque limit, not the ramp, sets the acceleration
    a_expect = min(p.motor.accel_limit_rps2, 50.0 / (2.0 * math.pi * p.motor.inertia_kg_m2))
    assert a_max == pytest.approx(a_expect, rel=0.02)
    fast = Plant(PlantParams(), y0=p.cylinder.stroke_m)
    fast.set_state(x)
    n = []
    for _ in range(14):  # default 110 N m: the reference ramp rules, the PI loop follows it
        fast.step(u, 1e-3)
        n.append(fast.motor_speed_rps)
    assert (n[13] - n[3]) / 0.010 == pytest.approx(p.motor.accel_limit_rps2, rel=0.02)
    assert all(abs(nk - p.motor.accel_limit_rps2 * (k + 1) * 1e-3) < 0.3 for k, nk in enumerate(n))
    for _ in range(3000):
        plant.step(u, 1e-3)
        t_max = max(t_max, abs(plant.motor_torque_nm))
        p_max = max(p_max, plant.p0)
    assert t_max <= 50.0 + 1e-9
    p_limit = 50.0 * 2.0 * math.pi * p.motor.eta_hm / c.disp  # 12.9 MPa
    # above it the motor is pushed back into the pump's dead zone, where the outlet check closes and the
    # pump torque fades out (hydraulics.pump_torque): it stalls there, holding the pressure below the relief
    assert p_limit < p_max < c.p_rv
    assert plant.motor_speed_rps < c.n_dz
    assert plant.relief_flow_m3_s == 0.0


def test_drive_off_means_no_torque_and_the_motor_coasts() -> None:
    plant = Plant(PlantParams(), y0=0.1)
    _run(plant, PlantInputs(speed_cmd_rps=10.0, drive_enabled=True, sol=DOWN), 0.2)
    n0 = plant.motor_speed_rps
    plant.step(PlantInputs(speed_cmd_rps=10.0, drive_enabled=False, sol=DOWN), 1e-3)
    assert plant.motor_torque_nm == 0.0 and 0.9 * n0 < plant.motor_speed_rps < n0
    _run(plant, PlantInputs(drive_enabled=False, sol=DOWN), 1.0)
    assert plant.motor_speed_rps < 0.5 * n0


def test_fast_down_mass_balance_prefill_and_4dt_throttle() -> None:
    """Steady gravity fall: the cap chamber takes A1 v from the pump plus the prefill tank, the rod chamber
    pushes A2 v through the 4DT throttle, whose law gives p2 = (A2 v / k4)^2."""
    p = PlantParams()
    c = coefficients(p)
    plant = Plant(p, y0=0.005)
    _run(plant, PlantInputs(speed_cmd_rps=25.0, drive_enabled=True, sol=(True, False, True, True)), 1.5)
    v = plant.v
    assert 0.08 < v < 0.11  # spec: 90-100 mm/s
    assert plant.pump_flow_m3_s + plant.prefill_flow_m3_s == pytest.approx(c.a1 * v, rel=0.01)
    assert plant.prefill_flow_m3_s > plant.pump_flow_m3_s  # most of the cap volume comes from the tank
    assert plant.p2 == pytest.approx((c.a2 * v / c.k_4) ** 2, rel=0.02)
    assert plant.p1 < c.p_t
    # LuGre in steady sliding: z = g(v)/sigma0, F_f = g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2), plus B v
    g = p.friction.coulomb_n + (p.friction.static_n - p.friction.coulomb_n) * math.exp(
        -((v / p.friction.stribeck_velocity_m_s) ** 2))
    f_net = c.a1 * plant.p1 - c.a2 * plant.p2 + c.mg - p.friction.viscous_n_s_m * v
    assert f_net == pytest.approx(g, rel=0.02)


def test_workpiece_contact_force_and_indentation() -> None:
    p = _replace(PlantParams(), friction={"enabled": False}, workpiece={"enabled": True, "contact_y_m": 0.1})
    c = coefficients(p)
    plant = Plant(p, y0=0.1)
    _run(plant, PlantInputs(speed_cmd_rps=10.0, drive_enabled=True, sol=DOWN), 3.0)
    f_hyd = c.a1 * plant.p1 - c.a2 * plant.p2 + c.mg
    assert plant.p0 > c.p_rv  # pressing on the relief setting
    assert plant.contact_force_n == pytest.approx(f_hyd, rel=1e-3)
    assert plant.y - c.y_c == pytest.approx(plant.contact_force_n / c.k_w, rel=1e-3)


def test_top_end_stop_holds_the_slide_under_full_fast_up_pressure() -> None:
    p = PlantParams()
    c = coefficients(p)
    plant = Plant(p, y0=0.02)
    _run(plant, PlantInputs(speed_cmd_rps=30.0, drive_enabled=True, sol=(False, True, True, False)), 2.0)
    assert plant.p0 > c.p_rv and abs(plant.v) < 1e-4
    f_up = c.a2 * plant.p2 - c.a1 * plant.p1 - c.mg
    assert -plant.y == pytest.approx(f_up / c.k_es, rel=0.02)  # into the stop by force / stiffness


@pytest.mark.parametrize("kind", ["step", "sine", "random_walk"])
def test_disturbance_force(kind: str) -> None:
    p = _replace(PlantParams(), disturbance={"kind": kind, "amplitude_n": 2e3, "frequency_hz": 5.0,
                                             "start_s": 0.1})
    plant = Plant(p, y0=0.25, seed=3)
    f = []
    for _ in range(20000):
        plant.step(PlantInputs(), 1e-3)
        f.append(plant.disturbance_force_n)
    f_a = np.array(f)
    assert np.all(f_a[:99] == 0.0)  # nothing before start_s
    if kind == "step":
        assert np.all(f_a[101:] == 2e3)
    elif kind == "sine":
        t = (np.arange(f_a.size) + 1) * 1e-3 - 2.5e-4  # the force is the one of the last substep
        ref = 2e3 * np.sin(2 * np.pi * 5.0 * (t - 0.1))
        assert np.abs(f_a[200:] - ref[200:]).max() < 2e3 * 2 * np.pi * 5.0 * 2.5e-4 + 1.0
    else:  # Gauss-Markov: stationary std = amplitude, correlation time 1/(2 pi f)
        assert np.std(f_a[1000:]) == pytest.approx(2e3, rel=0.2)
        again = Plant(p, y0=0.25, seed=3)
        for _ in range(500):
            again.step(PlantInputs(), 1e-3)
        assert again.disturbance_force_n == f_a[499]  # seeded: reproducible


def test_position_transducer_resolution_and_noise() -> None:
    s = SensorParams()
    sens = PositionSensor.from_params(s, np.random.default_rng(0))
    x = np.array([sens.measure(0.1234567) for _ in range(20000)])
    steps = x / s.position_resolution_m
    assert np.allclose(steps, np.round(steps), atol=1e-6)
    expect = math.sqrt(s.position_noise_m**2 + s.position_resolution_m**2 / 12.0)
    assert np.std(x) == pytest.approx(expect, rel=0.1)
    assert abs(np.mean(x) - 0.1234567) < 0.5 * s.position_resolution_m
    ps = PressureSensor.from_params(s, np.random.default_rng(1))
    px = np.array([ps.measure(1e6) for _ in range(20000)])
    assert np.std(px) == pytest.approx(s.pressure_noise_pa, rel=0.05)


def test_solenoid_dead_time_then_spool_time_constant() -> None:
    node = ValveNode(ValveNodeParams(switch_delay_s=0.01))
    p = PlantParams()
    plant = Plant(p, y0=0.25)
    t = 0.0
    out = []
    for k in range(60):
        t = k * 1e-3
        node.command(t, DOWN)
        sol = node.update(t)
        plant.step(PlantInputs(sol=sol), 1e-3)
        out.append(plant.spool[0])
    assert out[9] == 0.0 and out[11] > 0.0  # nothing moves for 10 ms
    tau = p.valves.tau_on_s
    # 1 - exp(-(t - delay)/tau) at the end of the 40th period after the delay
    assert out[49] == pytest.approx(1.0 - math.exp(-0.040 / tau), abs=0.01)


def test_default_plant_differs_from_the_controllers_nominal_model() -> None:
    """Spec 4.1: same geometry and mass, friction 20 % low in the controller, constant beta_e there against
    the aerated beta(p) here, lumped leakage there against pump + cylinder leakage here."""
    from pchps_daemon.evaluation.plant_bench import nominal_mismatch

    r = {k: v["ratio"] for k, v in nominal_mismatch().items()}
    for k in ("mass_kg", "area_cap_m2", "area_rod_m2", "pump_displacement_m3_rev"):
        assert r[k] == pytest.approx(1.0, rel=1e-3), k
    assert r["coulomb_n"] == pytest.approx(1.25) and r["static_n"] == pytest.approx(1.25)
    assert r["bulk_modulus_at_0.3MPa_pa"] < 0.7 < 1.1 < r["bulk_modulus_at_10MPa_pa"]
