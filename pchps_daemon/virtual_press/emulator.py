"""The virtual press on the bus: the drive, transducer and valve nodes around the plant model.

Per period: switch scripted faults that are due, drain command frames (checked like any node would:
length, CRC, alive counter), run the node logic, advance the plant by one period with the inputs held
(ZOH), then send the transducer and status frames that are due at their DBC cycle times. It shares
nothing with the daemon but the bus.

Fault injection (see :mod:`.faults` for every switch and its parameters)::

    press.inject("position_freeze")                          # in effect from the next period, until cleared
    press.inject("valve_stuck", solenoid=4, state="open", duration_s=0.5)
    press.inject("drive_fault", code=1, at_s=3.0)            # armed: at press time 3 s
    press.inject_text("balance_leak coeff_m3_s_pa=2e-11 at_y_m=0.29")
    press.clear("position_freeze"); press.clear()            # one name (all its targets) / everything
    press.active_faults                                      # ("valve_stuck", ...) in effect now
    press.fault_log                                          # [(press time s, "on"/"off", text), ...]

Press time is ``cycle * period_s`` from construction (deterministic, independent of the caller's clock).
:meth:`inject` and :meth:`clear` may be called from any thread (a lock hands them to the press thread); in
lockstep (``SimulatedBench().press.press``) they take effect at the next ``lockstep.step()``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from ..canbus.codec import Codec, FrameError
from ..core.model import DriveState
from ..core.plant import Plant, PlantInputs
from ..core.sensors import PositionSensor, PressureSensor
from .faults import FaultError, FaultInjection
from .nodes import DriveNode, ValveNode
from .settings import VirtualPressConfig

__all__ = ["FaultError", "FaultInjection", "VirtualPress"]

_FRAMES_OUT = ("PositionFeedback", "PressureP1Feedback", "PressureP2Feedback", "ServoStatus", "ValveStatus")
_STATES = {"disabled": DriveState.DISABLED, "ready": DriveState.READY, "quick_stop": DriveState.QUICK_STOP}


@dataclass
class _Active:
    inj: FaultInjection
    t_on: float
    t_off: float | None  # None: until cleared


@dataclass
class _Armed:
    inj: FaultInjection
    side: float | None = None  # sign of (y - at_y_m) when armed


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
        self._pmax = s.pressure_max_pa
        self._fault_rng = np.random.default_rng((cfg.seed, 0xFA))
        self.drive = DriveNode(cfg.drive)
        self.valves = ValveNode(cfg.valves)
        self.inputs = PlantInputs()
        self.period_s = cfg.period_s
        self.cycle = 0
        self.rx_rejected = 0
        self.rx_ok = 0
        self.tx_count = 0
        self._enc = {n: self.codec.encoder(n) for n in _FRAMES_OUT}
        self._msg = {n: can.Message(arbitration_id=self.codec.frame_ids[n], is_extended_id=False)
                     for n in _FRAMES_OUT}
        self._every = {n: max(1, round(self.codec.cycle_ms[n] / 1e3 / self.period_s)) for n in _FRAMES_OUT}
        self._ids = {self.codec.frame_ids["ServoCommand"]: "ServoCommand",
                     self.codec.frame_ids["ValveCommand"]: "ValveCommand"}
        self._counters: dict[str, int | None] = dict.fromkeys(self._ids.values())
        # fault injection
        self._lock = threading.Lock()  # inject/clear may come from another thread than step
        self._armed: list[_Armed] = []
        self._active: dict[tuple[str, Any], _Active] = {}
        self.fault_log: list[tuple[float, str, str]] = []
        self._fx: dict[str, Any] = {}  # effects of the active faults, rebuilt on every change
        self._tx_faults: dict[str, dict[str, Any]] = {}
        self._delayed: list[tuple[float, can.Message]] = []
        self._sent_n: dict[str, int] = dict.fromkeys(_FRAMES_OUT, 0)
        self._leak: tuple[float, float, float] | None = None
        self._spike_next = 0.0
        self._spike_t_on: float | None = None
        for text in cfg.faults:
            self.inject_text(text)

    @property
    def receive_ids(self) -> list[int]:
        return sorted(self._ids)

    @property
    def time_s(self) -> float:
        """Press time: periods run since construction times the period."""
        return self.cycle * self.period_s

    # ------------------------------------------------------------------------------- fault injection
    def inject(self, name: str, *, at_s: float | None = None, at_y_m: float | None = None,
               duration_s: float = 0.0, **params: Any) -> FaultInjection:
        """Switch fault ``name`` on (see :data:`.faults.FAULTS` for names and parameters).

        Without ``at_s``/``at_y_m`` it takes effect from the next period; ``at_s`` is press time
        (:attr:`time_s`), ``at_y_m`` the first time the true slide position reaches that level. It stays
        until :meth:`clear` or for ``duration_s`` (> 0). Injecting the same fault on the same target
        (sensor, solenoid, frame) again replaces the earlier one. Raises :class:`FaultError` (a ValueError)
        naming the fault, the key and what is allowed."""
        return self.schedule(FaultInjection.make(name, at_s=at_s, at_y_m=at_y_m, duration_s=duration_s,
                                                 **params))

    def inject_text(self, text: str) -> FaultInjection:
        """As :meth:`inject`, from the text form ``NAME [key=value ...]`` used in YAML and on the command line."""
        return self.schedule(FaultInjection.parse(text))

    def schedule(self, inj: FaultInjection) -> FaultInjection:
        """Arm an already validated injection."""
        side = None
        if inj.at_y_m is not None:
            side = 1.0 if self.plant.y > inj.at_y_m else -1.0
        with self._lock:
            self._armed.append(_Armed(inj, side))
        return inj

    def clear(self, name: str | None = None, **target: Any) -> int:
        """Switch faults off now (and drop armed ones): all, all of ``name``, or ``name`` on one target
        (``clear("valve_stuck", solenoid=4)``). Returns how many were removed."""
        def match(inj: FaultInjection) -> bool:
            if name is not None and inj.name != name:
                return False
            return all(_same(inj.get(k), v) for k, v in target.items())

        with self._lock:
            n0 = len(self._armed)
            self._armed = [a for a in self._armed if not match(a.inj)]
            removed = n0 - len(self._armed)
            for key in [k for k, a in self._active.items() if match(a.inj)]:
                self._switch_off(key)
                removed += 1
            if removed:
                self._apply()
        return removed

    @property
    def active_faults(self) -> tuple[str, ...]:
        return tuple(sorted({a.inj.name for a in self._active.values()}))

    @property
    def active_injections(self) -> tuple[FaultInjection, ...]:
        return tuple(a.inj for a in self._active.values())

    @property
    def armed_injections(self) -> tuple[FaultInjection, ...]:
        return tuple(a.inj for a in self._armed)

    def _switch_off(self, key: tuple[str, Any]) -> None:
        a = self._active.pop(key)
        self.fault_log.append((self.time_s, "off", str(a.inj)))

    def _update_faults(self, tp: float) -> None:
        changed = False
        for key in [k for k, a in self._active.items() if a.t_off is not None and tp >= a.t_off - 1e-12]:
            self._switch_off(key)
            changed = True
        if self._armed:
            y = self.plant.y
            due: list[_Armed] = []
            keep: list[_Armed] = []
            for a in self._armed:
                inj = a.inj
                ok = inj.at_s is None or tp >= inj.at_s - 1e-12
                if ok and inj.at_y_m is not None:
                    ok = a.side is not None and (y - inj.at_y_m) * a.side <= 0.0
                (due if ok else keep).append(a)
            self._armed = keep
            for a in due:
                inj = a.inj
                if inj.key in self._active:
                    self._switch_off(inj.key)
                self._active[inj.key] = _Active(inj, tp, tp + inj.duration_s if inj.duration_s > 0.0 else None)
                self.fault_log.append((tp, "on", str(inj)))
                changed = True
        if changed:
            self._apply()

    def _apply(self) -> None:
        """Set every component's fault switches from the active injections (defaults when none)."""
        fx: dict[str, Any] = {}
        tx: dict[str, dict[str, Any]] = {}
        pf = self.plant.faults
        pf.leakage_scale, pf.balance_leak, pf.extra_force_n = 1.0, 0.0, 0.0
        stuck: list[bool | None] = [None, None, None, None]
        self._leak = None
        d, vn = self.drive, self.valves
        d.forced_fault, d.forced_state, d.ignore_commands, d.sto = False, None, False, False
        vn.estop_pressed = vn.io_error = False
        ps = {"p1": self.p1_sensor, "p2": self.p2_sensor}
        for s in (self.pos_sensor, *ps.values()):
            s.frozen, s.offset, s.hold = False, 0.0, None
        for a in self._active.values():
            inj, n = a.inj, a.inj.name
            g = inj.get
            if n == "position_freeze":
                self.pos_sensor.frozen = True
            elif n == "position_offset":
                self.pos_sensor.offset = float(g("offset_m"))
            elif n in ("position_dropout", "position_sensor_error"):
                fx[n] = True
            elif n == "position_spike":
                fx[n] = (float(g("magnitude_m")), float(g("every_s")))
                if self._spike_t_on != a.t_on:  # a new spike injection (not just another fault changing)
                    self._spike_t_on, self._spike_next = a.t_on, a.t_on
            elif n == "position_out_of_range":
                fx[n] = g("end")
            elif n == "pressure_open_wire":
                fx[f"open_{g('sensor')}"] = True
            elif n == "pressure_stuck":
                s = ps[str(g("sensor"))]
                v = float(g("value_pa"))
                if v < -1e5:
                    s.frozen = True
                else:
                    s.hold = v
            elif n == "pressure_offset":
                ps[str(g("sensor"))].offset = float(g("offset_pa"))
            elif n == "drive_fault":
                d.forced_fault, d.forced_fault_code = True, int(g("code"))
            elif n == "drive_disable":
                d.forced_state = _STATES[str(g("state"))]
            elif n == "drive_ignore_commands":
                d.ignore_commands = True
            elif n == "valve_stuck":
                stuck[int(g("solenoid")) - 1] = g("state") == "open"
            elif n == "spool_feedback_wrong":
                fx.setdefault("spool_wrong", set()).add(int(g("solenoid")) - 1)
            elif n == "valve_io_error":
                vn.io_error = True
                fx[n] = True
            elif n == "estop":
                vn.estop_pressed = True
                d.sto = bool(g("sto"))
            elif n == "leakage":
                self._leak = (float(g("scale")), float(g("growth_per_s")), a.t_on)
                pf.leakage_scale = self._leak[0]
            elif n == "balance_leak":
                pf.balance_leak = float(g("coeff_m3_s_pa"))
            elif n == "extra_force":
                pf.extra_force_n = float(g("force_n"))
            elif n.startswith("frame_"):
                frames = _FRAMES_OUT if g("frame") == "all" else (str(g("frame")),)
                for fr in frames:
                    tx.setdefault(fr, {})[n] = inj
        pf.stuck = tuple(stuck)
        self._fx, self._tx_faults = fx, tx

    # ----------------------------------------------------------------------------------- the period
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
        """One node period at time t (seconds, any monotonic base; faults use :attr:`time_s`)."""
        tp = self.cycle * self.period_s
        if self._armed or self._active:
            with self._lock:
                self._update_faults(tp)
            if self._leak is not None:
                s0, rate, t_on = self._leak
                self.plant.faults.leakage_scale = s0 + rate * (tp - t_on)
        self._receive(t)
        dt = self.period_s
        speed, enabled = self.drive.update(t, dt)
        inp = self.inputs
        inp.speed_cmd_rps, inp.drive_enabled, inp.sol = speed, enabled, self.valves.update(t)
        self.plant.step(inp, dt)
        self._send_due(tp)
        self.cycle += 1

    # ------------------------------------------------------------------------------------ transmit
    def _encode(self, name: str, **values: float | int) -> bytes:
        enc = self._enc[name]
        tf = self._tx_faults.get(name)
        if tf and "frame_repeat_counter" in tf and self._sent_n[name] > 0:
            enc.counter = (enc.counter - 1) & 0xF
        return enc.encode_into(values)

    def _send(self, name: str, data: bytes, tp: float) -> None:
        tf = self._tx_faults.get(name)
        self._sent_n[name] += 1
        if tf:
            drop = tf.get("frame_drop")
            if drop is not None and float(self._fault_rng.random()) < float(drop.get("probability")):
                return
            crc = tf.get("frame_bad_crc")
            if crc is not None and self._sent_n[name] % int(crc.get("every")) == 0:
                data = bytes([data[0] ^ 0x5A]) + data[1:]
            wl = tf.get("frame_wrong_length")
            if wl is not None:
                n = int(wl.get("dlc"))
                data = data[:n] if n <= len(data) else data + bytes(n - len(data))
            dl = tf.get("frame_delay")
            if dl is not None and float(dl.get("delay_s")) > 0.0:
                m = can.Message(arbitration_id=self.codec.frame_ids[name], is_extended_id=False, data=data)
                self._delayed.append((tp + float(dl.get("delay_s")), m))
                return
        msg = self._msg[name]
        msg.data = bytearray(data)
        msg.dlc = len(data)
        self._put(msg)

    def _put(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=0.0)
            self.tx_count += 1
        except (can.CanError, OSError):
            pass  # a real transducer does not crash on a full queue either; the daemon sees the gap

    def _send_due(self, tp: float) -> None:
        if self._delayed:
            due = [m for ts, m in self._delayed if ts <= tp + 1e-12]
            self._delayed = [(ts, m) for ts, m in self._delayed if ts > tp + 1e-12]
            for m in due:
                self._put(m)
        k, p, ev, fx = self.cycle, self.plant, self._every, self._fx
        if k % ev["PositionFeedback"] == 0 and "position_dropout" not in fx:
            y = self.pos_sensor.measure(p.y)
            spike = fx.get("position_spike")
            if spike is not None and tp >= self._spike_next - 1e-12:
                y += spike[0]
                self._spike_next = tp + spike[1] if spike[1] > 0.0 else float("inf")
            y_mm = y * 1e3
            oor = not (-10.0 <= y_mm <= 1010.0)
            end = fx.get("position_out_of_range")
            if end is not None:
                oor, y_mm = True, (1010.0 if end == "high" else -10.0)
            y_mm = min(1010.0, max(-10.0, y_mm))
            self._send("PositionFeedback", self._encode(
                "PositionFeedback", Position=round(y_mm, 4), SensorError=int("position_sensor_error" in fx),
                OutOfRange=int(oor)), tp)
        if k % ev["PressureP1Feedback"] == 0:
            self._send_pressure("PressureP1Feedback", self.p1_sensor, p.p1, "open_p1" in fx, tp)
        if k % ev["PressureP2Feedback"] == 0:
            self._send_pressure("PressureP2Feedback", self.p2_sensor, p.p2, "open_p2" in fx, tp)
        if k % ev["ServoStatus"] == 0:
            rpm = max(-5000.0, min(5000.0, round(p.motor_speed_rps * 60.0, 2)))
            torque = max(-320.0, min(320.0, round(p.motor_torque_nm, 2)))
            self._send("ServoStatus", self._encode(
                "ServoStatus", ActualSpeed=rpm, Torque=torque, DriveState=int(self.drive.state),
                FaultCode=self.drive.fault_code), tp)
        if k % ev["ValveStatus"] == 0:
            sp = [s > 0.5 for s in p.spool]
            for i in fx.get("spool_wrong", ()):
                sp[i] = not sp[i]
            self._send("ValveStatus", self._encode(
                "ValveStatus", Spool1DT=int(sp[0]), Spool2DT=int(sp[1]), Spool3DT=int(sp[2]),
                Spool4DT=int(sp[3]), ChargeValveOpen=int(p.prefill_open > 0.5),
                EStopOk=int(not self.valves.estop_pressed), IoError=int("valve_io_error" in fx)), tp)

    def _send_pressure(self, name: str, sensor: PressureSensor, true_pa: float, open_wire: bool, tp: float) -> None:
        if open_wire:
            mpa, err = -0.1, 1
        else:
            mpa, err = round(min(self._pmax, max(-0.1e6, sensor.measure(true_pa))) / 1e6, 3), 0
        self._send(name, self._encode(name, Pressure=mpa, SensorError=err), tp)


def _same(a: Any, b: Any) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)
