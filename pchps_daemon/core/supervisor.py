"""Safety rules: staleness, plausibility and limits -> faults (as data) and the safe override.

The daemon is not the press's safety function (the e-stop chain, STO, spring-return valves and the
balance valve are), but it must never command against them: every fault here latches, forces the
safe command (or a controlled stop first), and only an operator reset with the cause gone clears it.
"""

from __future__ import annotations

from ..settings import LimitSettings
from .faults import FLOOR, Fault, FaultCode, Level
from .feedback import Measurements
from .model import DriveState

_SOURCE_FAULT = {
    "position": FaultCode.POSITION_LOST,
    "p1": FaultCode.PRESSURE_P1_LOST,
    "p2": FaultCode.PRESSURE_P2_LOST,
    "drive": FaultCode.DRIVE_HEARTBEAT_LOST,
    "valves": FaultCode.VALVE_IO_LOST,
}


class Supervisor:
    def __init__(self, limits: LimitSettings, period_s: float) -> None:
        self.lim = limits
        self.period_s = period_s
        self.latched: dict[FaultCode, Fault] = {}
        self.history: list[Fault] = []  # bounded: the newest 200
        self._ferr_since: float | None = None
        self._new: list[Fault] = []

    # -- state ------------------------------------------------------------------------------------
    @property
    def level(self) -> Level | None:
        """Highest latched reaction level, or None when healthy."""
        worst = None
        for f in self.latched.values():
            if f.level > Level.WARNING and (worst is None or f.level > worst):
                worst = f.level
        return worst

    @property
    def active(self) -> Fault | None:
        """The latched fault with the highest level (first found wins on a tie)."""
        best: Fault | None = None
        for f in self.latched.values():
            if best is None or f.level > best.level:
                best = f
        return best

    def raise_fault(self, code: FaultCode, message: str, t: float, level: Level | None = None) -> Fault | None:
        """Latch a fault (once per code until reset); never below its safe floor."""
        if code in self.latched:
            return None
        floor = FLOOR.get(code, Level.SAFE_STOP)
        lvl = floor if level is None or level < floor else level
        f = Fault(code, lvl, message, t)
        self.latched[code] = f
        self.history.append(f)
        del self.history[:-200]
        self._new.append(f)
        return f

    def take_new(self) -> list[Fault]:
        """Faults raised since the last call (for the log and the status frame)."""
        new, self._new = self._new, []
        return new

    def reset(self, m: Measurements, t: float) -> tuple[bool, str]:
        """Clear latched faults if no cause persists; never moves anything."""
        causes = self.persisting_causes(m)
        if causes:
            return False, "reset refused, cause persists: " + "; ".join(causes)
        self.latched.clear()
        self._ferr_since = None
        return True, "faults cleared"

    def persisting_causes(self, m: Measurements) -> list[str]:
        lim = self.lim
        out = [f"{src} frames missing for {m.age[src]} cycles" for src in _SOURCE_FAULT
               if not m.fresh(src, lim.stale_cycles)]
        if not m.estop_ok:
            out.append("e-stop / safety chain open")
        if m.drive_state is DriveState.FAULT:
            out.append(f"drive in fault (code {m.drive_fault_code})")
        if m.position_error or m.position_out_of_range:
            out.append("position transducer reports an error")
        if m.p1_error or m.p2_error:
            out.append("pressure transducer reports an error")
        if max(m.p1, m.p2) >= lim.pressure_trip_pa:
            out.append(f"pressure {max(m.p1, m.p2) / 1e6:.2f} MPa at or above the trip limit")
        if m.bus_error:
            out.append(f"bus: {m.bus_error}")
        return out

    # -- the per-cycle check ----------------------------------------------------------------------
    def check(self, t: float, m: Measurements, *, moving: bool, drive_expected: bool,
              ref_pos: float | None, ref_vel: float, v_est: float, sol_cmd: tuple[bool, ...],
              sol_cmd_age_s: float, enable_age_s: float) -> None:
        """One cycle of monitors. ``*_age_s``: how long the command has been unchanged / enabled."""
        lim = self.lim
        for src, code in _SOURCE_FAULT.items():
            if not m.fresh(src, lim.stale_cycles):
                self.raise_fault(code, f"no valid {src} frame for {m.age[src]} cycles "
                                       f"(limit {lim.stale_cycles})", t)
        if m.bus_error:
            self.raise_fault(FaultCode.BUS_ERROR, f"CAN bus: {m.bus_error}", t)
        if not m.estop_ok and m.fresh("valves", lim.stale_cycles):
            self.raise_fault(FaultCode.ESTOP, "e-stop / safety chain input open", t)
        if m.fresh("position", lim.stale_cycles):
            if m.position_error:
                self.raise_fault(FaultCode.POSITION_SENSOR_ERROR, "position transducer error flag set", t)
            if m.position_out_of_range:
                self.raise_fault(FaultCode.POSITION_OUT_OF_RANGE,
                                 f"position transducer out of range (y = {m.y * 1e3:.3f} mm)", t)
        if m.p1_error or m.p2_error:
            which = "p1" if m.p1_error else "p2"
            self.raise_fault(FaultCode.PRESSURE_SENSOR_ERROR, f"{which} transducer error flag set", t)
        if m.fresh("drive", lim.stale_cycles):
            if m.drive_state is DriveState.FAULT:
                self.raise_fault(FaultCode.DRIVE_FAULT, f"servo drive fault code {m.drive_fault_code}", t)
            elif drive_expected and enable_age_s > 0.1 and m.drive_state is not DriveState.ENABLED:
                self.raise_fault(FaultCode.DRIVE_NOT_ENABLED, f"drive in state "
                                 f"{m.drive_state.name.lower()} while enabled for {enable_age_s:.2f} s", t)
        pmax = max(m.p1, m.p2)
        if pmax >= lim.pressure_trip_pa:
            self.raise_fault(FaultCode.PRESSURE_TRIP, f"pressure {pmax / 1e6:.2f} MPa >= trip limit "
                                                      f"{lim.pressure_trip_pa / 1e6:.2f} MPa", t)
        elif pmax >= lim.pressure_work_limit_pa and moving:
            self.raise_fault(FaultCode.PRESSURE_WORK_LIMIT, f"pressure {pmax / 1e6:.2f} MPa >= working "
                                                            f"limit {lim.pressure_work_limit_pa / 1e6:.2f} MPa", t)
        if abs(v_est) > lim.overspeed_m_s:
            self.raise_fault(FaultCode.OVERSPEED, f"slide speed {v_est * 1e3:.1f} mm/s > limit "
                                                  f"{lim.overspeed_m_s * 1e3:.1f} mm/s", t)
        if moving and not (lim.soft_min_m <= m.y <= lim.soft_max_m):
            self.raise_fault(FaultCode.SOFT_LIMIT, f"position {m.y * 1e3:.3f} mm outside soft limits "
                                                   f"[{lim.soft_min_m * 1e3:.1f}, {lim.soft_max_m * 1e3:.1f}] mm", t)
        # following error, speed-scaled with a floor (as LinuxCNC FERROR / MIN_FERROR), held for a window
        if ref_pos is not None:
            allowed = lim.following_error_min_m + lim.following_error_per_speed_s * abs(ref_vel)
            err = m.y - ref_pos
            if abs(err) > allowed:
                if self._ferr_since is None:
                    self._ferr_since = t
                elif t - self._ferr_since >= lim.following_error_window_s:
                    self.raise_fault(FaultCode.FOLLOWING_ERROR, f"following error {err * 1e3:.3f} mm > "
                                                                f"{allowed * 1e3:.3f} mm", t)
            else:
                self._ferr_since = None
        else:
            self._ferr_since = None
        # valve spool feedback must follow the command within its switching time
        if m.fresh("valves", lim.stale_cycles) and sol_cmd_age_s > lim.spool_mismatch_s:
            for i in range(4):
                if m.spool[i] != sol_cmd[i]:
                    self.raise_fault(FaultCode.SPOOL_MISMATCH, f"{i + 1}DT spool feedback {int(m.spool[i])} "
                                                               f"contradicts command {int(sol_cmd[i])}", t)
                    break
