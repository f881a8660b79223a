"""A test rig: the virtual press on a virtual bus, commanded by the test through real frames."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from pchps_daemon.canbus.bus import open_bus
from pchps_daemon.canbus.codec import Codec, FrameError
from pchps_daemon.runtime.simulated import virtual_channel
from pchps_daemon.virtual_press.emulator import VirtualPress
from pchps_daemon.virtual_press.settings import VirtualPressConfig

CODEC = Codec()


class Rig:
    """Steps the press; sends ServoCommand/ValveCommand every period; decodes what the press sends."""

    def __init__(self, cfg: VirtualPressConfig | None = None, **replace: Any) -> None:
        cfg = cfg or VirtualPressConfig()
        if replace:
            cfg = dataclasses.replace(cfg, **replace)
        ch = virtual_channel()
        self.press_bus = open_bus("virtual", ch)
        self.bus = open_bus("virtual", ch)
        self.press = VirtualPress(cfg, self.press_bus, CODEC)
        self.servo = CODEC.encoder("ServoCommand")
        self.valve = CODEC.encoder("ValveCommand")
        self.enable = False
        self.speed_rps = 0.0
        self.sol = (False, False, False, False)
        self.fault_reset = False
        self.send_commands = True
        self.last: dict[str, dict[str, float | int]] = {}
        self.frames: list[tuple[float, str, bytes]] = []  # (press time, name, raw data) of every frame received
        self.bad: list[tuple[float, str, str]] = []  # (press time, name, FrameError kind)

    def close(self) -> None:
        self.press_bus.shutdown()
        self.bus.shutdown()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p = self.press
            t = p.time_s
            if self.send_commands:
                self.bus.send(can.Message(arbitration_id=CODEC.frame_ids["ServoCommand"], is_extended_id=False,
                                          data=self.servo.encode(Enable=int(self.enable), QuickStop=0,
                                                                 FaultReset=int(self.fault_reset),
                                                                 SpeedSetpoint=round(self.speed_rps * 60.0, 2))))
                s = self.sol
                self.bus.send(can.Message(arbitration_id=CODEC.frame_ids["ValveCommand"], is_extended_id=False,
                                          data=self.valve.encode(Sol1DT=int(s[0]), Sol2DT=int(s[1]),
                                                                 Sol3DT=int(s[2]), Sol4DT=int(s[3]))))
            p.step(t)
            while (m := self.bus.recv(timeout=0.0)) is not None:
                name = CODEC.frame_names.get(m.arbitration_id, "?")
                self.frames.append((t, name, bytes(m.data)))
                try:
                    _, v = CODEC.decode(m.arbitration_id, m.data)
                except FrameError as exc:
                    self.bad.append((t, name, exc.kind))
                    continue
                self.last[name] = v

    def run(self, seconds: float) -> None:
        self.step(round(seconds / self.press.period_s))

    def values(self, name: str) -> list[dict[str, float | int]]:
        out = []
        for _, n, data in self.frames:
            if n == name:
                with contextlib.suppress(FrameError):
                    out.append(CODEC.decode(CODEC.frame_ids[name], data)[1])
        return out


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def make(cfg: VirtualPressConfig | None = None, **replace: Any) -> Rig:
        r = Rig(cfg, **replace)
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()
