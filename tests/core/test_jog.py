"""The JOG stage of the sequencer, by plain function calls (no bus, no clock)."""

from __future__ import annotations

import pytest

from pchps_daemon.core.model import Stage
from pchps_daemon.core.sequencer import JOG_DOWN_VALVES, JOG_UP_VALVES, JogRequest, Mode, Sequencer, Setpoint
from pchps_daemon.settings import DaemonConfig

CFG = DaemonConfig()
DT = 0.001


def run(seq: Sequencer, sp: Setpoint, t: float, y: float, seconds: float, renew: bool = True,
        move: bool = True, dead_zone_rps: float = 0.0) -> tuple[float, float]:
    """Integrate y with the commanded slide speed (ideal plant, optional pump dead zone); returns (t, y)."""
    for _ in range(round(seconds / DT)):
        t += DT
        if renew and seq.stage is Stage.JOG:
            seq.renew_jog(t, CFG.jog.lease_s)
        seq.step(t, y, 0.0, 0.0, sp, DT)
        if move and seq.stage in (Stage.JOG, Stage.STOPPING) and sp.mode is Mode.OPEN_LOOP:
            model = CFG.control.model
            area = model.area_cap if seq.jog_dir > 0 else model.area_rod
            u = sp.speed_rps if sp.speed_rps > dead_zone_rps else 0.0
            y += seq.jog_dir * u * model.pump_displacement / area * DT
    return t, y


def test_jog_down_by_a_distance_ramps_cruises_and_brakes_onto_its_end() -> None:
    seq, sp = Sequencer(CFG.cycle), Setpoint()
    ok, msg = seq.start_jog(0.0, 0.1, JogRequest(1, 0.008, 0.02), CFG)
    assert ok and "jog down at 8 mm/s" in msg and "120.000 mm" in msg
    speeds = []
    t, y = 0.0, 0.1
    for _ in range(20):
        t, y = run(seq, sp, t, y, 0.25)
        speeds.append(seq.jog_v)
        assert sp.valves in (JOG_DOWN_VALVES,) or seq.stage is not Stage.JOG
        if seq.stage is Stage.IDLE:
            break
    assert seq.stage is Stage.IDLE and seq.jog_end_reason.startswith("arrived")
    assert max(speeds) == pytest.approx(0.008)
    assert y == pytest.approx(0.12, abs=CFG.jog.arrive_tolerance_m + 1e-4)


def test_jog_speed_is_capped_at_the_reduced_speed() -> None:
    seq = Sequencer(CFG.cycle)
    ok, msg = seq.start_jog(0.0, 0.1, JogRequest(-1, 1.0), CFG)
    assert ok and seq.jog_speed_m_s == CFG.jog.speed_max_m_s and "capped from 1000 mm/s" in msg


def test_jog_up_stops_inside_the_soft_limit_and_is_refused_there() -> None:
    seq, sp = Sequencer(CFG.cycle), Setpoint()
    ok, _ = seq.start_jog(0.0, 0.01, JogRequest(-1, 0.01), CFG)
    assert ok
    t, y = run(seq, sp, 0.0, 0.01, 4.0)
    assert sp.valves is not JOG_UP_VALVES or seq.stage is Stage.IDLE
    assert seq.stage is Stage.IDLE
    limit = CFG.limits.soft_min_m + CFG.jog.limit_margin_m
    assert limit - 1e-4 <= y <= limit + CFG.jog.arrive_tolerance_m + 1e-4
    ok, why = seq.start_jog(t, y, JogRequest(-1), CFG)
    assert not ok and "top soft limit" in why
    ok, _ = seq.start_jog(t, y, JogRequest(1, None, 0.001), CFG)  # the other way is fine
    assert ok


def test_no_renewal_stops_the_jog_after_the_lease_and_flags_it() -> None:
    seq, sp = Sequencer(CFG.cycle), Setpoint()
    seq.start_jog(0.0, 0.1, JogRequest(1), CFG)
    t, _ = run(seq, sp, 0.0, 0.1, CFG.jog.lease_s - 0.01, renew=False)
    assert seq.stage is Stage.JOG and not seq.jog_expired
    t, _ = run(seq, sp, t, 0.1, 0.02, renew=False, move=False)
    assert seq.stage is Stage.STOPPING and seq.jog_expired and seq.jog_end_reason.startswith("lease expired")
    ok, why = seq.renew_jog(t, CFG.jog.lease_s)
    assert not ok and "lease expired" in why
    run(seq, sp, t, 0.1, 0.5, renew=False, move=False)
    assert seq.stage is Stage.IDLE and sp.speed_rps == 0.0


def test_release_ramps_down_on_the_jog_valves_then_idles() -> None:
    seq, sp = Sequencer(CFG.cycle), Setpoint()
    seq.start_jog(0.0, 0.1, JogRequest(-1, 0.01), CFG)
    t, y = run(seq, sp, 0.0, 0.1, 0.5)
    u0 = sp.speed_rps
    assert u0 > 0
    seq.end_jog(t, "released by the operator")
    seq.step(t + DT, y, 0.0, 0.0, sp, DT)
    assert seq.stage is Stage.STOPPING and sp.valves == JOG_UP_VALVES and 0 < sp.speed_rps <= u0
    run(seq, sp, t + DT, y, 0.5, renew=False)
    assert seq.stage is Stage.IDLE and not seq.jog_expired


@pytest.mark.parametrize("req, words", [
    (JogRequest(0), "direction 0"),
    (JogRequest(1, -0.001), "speed"),
    (JogRequest(1, float("nan")), "speed"),
    (JogRequest(1, None, 0.0), "distance"),
])
def test_bad_jog_requests_are_refused(req: JogRequest, words: str) -> None:
    seq = Sequencer(CFG.cycle)
    ok, why = seq.start_jog(0.0, 0.1, req, CFG)
    assert not ok and words in why and seq.stage is Stage.IDLE


def test_jog_only_from_idle() -> None:
    seq = Sequencer(CFG.cycle)
    seq.start_cycle(0.0)
    ok, why = seq.start_jog(0.0, 0.1, JogRequest(1), CFG)
    assert not ok and "only start in idle" in why


def test_a_pump_dead_zone_does_not_stall_the_jog_short_of_its_end() -> None:
    """Braking towards the end would ask for less than the pump's dead zone; the creep speed keeps it going."""
    dz = CFG.control.model.pump_dead_zone * 2.5  # the press's dead zone well above what the model knows
    for direction in (1, -1):
        seq, sp = Sequencer(CFG.cycle), Setpoint()
        ok, _ = seq.start_jog(0.0, 0.1, JogRequest(direction, 0.005, 0.004), CFG)
        assert ok
        _, y = run(seq, sp, 0.0, 0.1, 5.0, dead_zone_rps=dz)
        assert seq.stage is Stage.IDLE and seq.jog_end_reason.startswith("arrived"), seq.jog_end_reason
        assert abs(y - (0.1 + direction * 0.004)) <= CFG.jog.arrive_tolerance_m + 1e-4
