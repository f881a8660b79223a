"""The offline Table 1 runner: figures from a trace, one stroke on the truth plant, cycles, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pchps_daemon.evaluation.experiment import (
    METRIC_KEYS,
    controller_for,
    eval_plant,
    metrics,
    run_offline,
    run_stroke,
)
from pchps_daemon.settings import DaemonConfig


def _short_cfg(hold_s: float = 0.6) -> DaemonConfig:
    """Custom 3 mm S-curve at 5 mm/s, short hold: a fast stroke on the real truth plant."""
    cfg = DaemonConfig()
    cyc = dataclasses.replace(cfg.cycle, condition=0, custom_travel_m=0.003, hold_time_s=hold_s)
    return dataclasses.replace(cfg, cycle=cyc)


def test_metrics_of_a_known_trace() -> None:
    ts = 1e-3
    t = np.arange(0.0, 3.0, ts)
    t_motion = 1.0
    target = 0.01
    ref = np.where(t < t_motion, target * t / t_motion, target)
    y = ref.copy()
    y[200] += 0.1e-3  # 0.1 mm spike in motion
    y[t >= t_motion] = target + 3e-6  # 3 um inside the band after the move
    y[1500] = target + 0.02e-3  # one excursion out of the band 0.5 s after the move
    p1 = np.full_like(t, 0.3e6)
    p1[10] = 1.1e6
    sat = (t < 0.3).astype(float)
    m = metrics(t, ref, y, p1, sat, t_motion, target)
    assert set(m) == set(METRIC_KEYS)
    assert m["max_tracking_error_mm"] == pytest.approx(0.1, rel=1e-9)
    assert m["rms_tracking_error_mm"] == pytest.approx(0.1 / np.sqrt(1000), rel=1e-6)
    assert m["final_error_mm"] == pytest.approx(0.003, rel=1e-6)
    assert m["overshoot_mm"] == pytest.approx(0.02, rel=1e-6)
    assert m["settling_time_s"] == pytest.approx(0.501, abs=1e-9)
    assert m["peak_p1_mpa"] == pytest.approx(1.1)
    assert m["saturated_fraction"] == pytest.approx(0.1, abs=1e-3)
    y[-1] = target + 1e-5  # out of the band at the very end: never settled
    assert metrics(t, ref, y, p1, sat, t_motion, target)["settling_time_s"] is None
    with pytest.raises(ValueError, match="empty"):
        metrics(t[:0], ref[:0], y[:0], p1[:0], sat[:0], t_motion, target)


@pytest.mark.parametrize("name", ["pid", "pidff", "airc"])
def test_one_stroke_on_the_truth_plant_tracks_and_stops(name: str) -> None:
    cfg = _short_cfg()
    m, tr = run_stroke(controller_for(cfg, name), 0, eval_plant(), cfg, seed=1, keep_trace=True)
    assert tr is not None
    assert tr.target == pytest.approx(cfg.cycle.slow_down_start_m + 0.003)
    assert tr.ref[-1] == pytest.approx(tr.target)
    # a working loop follows a 3 mm move within a fraction of a millimetre and ends near the target
    assert m["max_tracking_error_mm"] is not None and m["max_tracking_error_mm"] < 0.3
    assert m["final_error_mm"] is not None and m["final_error_mm"] < 0.3
    assert np.all(tr.u >= cfg.control.u_min_rps) and np.all(tr.u <= cfg.control.u_max_rps)


def test_stroke_is_deterministic_and_seed_dependent() -> None:
    cfg = _short_cfg(0.3)
    a, _ = run_stroke(controller_for(cfg, "pidff"), 0, eval_plant(), cfg, seed=1)
    b, _ = run_stroke(controller_for(cfg, "pidff"), 0, eval_plant(), cfg, seed=1)
    c, _ = run_stroke(controller_for(cfg, "pidff"), 0, eval_plant(), cfg, seed=2)
    assert a == b
    assert a != c


def test_cycles_carry_the_airc_estimates_over() -> None:
    cfg = _short_cfg(0.3)
    ctl = controller_for(cfg, "airc")
    run_stroke(ctl, 0, eval_plant(), cfg, seed=1)
    th_after_1 = ctl.theta[0]  # type: ignore[attr-defined]
    th0 = cfg.control.airc.theta1_0
    one_step = cfg.control.airc.rate_limit1 * th0 * cfg.loop.period_s
    assert abs(th_after_1 - th0) > 10 * one_step  # the first stroke moved theta1
    _, tr = run_stroke(ctl, 0, eval_plant(), cfg, seed=2, keep_trace=True)
    assert tr is not None
    # the second stroke starts where the first left theta1, not at theta1_0
    assert abs(tr.telemetry["theta1"][0] - th_after_1) <= one_step * (1 + 1e-9)
    res = run_offline("airc", 0, eval_plant(), cfg, cycles=2, keep_trace=True)
    assert [r.cycle for r in res] == [1, 2]
    assert res[0].trace is None and res[1].trace is not None
    with pytest.raises(ValueError, match="cycles"):
        run_offline("airc", 0, eval_plant(), cfg, cycles=0)


def test_plant_period_must_match_the_loop() -> None:
    cfg = _short_cfg(0.3)
    pc = dataclasses.replace(eval_plant(), period_s=0.002)
    with pytest.raises(ValueError, match="period"):
        run_stroke(controller_for(cfg, "pid"), 0, pc, cfg, seed=1)


def test_hold_compliance_limit_is_the_cap_oil_spring() -> None:
    from pchps_daemon.evaluation.experiment import hold_compliance_limit_mm, with_disturbance

    cfg = DaemonConfig()
    sine = hold_compliance_limit_mm(eval_plant(), cfg, 4)
    # 500 N on (V01 + A1 y) / (beta A1^2): tens of micrometres at low pressure, aerated oil
    assert 0.005 < sine < 0.05
    assert hold_compliance_limit_mm(with_disturbance(eval_plant(), "none"), cfg, 4) == 0.0
    with pytest.raises(ValueError, match="sine, random_walk, none"):
        with_disturbance(eval_plant(), "gust")
