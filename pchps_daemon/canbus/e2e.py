"""End-to-end protection of the pchps CAN frames, in the style of AUTOSAR E2E Profile 1.

Layout of every protected frame (see ``dbc/pchps.dbc``):

* byte 0: CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF), computed over the
  16-bit Data ID (low byte, then high byte; the Data ID is the frame's arbitration ID) followed by
  payload bytes 1..len-1. Putting the Data ID into the CRC catches a frame delivered under the wrong
  identifier (a masquerade) without spending payload bits on it.
* low nibble of byte 1: a 4-bit alive counter that the sender increments (mod 16) per transmission,
  so a receiver can tell fresh data from a stuck sender (repeated) and count lost frames (jump).

This differs from the AUTOSAR profile in details that do not matter on this bus (the profile's
"DataIDMode" variants, the CRC's position); hence "style". Pure module: no I/O, no clock, no globals
beyond the constant CRC table.
"""

from __future__ import annotations

from enum import IntEnum

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF
CRC8_CHECK = 0x4B
"""AUTOSAR's published check value of CRC-8 SAE J1850 over the ASCII string "123456789"."""

COUNTER_MODULO = 16
COUNTER_MASK = 0x0F


def _build_table(poly: int) -> tuple[int, ...]:
    """256-entry table of the MSB-first CRC-8 for ``poly``: one lookup per byte instead of 8 shifts."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC8_TABLE: tuple[int, ...] = _build_table(CRC8_POLY)


def crc8_sae_j1850(data: bytes | bytearray | memoryview, init: int = CRC8_INIT) -> int:
    """Plain CRC-8 SAE J1850 of ``data`` (init 0xFF, final XOR 0xFF); b"123456789" gives 0x4B."""
    table = CRC8_TABLE
    crc = init
    for byte in memoryview(data).cast("B"):
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOR_OUT


def data_id_seed(data_id: int) -> int:
    """CRC register after the Data ID bytes (low, high): precompute it once per frame."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"Data ID {data_id!r} outside 0..0xFFFF")
    table = CRC8_TABLE
    crc = table[CRC8_INIT ^ (data_id & 0xFF)]
    return table[crc ^ (data_id >> 8)]


def crc_from_seed(seed: int, data: bytes | bytearray) -> int:
    """Frame CRC from a :func:`data_id_seed` value, over ``data[1:]`` (byte 0 is the CRC itself)."""
    table = CRC8_TABLE
    crc = seed
    for i in range(1, len(data)):
        crc = table[crc ^ data[i]]
    return crc ^ CRC8_XOR_OUT


def frame_crc(data_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of a frame: CRC-8 over Data ID (low, high) and payload bytes 1..len-1."""
    return crc_from_seed(data_id_seed(data_id), data)


def crc_ok(data_id: int, data: bytes | bytearray) -> bool:
    """True when byte 0 of ``data`` holds the right E2E CRC for ``data_id``."""
    return len(data) >= 1 and data[0] == frame_crc(data_id, data)


def counter_of(data: bytes | bytearray) -> int:
    """Alive counter of a protected frame (low nibble of byte 1)."""
    return data[1] & COUNTER_MASK


def next_counter(counter: int) -> int:
    """The counter after ``counter``: 0..15, 15 wraps to 0."""
    return (counter + 1) & COUNTER_MASK


def protect(data_id: int, buf: bytearray, counter: int) -> None:
    """Write ``counter`` into the low nibble of byte 1 (keeping the high nibble) and the CRC into byte 0."""
    if len(buf) < 2:
        raise ValueError(f"a protected frame needs at least 2 bytes, got {len(buf)}")
    if not 0 <= counter <= COUNTER_MASK:
        raise ValueError(f"alive counter {counter!r} outside 0..15")
    buf[1] = (buf[1] & 0xF0) | counter
    buf[0] = frame_crc(data_id, buf)


class AliveStatus(IntEnum):
    """Classification of a received alive counter against the previous one."""

    INITIAL = 0  # first counter after construction or reset(): nothing to compare with
    OK = 1  # advanced by 1..max_gap (gap - 1 frames lost, tolerated)
    REPEATED = 2  # same counter again: stale data from a stuck sender, or a duplicate
    JUMP = 3  # advanced by more than max_gap: too many frames lost (or a sender restart)


class AliveCheck:
    """Receiver-side alive-counter check for one frame.

    ``max_gap`` is the largest tolerated advance: 1 tolerates no loss, 2 one lost frame in a row, and
    so on up to 15. Counters are mod 16, so 16 lost frames look like a repeat and 17 like a gap of 1:
    a receive timeout (elsewhere) must cover long outages. After a JUMP the check resynchronises on the
    new counter; after a REPEATED it keeps the old reference. Policy (how many jumps make a fault)
    belongs to the interlocks, which read the statistics below.
    """

    __slots__ = ("gap", "jumps", "last", "lost", "max_gap", "ok", "repeated")

    def __init__(self, max_gap: int = 1) -> None:
        if not 1 <= max_gap <= COUNTER_MODULO - 1:
            raise ValueError(f"max_gap {max_gap!r} outside 1..15")
        self.max_gap = max_gap
        self.last: int | None = None  # reference counter, None before the first frame
        self.gap = 0  # advance seen by the latest check (0 for INITIAL and REPEATED)
        self.ok = 0  # statistics since construction (reset() keeps them)
        self.repeated = 0
        self.jumps = 0
        self.lost = 0  # frames missed, estimated from the gaps (mod 16)

    def reset(self) -> None:
        """Forget the reference counter (e.g. after a receive timeout); statistics are kept."""
        self.last = None
        self.gap = 0

    def check(self, counter: int) -> AliveStatus:
        """Classify ``counter`` (0..15); ``self.gap`` then holds the advance."""
        if not 0 <= counter <= COUNTER_MASK:
            raise ValueError(f"alive counter {counter!r} outside 0..15")
        last = self.last
        if last is None:
            self.last = counter
            self.gap = 0
            return AliveStatus.INITIAL
        gap = (counter - last) & COUNTER_MASK
        if gap == 0:
            self.gap = 0
            self.repeated += 1
            return AliveStatus.REPEATED
        self.gap = gap
        self.last = counter
        self.lost += gap - 1
        if gap <= self.max_gap:
            self.ok += 1
            return AliveStatus.OK
        self.jumps += 1
        return AliveStatus.JUMP
