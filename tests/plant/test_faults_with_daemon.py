"""Smoke test of the fault API with the real daemon on the other side of the bus (issue 6 builds the suite)."""

from __future__ import annotations

import pytest

from pchps_daemon.core.faults import FaultCode
from pchps_daemon.core.model import Stage
from pchps_daemon.runtime.simulated import SimulatedBench


@pytest.mark.parametrize(("fault", "params", "code"), [
    ("estop", {}, FaultCode.ESTOP),
    ("position_dropout", {}, FaultCode.POSITION_LOST),
    pytest.param("drive_fault", {"code": 1}, FaultCode.DRIVE_FAULT, marks=pytest.mark.slow),
    pytest.param("pressure_open_wire", {"sensor": "p2"}, FaultCode.PRESSURE_SENSOR_ERROR, marks=pytest.mark.slow),
])
def test_daemon_sees_an_injected_fault_in_slow_down_and_the_slide_stops(fault: str, params: dict[str, object],
                                                                      code: FaultCode) -> None:
    with SimulatedBench() as bench:
        bench.prepare()
        ok, msg = bench.request("start", 1)
        assert ok, msg
        ls, press, core = bench.lockstep, bench.press.press, bench.daemon.core
        assert ls is not None
        for _ in range(20000):
            ls.step()
            if core.seq.stage is Stage.SLOW_DOWN:
                break
        ls.step(500)
        assert core.seq.stage is Stage.SLOW_DOWN and not core.sup.latched
        press.inject(fault, **params)
        ls.step(200)
        assert code in core.sup.latched, [f.name for f in core.sup.latched.values()]
        ls.step(500)
        y0 = press.plant.y
        ls.step(1000)
        assert abs(press.plant.y - y0) < 0.05e-3  # stopped and held by the counterbalance valve
