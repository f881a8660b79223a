"""The section probe behind ``pchps bench loop --sections``: it times the daemon's real cycle, and its
analysis tells the same work done slower from more work done."""

from __future__ import annotations

import numpy as np
import pytest

from pchps_daemon.evaluation.loop_sections import SECTIONS, SectionProbe, analyse_sections, p50_by_second
from pchps_daemon.runtime.simulated import SimulatedBench

BASE = np.array([10.0, 1.5, 14.0, 10.0, 8.0, 1.0, 3.0])  # us per section, in SECTIONS order


def _cycles(n: int, rng: np.random.Generator) -> np.ndarray:
    return BASE * rng.uniform(0.95, 1.05, size=(n, len(SECTIONS)))


def test_a_machine_slowdown_slows_every_section_alike() -> None:
    rng = np.random.default_rng(1)
    rows = _cycles(10000, rng)
    rows[::100] *= 2.5  # 1 % of cycles: everything 2.5x slower
    r = analyse_sections(rows, rows.sum(axis=1))
    assert r["slow_cycles"] == 100
    assert r["compute_ratio"] == pytest.approx(2.5, rel=0.05)
    assert all(v == pytest.approx(2.5, rel=0.06) for v in r["slow_median_ratio"].values())
    assert r["fixed_work_slowed"]["slow_cycles"] == 1.0
    assert r["fixed_work_slowed"]["all_cycles"] == pytest.approx(0.01)


def test_more_work_in_one_section_is_named() -> None:
    rng = np.random.default_rng(2)
    rows = _cycles(10000, rng)
    drain = SECTIONS.index("drain")
    rows[::100, drain] += 60.0  # 1 % of cycles drain a burst of frames
    r = analyse_sections(rows, rows.sum(axis=1))
    assert r["largest_excess"]["drain"] == 100
    assert r["slow_median_ratio"]["drain"] > 4
    assert all(v == pytest.approx(1.0, abs=0.06) for k, v in r["slow_median_ratio"].items() if k != "drain")
    assert r["fixed_work_slowed"]["slow_cycles"] == 0.0


def test_analysis_refuses_rows_that_do_not_match_the_cycles() -> None:
    with pytest.raises(ValueError, match="one row of 7 sections per cycle"):
        analyse_sections(np.zeros((10, 3)), np.zeros(10))
    with pytest.raises(ValueError):
        analyse_sections(np.zeros((0, len(SECTIONS))), np.zeros(0))


def test_p50_by_second_shows_a_slow_phase() -> None:
    flat = np.full(5000, 50.0)
    assert p50_by_second(flat, 1000) == {"min": 50.0, "median": 50.0, "max": 50.0, "seconds": 5}
    stepped = flat.copy()
    stepped[2000:3000] = 100.0
    assert p50_by_second(stepped[:4500], 1000) == {"min": 50.0, "median": 50.0, "max": 100.0, "seconds": 4}
    assert p50_by_second(flat[:999], 1000)["seconds"] == 0


def test_probe_times_the_daemon_cycle_it_wraps() -> None:
    with SimulatedBench() as bench:
        assert bench.lockstep is not None
        daemon = bench.daemon
        probe = SectionProbe(4096)
        probe.attach(daemon)
        bench.lockstep.step(600)
        n = daemon.loop.stats.n
        rows = probe.rows[:n].copy()
        after = probe.rows[n:n + 10].copy()  # before close(), whose safe-state frames go through send too
    col = {name: k for k, name in enumerate(SECTIONS)}
    assert n == 600
    for name in ("tick", "drain", "core_step", "send", "trailing_drain", "rest"):
        assert (rows[:, col[name]] > 0).all(), name  # every cycle ran every part of the body
    assert (rows[:, col["pump"]] == 0).all()  # lockstep: no frame trigger, nothing waits on the socket
    assert (after == 0).all()  # nothing written past the cycles that ran
    compute = rows.sum(axis=1)
    report = probe.report(np.concatenate([compute, np.zeros(4096 - n)]).astype(np.int64), 100, n, 1000)
    assert report["cycles"] == n - 100 and report["slow_cycles"] >= 5
    assert report["tick_p50_by_second"]["seconds"] == 0
    assert sum(v["share"] for v in report["by_stage"].values()) == pytest.approx(1.0, abs=0.01)


def test_a_dearer_stage_is_not_counted_as_slow_work() -> None:
    rng = np.random.default_rng(3)
    rows = _cycles(10000, rng)
    stages = np.zeros(10000, np.int8)
    stages[6000:] = 3  # slow-down: its core step costs twice as much, every cycle
    step = SECTIONS.index("core_step")
    rows[6000:, step] *= 2.0
    rows[::100] *= 2.5  # and the machine slows 1 % of cycles, in both stages
    r = analyse_sections(rows, rows.sum(axis=1), stages)
    assert r["slow_median_ratio"]["core_step"] == pytest.approx(2.5, rel=0.1)  # against its own stage's p50
    assert set(r["by_stage"]) == {"idle", "slow_down"}
    assert r["by_stage"]["slow_down"]["share"] == pytest.approx(0.4)
    assert r["by_stage"]["slow_down"]["compute_p50_us"] > r["by_stage"]["idle"]["compute_p50_us"]
    with pytest.raises(ValueError, match="one stage per cycle"):
        analyse_sections(rows, rows.sum(axis=1), stages[:10])
