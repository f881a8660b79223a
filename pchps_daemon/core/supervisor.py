"""Safety rules: staleness, plausibility and limits -> faults (as data) and the safe override.

The daemon is not the press's safety function (the e-stop chain, STO, spring-return valves and the
balance valve are), but it must never command against them: every fault here latches, forces the
safe command (or a controlled stop first), and only an operator reset with the cause gone clears it.

Pure and clocked from outside. Each cycle the core calls :meth:`Supervisor.filter_position` (spike
filter, before anything uses the position) and :meth:`Supervisor.check` with a :class:`CycleContext`
describing what it commanded last cycle (the command the press is acting on now). Every monitor and
its limit, in the order of ``check``:

==========================  ==================================================  =====================
fault                       condition                                           limit (LimitSettings)
==========================  ==================================================  =====================
*_LOST                      no valid frame from a source for N of its periods   stale_cycles
BUS_ERROR / _PASSIVE        adapter reports bus-off/down / error-passive        -
FRAME_ERRORS (warning)      more rejected frames than the limit per window      frame_error_limit/_window_s
ESTOP                       safety-chain input open on a fresh ValveStatus      -
VALVE_IO_ERROR              the valve module's own error flag                   -
POSITION_SENSOR_ERROR       transducer error flag                               -
POSITION_OUT_OF_RANGE       transducer out-of-range flag                        -
POSITION_SPIKES             jump > overspeed*dt + margin, repeated in window    position_jump_margin_m, ..
POSITION_FROZEN             pump turning with 1DT xor 2DT, position still       frozen_*
PRESSURE_SENSOR_ERROR       error flag, or reading below the open-wire level    pressure_min_valid_pa
PRESSURE_STUCK              bit-identical reading while the pump delivers       pressure_stuck_window_s
PRESSURE_IMPLAUSIBLE        drive torque vs D p / (2 pi eta) off, for a window  torque_*
DRIVE_FAULT / NOT_ENABLED   drive reports fault / not enabled after the timeout drive_enable_timeout_s
DRIVE_NOT_FOLLOWING         enabled after disable; speed off the command        drive_speed_*
PRESSURE_TRIP / WORK_LIMIT  max(p1, p2) at the trip / working limit             pressure_trip_pa / _work_
OVERSPEED                   |v| above the limit                                 overspeed_m_s
SOFT_LIMIT                  outside the soft limits *and* commanded further out soft_min_m / soft_max_m
FOLLOWING_ERROR             |y - ref| > floor + k |ref_vel| for the window       following_error_*
HOLD_DRIFT                  hold: |y - target|; idle: |y - y_settled| too large hold_drift_m, _settle_s
STAGE_TIMEOUT               an open-loop stage lasts too long                   cycle.stage_timeout_s
DECOMPRESSION_FAILED        decompression too slow, or fast-up with cap press.  cycle.decompress_*, ...
CHANGEOVER_OVERRUN          fast stages past the changeover point               changeover_overrun_m
SPOOL_MISMATCH              spool feedback != command after the switching time  spool_mismatch_s
==========================  ==================================================  =====================
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from ..settings import CycleSettings, LimitSettings
from .control.base import NominalModel
from .faults import FLOOR, Fault, FaultCode, Level
from .feedback import Measurements
from .model import DriveState, Stage

_SOURCE_FAULT = {
    "position": FaultCode.POSITION_LOST,
    "p1": FaultCode.PRESSURE_P1_LOST,
    "p2": FaultCode.PRESSURE_P2_LOST,
    "drive": FaultCode.DRIVE_HEARTBEAT_LOST,
    "valves": FaultCode.VALVE_IO_LOST,
}
_OPEN_LOOP_STAGES = (Stage.FAST_DOWN, Stage.TRANSFER, Stage.FAST_UP, Stage.STOPPING)
_PUMP_ZERO = frozenset({FaultCode.PRESSURE_WORK_LIMIT})
"""Controlled-stop faults whose stop does not ramp: the pump speed goes to zero at once."""

# Hot-path constants: in CPython 3.11 reading an enum member through its class (``Stage.IDLE``) costs about
# 70 ns, a module global about 5 ns; ``check`` compares a dozen of them every cycle.
_IDLE, _FAST_DOWN, _TRANSFER = Stage.IDLE, Stage.FAST_DOWN, Stage.TRANSFER
_HOLD, _DECOMPRESS, _FAST_UP = Stage.HOLD, Stage.DECOMPRESS, Stage.FAST_UP
_DRIVE_ENABLED, _DRIVE_FAULT = DriveState.ENABLED, DriveState.FAULT


@dataclass(slots=True)
class CycleContext:
    """What the core commanded (the command the press acts on during this cycle) and where it is."""

    stage: Stage = Stage.IDLE
    stage_elapsed_s: float = 0.0
    ref_pos: float | None = None  # closed-loop reference position, None in open loop
    ref_vel: float = 0.0
    v_est: float = 0.0  # slide speed from the observer, m/s
    u_cmd: float = 0.0  # pump speed sent last cycle, rev/s
    sol_cmd: tuple[bool, bool, bool, bool] = (False, False, False, False)
    sol_cmd_age_s: float = 0.0  # how long the solenoid command has been unchanged
    drive_expected: bool = False  # enable was sent
    enable_age_s: float = 0.0  # how long enable has been sent


@dataclass(slots=True)
class _Since:
    """Start time of a condition that must hold for a window (None = not holding)."""

    t: float | None = None

    def hold(self, cond: bool, t: float, window: float) -> bool:
        """True once ``cond`` has held continuously for ``window``."""
        if not cond:
            self.t = None
            return False
        if self.t is None:
            self.t = t
        return t - self.t >= window


@dataclass(slots=True)
class _Trackers:
    ferr: _Since = field(default_factory=_Since)
    torque: _Since = field(default_factory=_Since)
    drive_off: _Since = field(default_factory=_Since)
    drive_speed: _Since = field(default_factory=_Since)
    y_good: float | None = None  # last accepted position sample
    t_good: float = 0.0
    spikes: deque[float] = field(default_factory=lambda: deque(maxlen=128))
    fz_y: float | None = None  # frozen-position reference
    fz_t: float = 0.0
    p_last: list[float | None] = field(default_factory=lambda: [None, None])
    p_since: list[float] = field(default_factory=lambda: [0.0, 0.0])
    idle_since: float | None = None
    drift_ref: float | None = None
    fe_t0: float | None = None  # frame-error window start and count at its start
    fe_n0: int = 0


class Supervisor:
    def __init__(self, limits: LimitSettings, period_s: float, cycle: CycleSettings | None = None,
                 model: NominalModel | None = None) -> None:
        self.lim = limits
        self.period_s = period_s
        self.cycle = cycle or CycleSettings()
        self.model = model or NominalModel()
        self.latched: dict[FaultCode, Fault] = {}
        self.history: list[Fault] = []  # bounded: the newest 200
        self.spikes_filtered = 0  # position samples replaced by the last good one, cumulative
        self._tr = _Trackers()
        self._new: list[Fault] = []
        self._v = 0.0

    # -- state ------------------------------------------------------------------------------------
    @property
    def level(self) -> Level | None:
        """Highest latched reaction level, or None when healthy (warnings do not count)."""
        worst = None
        for f in self.latched.values():
            if f.level > Level.WARNING and (worst is None or f.level > worst):
                worst = f.level
        return worst

    @property
    def active(self) -> Fault | None:
        """The latched fault with the highest level; on a tie an open e-stop (it explains the drive and valve
        faults that follow it), else the first one raised."""
        best: Fault | None = None
        for f in self.latched.values():
            if best is None or (f.level, f.code is FaultCode.ESTOP) > (best.level, best.code is FaultCode.ESTOP):
                best = f
        return best

    @property
    def pump_zero(self) -> bool:
        """A latched fault wants the pump speed at zero at once (not ramped)."""
        return any(c in self.latched for c in _PUMP_ZERO)

    def raise_fault(self, code: FaultCode, message: str, t: float, level: Level | None = None) -> Fault | None:
        """Latch a fault (once per code until reset); never below its safe floor."""
        if code in self.latched:
            return None
        floor = FLOOR.get(code, Level.SAFE_STOP)
        if self.lim.escalate and code.name.lower() in {n.strip() for n in self.lim.escalate.split(",")}:
            floor = Level.SAFE_STOP  # configured: raised, never lowered
        lvl = floor if level is None or level < floor else level
        f = Fault(code, lvl, message, t)
        self.latched[code] = f
        self.history.append(f)
        del self.history[:-200]
        self._new.append(f)
        return f

    @property
    def has_new(self) -> bool:
        return bool(self._new)

    def take_new(self) -> list[Fault]:
        """Faults raised since the last call (for the log and the status frame)."""
        new, self._new = self._new, []
        return new

    def reset(self, m: Measurements, t: float) -> tuple[bool, str]:
        """Clear latched faults if no cause persists; never moves anything."""
        causes = self.persisting_causes(m)
        if causes:
            return False, "reset refused, cause persists: " + "; ".join(causes)
        n = len(self.latched)
        self.latched.clear()
        self._tr = _Trackers()  # every monitor starts again from the present measurements
        return True, f"{n} fault(s) cleared; start a new cycle to move"

    def persisting_causes(self, m: Measurements) -> list[str]:
        lim = self.lim
        out = [f"{src} frames missing for {m.age[src]} cycles" for src in _SOURCE_FAULT
               if not m.fresh(src, lim.stale_cycles)]
        if not m.estop_ok:
            out.append("e-stop / safety chain open")
        if m.io_error:
            out.append("valve module reports an I/O error")
        if m.drive_state is DriveState.FAULT:
            out.append(f"drive in fault (code {m.drive_fault_code})")
        if m.position_error or m.position_out_of_range:
            out.append("position transducer reports an error")
        if m.p1_error or m.p2_error:
            out.append("pressure transducer reports an error")
        for name, p in (("p1", m.p1), ("p2", m.p2)):
            if p < lim.pressure_min_valid_pa:
                out.append(f"{name} reads {p / 1e6:.3f} MPa (open wire)")
        if max(m.p1, m.p2) >= lim.pressure_trip_pa:
            out.append(f"pressure {max(m.p1, m.p2) / 1e6:.2f} MPa at or above the trip limit")
        if abs(self._v) > lim.overspeed_m_s:
            out.append(f"slide still moving at {self._v * 1e3:.1f} mm/s")
        if m.bus_error:
            out.append(f"bus: {m.bus_error}")
        return out

    def clip_position(self, y: float) -> float:
        """A requested position clipped into the soft travel limits (jog and move targets)."""
        return min(self.lim.soft_max_m, max(self.lim.soft_min_m, y))

    # -- position spike filter (before anything uses m.y) ------------------------------------------
    def filter_position(self, t: float, m: Measurements) -> None:
        """Replace a new position sample that jumps further than the slide can move by the last good one.

        Counts every spike; ``position_spike_limit`` of them within ``position_spike_window_s`` latch
        POSITION_SPIKES. Writes the filtered value back into ``m.y`` (the adapter overwrites it with the
        next frame, so nothing is lost)."""
        if m.age["position"] != 0:
            return
        tr, lim = self._tr, self.lim
        y = m.y
        if tr.y_good is None:
            tr.y_good, tr.t_good = y, t
            return
        dt = t - tr.t_good
        if self.period_s > dt:  # dt = max(t - t_good, period_s) without the builtin call (same result)
            dt = self.period_s
        allowed = lim.overspeed_m_s * dt + lim.position_jump_margin_m
        jump = y - tr.y_good
        if abs(jump) <= allowed:
            tr.y_good, tr.t_good = y, t
            return
        self.spikes_filtered += 1
        tr.spikes.append(t)
        while tr.spikes and t - tr.spikes[0] > lim.position_spike_window_s:
            tr.spikes.popleft()
        if len(tr.spikes) >= lim.position_spike_limit:
            self.raise_fault(FaultCode.POSITION_SPIKES, f"position jumped {jump * 1e3:+.3f} mm in {dt * 1e3:.1f} ms "
                                                        f"(allowed {allowed * 1e3:.3f} mm), {len(tr.spikes)} spikes "
                                                        f"within {lim.position_spike_window_s:g} s", t)
        m.y = tr.y_good

    # -- the per-cycle check ----------------------------------------------------------------------
    def check(self, t: float, m: Measurements, c: CycleContext) -> None:
        """One cycle of monitors (see the module table)."""
        # 1 kHz path: values read more than once are held in locals, enum members are module globals (see
        # _IDLE), min/max of two floats are conditional expressions (same result, no builtin call), and a
        # window monitor whose condition is false clears its _Since directly
        lim, tr = self.lim, self._tr
        self._v = v_est = c.v_est
        age, stale = m.age, lim.stale_cycles
        fresh_pos = age["position"] <= stale  # Measurements.fresh, without a call per source
        fresh_p1 = age["p1"] <= stale
        fresh_p2 = age["p2"] <= stale
        fresh_drive = age["drive"] <= stale
        fresh_valves = age["valves"] <= stale
        if not (fresh_pos and fresh_p1 and fresh_p2 and fresh_drive and fresh_valves):
            for src, code in _SOURCE_FAULT.items():
                if age[src] > stale:
                    self.raise_fault(code, f"no valid {src} frame for {age[src]} cycles (limit {stale})", t)
        # -- bus and frames
        if m.bus_error:
            self.raise_fault(FaultCode.BUS_ERROR, f"CAN bus: {m.bus_error}", t)
        if m.bus_error_passive:
            self.raise_fault(FaultCode.BUS_ERROR_PASSIVE, "CAN controller error-passive (many bus errors)", t)
        rejected = m.frames_rejected
        fe_t0 = tr.fe_t0
        if fe_t0 is None:
            fe_t0 = tr.fe_t0 = t
            tr.fe_n0 = rejected
        elif rejected - tr.fe_n0 > lim.frame_error_limit:
            self.raise_fault(FaultCode.FRAME_ERRORS, f"{rejected - tr.fe_n0} frames rejected within "
                                                     f"{t - fe_t0:.3f} s (limit {lim.frame_error_limit} per "
                                                     f"{lim.frame_error_window_s:g} s)", t)
        if t - fe_t0 >= lim.frame_error_window_s:
            tr.fe_t0, tr.fe_n0 = t, rejected
        # -- drive and I/O
        if fresh_valves:
            if not m.estop_ok:
                self.raise_fault(FaultCode.ESTOP, "e-stop / safety chain input open", t)
            if m.io_error:
                self.raise_fault(FaultCode.VALVE_IO_ERROR, "valve module reports an I/O error", t)
        if fresh_drive:
            if m.drive_state is _DRIVE_FAULT:
                self.raise_fault(FaultCode.DRIVE_FAULT, f"servo drive fault code {m.drive_fault_code}", t)
            elif c.drive_expected and c.enable_age_s > lim.drive_enable_timeout_s \
                    and m.drive_state is not _DRIVE_ENABLED:
                self.raise_fault(FaultCode.DRIVE_NOT_ENABLED, f"drive in state {m.drive_state.name.lower()} "
                                                              f"while enable was sent for {c.enable_age_s:.3f} s "
                                                              f"(limit {lim.drive_enable_timeout_s:g} s)", t)
            self._drive_following(t, m, c)
        # -- sensors
        sol = c.sol_cmd
        # the pump delivers into one chamber (1DT xor 2DT) at speed: min(|u_cmd|, |n|) >= frozen_min_speed_rps
        if sol[0] != sol[1]:
            u_abs, n_abs = abs(c.u_cmd), abs(m.drive_speed_rps)
            delivering = (n_abs if n_abs < u_abs else u_abs) >= lim.frozen_min_speed_rps
        else:
            delivering = False
        if fresh_pos:
            if m.position_error:
                self.raise_fault(FaultCode.POSITION_SENSOR_ERROR, "position transducer error flag set", t)
            if m.position_out_of_range:
                self.raise_fault(FaultCode.POSITION_OUT_OF_RANGE,
                                 f"position transducer out of range (y = {m.y * 1e3:.3f} mm)", t)
            self._frozen(t, m, delivering)
        p1, p2 = m.p1, m.p2
        if fresh_p1:
            self._pressure(t, 0, "p1", p1, m.p1_error, age["p1"], delivering and sol[0])
        if fresh_p2:
            self._pressure(t, 1, "p2", p2, m.p2_error, age["p2"], delivering and sol[1])
        if fresh_drive and fresh_p1 and fresh_p2:
            self._torque(t, m, c)
        # -- hydraulics
        pmax = p2 if p2 > p1 else p1  # max(p1, p2)
        moving = c.stage is not _IDLE
        if pmax >= lim.pressure_trip_pa:
            self.raise_fault(FaultCode.PRESSURE_TRIP, f"pressure {pmax / 1e6:.2f} MPa >= trip limit "
                                                      f"{lim.pressure_trip_pa / 1e6:.2f} MPa", t)
        elif pmax >= lim.pressure_work_limit_pa and moving:
            self.raise_fault(FaultCode.PRESSURE_WORK_LIMIT, f"pressure {pmax / 1e6:.2f} MPa >= working "
                                                            f"limit {lim.pressure_work_limit_pa / 1e6:.2f} MPa", t)
        # -- motion
        if abs(v_est) > lim.overspeed_m_s:
            self.raise_fault(FaultCode.OVERSPEED, f"slide speed {v_est * 1e3:.1f} mm/s > limit "
                                                  f"{lim.overspeed_m_s * 1e3:.1f} mm/s", t)
        if fresh_pos:
            if not lim.soft_min_m <= m.y <= lim.soft_max_m:  # inside the limits: no direction to check
                self._soft_limits(t, m, c)
            self._drift(t, m, c)
        ref_pos = c.ref_pos
        if ref_pos is not None:
            allowed = lim.following_error_min_m + lim.following_error_per_speed_s * abs(c.ref_vel)
            err = m.y - ref_pos
            if abs(err) > allowed:
                if tr.ferr.hold(True, t, lim.following_error_window_s):
                    self.raise_fault(FaultCode.FOLLOWING_ERROR, f"following error {err * 1e3:+.3f} mm beyond "
                                                                f"{allowed * 1e3:.3f} mm for "
                                                                f"{lim.following_error_window_s:g} s", t)
            else:
                tr.ferr.t = None  # ferr.hold(False, ...)
        else:
            tr.ferr.t = None
        self._stages(t, m, c)
        # valve spool feedback must follow the command within its switching time
        if fresh_valves and c.sol_cmd_age_s > lim.spool_mismatch_s and m.spool != sol:  # equal: nothing to find
            for i in range(4):
                if m.spool[i] != sol[i]:
                    self.raise_fault(FaultCode.SPOOL_MISMATCH, f"{i + 1}DT spool feedback {int(m.spool[i])} "
                                                               f"contradicts command {int(sol[i])} for "
                                                               f"{c.sol_cmd_age_s:.3f} s", t)
                    break

    # -- monitors ---------------------------------------------------------------------------------
    def _frozen(self, t: float, m: Measurements, driven: bool) -> None:
        """``driven``: the pump delivers into one chamber at speed (computed once in ``check``)."""
        lim, tr = self.lim, self._tr
        if not driven or tr.fz_y is None or abs(m.y - tr.fz_y) > lim.frozen_band_m:
            tr.fz_y, tr.fz_t = m.y, t
        elif t - tr.fz_t >= lim.frozen_window_s:
            self.raise_fault(FaultCode.POSITION_FROZEN, f"position stayed within {lim.frozen_band_m * 1e3:.3f} mm "
                                                        f"of {tr.fz_y * 1e3:.3f} mm for {t - tr.fz_t:.3f} s while "
                                                        f"the pump turned at {m.drive_speed_rps:.1f} rev/s", t)

    def _pressure(self, t: float, i: int, name: str, p: float, flag: bool, age: int, fed: bool) -> None:
        """One fresh pressure transducer ``i`` (0 = p1, 1 = p2); ``fed``: the pump delivers into its chamber."""
        lim, tr = self.lim, self._tr
        if flag:
            self.raise_fault(FaultCode.PRESSURE_SENSOR_ERROR, f"{name} transducer error flag set", t)
        if p < lim.pressure_min_valid_pa:
            self.raise_fault(FaultCode.PRESSURE_SENSOR_ERROR, f"{name} reads {p / 1e6:.3f} MPa, below "
                                                              f"{lim.pressure_min_valid_pa / 1e6:.3f} MPa "
                                                              "(open wire)", t)
        if age == 0:  # stuck: only the chamber the pump feeds must change while it delivers
            if p != tr.p_last[i] or not fed:
                tr.p_last[i], tr.p_since[i] = p, t
            elif t - tr.p_since[i] >= lim.pressure_stuck_window_s:
                self.raise_fault(FaultCode.PRESSURE_STUCK, f"{name} stuck at {p / 1e6:.3f} MPa for "
                                                           f"{t - tr.p_since[i]:.3f} s while the pump delivers", t)

    def _drive_following(self, t: float, m: Measurements, c: CycleContext) -> None:
        """The drive must do what it is told: follow the speed command when enabled, and disable when told."""
        lim, tr = self.lim, self._tr
        enabled = m.drive_state is _DRIVE_ENABLED
        if enabled and not c.drive_expected:
            if tr.drive_off.hold(True, t, lim.drive_enable_timeout_s):
                self.raise_fault(FaultCode.DRIVE_NOT_FOLLOWING, f"drive still enabled at {m.drive_speed_rps:.1f} "
                                                                f"rev/s {lim.drive_enable_timeout_s:g} s after "
                                                                "disable", t)
        else:
            tr.drive_off.t = None  # drive_off.hold(False, ...)
        dev = m.drive_speed_rps - c.u_cmd
        if enabled and c.drive_expected and c.enable_age_s > lim.drive_enable_timeout_s \
                and abs(dev) > lim.drive_speed_tolerance_rps:
            if tr.drive_speed.hold(True, t, lim.drive_speed_window_s):
                self.raise_fault(FaultCode.DRIVE_NOT_FOLLOWING, f"drive speed {m.drive_speed_rps:.1f} rev/s, "
                                                                f"command {c.u_cmd:.1f} rev/s for "
                                                                f"{lim.drive_speed_window_s:g} s (tolerance "
                                                                f"{lim.drive_speed_tolerance_rps:g})", t)
        else:
            tr.drive_speed.t = None  # drive_speed.hold(False, ...)

    def _torque(self, t: float, m: Measurements, c: CycleContext) -> None:
        """The drive's torque must match the pressure at the pump outlet: T = D p / (2 pi eta)."""
        lim = self.lim
        s1, s2 = c.sol_cmd[0], c.sol_cmd[1]
        n = m.drive_speed_rps
        steady = (s1 != s2) and abs(n) >= lim.torque_check_min_speed_rps \
            and abs(n - c.u_cmd) <= lim.torque_check_max_accel_rps
        if not steady:  # nothing to compare: the window starts again (torque.hold(False, ...))
            self._tr.torque.t = None
            return
        p = m.p1 if s1 else m.p2
        expected = self.model.pump_displacement * p / (2.0 * math.pi * lim.pump_efficiency)
        tol = lim.torque_tolerance_nm + lim.torque_tolerance_rel * abs(expected)
        residual = m.drive_torque_nm - expected
        if self._tr.torque.hold(abs(residual) > tol, t, lim.torque_window_s):
            side = "p1" if s1 else "p2"
            self.raise_fault(FaultCode.PRESSURE_IMPLAUSIBLE, f"drive torque {m.drive_torque_nm:.1f} N m but "
                                                             f"{side} = {(m.p1 if s1 else m.p2) / 1e6:.2f} MPa "
                                                             f"means {expected:.1f} N m (tolerance {tol:.1f})", t)

    def _soft_limits(self, t: float, m: Measurements, c: CycleContext) -> None:
        """Outside the soft limits only motion back into range is allowed."""
        lim = self.lim
        y = m.y
        s1, s2, _, s4 = c.sol_cmd
        down = bool((s1 and not s2 and c.u_cmd > 0.0) or s4)
        up = bool(s2 and not s1 and c.u_cmd > 0.0)
        if y > lim.soft_max_m and down:
            self.raise_fault(FaultCode.SOFT_LIMIT, f"position {y * 1e3:.3f} mm below the soft limit "
                                                   f"{lim.soft_max_m * 1e3:.1f} mm and moving down", t)
        elif y < lim.soft_min_m and up:
            self.raise_fault(FaultCode.SOFT_LIMIT, f"position {y * 1e3:.3f} mm above the soft limit "
                                                   f"{lim.soft_min_m * 1e3:.1f} mm and moving up", t)

    def _drift(self, t: float, m: Measurements, c: CycleContext) -> None:
        """Hold: the slide stays on the target. Idle: it stays where it settled (balance valve)."""
        lim, tr, st = self.lim, self._tr, c.stage
        if st is _HOLD and c.ref_pos is not None and c.stage_elapsed_s >= lim.hold_drift_settle_s \
                and abs(m.y - c.ref_pos) > lim.hold_drift_m:
            self.raise_fault(FaultCode.HOLD_DRIFT, f"slide {(m.y - c.ref_pos) * 1e3:+.3f} mm off the hold "
                                                   f"position (limit {lim.hold_drift_m * 1e3:.3f} mm)", t)
        if st is not _IDLE:
            tr.idle_since = tr.drift_ref = None
            return
        if tr.idle_since is None:
            tr.idle_since = t
        if tr.drift_ref is None:
            if t - tr.idle_since >= lim.hold_drift_settle_s:
                tr.drift_ref = m.y
        elif abs(m.y - tr.drift_ref) > lim.hold_drift_m:
            self.raise_fault(FaultCode.HOLD_DRIFT, f"slide drifted {(m.y - tr.drift_ref) * 1e3:+.3f} mm at rest "
                                                   f"(limit {lim.hold_drift_m * 1e3:.3f} mm)", t)

    def _stages(self, t: float, m: Measurements, c: CycleContext) -> None:
        cy, lim, st = self.cycle, self.lim, c.stage
        if st in _OPEN_LOOP_STAGES and c.stage_elapsed_s > cy.stage_timeout_s:
            self.raise_fault(FaultCode.STAGE_TIMEOUT, f"stage {st.name.lower()} still running after "
                                                      f"{c.stage_elapsed_s:.2f} s (limit {cy.stage_timeout_s:g} s)", t)
        if st is _DECOMPRESS and c.stage_elapsed_s > cy.decompress_timeout_s:
            self.raise_fault(FaultCode.DECOMPRESSION_FAILED, f"cap pressure still {m.p1 / 1e6:.2f} MPa after "
                                                             f"{c.stage_elapsed_s:.2f} s of decompression (needs < "
                                                             f"{cy.decompress_pressure_pa / 1e6:.2f} MPa)", t)
        if st is _FAST_UP:
            p_up = cy.decompress_pressure_pa + lim.fast_up_cap_margin_pa
            if m.p1 > p_up:
                self.raise_fault(FaultCode.DECOMPRESSION_FAILED, f"fast-up with cap pressure {m.p1 / 1e6:.2f} MPa "
                                                                 f"(limit {p_up / 1e6:.2f} MPa)", t)
        elif (st is _FAST_DOWN or st is _TRANSFER) and m.y > cy.slow_down_start_m + lim.changeover_overrun_m:
            self.raise_fault(FaultCode.CHANGEOVER_OVERRUN, f"{st.name.lower()} passed the changeover point "
                                                           f"{cy.slow_down_start_m * 1e3:.1f} mm at "
                                                           f"{m.y * 1e3:.3f} mm", t)
