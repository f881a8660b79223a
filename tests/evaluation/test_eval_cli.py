"""``pchps eval``: options, table, JSON keys, claims lines, plots; the slow suite runs all of Table 1."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from pchps_daemon.cli import evaluate
from pchps_daemon.evaluation.eval_cli import run_eval

ROOT = Path(__file__).resolve().parents[2]
JSON_KEYS = {"condition", "controller", "cycle", "max_tracking_error_mm", "rms_tracking_error_mm",
             "final_error_mm", "overshoot_mm", "settling_time_s", "saturated_fraction"}


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    evaluate.add_arguments(p)
    return p.parse_args(list(argv))


def test_json_output_has_the_issue_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_eval(_args("--condition", "4", "--controller", "pidff,airc", "--json", "--jobs", "1")) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["condition"], r["controller"], r["cycle"]) for r in rows] == [(4, "pidff", 1), (4, "airc", 1)]
    for r in rows:
        assert set(r) >= JSON_KEYS
        assert 0.0 < r["max_tracking_error_mm"] < 1.0
        assert 0.0 <= r["saturated_fraction"] <= 1.0


def test_table_claims_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "figs"
    assert run_eval(_args("--condition", "1", "--controller", "pid,airc", "--plot", str(out))) == 0
    text = capsys.readouterr().out
    assert "max|e| mm" in text and "final mm" in text
    assert "paper's AIRC claim (0.2 / 0.005 mm)" in text
    assert "airc better than pid on both figures in" in text
    assert run_eval(_args("--condition", "1", "--controller", "pid", "--markdown")) == 0
    md = capsys.readouterr().out
    assert "| cond | controller | cycle |" in md and "| 1 | pid | 1 |" in md
    png = out / "table1_condition1.png"
    assert png.exists() and png.stat().st_size > 10_000


def test_offnominal_plant_file_and_bad_options(capsys: pytest.CaptureFixture[str]) -> None:
    plant = ROOT / "config" / "virtual-press-offnominal.yaml"
    assert run_eval(_args("--condition", "2", "--controller", "pid", "--plant", str(plant), "--json")) == 0
    assert json.loads(capsys.readouterr().out)[0]["condition"] == 2
    with pytest.raises(SystemExit, match="expected one of 1, 2, 3, 4 or all"):
        run_eval(_args("--condition", "7"))
    with pytest.raises(SystemExit, match="pid, pidff, airc"):
        run_eval(_args("--controller", "lqr"))
    with pytest.raises(SystemExit, match="cycles"):
        run_eval(_args("--cycles", "0"))


@pytest.mark.slow
def test_table1_offline_and_bus_agree(capsys: pytest.CaptureFixture[str]) -> None:
    """All four conditions offline, condition 4 through the bus: the two paths run the same controller code
    on the same plant, so their figures must agree to the transport and fast-down differences."""
    assert run_eval(_args("--json")) == 0
    off = {(r["condition"], r["controller"]): r for r in json.loads(capsys.readouterr().out)}
    assert len(off) == 12
    for r in off.values():  # every loop tracks Table 1 inside the paper's 0.2 mm band, within 2x
        assert r["max_tracking_error_mm"] < 0.4, r
    assert run_eval(_args("--bus", "--condition", "4", "--json")) == 0
    bus = {(r["condition"], r["controller"]): r for r in json.loads(capsys.readouterr().out)}
    for key, b in bus.items():
        o = off[key]
        assert abs(b["max_tracking_error_mm"] - o["max_tracking_error_mm"]) < 0.1, (key, b, o)
        assert abs(b["final_error_mm"] - o["final_error_mm"]) < 0.1, (key, b, o)


@pytest.mark.slow
def test_bus_telemetry_carries_the_airc_terms() -> None:
    """The daemon's telemetry rows hold the active controller's estimates and terms (issue 4)."""
    from pchps_daemon.evaluation.eval_cli import run_bus
    from pchps_daemon.evaluation.experiment import eval_plant
    from pchps_daemon.settings import DaemonConfig

    cfg = DaemonConfig()
    (res,) = run_bus(["airc"], [4], eval_plant(), cfg, 1, keep_trace=True, jobs=1)
    assert res.trace is not None
    tel = res.trace.telemetry
    th1 = tel["theta1"]
    assert np.all(th1 >= cfg.control.airc.theta1_min) and np.all(th1 <= cfg.control.airc.theta1_max)
    assert np.ptp(th1) > 0.0  # adapting, live
    assert np.ptp(tel["ctl_integral"]) > 0.0 and np.ptp(tel["ctl_u_model"]) > 0.0
    u_sum = tel["ctl_u_model"] + tel["ctl_u_feedback"]
    assert np.allclose(u_sum, tel["ctl_u_unsat"], atol=1e-9)  # the terms add up to the raw command
