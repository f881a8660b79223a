"""End to end over the bus, the special cases: bus-off, interface down, e-stop log line, restarted daemon.

The table of press faults over the bus is ``test_over_the_bus.py``; this file keeps the cases that need a
hand on the daemon's receive path (error frames, a failing socket) or look at the log.

Faults are switched in the virtual press (its fault-injection API: transducers, frames, drive, valves) or on
the bus itself (crafted error frames, a receive path that fails). Every case checks the daemon's reaction
*as frames on the bus*: the first ServoCommand with Enable=0 and speed 0 and ValveCommand with every
solenoid off after the fault, and its time bound; then that the true slide stops and the fault is latched.
"""

from __future__ import annotations

import errno
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import can
import pytest

from pchps_daemon.core.faults import FaultCode
from pchps_daemon.core.model import DaemonState, Stage
from pchps_daemon.runtime.simulated import SimulatedBench

CYCLE = 0.001


@dataclass
class Sniffer:
    """Every frame the daemon sends, stamped with the loop's simulated time."""

    bench: SimulatedBench
    frames: list[tuple[float, str, dict[str, Any]]] = field(default_factory=list)

    def install(self) -> None:
        d, codec = self.bench.daemon, self.bench.codec
        names = {codec.frame_ids[n]: n for n in ("ServoCommand", "ValveCommand", "DaemonStatus")}
        orig = d.bus.send

        def send(msg: can.Message, timeout: float | None = None) -> None:
            name = names.get(msg.arbitration_id)
            if name is not None:
                _, v = codec.decode(msg.arbitration_id, bytes(msg.data))
                self.frames.append((d.loop.t, name, v))  # type: ignore[attr-defined]
            orig(msg, timeout)

        d.bus.send = send  # type: ignore[method-assign]

    def first_safe(self, t0: float) -> tuple[float, float]:
        """Times of the first safe ServoCommand and the first all-off ValveCommand at or after t0."""
        servo = next(t for t, n, v in self.frames if t >= t0 and n == "ServoCommand"
                     and v["Enable"] == 0 and v["SpeedSetpoint"] == 0.0)
        valve = next(t for t, n, v in self.frames if t >= t0 and n == "ValveCommand"
                     and not any(v[f"Sol{i}DT"] for i in range(1, 5)))
        return servo, valve

    def unsafe_after(self, t0: float) -> list[tuple[float, str]]:
        return [(t, n) for t, n, v in self.frames if t >= t0 and (
            (n == "ServoCommand" and (v["Enable"] or v["SpeedSetpoint"] != 0.0))
            or (n == "ValveCommand" and any(v[f"Sol{i}DT"] for i in range(1, 5))))]


_BENCH: list[SimulatedBench] = []


def _wait(cond: Callable[[], bool], timeout: float = 30.0) -> None:
    """Step the lockstep bench (simulated time) until ``cond`` holds."""
    ls = _BENCH[-1].lockstep
    assert ls is not None
    for _ in range(round(timeout / ls.period_s)):
        if cond():
            return
        ls.step()
    raise AssertionError(f"not within {timeout} s of simulated time")


@contextmanager
def running(stage: Stage, extra_s: float) -> Iterator[tuple[SimulatedBench, Sniffer]]:
    bench = SimulatedBench()
    _BENCH.append(bench)
    sniff = Sniffer(bench)
    sniff.install()
    with bench:
        bench.prepare()
        ok, msg = bench.request("start", 1)
        assert ok, msg
        d = bench.daemon
        _wait(lambda: d.core.seq.stage is stage)
        t_stage = d.loop.t  # type: ignore[attr-defined]
        _wait(lambda: d.loop.t >= t_stage + extra_s)  # type: ignore[attr-defined]
        assert not d.core.sup.latched, [f.message for f in d.core.sup.latched.values()]
        yield bench, sniff


def _inject_and_check(bench: SimulatedBench, sniff: Sniffer, inject: Callable[[float], object], code: FaultCode,
                      bound_s: float, stop_m: float | None = 0.006, safe_bound_s: float | None = None) -> float:
    d, press = bench.daemon, bench.press.press
    t_inj = press.time_s + 0.02
    inject(t_inj)
    _wait(lambda: code in d.core.sup.latched)
    f = d.core.sup.latched[code]
    took = f.t - t_inj
    assert 0.0 <= took <= bound_s + 1e-9, f"{code.name} after {took * 1e3:.1f} ms (bound {bound_s * 1e3:.1f} ms)"
    first = min(ff.t for ff in d.core.sup.latched.values())
    y_det = press.plant.y
    _wait(lambda: d.loop.t >= first + 0.4)  # type: ignore[attr-defined]
    servo, valve = sniff.first_safe(first)
    sb = CYCLE + 1e-9 if safe_bound_s is None else safe_bound_s
    assert servo - first <= sb and valve - first <= sb, (servo - first, valve - first)
    assert not sniff.unsafe_after(first + sb)
    assert d.core.state is DaemonState.FAULTED and d.core.seq.stage is Stage.IDLE
    if stop_m is not None:
        assert abs(press.plant.y - y_det) < stop_m, f"slide ran {(press.plant.y - y_det) * 1e3:.2f} mm"
        assert abs(press.plant.v) < 1e-3
    return took


def test_bad_crc_on_every_position_frame() -> None:
    with running(Stage.FAST_DOWN, 0.5) as (bench, sniff):
        _inject_and_check(bench, sniff, lambda t: bench.press.press.inject("frame_bad_crc", frame="PositionFeedback",
                                                                              at_s=t),
                          FaultCode.POSITION_LOST, 4 * CYCLE + 1e-9)
        assert any(k.startswith("PositionFeedback") for k in bench.daemon.link.rejected), bench.daemon.link.rejected
        assert bench.daemon.meas.frames_rejected > 0


def test_estop_over_the_bus_within_one_cycle_of_its_frame(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="pchps.daemon")
    with running(Stage.FAST_DOWN, 0.3) as (bench, sniff):
        # ValveStatus comes every 10 ms: the e-stop is seen with the next one, and acted on in that cycle
        _inject_and_check(bench, sniff, lambda t: bench.press.press.inject("estop", at_s=t), FaultCode.ESTOP,
                          0.010 + 2 * CYCLE)
        status = [v for t, n, v in sniff.frames if n == "DaemonStatus" and v["ActiveFault"] == FaultCode.ESTOP]
        assert status and status[-1]["State"] == DaemonState.FAULTED
    logged = [r for r in caplog.records if "fault 504 estop (safe_stop)" in r.getMessage()]
    assert len(logged) == 1 and logged[0].levelno == logging.WARNING


def test_bus_off_error_frame() -> None:
    """SocketCAN delivers error frames whatever the receive filters; python-can's virtual bus filters them in
    software, so the frame is handed to the daemon's receive path directly, as the kernel would."""
    with running(Stage.FAST_DOWN, 0.5) as (bench, sniff):
        d = bench.daemon
        orig = d.bus.recv
        pending: list[can.Message] = []

        def recv(timeout: float | None = None) -> can.Message | None:
            return pending.pop() if pending else orig(timeout)

        d.bus.recv = recv  # type: ignore[method-assign]
        at = [1e9]

        def bus_off(t: float) -> None:
            at[0] = t

        def feed() -> None:
            if d.loop.t >= at[0] and at[0] > 0:  # type: ignore[attr-defined]
                pending.append(can.Message(arbitration_id=0x040, is_error_frame=True, is_extended_id=False,
                                           data=bytes(8)))
                at[0] = -1.0

        d.core.step = _before(d.core.step, feed)  # type: ignore[method-assign]
        _inject_and_check(bench, sniff, bus_off, FaultCode.BUS_ERROR, 2 * CYCLE)
        assert "bus-off" in d.core.sup.latched[FaultCode.BUS_ERROR].message


def _before(fn: Callable[..., Any], pre: Callable[[], None]) -> Callable[..., Any]:
    def wrapped(*a: Any) -> Any:
        r = fn(*a)
        pre()  # queued now, received by the next cycle's poll
        return r

    return wrapped


def test_interface_down_no_exception_storm() -> None:
    """Every receive fails with ENETDOWN for 0.2 s: one fault, no exception out of the loop, the loop lives."""
    with running(Stage.FAST_DOWN, 0.5) as (bench, sniff):
        d = bench.daemon
        orig = d.bus.recv
        state = {"t_off": 1e9, "raised": 0}

        def recv(timeout: float | None = None) -> can.Message | None:
            t = d.loop.t  # type: ignore[attr-defined]
            if state["t_off"] <= t < state["t_off"] + 0.2:
                state["raised"] += 1
                raise OSError(errno.ENETDOWN, "Network is down")
            return orig(timeout)

        d.bus.recv = recv  # type: ignore[method-assign]

        def down(t: float) -> None:
            state["t_off"] = t

        _inject_and_check(bench, sniff, down, FaultCode.BUS_ERROR, 2 * CYCLE)
        _wait(lambda: d.loop.t >= state["t_off"] + 0.3)  # type: ignore[attr-defined]
        assert d.loop.alive and d.internal_errors == 0 and state["raised"] > 100
        assert d.meas.bus_error == ""  # cleared by the first valid frame after the link came back
        ok, msg = bench.request("reset")
        assert ok, msg


def test_a_restarted_daemon_reports_faulted_on_its_status_frame() -> None:
    bench = SimulatedBench()
    _BENCH.append(bench)
    sniff = Sniffer(bench)
    sniff.install()
    with bench:
        _wait(lambda: bench.daemon.sources_fresh())
        _wait(lambda: bench.daemon.loop.t >= 0.1)  # type: ignore[attr-defined]
        status = [v for _, n, v in sniff.frames if n == "DaemonStatus"]
        assert status and all(v["State"] == DaemonState.FAULTED and v["ActiveFault"] == FaultCode.RESTARTED
                              for v in status)
        assert not sniff.unsafe_after(0.0)
