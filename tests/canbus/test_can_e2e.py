"""E2E protection: CRC-8 SAE J1850 against published values and a bitwise reference; alive check."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pchps_daemon.canbus import e2e
from pchps_daemon.canbus.e2e import AliveCheck, AliveStatus


def _crc8_bitwise(data: bytes, init: int = 0xFF, poly: int = 0x1D, xor_out: int = 0xFF) -> int:
    """Textbook MSB-first CRC, independent of the table."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


def test_crc8_autosar_check_value() -> None:
    # AUTOSAR SWS CRC Library, CRC8 (SAE J1850): check "123456789" -> 0x4B, magic check 0xC4.
    assert e2e.crc8_sae_j1850(b"123456789") == 0x4B == e2e.CRC8_CHECK


@pytest.mark.parametrize(
    ("data", "expected"),
    [  # the further test vectors of the AUTOSAR CRC library specification, CRC8 SAE J1850
        (bytes([0x00, 0x00, 0x00, 0x00]), 0x59),
        (bytes([0xF2, 0x01, 0x83]), 0x37),
        (bytes([0x0F, 0xAA, 0x00, 0x55]), 0x79),
        (bytes([0x00, 0xFF, 0x55, 0x11]), 0xB8),
        (bytes([0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]), 0xCB),
        (bytes([0x92, 0x6B, 0x55]), 0x8C),
        (bytes([0xFF, 0xFF, 0xFF, 0xFF]), 0x74),
    ],
)
def test_crc8_autosar_vectors(data: bytes, expected: int) -> None:
    assert e2e.crc8_sae_j1850(data) == expected


def test_table_is_the_polynomial() -> None:
    assert len(e2e.CRC8_TABLE) == 256
    assert e2e.CRC8_TABLE[1] == 0x1D
    for byte in range(256):
        assert e2e.CRC8_TABLE[byte] == _crc8_bitwise(bytes([byte]), init=0, xor_out=0)


@given(st.binary(max_size=64))
def test_table_crc_equals_bitwise(data: bytes) -> None:
    assert e2e.crc8_sae_j1850(data) == _crc8_bitwise(data)


@given(st.integers(0, 0x7FF), st.binary(min_size=1, max_size=8))
def test_frame_crc_covers_data_id_then_payload_after_byte0(data_id: int, data: bytes) -> None:
    expected = _crc8_bitwise(bytes([data_id & 0xFF, data_id >> 8]) + data[1:])
    assert e2e.frame_crc(data_id, data) == expected
    assert e2e.crc_from_seed(e2e.data_id_seed(data_id), data) == expected
    # byte 0 (the CRC slot) does not enter the CRC
    assert e2e.frame_crc(data_id, bytes([data[0] ^ 0xFF]) + data[1:]) == expected


@given(st.integers(0, 0x7FF), st.binary(min_size=2, max_size=8), st.integers(0, 15))
def test_protect_then_check(data_id: int, payload: bytes, counter: int) -> None:
    buf = bytearray(payload)
    e2e.protect(data_id, buf, counter)
    assert e2e.counter_of(buf) == counter
    assert buf[1] >> 4 == payload[1] >> 4  # the high nibble of byte 1 is kept
    assert buf[2:] == payload[2:]
    assert e2e.crc_ok(data_id, buf)


def test_crc_detects_single_bit_flips_and_wrong_id() -> None:
    buf = bytearray(b"\x00\x05\x12\x34\x56\x78\x9a\xbc")
    e2e.protect(0x180, buf, 5)
    for bit in range(8, 64):  # every payload bit outside the CRC byte
        flipped = bytearray(buf)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert not e2e.crc_ok(0x180, flipped), bit
    assert not e2e.crc_ok(0x181, buf)  # same bytes under another ID: masquerade caught
    assert not e2e.crc_ok(0x180, b"")


def test_protect_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="counter"):
        e2e.protect(0x100, bytearray(4), 16)
    with pytest.raises(ValueError, match="2 bytes"):
        e2e.protect(0x100, bytearray(1), 0)
    with pytest.raises(ValueError, match="Data ID"):
        e2e.data_id_seed(0x10000)


def test_next_counter_wraps() -> None:
    seq = [0]
    for _ in range(20):
        seq.append(e2e.next_counter(seq[-1]))
    assert seq[:17] == [*range(16), 0]
    assert seq[20] == 4


def test_alive_check_sequence() -> None:
    check = AliveCheck()
    assert check.check(14) is AliveStatus.INITIAL
    assert check.check(15) is AliveStatus.OK and check.gap == 1
    assert check.check(0) is AliveStatus.OK and check.gap == 1  # wrap 15 -> 0
    assert check.check(0) is AliveStatus.REPEATED and check.gap == 0
    assert check.check(1) is AliveStatus.OK
    assert check.check(3) is AliveStatus.JUMP and check.gap == 2  # one lost, not tolerated by default
    assert check.check(4) is AliveStatus.OK  # resynchronised on 3
    assert check.check(2) is AliveStatus.JUMP and check.gap == 14  # backwards = a big jump mod 16
    assert (check.ok, check.repeated, check.jumps, check.lost) == (4, 1, 2, 1 + 13)
    check.reset()
    assert check.check(9) is AliveStatus.INITIAL
    assert check.ok == 4  # statistics survive reset


def test_alive_check_max_gap_parameter() -> None:
    check = AliveCheck(max_gap=3)
    check.check(15)
    assert check.check(2) is AliveStatus.OK and check.gap == 3  # 0 and 1 lost, tolerated
    assert check.lost == 2
    assert check.check(6) is AliveStatus.JUMP and check.gap == 4


@given(st.integers(1, 15), st.integers(0, 15), st.integers(0, 15))
def test_alive_check_classifies_every_gap(max_gap: int, first: int, second: int) -> None:
    check = AliveCheck(max_gap=max_gap)
    check.check(first)
    gap = (second - first) % 16
    status = check.check(second)
    if gap == 0:
        assert status is AliveStatus.REPEATED
    elif gap <= max_gap:
        assert status is AliveStatus.OK
    else:
        assert status is AliveStatus.JUMP
    assert check.gap == gap


def test_alive_check_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        AliveCheck(max_gap=0)
    with pytest.raises(ValueError):
        AliveCheck(max_gap=16)
    with pytest.raises(ValueError):
        AliveCheck().check(16)
