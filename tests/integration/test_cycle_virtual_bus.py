"""A whole press cycle, daemon and virtual press talking only CAN frames on the virtual bus."""

from __future__ import annotations

import numpy as np
import pytest

from pchps_daemon.core.model import Stage
from pchps_daemon.evaluation.cycle_report import COL, stage_table
from pchps_daemon.runtime.simulated import SimulatedBench
from pchps_daemon.settings import DaemonConfig


@pytest.fixture(scope="module")
def cycle() -> tuple[np.ndarray, SimulatedBench]:
    bench = SimulatedBench(DaemonConfig())
    with bench:
        bench.prepare()
        rows = bench.run_cycle(1, timeout=60.0)
    return rows, bench


def test_stages_happen_in_order(cycle: tuple[np.ndarray, SimulatedBench]) -> None:
    rows, bench = cycle
    stages = rows[:, COL["stage"]].astype(int)
    order = [int(s) for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]]
    assert order == [Stage.FAST_DOWN, Stage.TRANSFER, Stage.SLOW_DOWN, Stage.HOLD, Stage.DECOMPRESS,
                     Stage.FAST_UP, Stage.IDLE]
    assert not bench.daemon.core.sup.latched, [f.message for f in bench.daemon.core.sup.latched.values()]


def test_press_ends_where_it_should(cycle: tuple[np.ndarray, SimulatedBench]) -> None:
    rows, bench = cycle
    cfg = bench.daemon.cfg
    table = {r["stage"]: r for r in stage_table(rows, cfg, bench.daemon.core.seq.target_m)}
    # slow-down tracks the S-curve and hold ends on the target (generous bounds: real-time threads in CI)
    assert table["slow_down"]["max_tracking_error_mm"] < 0.5
    assert abs(table["hold"]["final_position_error_mm"]) < 0.05
    assert table["slow_down"]["duration_s"] == pytest.approx(6.0, abs=0.3)
    # and the slide is back at the top, parked
    assert rows[-1, COL["y"]] <= cfg.cycle.top_m + 0.002
    assert bench.daemon.core.seq.stage is Stage.IDLE


def test_no_frames_were_rejected(cycle: tuple[np.ndarray, SimulatedBench]) -> None:
    _, bench = cycle
    assert bench.daemon.meas.frames_rejected == 0, bench.daemon.link.rejected
    assert bench.press.press.rx_rejected == 0
