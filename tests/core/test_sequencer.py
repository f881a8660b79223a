"""The stage machine follows the paper's cycle and only the transitions in its table."""

from __future__ import annotations

import pytest

from pchps_daemon.core.model import STAGE_VALVES, Stage
from pchps_daemon.core.sequencer import TRANSITIONS, Mode, Sequencer, Setpoint
from pchps_daemon.settings import CycleSettings

TS = 0.001


def drive_through(seq: Sequencer) -> list[Stage]:
    """Feed an idealised slide: fast stages move it, closed-loop stages follow the reference."""
    sp = Setpoint()
    y, v, p1, t = 0.005, 0.0, 0.3e6, 0.0
    seen = [seq.stage]
    for _ in range(60000):
        t += TS
        seq.step(t, y, v, p1, sp, TS)
        if seq.stage is not seen[-1]:
            seen.append(seq.stage)
        if seq.stage is Stage.FAST_DOWN:
            v = 0.09
        elif seq.stage is Stage.TRANSFER:
            v = sp.speed_rps * 2.2e-5 / 0.0201  # pump displacement over cap area
        elif seq.stage in (Stage.SLOW_DOWN, Stage.HOLD):
            v = sp.ref[1]
            y = sp.ref[0] - v * TS
        elif seq.stage is Stage.DECOMPRESS:
            v, p1 = 0.0, max(0.0, p1 - 5e6 * TS)
        elif seq.stage is Stage.FAST_UP:
            v = -0.06
        else:
            v = 0.0
        y += v * TS
        if seq.stage is Stage.IDLE and len(seen) > 1:
            break
    return seen


def test_full_cycle_in_order() -> None:
    seq = Sequencer(CycleSettings())
    assert seq.start_cycle(0.0) == ""
    seen = drive_through(seq)
    assert seen == [Stage.FAST_DOWN, Stage.TRANSFER, Stage.SLOW_DOWN, Stage.HOLD, Stage.DECOMPRESS,
                    Stage.FAST_UP, Stage.IDLE]
    assert seq.cycles_done == 1
    assert seq.target_m == pytest.approx(0.27 + 0.020)


def test_valves_and_modes_per_stage() -> None:
    seq = Sequencer(CycleSettings())
    sp = Setpoint()
    seq.step(0.0, 0.005, 0.0, 0.0, sp, TS)
    assert sp.mode is Mode.SAFE and not any(sp.valves.as_tuple())
    seq.start_cycle(0.0)
    seq.step(0.001, 0.005, 0.0, 0.0, sp, TS)
    assert sp.valves == STAGE_VALVES[Stage.FAST_DOWN] and sp.valves.as_tuple() == (True, False, True, True)
    assert sp.mode is Mode.OPEN_LOOP and sp.speed_rps > 0


def test_start_refused_unless_idle_and_bad_condition() -> None:
    seq = Sequencer(CycleSettings())
    assert "condition 7" in seq.start_cycle(0.0, 7)
    assert seq.start_cycle(0.0, 2) == ""
    assert "only start in idle" in seq.start_cycle(0.1)


def test_stop_ramps_then_valves_off() -> None:
    seq = Sequencer(CycleSettings())
    sp = Setpoint()
    seq.start_cycle(0.0)
    seq.step(0.001, 0.01, 0.05, 0.0, sp, TS)
    seq.stop(0.002, 20.0)
    seq.step(0.003, 0.01, 0.05, 0.0, sp, TS)
    assert seq.stage is Stage.STOPPING and 0 < sp.speed_rps < 20.0 and sp.valves.sol1
    t = 0.003
    while seq.stage is Stage.STOPPING:
        t += TS
        seq.step(t, 0.01, 0.0, 0.0, sp, TS)
    assert seq.stage is Stage.IDLE and sp.speed_rps == 0.0 and not any(sp.valves.as_tuple())
    assert t < 0.2


def test_transition_table_is_enforced() -> None:
    seq = Sequencer(CycleSettings())
    assert (Stage.IDLE, Stage.HOLD) not in TRANSITIONS
    with pytest.raises(RuntimeError, match="not in the table"):
        seq._enter(Stage.HOLD, 0.0)


def _return_from(seq: Sequencer, y: float) -> list[Stage]:
    """Drive an idealised slide from ``y`` through a return stroke; the stages seen."""
    sp = Setpoint()
    p1, t, seen = 2e6, 0.0, [seq.stage]
    for _ in range(20000):
        t += TS
        seq.step(t, y, 0.0, p1, sp, TS)
        if seq.stage is not seen[-1]:
            seen.append(seq.stage)
        if seq.stage is Stage.DECOMPRESS:
            assert sp.mode is Mode.OPEN_LOOP and sp.speed_rps == 0.0
            p1 = max(0.0, p1 - 5e6 * TS)
        elif seq.stage is Stage.FAST_UP:
            assert sp.valves == STAGE_VALVES[Stage.FAST_UP] and sp.speed_rps > 0
            y -= 0.06 * TS
        elif seq.stage is Stage.IDLE:
            break
    return seen


def test_return_stroke_goes_to_the_top_and_counts_no_cycle() -> None:
    cfg = CycleSettings()
    seq = Sequencer(cfg)
    assert seq.start_return(0.0, 0.2) == ""
    assert seq.returning and seq.stage is Stage.DECOMPRESS
    assert _return_from(seq, 0.2) == [Stage.DECOMPRESS, Stage.FAST_UP, Stage.IDLE]
    assert seq.cycles_done == 0 and not seq.returning
    assert seq.start_cycle(0.0) == ""  # a cycle after it counts as usual
    drive_through(seq)
    assert seq.cycles_done == 1


def test_return_stroke_refused_at_the_top_and_unless_idle() -> None:
    cfg = CycleSettings()
    seq = Sequencer(cfg)
    assert "nothing to return" in seq.start_return(0.0, cfg.top_m)
    assert seq.stage is Stage.IDLE and not seq.returning
    seq.start_cycle(0.0)
    assert "only start in idle" in seq.start_return(0.0, 0.2)


def test_an_aborted_return_stroke_leaves_no_return_pending() -> None:
    seq = Sequencer(CycleSettings())
    seq.start_return(0.0, 0.2)
    seq.abort(0.01)
    assert seq.stage is Stage.IDLE and not seq.returning
    assert seq.start_cycle(0.02) == ""
    drive_through(seq)
    assert seq.cycles_done == 1  # the cycle after an aborted return is counted
