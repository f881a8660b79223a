"""Opening the CAN bus: the one place that calls ``can.Bus``.

``ignore_config=True`` always, so no ~/.canrc or CAN_* environment variable can change the interface
under a press. Kernel receive filters (SocketCAN) keep every ID the node does not consume out of its
socket, so a flood of foreign frames costs the kernel, not the control loop.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import can

from ..errors import BusError

INTERFACES = ("socketcan", "virtual")


def open_bus(interface: str, channel: str, *, receive_ids: Iterable[int] | None = None,
             bitrate: int | None = None) -> can.BusABC:
    if interface not in INTERFACES:
        raise BusError(f"CAN interface {interface!r} is not allowed; expected one of {', '.join(INTERFACES)}")
    filters = None
    if receive_ids is not None:
        filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(set(receive_ids))]
    kwargs: dict[str, Any] = {"receive_own_messages": False}
    if interface == "virtual":
        kwargs["preserve_timestamps"] = False
    try:
        bus = can.Bus(interface=interface, channel=channel, ignore_config=True, can_filters=filters, **kwargs)
    except (OSError, can.CanError, ValueError) as exc:
        raise BusError(f"cannot open CAN {interface} channel {channel!r}: {exc}") from None
    return bus
