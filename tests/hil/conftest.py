"""Fixtures for the hardware-in-the-loop suite, which needs a real kernel SocketCAN vcan0.

`make test-hil` (tools/run_hil.py) runs it where vcan0 exists: natively, or in a throwaway VM when the
host kernel has no CAN. Elsewhere the `vcan_channel` fixture skips. Under run_hil.py the environment
variable PCHPS_HIL_REQUIRE_VCAN=1 turns that skip into a failure, so a HIL run cannot pass by skipping.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

CHANNEL = "vcan0"
IFF_UP = 0x1


def _vcan_problem(channel: str) -> str | None:
    """Why `channel` cannot carry frames here, or None if it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN support"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return f"the kernel refuses AF_CAN sockets ({exc.strerror}); run `make test-hil`"
    dev = Path("/sys/class/net") / channel
    if not dev.exists():
        return f"no {channel} interface; run `make test-hil` (or `ip link add dev {channel} type vcan`)"
    if not int((dev / "flags").read_text(), 16) & IFF_UP:
        return f"{channel} exists but is down (`ip link set up {channel}`)"
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The name of an up vcan interface ("vcan0"); skips (or fails under run_hil.py) without one."""
    problem = _vcan_problem(CHANNEL)
    if problem is not None:
        if os.environ.get("PCHPS_HIL_REQUIRE_VCAN") == "1":
            pytest.fail(f"HIL run without a usable {CHANNEL}: {problem}", pytrace=False)
        pytest.skip(problem)
    return CHANNEL
