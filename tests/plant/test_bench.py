"""``pchps bench plant`` runs and prints what the README quotes (figures themselves are not asserted)."""

from __future__ import annotations

import json

import pytest

from pchps_daemon.evaluation.plant_bench import run_plant_bench


@pytest.mark.slow
def test_plant_bench_prints_the_real_time_factor_and_the_reference_errors() -> None:
    r = json.loads(json.dumps(run_plant_bench()))
    assert r["real_time_factor"] > 0.0 and r["simulated_s"] > 15.0  # a full cycle was recorded and replayed
    assert abs(r["final_y_m"] - 0.005) < 1e-3  # the replay ended back at the top, as the recorded cycle did
    assert r["reference"]["max_err_stroke"]["y_m"] < 2e-6
    assert set(r["mismatch_vs_controller_model"]) >= {"mass_kg", "coulomb_n"}
