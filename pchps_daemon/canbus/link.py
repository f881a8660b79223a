"""The daemon's side of the bus: drain frames into Measurements, send commands and status.

Everything the control loop touches per cycle: ``poll()`` drains the socket without blocking, checks
each frame (codec: length, CRC, range; here: alive counter) and keeps only valid values; ``tick(now)``
ages every source in units of *its own* frame cycle; ``send_*`` encode and write. No exception from a
bad frame or a broken bus reaches the loop: frames are dropped and counted, bus errors become
``Measurements.bus_error`` (a fault, hence the safe state).

Per-frame cost matters here (several frames per 1 ms cycle, in CPython, caches cold after the loop's
sleep): frames come as plain tuples through :mod:`.rawio`, not as ``can.Message`` objects, and each
feedback identifier maps straight to its own handler, so a valid frame costs one dict lookup, one
generated decode and a few attribute stores.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable

import can

from ..core.feedback import Command, Measurements
from ..core.model import DriveState
from .codec import Codec, DbcError, FrameError
from .rawio import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, frame_io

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
_DRIVE_STATES = {int(s): s for s in DriveState}
_SERVO_ORDER = ("Enable", "QuickStop", "FaultReset", "SpeedSetpoint")
_VALVE_ORDER = ("Sol1DT", "Sol2DT", "Sol3DT", "Sol4DT")
_STATUS_ORDER = ("Stage", "State", "ActiveFault", "FaultCount", "LoopOverruns")


class _Source:
    """Receive bookkeeping of one feedback frame: its decoder, period, last arrival and alive counter."""

    __slots__ = ("counter", "frame", "is_position", "last_rx", "name", "period_s", "unpack")

    def __init__(self, frame: str, codec: Codec) -> None:
        self.frame = frame
        self.name = FEEDBACK_SOURCES[frame]
        self.is_position = self.name == "position"
        self.period_s = codec.cycle_ms[frame] / 1e3
        self.unpack = codec.decoder(frame)
        self.last_rx: float | None = None
        self.counter: int | None = None


class DaemonLink:
    def __init__(self, bus: can.BusABC, codec: Codec, meas: Measurements) -> None:
        self.bus = bus
        self.io = frame_io(bus)
        self.codec = codec
        self.m = meas
        self._src = {n: _Source(n, codec) for n in FEEDBACK_SOURCES}
        on = {"position": self._on_position, "p1": self._on_p1, "p2": self._on_p2, "drive": self._on_drive,
              "valves": self._on_valves}
        self._handlers: dict[int, tuple[_Source, Callable[[dict[str, float | int]], bool]]] = {
            codec.frame_ids[n]: (s, on[s.name]) for n, s in self._src.items()}
        self.rejected: dict[str, int] = {}
        self.last_reject = ""
        self.received = 0
        self.position_rx_ns = 0  # monotonic drain time of the newest position frame; the loop clears it
        self.position_arrival_ns = 0  # that stamp on the monotonic clock (0: no usable stamp)
        self._servo = codec.encoder("ServoCommand")
        self._valve = codec.encoder("ValveCommand")
        self._status = codec.encoder("DaemonStatus")
        self._id_servo = codec.frame_ids["ServoCommand"]
        self._id_valve = codec.frame_ids["ValveCommand"]
        self._id_status = codec.frame_ids["DaemonStatus"]
        # values go to the encoders by position (no mapping per frame): the order is checked here, once
        for enc, order in ((self._servo, _SERVO_ORDER), (self._valve, _VALVE_ORDER), (self._status, _STATUS_ORDER)):
            if enc.signal_order != order:
                raise DbcError(f"{enc.name}: signals {enc.signal_order}, the daemon sends {order}")
        self.valve_period = max(1, codec.cycle_ms["ValveCommand"])
        self.status_period = max(1, codec.cycle_ms["DaemonStatus"])
        self.sent = 0
        self.send_errors = 0
        self._sol_sent: tuple[bool, bool, bool, bool] | None = None
        self._bus_off = False
        self._bus_error_since: float | None = None
        fd = self.io.fileno()
        self._waiting: Callable[[int], list[tuple[int, int]]] | None = None  # zero-timeout readiness check
        if fd >= 0:
            ready = select.poll()
            ready.register(fd, select.POLLIN)
            self._waiting = ready.poll

    @property
    def receive_ids(self) -> list[int]:
        return sorted(self._handlers)

    def fileno(self) -> int:
        """The bus descriptor the loop may wait on (-1: none, e.g. python-can's in-process virtual bus)."""
        return self.io.fileno()

    def poll_if_waiting(self, now: float) -> int:
        """:meth:`poll`, after a zero-timeout check that a frame waits at all (where the bus has a descriptor).

        For a drain that usually finds nothing: poll(2) with no timeout costs a third of the failed
        non-blocking read (EAGAIN, raised and caught in Python) it saves."""
        if self._waiting is not None and not self._waiting(0):
            return 0
        return self.poll(now)

    def _reject(self, why: str) -> None:
        key = why.split(":")[0]
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self.m.frames_rejected += 1
        self.last_reject = why

    # -- receive ------------------------------------------------------------------------------------
    def poll(self, now: float, until_position: bool = False) -> int:
        """Drain the frames that were waiting when the drain began (or up to the first valid position frame);
        returns how many were valid.

        Bounded by arrival: a frame stamped after the drain began is taken and ends the drain. Without the
        bound a drain that started in the middle of a node's burst races the sender frame by frame and
        lasts as long as the burst does (in the bench: the cycles in which the valve status came along
        were most of the slowest 1 %); what arrives later waits for the next drain. Frames without a stamp
        (0.0), or with one from another clock (not within a second after the start), count as waiting."""
        n = 0
        read, handlers, age = self.io.read_frame, self._handlers, self.m.age
        began = time.time()
        ends = began + 1.0
        stamp = 0.0
        while not began < stamp < ends:
            try:
                frame = read()
            except (can.CanError, OSError, ValueError) as exc:
                self._bus_failed(now, f"receive failed: {exc}")
                break
            if frame is None:
                break
            can_id, data, stamp = frame
            h = handlers.get(can_id)  # flag bits (extended, remote, error) never match a feedback ID
            if h is None:
                self._unexpected(can_id, data, now)
                continue
            src, apply = h
            try:
                values = src.unpack(data)
            except FrameError as exc:
                self._reject(f"{src.frame}: {exc}")
                continue
            counter, last = int(values["Counter"]), src.counter
            src.counter = counter
            if last is not None and counter != (last + 1) & 0xF:
                self._counter_bad(src, last, counter)
                continue
            if not apply(values):
                continue
            src.last_rx = now
            age[src.name] = 0
            n += 1
            if src.is_position:
                self._position_arrived(stamp)
                if until_position:
                    break
        if n:
            self.received += n
            if self._bus_error_since is not None and not self._bus_off:
                self._bus_error_since = None
                self.m.bus_error = ""
        return n

    def _position_arrived(self, stamp: float) -> None:
        """Arrival time of a position frame: the latency figure and the loop's phase reference."""
        out = time.monotonic_ns()
        self.position_rx_ns = out
        arrival = 0
        if stamp:  # wall-clock stamp (SocketCAN: the kernel; bench transports: the sender) -> monotonic
            arrival = round(stamp * 1e9) - (time.time_ns() - out)
            if not 0 <= out - arrival < 1_000_000_000:
                arrival = 0  # a stamp from some other clock (adapter hardware time, another epoch)
        self.position_arrival_ns = arrival

    def _unexpected(self, can_id: int, data: bytes, now: float) -> None:
        if can_id & CAN_ERR_FLAG:
            self._error_frame(can_id & 0x1FFFFFFF, data, now)
        elif can_id & (CAN_RTR_FLAG | CAN_EFF_FLAG):
            self._reject("unexpected frame type")
        else:
            self._reject(f"unknown id: 0x{can_id:03X}")

    def _error_frame(self, cls: int, data: bytes, now: float) -> None:
        """SocketCAN error frames carry the controller state (linux/can/error.h); nothing else does."""
        self._reject("error frame")
        ctrl = data[1] if len(data) > 1 else 0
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

    def _counter_bad(self, src: _Source, last: int, counter: int) -> None:
        if counter == last:
            self._reject(f"{src.name}: repeated alive counter {counter}")
        else:
            self._reject(f"{src.name}: alive counter jumped {last} -> {counter}")

    # one handler per feedback frame: engineering units -> SI, flags -> bools; False rejects the frame
    def _on_position(self, v: dict[str, float | int]) -> bool:
        m = self.m
        m.y = v["Position"] * _MM
        m.position_error = bool(v["SensorError"])
        m.position_out_of_range = bool(v["OutOfRange"])
        return True

    def _on_p1(self, v: dict[str, float | int]) -> bool:
        self.m.p1 = v["Pressure"] * _MPA
        self.m.p1_error = bool(v["SensorError"])
        return True

    def _on_p2(self, v: dict[str, float | int]) -> bool:
        self.m.p2 = v["Pressure"] * _MPA
        self.m.p2_error = bool(v["SensorError"])
        return True

    def _on_drive(self, v: dict[str, float | int]) -> bool:
        state = _DRIVE_STATES.get(int(v["DriveState"]))
        if state is None:
            self._reject(f"drive: unknown drive state {v['DriveState']}")
            return False
        m = self.m
        m.drive_speed_rps = v["ActualSpeed"] * _RPM_TO_RPS
        m.drive_torque_nm = float(v["Torque"])
        m.drive_state = state
        m.drive_fault_code = int(v["FaultCode"])
        return True

    def _on_valves(self, v: dict[str, float | int]) -> bool:
        m = self.m
        m.spool = (bool(v["Spool1DT"]), bool(v["Spool2DT"]), bool(v["Spool3DT"]), bool(v["Spool4DT"]))
        m.charge_valve_open = bool(v["ChargeValveOpen"])
        m.estop_ok = bool(v["EStopOk"])
        m.io_error = bool(v["IoError"])
        return True

    def tick(self, now: float) -> None:
        """Age every source in cycles of its own frame period (0 = a frame arrived within one period)."""
        age = self.m.age
        for src in self._src.values():
            last = src.last_rx
            age[src.name] = 1_000_000 if last is None else int((now - last) / src.period_s + 1e-9)

    # -- send ---------------------------------------------------------------------------------------
    def _send(self, can_id: int, data: bytes, now: float) -> None:
        try:
            self.io.write_frame(can_id, data)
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
        rpm = -4000.0 if rpm < -4000.0 else 4000.0 if rpm > 4000.0 else rpm
        self._send(self._id_servo, self._servo.encode_args(int(cmd.enable), int(cmd.quick_stop),
                                                           int(cmd.fault_reset), rpm), now)
        s = cmd.sol
        if cycle % self.valve_period == 0 or s != self._sol_sent:  # cyclic, and at once on every change
            self._sol_sent = s
            self._send(self._id_valve, self._valve.encode_args(int(s[0]), int(s[1]), int(s[2]), int(s[3])), now)

    def send_status(self, stage: int, state: int, fault: int, fault_count: int, overruns: int,
                    now: float) -> None:
        self._send(self._id_status, self._status.encode_args(stage, state, fault, min(fault_count, 255),
                                                             min(overruns, 255)), now)
