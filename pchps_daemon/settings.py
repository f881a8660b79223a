"""The daemon's configuration schema (config/pchps.yaml): bus, loop, cycle stages, controllers, limits.

Declared with :func:`core.params.param`, so the loader, ``pchps param`` and the README read the same
units and ranges. Cross-field rules (trip below relief, windows never zero) live in ``__post_init__``
so a file that breaks them is refused at load and the daemon does not start.
"""

from __future__ import annotations

from dataclasses import dataclass

from .core.control.airc import AIRCGains
from .core.control.base import NominalModel
from .core.control.pid import PIDFFGains, PIDGains
from .core.params import nested, param

CONTROLLER_NAMES = ("pid", "pidff", "airc")


@dataclass(frozen=True)
class BusSettings:
    interface: str = param("socketcan", "-", doc="python-can interface", choices=("socketcan", "virtual"))
    channel: str = param("can0", "-", doc="CAN channel (can0, vcan0; any name on the virtual interface)")
    bitrate: int = param(1_000_000, "bit/s", 10_000, 1_000_000, doc="nominal bitrate (set by networkd)")
    receive_filters: bool = param(True, "-", doc="kernel receive filters: only the DBC's feedback IDs")


@dataclass(frozen=True)
class LoopSettings:
    period_s: float = param(0.001, "s", 0.0005, 0.010, doc="control period (1 kHz default)")
    realtime_priority: int = param(0, "-", 0, 99, doc="SCHED_FIFO priority of the loop thread; 0 = normal")
    timer_slack_ns: int = param(1000, "ns", 1, 1_000_000, doc="prctl timer slack of the loop thread")
    cpu_latency_us: int = param(0, "us", -1, 10_000, doc="PM QoS limit on CPU wake-up latency while the daemon "
                                "runs (/dev/cpu_dma_latency): 0 keeps the CPUs out of deep idle states, as cyclictest "
                                "does; -1 leaves the system's setting")
    cpu: int = param(-1, "-", -1, 4095, doc="pin the loop thread to this CPU, best one kept free of other work "
                     "(isolcpus=, nohz_full=); -1 = not pinned")
    trigger: str = param("position", "-", doc="what starts a cycle: the position frame's arrival, with the "
                         "deadline as guard (needs a bus with a descriptor, e.g. SocketCAN), or the deadline alone",
                         choices=("position", "deadline"))
    align_to_position: bool = param(True, "-", doc="phase-lock the cycle just after the position frame's "
                                    "arrival (only when the loop period equals the frame's cycle time)")
    align_margin_s: float = param(30e-6, "s", 0.0, 0.0005,
                                  doc="wake this long after the position frame's usual (99.5 %) arrival time")


@dataclass(frozen=True)
class CycleSettings:
    """The press cycle (paper section 2.1; spec section 5.2). Positions downward from TDC."""

    top_m: float = param(0.005, "m", 0.0, 0.1, doc="park position at the top (end of fast-up)")
    slow_down_start_m: float = param(0.27, "m", 0.01, 0.9, doc="changeover fast-down -> slow-down", source="spec")
    condition: int = param(1, "-", 0, 4, doc="paper Table 1 condition for slow-down; 0 = custom profile below")
    custom_jerk: float = param(0.005, "m/s^3", 1e-4, 1.0, lo_open=True, doc="custom S-curve jerk")
    custom_accel: float = param(0.005, "m/s^2", 1e-4, 1.0, doc="custom S-curve max acceleration")
    custom_speed: float = param(0.005, "m/s", 1e-4, 0.05, doc="custom S-curve max speed")
    custom_travel_m: float = param(0.020, "m", 0.0005, 0.3, doc="custom slow-down travel")
    fast_down_speed_rps: float = param(20.0, "rev/s", 0.0, 33.3, doc="pump speed during fast-down (open loop)")
    brake_distance_m: float = param(0.010, "m", 0.0, 0.1, doc="fast-down ends this far above the changeover")
    transfer_speed_rps: float = param(5.0, "rev/s", 0.5, 10.0, doc="max pump speed while creeping onto the changeover")
    transfer_gain_rps_m: float = param(20000.0, "rev/s/m", 10.0, 1e5, doc="creep speed per metre still to go")
    transfer_tolerance_m: float = param(1e-4, "m", 1e-6, 0.005, lo_open=True,
                                        doc="the S-curve starts this close to the changeover point")
    transfer_settled_speed_m_s: float = param(0.001, "m/s", 1e-5, 0.01, lo_open=True,
                                              doc="and with the slide slower than this")
    hold_time_s: float = param(2.0, "s", 0.0, 600.0, doc="position holding time", source="paper")
    decompress_pressure_pa: float = param(0.5e6, "Pa", 0.0, 5e6, doc="fast-up only below this cap pressure")
    decompress_timeout_s: float = param(1.0, "s", 0.01, 10.0, doc="decompression must finish within")
    fast_up_speed_rps: float = param(30.0, "rev/s", 1.0, 33.3, doc="pump speed during fast-up")
    fast_up_slow_zone_m: float = param(0.03, "m", 0.001, 0.2, doc="fast-up slows down linearly in this zone")
    fast_up_min_speed_rps: float = param(3.0, "rev/s", 0.5, 10.0, doc="pump speed at the end of fast-up")
    stage_timeout_s: float = param(30.0, "s", 1.0, 600.0, lo_open=True, doc="any open-loop stage must end within")


@dataclass(frozen=True)
class ControlSettings:
    slow_down: str = param("airc", "-", doc="controller in slow-down", choices=CONTROLLER_NAMES)
    hold: str = param("airc", "-", doc="controller in position hold", choices=CONTROLLER_NAMES)
    airc_preset: str = param("custom", "-", doc="'custom' uses the airc gains below; else a named preset",
                             choices=("custom", "spec", "stiff", "paper"))
    u_min_rps: float = param(0.0, "rev/s", -33.4, 0.0, doc="0: one-quadrant pump with outlet check valve")
    u_max_rps: float = param(2000 / 60, "rev/s", 1.0, 50.0, doc="max pump speed command")
    slew_rps_per_s: float = param(1000.0, "rev/s^2", 1.0, 1e5, doc="command slew limit (drive accel)")
    model: NominalModel = nested(NominalModel)
    pid: PIDGains = nested(PIDGains)
    pidff: PIDFFGains = nested(PIDFFGains)
    airc: AIRCGains = nested(AIRCGains)


@dataclass(frozen=True)
class LimitSettings:
    """Supervisor limits. A window of zero would switch a monitor off, so none may be zero."""

    stale_cycles: int = param(3, "cycles", 1, 100, doc="a source with no valid frame for longer is lost")
    soft_min_m: float = param(0.0, "m", -0.01, 1.0, doc="soft travel limit, top")
    soft_max_m: float = param(0.32, "m", 0.0, 1.0, doc="soft travel limit, bottom")
    following_error_min_m: float = param(0.002, "m", 0.0, 0.05, lo_open=True, doc="following error floor")
    following_error_per_speed_s: float = param(0.05, "s", 0.0, 1.0,
                                               doc="following error allowance per unit of reference speed")
    following_error_window_s: float = param(0.02, "s", 0.0, 1.0, lo_open=True, doc="error must persist this long")
    overspeed_m_s: float = param(0.15, "m/s", 0.0, 1.0, lo_open=True, doc="slide speed limit")
    pressure_work_limit_pa: float = param(20e6, "Pa", 0.0, 40e6, lo_open=True, doc="pump to zero, pressing stops")
    pressure_trip_pa: float = param(23e6, "Pa", 0.0, 40e6, lo_open=True, doc="safe stop")
    relief_setting_pa: float = param(25e6, "Pa", 0.0, 40e6, lo_open=True, doc="the press's relief valve setting")
    hold_drift_m: float = param(0.0005, "m", 0.0, 0.01, lo_open=True, doc="slide drift allowed in hold / idle")
    spool_mismatch_s: float = param(0.1, "s", 0.0, 2.0, lo_open=True, doc="spool feedback may lag the command")
    drive_enable_timeout_s: float = param(0.1, "s", 0.0, 2.0, lo_open=True,
                                          doc="a drive must report ENABLED this long after enable, and leave it "
                                          "this long after disable (set above the drive's own disable ramp)")
    drive_speed_tolerance_rps: float = param(3.0, "rev/s", 0.0, 33.3, lo_open=True,
                                             doc="enabled drive: |actual - commanded speed| allowed ...")
    drive_speed_window_s: float = param(0.1, "s", 0.0, 2.0, lo_open=True, doc="... for at most this long")
    frame_error_limit: int = param(10, "frames", 1, 10000, doc="more rejected frames than this per window: warning")
    frame_error_window_s: float = param(1.0, "s", 0.0, 60.0, lo_open=True, doc="window of frame_error_limit")
    position_jump_margin_m: float = param(0.0005, "m", 0.0, 0.05, lo_open=True,
                                          doc="a position step beyond overspeed * dt + this is a spike")
    position_spike_limit: int = param(2, "spikes", 1, 100,
                                      doc="this many spikes within the window is a fault (fewer: filtered, counted)")
    position_spike_window_s: float = param(1.0, "s", 0.0, 60.0, lo_open=True, doc="window of position_spike_limit")
    frozen_min_speed_rps: float = param(3.0, "rev/s", 0.0, 33.3, lo_open=True,
                                        doc="pump speed above which, with 1DT or 2DT on, the slide must move")
    frozen_band_m: float = param(0.0002, "m", 0.0, 0.01, lo_open=True,
                                 doc="position change below this counts as frozen")
    frozen_window_s: float = param(0.25, "s", 0.0, 5.0, lo_open=True, doc="frozen this long while driven: fault")
    pressure_min_valid_pa: float = param(-0.05e6, "Pa", -0.1e6, 0.0,
                                         doc="a reading below this is an open wire (4-20 mA below 4 mA)")
    pressure_stuck_window_s: float = param(1.0, "s", 0.0, 60.0, lo_open=True,
                                           doc="a bit-identical reading of the pump-fed chamber this long while "
                                           "the pump delivers (longer for transducers quieter than 1 LSB)")
    torque_check_min_speed_rps: float = param(1.0, "rev/s", 0.0, 33.3, lo_open=True,
                                              doc="pressure-vs-torque check only above this pump speed ...")
    torque_check_max_accel_rps: float = param(1.0, "rev/s", 0.0, 33.3, lo_open=True,
                                              doc="... and with |actual - commanded speed| below this")
    pump_efficiency: float = param(0.9, "-", 0.3, 1.0, lo_open=True, doc="hydro-mechanical: T = D p / (2 pi eta)")
    torque_tolerance_nm: float = param(20.0, "N m", 0.0, 500.0, lo_open=True,
                                       doc="allowed |measured - expected| drive torque, absolute part")
    torque_tolerance_rel: float = param(0.25, "-", 0.0, 2.0, doc="... plus this fraction of the expected torque")
    torque_window_s: float = param(0.2, "s", 0.0, 5.0, lo_open=True, doc="implausible this long: fault")
    hold_drift_settle_s: float = param(0.5, "s", 0.0, 10.0, lo_open=True,
                                       doc="in idle the drift reference is taken this long after stopping")
    changeover_overrun_m: float = param(0.002, "m", 0.0, 0.05, lo_open=True,
                                        doc="fast stages may pass the changeover point by at most this")
    fast_up_cap_margin_pa: float = param(0.5e6, "Pa", 0.0, 10e6, lo_open=True,
                                         doc="in fast-up the cap pressure may exceed the decompression pressure by")
    escalate: str = param("", "-", doc="comma-separated fault names whose reaction is raised to safe_stop "
                          "(e.g. 'soft_limit,hold_drift'); reactions can never be lowered below their floor")

    def __post_init__(self) -> None:
        if not self.pressure_trip_pa < self.relief_setting_pa:
            raise ValueError(f"pressure_trip_pa {self.pressure_trip_pa:g} must be below relief_setting_pa "
                             f"{self.relief_setting_pa:g}")
        if not self.pressure_work_limit_pa < self.pressure_trip_pa:
            raise ValueError(f"pressure_work_limit_pa {self.pressure_work_limit_pa:g} must be below "
                             f"pressure_trip_pa {self.pressure_trip_pa:g}")
        if not self.soft_min_m < self.soft_max_m:
            raise ValueError(f"soft_min_m {self.soft_min_m:g} must be below soft_max_m {self.soft_max_m:g}")
        from .core.faults import FaultCode  # local: settings must not import the core at module level

        names = {c.name.lower() for c in FaultCode if c is not FaultCode.NONE}
        for name in (n.strip() for n in self.escalate.split(",") if n.strip()):
            if name not in names:
                raise ValueError(f"escalate: unknown fault {name!r}; allowed: {', '.join(sorted(names))}")


@dataclass(frozen=True)
class JogSettings:
    """Hold-to-run jog: open-loop pump speed from the nominal model, ramped, inside the soft limits."""

    speed_max_m_s: float = param(0.010, "m/s", 0.0, 0.05, lo_open=True,
                                 doc="reduced speed: no jog is faster (requests above are capped)")
    speed_default_m_s: float = param(0.005, "m/s", 0.0, 0.05, lo_open=True, doc="jog speed when none is asked")
    accel_m_s2: float = param(0.05, "m/s^2", 0.0, 1.0, lo_open=True, doc="jog speed ramp, up and down")
    lease_s: float = param(0.15, "s", 0.02, 1.0, doc="a jog stops unless its client renews it within this")
    limit_margin_m: float = param(0.001, "m", 0.0, 0.05, doc="jog stops this far inside the soft limits")
    arrive_tolerance_m: float = param(2e-4, "m", 1e-6, 0.005, lo_open=True,
                                      doc="a jog of a given distance ends this close to its end point")
    creep_speed_m_s: float = param(0.001, "m/s", 0.0, 0.01, lo_open=True,
                                   doc="slowest braking speed: keeps the pump above its dead zone to the end")


@dataclass(frozen=True)
class SocketSettings:
    """The operator's control socket (ipc/) and where accepted parameter changes persist."""

    path: str = param("/run/pchps/pchps.sock", "-", doc="control socket (Unix domain)")
    group: str = param("", "-", doc="group owning the socket (mode 0660); empty = process group")
    state_file: str = param("/var/lib/pchps/params.yaml", "-",
                            doc="accepted 'pchps param set' changes, on top of the config; empty = not kept")
    audit_file: str = param("", "-", doc="audit log of every change (JSON lines); empty = the journal only")
    max_clients: int = param(8, "-", 1, 64, doc="connections served at once; more are refused")
    max_request_rate_hz: float = param(50.0, "1/s", 1.0, 10000.0,
                                       doc="requests per second served per connection (more wait)")


@dataclass(frozen=True)
class DaemonConfig:
    bus: BusSettings = nested(BusSettings)
    loop: LoopSettings = nested(LoopSettings)
    cycle: CycleSettings = nested(CycleSettings)
    control: ControlSettings = nested(ControlSettings)
    limits: LimitSettings = nested(LimitSettings)
    jog: JogSettings = nested(JogSettings)
    socket: SocketSettings = nested(SocketSettings)

    def __post_init__(self) -> None:
        c, lim = self.cycle, self.limits
        if not lim.soft_min_m <= c.top_m < c.slow_down_start_m <= lim.soft_max_m:
            raise ValueError(f"need soft_min_m <= cycle.top_m < cycle.slow_down_start_m <= soft_max_m, got "
                             f"{lim.soft_min_m:g}, {c.top_m:g}, {c.slow_down_start_m:g}, {lim.soft_max_m:g}")
        # the AIRC's observer is a discrete filter: it is stable only with w_o * period <= 0.5. Refuse the
        # combination here, at load, rather than let the daemon start and fault (or raise) in slow-down.
        ctl, ts = self.control, self.loop.period_s
        if "airc" in (ctl.slow_down, ctl.hold):
            from .core.control.airc import AIRC_PRESETS

            w_o = ctl.airc.w_o if ctl.airc_preset == "custom" else AIRC_PRESETS[ctl.airc_preset].w_o
            if w_o * ts > 0.5:
                where = "control.airc.w_o" if ctl.airc_preset == "custom" else f"airc preset {ctl.airc_preset!r}"
                raise ValueError(f"{where} {w_o:g} rad/s is too fast for loop.period_s {ts:g} s: the observer "
                                 f"needs w_o * period <= 0.5, so w_o <= {0.5 / ts:.0f} rad/s or a shorter period")
