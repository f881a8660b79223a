"""The daemon's side of the bus: drain frames into Measurements, send commands and status.

Everything the control loop touches per cycle: ``poll()`` drains the socket without blocking
(``recv(timeout=0)``), checks each frame (codec: length, CRC, range; here: alive counter) and keeps
only valid values; ``tick(now)`` ages every source in units of *its own* frame cycle; ``send_*``
encode and write. No exception from a bad frame or a broken bus reaches the loop: frames are
dropped and counted, bus errors become ``Measurements.bus_error`` (a fault, hence the safe state).
"""

from __future__ import annotations

import math
import time

import can

from ..core.feedback import Command, Measurements
from ..core.model import DriveState
from .codec import Codec, FrameError

# frame name -> source name in Measurements.age
FEEDBACK_SOURCES = {
    "PositionFeedback": "position",
    "PressureP1Feedback": "p1",
    "PressureP2Feedback": "p2",
    "ServoStatus": "drive",
    "ValveStatus": "valves",
}
_MM = 1e-3
_MPA = 1e6
_RPM_TO_RPS = 1.0 / 60.0
# linux/can/error.h: error class in the CAN ID of an error frame, controller status in data[1]
_CAN_ERR_CRTL = 0x004
_CAN_ERR_BUSOFF = 0x040
_CAN_ERR_RESTARTED = 0x100
_CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # RX / TX error-passive
_CAN_ERR_CRTL_ACTIVE = 0x40  # back to error-active


class DaemonLink:
    def __init__(self, bus: can.BusABC, codec: Codec, meas: Measurements) -> None:
        self.bus = bus
        self.codec = codec
        self.m = meas
        self._names = {codec.frame_ids[n]: n for n in FEEDBACK_SOURCES}
        self._period_s = {FEEDBACK_SOURCES[n]: codec.cycle_ms[n] / 1e3 for n in FEEDBACK_SOURCES}
        self._last_rx: dict[str, float | None] = dict.fromkeys(self._period_s)
        self._last_counter: dict[str, int | None] = dict.fromkeys(self._period_s)
        self.rejected: dict[str, int] = {}
        self.last_reject = ""
        self.received = 0
        self.position_rx_ns = 0  # monotonic arrival of the newest position frame (latency figure)
        self.position_stamp = 0.0  # its bus timestamp (time.time() base, as python-can gives it)
        self._servo = codec.encoder("ServoCommand")
        self._valve = codec.encoder("ValveCommand")
        self._status = codec.encoder("DaemonStatus")
        self._msg_servo = can.Message(arbitration_id=codec.frame_ids["ServoCommand"], is_extended_id=False)
        self._msg_valve = can.Message(arbitration_id=codec.frame_ids["ValveCommand"], is_extended_id=False)
        self._msg_status = can.Message(arbitration_id=codec.frame_ids["DaemonStatus"], is_extended_id=False)
        self.valve_period = max(1, codec.cycle_ms["ValveCommand"])
        self.status_period = max(1, codec.cycle_ms["DaemonStatus"])
        self.sent = 0
        self.send_errors = 0
        self._sol_sent: tuple[bool, bool, bool, bool] | None = None
        self._bus_off = False
        self._bus_error_since: float | None = None

    @property
    def receive_ids(self) -> list[int]:
        return sorted(self._names)

    def _reject(self, why: str) -> None:
        key = why.split(":")[0]
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self.m.frames_rejected += 1
        self.last_reject = why

    # -- receive ------------------------------------------------------------------------------------
    def poll(self, now: float) -> int:
        """Drain every pending frame; returns how many were valid."""
        n = 0
        bus = self.bus
        while True:
            try:
                msg = bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self._bus_failed(now, f"receive failed: {exc}")
                return n
            if msg is None:
                break
            if msg.is_error_frame:
                self._error_frame(msg, now)
                continue
            if msg.is_remote_frame or msg.is_extended_id:
                self._reject("unexpected frame type")
                continue
            name = self._names.get(msg.arbitration_id)
            if name is None:
                self._reject(f"unknown id: 0x{msg.arbitration_id:03X}")
                continue
            try:
                _, values = self.codec.decode(msg.arbitration_id, msg.data)
            except FrameError as exc:
                self._reject(f"{name}: {exc}")
                continue
            if self._apply(name, values, now):
                n += 1
                if name == "PositionFeedback":
                    self.position_stamp = msg.timestamp  # host receive time (wall clock): latency figure
        self.received += n
        if n and self._bus_error_since is not None and not self._bus_off:
            self._bus_error_since = None
            self.m.bus_error = ""
        return n

    def _error_frame(self, msg: can.Message, now: float) -> None:
        """SocketCAN error frames carry the controller state (linux/can/error.h); nothing else does."""
        self._reject("error frame")
        cls = msg.arbitration_id
        ctrl = msg.data[1] if len(msg.data) > 1 else 0
        if cls & _CAN_ERR_BUSOFF:  # sticky until the controller reports its restart
            self._bus_off = True
            self._bus_failed(now, "bus-off (error frame from the CAN controller)")
        elif cls & _CAN_ERR_RESTARTED:
            self._bus_off = False
        if cls & _CAN_ERR_CRTL:
            if ctrl & _CAN_ERR_CRTL_PASSIVE:
                self.m.bus_error_passive = True
            elif ctrl & _CAN_ERR_CRTL_ACTIVE:
                self.m.bus_error_passive = False

    def _counter_ok(self, src: str, counter: int) -> bool:
        last = self._last_counter[src]
        self._last_counter[src] = counter
        if last is None:
            return True
        if counter == last:
            self._reject(f"{src}: repeated alive counter {counter}")
            return False
        if counter != (last + 1) & 0xF:
            self._reject(f"{src}: alive counter jumped {last} -> {counter}")
            return False
        return True

    def _apply(self, name: str, v: dict[str, float | int], now: float) -> bool:
        src = FEEDBACK_SOURCES[name]
        if not self._counter_ok(src, int(v["Counter"])):
            return False
        m = self.m
        if src == "position":
            m.y = float(v["Position"]) * _MM
            m.position_error = bool(v["SensorError"])
            m.position_out_of_range = bool(v["OutOfRange"])
            self.position_rx_ns = time.monotonic_ns()
        elif src == "p1":
            m.p1 = float(v["Pressure"]) * _MPA
            m.p1_error = bool(v["SensorError"])
        elif src == "p2":
            m.p2 = float(v["Pressure"]) * _MPA
            m.p2_error = bool(v["SensorError"])
        elif src == "drive":
            m.drive_speed_rps = float(v["ActualSpeed"]) * _RPM_TO_RPS
            m.drive_torque_nm = float(v["Torque"])
            try:
                m.drive_state = DriveState(int(v["DriveState"]))
            except ValueError:
                self._reject(f"drive: unknown drive state {v['DriveState']}")
                return False
            m.drive_fault_code = int(v["FaultCode"])
        else:
            m.spool = (bool(v["Spool1DT"]), bool(v["Spool2DT"]), bool(v["Spool3DT"]), bool(v["Spool4DT"]))
            m.charge_valve_open = bool(v["ChargeValveOpen"])
            m.estop_ok = bool(v["EStopOk"])
            m.io_error = bool(v["IoError"])
        self._last_rx[src] = now
        m.age[src] = 0
        return True

    def tick(self, now: float) -> None:
        """Age every source in cycles of its own frame period (0 = a frame arrived within one period)."""
        age = self.m.age
        for src, last in self._last_rx.items():
            if last is None:
                age[src] = 1_000_000
            else:
                age[src] = int((now - last) / self._period_s[src] + 1e-9)

    # -- send ---------------------------------------------------------------------------------------
    def _send(self, msg: can.Message, data: bytes, now: float) -> None:
        msg.data = bytearray(data)
        msg.dlc = len(data)
        try:
            self.bus.send(msg, timeout=0.0)
            self.sent += 1
        except (can.CanError, OSError, ValueError) as exc:
            self.send_errors += 1
            self._bus_failed(now, f"send failed: {exc}")

    def _bus_failed(self, now: float, why: str) -> None:
        if self._bus_error_since is None:
            self._bus_error_since = now
        self.m.bus_error = why

    def send_command(self, cmd: Command, cycle: int, now: float) -> None:
        rpm = round(cmd.speed_rps * 60.0, 2) if math.isfinite(cmd.speed_rps) else 0.0  # min/max pass NaN through
        rpm = max(-4000.0, min(4000.0, rpm))
        self._send(self._msg_servo, self._servo.encode(Enable=int(cmd.enable), QuickStop=int(cmd.quick_stop),
                                                       FaultReset=int(cmd.fault_reset), SpeedSetpoint=rpm), now)
        s = cmd.sol
        if cycle % self.valve_period == 0 or s != self._sol_sent:  # cyclic, and at once on every change
            self._sol_sent = s
            self._send(self._msg_valve, self._valve.encode(Sol1DT=int(s[0]), Sol2DT=int(s[1]), Sol3DT=int(s[2]),
                                                           Sol4DT=int(s[3])), now)

    def send_status(self, stage: int, state: int, fault: int, fault_count: int, overruns: int,
                    now: float) -> None:
        self._send(self._msg_status, self._status.encode(Stage=stage, State=state, ActiveFault=fault,
                                                         FaultCount=min(fault_count, 255),
                                                         LoopOverruns=min(overruns, 255)), now)
