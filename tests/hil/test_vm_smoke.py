"""Smoke tests of the kernel SocketCAN stack the HIL suite runs on (real vcan0, python-can, can-utils).

They check the plumbing the daemon and the virtual press rely on before any of their own HIL tests:
frames cross between sockets, kernel receive filters keep other IDs out, and the can-utils tools
interoperate with python-can. Timeouts are generous because in the VM Python runs several times slower.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.hil

RX_TIMEOUT = 3.0
# struct can_filter { canid_t can_id; canid_t can_mask; } in native byte order.
CAN_FILTER = struct.Struct("=II")
SOL_CAN_RAW = 101  # SOL_CAN_BASE (100) + CAN_RAW (1), <linux/can/raw.h>
CAN_RAW_FILTER = 1


def open_bus(channel: str, **kwargs: object) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, ignore_config=True,
                   receive_own_messages=False, **kwargs)


@pytest.fixture
def bus_pair(vcan_channel: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    with open_bus(vcan_channel) as tx, open_bus(vcan_channel) as rx:
        yield tx, rx


def drain(bus: can.BusABC) -> None:
    while bus.recv(timeout=0) is not None:
        pass


def test_frame_crosses_between_two_sockets(
    bus_pair: tuple[can.BusABC, can.BusABC], vcan_channel: str
) -> None:
    tx, rx = bus_pair
    drain(rx)
    sent = [
        can.Message(arbitration_id=0x123, data=bytes([1, 2, 3, 4, 5, 6, 7, 8]), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE0F, data=b"\xca\xfe", is_extended_id=True),
    ]
    for msg in sent:
        tx.send(msg)
    for msg in sent:
        got = rx.recv(timeout=RX_TIMEOUT)
        assert got is not None, f"frame {msg.arbitration_id:#x} did not arrive"
        assert got.arbitration_id == msg.arbitration_id
        assert got.is_extended_id == msg.is_extended_id
        assert bytes(got.data) == bytes(msg.data)
        assert got.dlc == len(msg.data)
        assert got.channel == vcan_channel
    # receive_own_messages=False: the sender's socket does not see its own frames.
    assert tx.recv(timeout=0.2) is None


def test_kernel_filter_keeps_other_ids_out(vcan_channel: str) -> None:
    filters = [{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}]
    with open_bus(vcan_channel) as tx, open_bus(vcan_channel, can_filters=filters) as rx:
        # The filter is installed in the kernel socket, not emulated in Python.
        raw = rx.socket.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, CAN_FILTER.size * 4)
        assert len(raw) == CAN_FILTER.size
        can_id, can_mask = CAN_FILTER.unpack(raw)
        assert can_id & 0x1FFFFFFF == 0x100
        assert can_mask & 0x7FF == 0x7FF
        drain(rx)
        tx.send(can.Message(arbitration_id=0x200, data=b"\x02", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x100, data=b"\x00", is_extended_id=False))
        got = rx.recv(timeout=RX_TIMEOUT)
        assert got is not None and got.arbitration_id == 0x100
        assert bytes(got.data) == b"\x00"
        assert rx.recv(timeout=0.3) is None


needs_can_utils = pytest.mark.skipif(
    shutil.which("cansend") is None or shutil.which("candump") is None,
    reason="can-utils not installed (apt-get install can-utils; tools/run_hil.py installs it)",
)


@needs_can_utils
def test_cansend_reaches_python_can(vcan_channel: str) -> None:
    with open_bus(vcan_channel) as rx:
        drain(rx)
        subprocess.run(["cansend", vcan_channel, "123#DEADBEEF"], check=True, timeout=30)
        got = rx.recv(timeout=RX_TIMEOUT)
    assert got is not None, "cansend's frame did not arrive"
    assert got.arbitration_id == 0x123
    assert not got.is_extended_id
    assert bytes(got.data) == bytes.fromhex("DEADBEEF")


@needs_can_utils
def test_candump_log_parses_with_python_can(vcan_channel: str, tmp_path: Path) -> None:
    expected = {
        (0x321, False): bytes.fromhex("0102030405060708"),
        (0x18FF50E5, True): bytes.fromhex("A5"),
    }
    frames = [can.Message(arbitration_id=i, is_extended_id=ext, data=d) for (i, ext), d in expected.items()]
    log = tmp_path / "candump.log"
    with log.open("w") as out:
        dump = subprocess.Popen(["candump", "-L", "-n", "4", vcan_channel], stdout=out)
    try:
        # candump opens its socket at some point after the fork: keep sending until it has seen 4.
        with open_bus(vcan_channel) as tx:
            deadline = time.monotonic() + 30
            while dump.poll() is None and time.monotonic() < deadline:
                for msg in frames:
                    tx.send(msg)
                time.sleep(0.05)
        assert dump.wait(timeout=5) == 0
    finally:
        if dump.poll() is None:
            dump.kill()
            dump.wait()
    parsed = list(can.io.CanutilsLogReader(str(log)))
    assert len(parsed) == 4, log.read_text()
    for msg in parsed:
        assert msg.channel == vcan_channel
        assert msg.timestamp > 0
        assert expected[(msg.arbitration_id, msg.is_extended_id)] == bytes(msg.data)
