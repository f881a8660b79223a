"""Contract shared by every controller: registry, bumpless start, limits, anti-windup, telemetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_control_designplant import NOM, TS, DesignPlantParams, simulate

from pchps_daemon.core.control import (
    AIRC,
    AIRC_PRESETS,
    CONTROLLERS,
    PID,
    PIDFF,
    AIRCGains,
    CommandLimits,
    ControlInput,
    NominalModel,
    PIDFFGains,
    PIDGains,
    make_controller,
)
from pchps_daemon.core.params import describe
from pchps_daemon.core.trajectory import SCurveLimits

NAMES = ("pid", "pidff", "airc")


def _rest_input(y: float = 0.27) -> ControlInput:
    # slide held by the counterbalance valve: p2 = 1.2 MPa, A1 p1 + m g = A2 p2
    p2 = 1.2e6
    p1 = (NOM.area_rod * p2 - NOM.mass * 9.81) / NOM.area_cap
    return ControlInput(y=y, p1=p1, p2=p2, ref_pos=y)


def test_registry_names_and_classes() -> None:
    assert dict(CONTROLLERS) == {"pid": PID, "pidff": PIDFF, "airc": AIRC}
    for name in NAMES:
        c = make_controller(name, None, NOM, CommandLimits(), TS)
        assert c.name == name
        assert type(c) is CONTROLLERS[name]


def test_unknown_name_lists_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match=r"airc, pid, pidff"):
        make_controller("lqr", None, NOM, CommandLimits(), TS)


def test_presets_by_name_and_wrong_gain_types() -> None:
    c = make_controller("airc", "paper", NOM, CommandLimits(), TS)
    assert c.gains is AIRC_PRESETS["paper"]
    with pytest.raises(ValueError, match="paper, spec, stiff"):
        make_controller("airc", "fast", NOM, CommandLimits(), TS)
    with pytest.raises(TypeError):
        make_controller("pid", "spec", NOM, CommandLimits(), TS)
    with pytest.raises(TypeError, match="AIRCGains"):
        make_controller("airc", PIDGains(), NOM, CommandLimits(), TS)
    with pytest.raises(TypeError, match="PIDFFGains"):
        make_controller("pidff", PIDGains(), NOM, CommandLimits(), TS)
    assert isinstance(make_controller("pidff", PIDFFGains(kp=1e4), NOM, CommandLimits(), TS), PIDFF)


def test_invalid_limits_and_period() -> None:
    with pytest.raises(ValueError):
        CommandLimits(u_min=10.0, u_max=5.0)
    with pytest.raises(ValueError):
        make_controller("pid", None, NOM, CommandLimits(), 0.0)
    with pytest.raises(ValueError, match="theta1_0"):
        AIRCGains(theta1_0=1e6)


def test_every_parameter_is_declared_with_a_unit() -> None:
    for cls in (NominalModel, CommandLimits, PIDGains, PIDFFGains, AIRCGains):
        rows = describe(cls)
        assert rows
        for r in rows:
            assert r["unit"] is not None, r["name"]
            assert r["doc"], r["name"]


@pytest.mark.parametrize("name", NAMES)
def test_step_before_start_raises(name: str) -> None:
    c = make_controller(name, None, NOM, CommandLimits(), TS)
    with pytest.raises(RuntimeError, match="start"):
        c.step(_rest_input())


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("u_prev", [0.0, 1.7, 6.0])
def test_bumpless_start_first_output_is_u_prev(name: str, u_prev: float) -> None:
    c = make_controller(name, None, NOM, CommandLimits(), TS)
    inp = _rest_input()
    inp.ref_pos = 0.27 + 3e-6  # a few um off: a jumping controller would show it
    c.start(inp, u_prev)
    u0 = c.step(inp)
    assert u0 == pytest.approx(u_prev, abs=1e-9)
    u1 = c.step(inp)
    assert abs(u1 - u0) < 0.5  # no kick on the second period either


@pytest.mark.parametrize("name", NAMES)
def test_bumpless_start_in_closed_loop(name: str) -> None:
    """Entering with u_prev = 4 rev/s on a plant at rest: the first command is 4, no jump over 1 rev/s."""
    r = simulate(name, travel=0.002, hold_s=0.3, u_prev=4.0)
    assert r.u[0] == pytest.approx(4.0)
    assert np.max(np.abs(np.diff(r.u[:50]))) <= 1.0 + 1e-9  # the slew limit, never a step


@pytest.mark.parametrize("name", NAMES)
def test_telemetry_is_one_dict_with_documented_keys(name: str) -> None:
    c = make_controller(name, None, NOM, CommandLimits(), TS)
    t0 = c.telemetry()
    assert set(t0) == set(type(c).TELEMETRY_KEYS)  # type: ignore[attr-defined]
    inp = _rest_input()
    c.start(inp, 0.0)
    for k in range(20):
        inp.ref_pos = 0.27 + 1e-6 * k
        u = c.step(inp)
        t = c.telemetry()
        assert t is t0
        assert t["u"] == u
        assert all(math.isfinite(v) for v in t.values())
    assert set(t0) == set(type(c).TELEMETRY_KEYS)  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("ulim", [CommandLimits(), CommandLimits(u_min=-33.3, u_max=33.3, slew=500.0)])
def test_output_stays_in_limits_and_slew(name: str, ulim: CommandLimits) -> None:
    rng = np.random.default_rng(3)
    c = make_controller(name, None, NOM, ulim, TS)
    inp = _rest_input()
    c.start(inp, 0.0)
    u_last = 0.0
    for _ in range(3000):
        inp.y = 0.27 + rng.normal(0, 2e-3)
        inp.p1 = rng.uniform(-0.1e6, 20e6)
        inp.p2 = rng.uniform(-0.1e6, 20e6)
        inp.ref_pos = 0.27 + rng.normal(0, 5e-3)
        inp.ref_vel = rng.normal(0, 0.02)
        inp.ref_acc = rng.normal(0, 0.02)
        inp.ref_jerk = rng.normal(0, 0.02)
        u = c.step(inp)
        assert ulim.u_min <= u <= ulim.u_max
        assert abs(u - u_last) <= ulim.slew * TS * (1 + 1e-12)
        u_last = u


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_input_holds_output_and_state(name: str) -> None:
    c = make_controller(name, None, NOM, CommandLimits(), TS)
    inp = _rest_input()
    inp.ref_pos = 0.2701
    c.start(inp, 0.0)
    u = 0.0
    for _ in range(10):
        u = c.step(inp)
    inp.y = math.nan
    assert c.step(inp) == u
    assert c.telemetry()["input_ok"] == 0.0
    inp.y = 0.27
    u2 = c.step(inp)
    assert math.isfinite(u2)
    assert c.telemetry()["input_ok"] == 1.0
    assert all(math.isfinite(v) for v in c.telemetry().values())


def _long_saturation_run(name: str, gains: object | None = None) -> tuple[np.ndarray, float]:
    """|u| <= 3 rev/s (about 3.3 mm/s) against a 10 mm/s S-curve: seconds at u_max, then the catch-up. (A
    4-quadrant pump, so that an overshoot could be pulled back and the test measures windup, not the
    one-quadrant creep.) Returns the position trace and the target."""
    ulim = CommandLimits(u_min=-3.0, u_max=3.0)
    r = simulate(name, gains, travel=0.010, hold_s=2.5, ulim=ulim, limits=SCurveLimits(10e-3, 10e-3, 10e-3),
                 prm=DesignPlantParams(check_valve=False))
    sat_hi = r.u >= ulim.u_max
    assert sat_hi.sum() > 1500  # more than 1.5 s pinned at u_max
    return r.y, float(r.ref[-1])


@pytest.mark.parametrize("name", NAMES)
def test_no_windup_overshoot_after_long_saturation(name: str) -> None:
    y, target = _long_saturation_run(name)
    over = np.max(y - target)
    # a wound-up integrator over 1.5 s of saturation would carry the slide millimetres past the target;
    # 0.1 mm leaves room for the ordinary transient of a loop that stops integrating while saturated
    assert over < 0.1e-3, f"overshoot {over * 1e3:.3f} mm"


def test_airc_spec_anti_windup_alone_overshoots() -> None:
    """The reason for the hold-off: with the spec's conditional integration only, the same run overshoots."""
    y, target = _long_saturation_run("airc", AIRC_PRESETS["spec"])
    assert np.max(y - target) > 0.15e-3


@pytest.mark.parametrize("name", [
    "pid", "pidff",
    pytest.param("airc", marks=pytest.mark.xfail(strict=True, reason="after the catch-up the AIRC hunts "
                                                 "+-0.03 mm with a ~1.2 s period (RISE beta sgn term against "
                                                 "stick-slip), decaying; not windup (overshoot is 0.07 mm)")),
])
def test_settles_after_long_saturation(name: str) -> None:
    y, target = _long_saturation_run(name)
    # within 0.02 mm at most 1 s after the slide first reaches the target
    k_reach = int(np.argmax(y >= target - 0.02e-3))
    assert k_reach > 0
    assert np.max(np.abs(y[k_reach + 1000:] - target)) < 0.02e-3


def _blocked_run(name: str, n: int) -> tuple[list[float], list[dict[str, float]]]:
    """The slide does not move (measurements frozen) while the reference runs away: the raw command
    saturates at u_max, and nothing that integrates may keep integrating."""
    c = make_controller(name, None, NOM, CommandLimits(u_max=5.0), TS)
    inp = _rest_input()
    c.start(inp, 0.0)
    us, tels = [], []
    for k in range(n):
        inp.ref_pos = 0.27 + 0.01 * k * TS
        inp.ref_vel = 0.01
        us.append(c.step(inp))
        tels.append(dict(c.telemetry()))
    return us, tels


@pytest.mark.parametrize("name", ["pid", "pidff"])
def test_pid_integrator_frozen_while_saturated(name: str) -> None:
    us, tels = _blocked_run(name, 1500)
    sat = [k for k in range(len(us)) if tels[k]["saturated"] and us[k] == 5.0]
    assert len(sat) > 1000
    first = sat[0]
    # from the first saturated period on, the integral term never grows again
    i_vals = [tels[k]["i_term"] for k in range(first, len(us))]
    assert max(i_vals) <= i_vals[0] + 1e-12


def test_airc_rise_and_adaptation_frozen_while_saturated() -> None:
    us, tels = _blocked_run("airc", 1500)
    sat = [k for k in range(len(us)) if tels[k]["saturated"] and us[k] == 5.0]
    assert len(sat) > 1000
    first = sat[0]
    is_vals = [tels[k]["alpha2s2"] for k in range(first, len(us))]
    assert max(is_vals) <= is_vals[0] + 1e-12
    for key in ("theta1", "theta2", "theta3"):
        vals = {tels[k][key] for k in sat}
        assert len(vals) == 1, key


@pytest.mark.parametrize("bumpless", [True, False])
def test_airc_eso_start_sees_no_phantom_velocity(bumpless: bool) -> None:
    """A slide at rest whose measured force does not balance the model (friction holds 1.5 kN): with the ESO
    disturbance started where the model acceleration is zero, v_hat stays put; started at 0, the observer
    believes the slide accelerates and v_hat runs off for tens of milliseconds."""
    c = make_controller("airc", AIRCGains(eso_bumpless=bumpless), NOM, CommandLimits(), TS)
    inp = _rest_input()
    inp.p2 += 1500.0 / NOM.area_rod  # 1.5 kN more upward force than weight: held by static friction
    c.start(inp, 0.0)
    vmax = 0.0
    for _ in range(30):
        c.step(inp)
        vmax = max(vmax, abs(c.telemetry()["v_hat"]))
    if bumpless:
        assert vmax < 1e-6
    else:
        assert vmax > 1e-3  # > 1 mm/s of phantom velocity


def test_airc_dead_zone_inverse_adds_n_dz_while_the_reference_moves() -> None:
    inp = _rest_input()
    inp.ref_vel = 5e-3
    ua = []
    for on in (False, True):
        c = make_controller("airc", AIRCGains(dead_zone_inverse=on), NOM, CommandLimits(), TS)
        c.start(inp, 0.0)
        c.step(inp)
        ua.append(c.telemetry()["ua"])
    assert ua[1] - ua[0] == pytest.approx(NOM.pump_dead_zone * math.tanh(5e-3 / 2e-4), rel=1e-9)
