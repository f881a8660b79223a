"""The virtual press on the bus: the drive, transducer and valve nodes around the plant model.

Per period: drain command frames (checked like any node would: length, CRC, alive counter),
run the node logic, advance the plant by one period with the inputs held (ZOH), then send the
transducer and status frames that are due at their DBC cycle times. It shares nothing with the
daemon but the bus.
"""

from __future__ import annotations

import can
import numpy as np

from ..canbus.codec import Codec, FrameError
from ..core.plant import Plant, PlantInputs
from ..core.sensors import PositionSensor, PressureSensor
from .nodes import DriveNode, ValveNode
from .settings import VirtualPressConfig

_FRAMES_OUT = ("PositionFeedback", "PressureP1Feedback", "PressureP2Feedback", "ServoStatus", "ValveStatus")


class VirtualPress:
    def __init__(self, cfg: VirtualPressConfig, bus: can.BusABC, codec: Codec | None = None) -> None:
        self.cfg = cfg
        self.bus = bus
        self.codec = codec or Codec()
        self.plant = Plant(cfg.plant, y0=cfg.initial_position_m, seed=cfg.seed)
        rng = np.random.default_rng(cfg.seed)
        s = cfg.sensors
        self.pos_sensor = PositionSensor.from_params(s, rng)
        self.p1_sensor = PressureSensor.from_params(s, rng)
        self.p2_sensor = PressureSensor.from_params(s, rng)
        self.drive = DriveNode(cfg.drive)
        self.valves = ValveNode(cfg.valves)
        self.inputs = PlantInputs()
        self.period_s = cfg.period_s
        self.cycle = 0
        self.rx_rejected = 0
        self.rx_ok = 0
        self._enc = {n: self.codec.encoder(n) for n in _FRAMES_OUT}
        self._msg = {n: can.Message(arbitration_id=self.codec.frame_ids[n], is_extended_id=False)
                     for n in _FRAMES_OUT}
        self._every = {n: max(1, round(self.codec.cycle_ms[n] / 1e3 / self.period_s)) for n in _FRAMES_OUT}
        self._ids = {self.codec.frame_ids["ServoCommand"]: "ServoCommand",
                     self.codec.frame_ids["ValveCommand"]: "ValveCommand"}
        self._counters: dict[str, int | None] = dict.fromkeys(self._ids.values())

    @property
    def receive_ids(self) -> list[int]:
        return sorted(self._ids)

    def _receive(self, t: float) -> None:
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError):
                return
            if msg is None:
                return
            name = self._ids.get(msg.arbitration_id)
            if name is None or msg.is_error_frame or msg.is_remote_frame:
                continue
            try:
                _, v = self.codec.decode(msg.arbitration_id, msg.data)
            except FrameError:
                self.rx_rejected += 1
                continue
            counter = int(v["Counter"])
            last = self._counters[name]
            self._counters[name] = counter
            if last is not None and counter == last:
                self.rx_rejected += 1  # a repeated counter is a stale frame: ignore it, as a drive would
                continue
            self.rx_ok += 1
            if name == "ServoCommand":
                self.drive.command(t, bool(v["Enable"]), bool(v["QuickStop"]), bool(v["FaultReset"]),
                                   float(v["SpeedSetpoint"]) / 60.0)
            else:
                self.valves.command(t, (bool(v["Sol1DT"]), bool(v["Sol2DT"]), bool(v["Sol3DT"]),
                                        bool(v["Sol4DT"])))

    def step(self, t: float) -> None:
        """One node period at time t (seconds, any monotonic base)."""
        self._receive(t)
        dt = self.period_s
        speed, enabled = self.drive.update(t, dt)
        inp = self.inputs
        inp.speed_cmd_rps, inp.drive_enabled, inp.sol = speed, enabled, self.valves.update(t)
        self.plant.step(inp, dt)
        self._send_due()
        self.cycle += 1

    def _send(self, name: str, data: bytes) -> None:
        msg = self._msg[name]
        msg.data = bytearray(data)
        msg.dlc = len(data)
        try:  # noqa: SIM105 - no contextlib in the per-frame path
            self.bus.send(msg, timeout=0.0)
        except (can.CanError, OSError):
            pass  # a real transducer does not crash on a full queue either; the daemon sees the gap

    def _send_due(self) -> None:
        k, p, ev = self.cycle, self.plant, self._every
        if k % ev["PositionFeedback"] == 0:
            y_mm = self.pos_sensor.measure(p.y) * 1e3
            oor = not (-10.0 <= y_mm <= 1010.0)
            y_mm = min(1010.0, max(-10.0, y_mm))
            self._send("PositionFeedback", self._enc["PositionFeedback"].encode(
                Position=round(y_mm, 4), SensorError=0, OutOfRange=int(oor)))
        if k % ev["PressureP1Feedback"] == 0:
            self._send("PressureP1Feedback", self._enc["PressureP1Feedback"].encode(
                Pressure=_mpa(self.p1_sensor.measure(p.p1)), SensorError=0))
        if k % ev["PressureP2Feedback"] == 0:
            self._send("PressureP2Feedback", self._enc["PressureP2Feedback"].encode(
                Pressure=_mpa(self.p2_sensor.measure(p.p2)), SensorError=0))
        if k % ev["ServoStatus"] == 0:
            rpm = max(-5000.0, min(5000.0, round(p.motor_speed_rps * 60.0, 2)))
            torque = max(-320.0, min(320.0, round(p.motor_torque_nm, 2)))
            self._send("ServoStatus", self._enc["ServoStatus"].encode(
                ActualSpeed=rpm, Torque=torque, DriveState=int(self.drive.state),
                FaultCode=self.drive.fault_code))
        if k % ev["ValveStatus"] == 0:
            sp = p.spool
            self._send("ValveStatus", self._enc["ValveStatus"].encode(
                Spool1DT=int(sp[0] > 0.5), Spool2DT=int(sp[1] > 0.5), Spool3DT=int(sp[2] > 0.5),
                Spool4DT=int(sp[3] > 0.5), ChargeValveOpen=int(p.prefill_open > 0.5),
                EStopOk=int(not self.valves.estop_pressed), IoError=0))


def _mpa(p_pa: float) -> float:
    return round(min(60.0, max(-0.1, p_pa / 1e6)), 3)
