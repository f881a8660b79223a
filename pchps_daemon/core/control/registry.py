"""Controller names -> classes, and the one factory the daemon and the evaluation use."""

from __future__ import annotations

import types
from collections.abc import Mapping

from pchps_daemon.core.control.airc import AIRC, AIRC_PRESETS
from pchps_daemon.core.control.base import CommandLimits, NominalModel, PositionController
from pchps_daemon.core.control.pid import PID, PIDFF

CONTROLLERS: Mapping[str, type[PositionController]] = types.MappingProxyType(
    {"pid": PID, "pidff": PIDFF, "airc": AIRC})


def make_controller(name: str, gains: object | None, model: NominalModel, limits: CommandLimits,
                    period_s: float) -> PositionController:
    """Build a controller by name. ``gains`` None = the class default; for "airc" a preset name
    ("spec", "stiff", "paper") is accepted as well as an :class:`AIRCGains`."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(sorted(CONTROLLERS))}") from None
    if isinstance(gains, str):
        if cls is not AIRC:
            raise TypeError(f"a preset name is only accepted for 'airc', not {name!r}")
        try:
            gains = AIRC_PRESETS[gains]
        except KeyError:
            raise ValueError(f"unknown AIRC preset {gains!r}; allowed: {', '.join(sorted(AIRC_PRESETS))}"
                             ) from None
    return cls(gains, model, limits, period_s)
