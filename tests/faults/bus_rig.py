"""End-to-end fault-injection rig: the daemon and the virtual press on python-can's virtual bus, in lockstep.

The rig watches the bus the way a CAN analyser would: a third handle on the same virtual channel receives
every frame the daemon *sends* (ServoCommand, ValveCommand, DaemonStatus), decoded with the DBC codec and
stamped with the simulated time of the control cycle that sent it. Faults are switched only in the virtual
press (its named fault switches, :data:`pchps_daemon.virtual_press.faults.FAULTS`) or on the bus; the
assertions read the frames on the bus, the daemon's latched faults and the truth plant of the press.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from pchps_daemon.core.model import Stage
from pchps_daemon.runtime.simulated import Lockstep, SimulatedBench
from pchps_daemon.settings import DaemonConfig
from pchps_daemon.virtual_press.emulator import VirtualPress
from pchps_daemon.virtual_press.settings import VirtualPressConfig

DAEMON_TX = ("ServoCommand", "ValveCommand", "DaemonStatus")
Frame = tuple[float, str, dict[str, Any]]


def short_stroke_config() -> DaemonConfig:
    """A short press cycle (changeover at 70 mm, braking 5 mm above it, 4 mm custom slow-down, 0.5 s hold):
    slow-down at 1.1 s, hold at 1.8 s, fast-up at 2.3 s of simulated time; the supervisor's limits are the
    defaults."""
    c = DaemonConfig()
    return dataclasses.replace(c, cycle=dataclasses.replace(
        c.cycle, slow_down_start_m=0.07, condition=0, custom_travel_m=0.004, custom_speed=0.01,
        custom_accel=0.05, custom_jerk=0.5, hold_time_s=0.5, transfer_speed_rps=10.0, brake_distance_m=0.005))


def is_safe(name: str, v: dict[str, Any]) -> bool:
    """A daemon command frame that commands the safe state (status frames count as safe)."""
    if name == "ServoCommand":
        return v["Enable"] == 0 and v["SpeedSetpoint"] == 0.0
    if name == "ValveCommand":
        return not any(v[f"Sol{i}DT"] for i in range(1, 5))
    return True


@dataclass
class BusTap:
    """A passive listener on the bench's virtual channel: the daemon's frames as they appear on the bus."""

    bench: SimulatedBench
    frames: list[Frame] = field(default_factory=list)
    rejected: int = 0

    def __post_init__(self) -> None:
        codec = self.bench.codec
        self._names = {codec.frame_ids[n]: n for n in DAEMON_TX}
        # no can_filters: with them, recv(timeout=0) returns None at the first frame they filter out
        self.bus = can.Bus(interface="virtual", channel=self.bench.channel, receive_own_messages=False)

    def drain(self, t: float) -> None:
        codec = self.bench.codec
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            name = self._names.get(msg.arbitration_id)
            if name is None:
                continue
            _, values = codec.decode(msg.arbitration_id, bytes(msg.data))  # CRC and length checked here
            self.frames.append((t, name, values))

    def close(self) -> None:
        self.bus.shutdown()

    # -- queries ------------------------------------------------------------------------------------
    def since(self, t0: float, name: str | None = None) -> list[Frame]:
        return [f for f in self.frames if f[0] >= t0 - 1e-12 and (name is None or f[1] == name)]

    def first_safe(self, t0: float) -> tuple[float | None, float | None]:
        """Times of the first safe ServoCommand and the first all-off ValveCommand at or after ``t0``, each
        followed only by safe frames of its kind (None: not seen)."""
        out: list[float | None] = []
        for kind in ("ServoCommand", "ValveCommand"):
            fr = self.since(t0, kind)
            t_safe: float | None = None
            for t, n, v in fr:
                if not is_safe(n, v):
                    t_safe = None
                elif t_safe is None:
                    t_safe = t
            out.append(t_safe)
        return out[0], out[1]

    def unsafe_since(self, t0: float) -> list[tuple[float, str]]:
        return [(t, n) for t, n, v in self.since(t0) if not is_safe(n, v)]


class BusBench:
    """A :class:`SimulatedBench` (lockstep) with a :class:`BusTap`; every step goes through :meth:`step`."""

    def __init__(self, cfg: DaemonConfig | None = None, press_cfg: VirtualPressConfig | None = None) -> None:
        self.bench = SimulatedBench(cfg, press_cfg)
        ls = self.bench.lockstep
        assert ls is not None
        self.ls: Lockstep = ls
        self.tap = BusTap(self.bench)
        self.bench.__enter__()

    def close(self) -> None:
        self.tap.close()
        self.bench.close()

    def __enter__(self) -> BusBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- handles ------------------------------------------------------------------------------------
    @property
    def press(self) -> VirtualPress:
        return self.bench.press.press

    @property
    def core(self) -> Any:
        return self.bench.daemon.core

    @property
    def t(self) -> float:
        """Simulated time of the next control cycle."""
        return self.ls.t

    @property
    def stage(self) -> Stage:
        return self.core.seq.stage

    def latched(self) -> dict[Any, Any]:
        return self.core.sup.latched

    # -- stepping -----------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            t = self.ls.t
            self.ls.step()
            self.tap.drain(t)

    def run(self, seconds: float) -> None:
        self.step(round(seconds / self.ls.period_s))

    def wait(self, cond: Callable[[], bool], timeout_s: float, what: str = "condition") -> float:
        """Step until ``cond`` holds; the simulated time it took. Fails after ``timeout_s``."""
        t0 = self.t
        for _ in range(round(timeout_s / self.ls.period_s) + 1):
            if cond():
                return self.t - t0
            self.step()
        raise AssertionError(f"{what} not within {timeout_s} s of simulated time; latched: "
                             f"{[f.message for f in self.latched().values()]}")

    def request(self, kind: str, condition: int | None = None) -> tuple[bool, str]:
        t = self.t
        ok, msg = self.bench.request(kind, condition)  # steps one cycle
        self.tap.drain(t)
        return ok, msg

    # -- scenario helpers ---------------------------------------------------------------------------
    def prepare(self) -> None:
        """Fresh frames from every node, then the operator's start-up reset (the daemon comes up faulted)."""
        d = self.bench.daemon
        self.wait(d.sources_fresh, 1.0, "fresh frames from every node")
        ok, msg = self.request("reset")
        assert ok, msg

    def run_to(self, stage: Stage, extra_s: float = 0.0, condition: int | None = None) -> None:
        """Prepare, start a cycle and run into ``stage`` (then ``extra_s`` further), fault-free."""
        self.prepare()
        if stage is not Stage.IDLE:
            ok, msg = self.request("start", condition)
            assert ok, msg
            self.wait(lambda: self.stage is stage, 15.0, f"stage {stage.name}")
        self.run(extra_s)
        assert self.stage is stage and not self.latched(), [f.message for f in self.latched().values()]

    def inject(self, name: str, **params: Any) -> float:
        """Switch a press fault on now; the press time at which it took effect."""
        n = len(self.press.fault_log)
        self.press.inject(name, **params)
        self.wait(lambda: len(self.press.fault_log) > n, 0.01, f"fault {name} switched on")
        t_on, what, _ = self.press.fault_log[n]
        assert what == "on"
        return t_on
