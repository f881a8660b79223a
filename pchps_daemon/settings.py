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

    def __post_init__(self) -> None:
        if not self.pressure_trip_pa < self.relief_setting_pa:
            raise ValueError(f"pressure_trip_pa {self.pressure_trip_pa:g} must be below relief_setting_pa "
                             f"{self.relief_setting_pa:g}")
        if not self.pressure_work_limit_pa < self.pressure_trip_pa:
            raise ValueError(f"pressure_work_limit_pa {self.pressure_work_limit_pa:g} must be below "
                             f"pressure_trip_pa {self.pressure_trip_pa:g}")
        if not self.soft_min_m < self.soft_max_m:
            raise ValueError(f"soft_min_m {self.soft_min_m:g} must be below soft_max_m {self.soft_max_m:g}")


@dataclass(frozen=True)
class SocketSettings:
    path: str = param("/run/pchps/pchps.sock", "-", doc="control socket (Unix domain)")
    group: str = param("", "-", doc="group owning the socket (mode 0660); empty = process group")


@dataclass(frozen=True)
class DaemonConfig:
    bus: BusSettings = nested(BusSettings)
    loop: LoopSettings = nested(LoopSettings)
    cycle: CycleSettings = nested(CycleSettings)
    control: ControlSettings = nested(ControlSettings)
    limits: LimitSettings = nested(LimitSettings)
    socket: SocketSettings = nested(SocketSettings)

    def __post_init__(self) -> None:
        c, lim = self.cycle, self.limits
        if not lim.soft_min_m <= c.top_m < c.slow_down_start_m <= lim.soft_max_m:
            raise ValueError(f"need soft_min_m <= cycle.top_m < cycle.slow_down_start_m <= soft_max_m, got "
                             f"{lim.soft_min_m:g}, {c.top_m:g}, {c.slow_down_start_m:g}, {lim.soft_max_m:g}")
