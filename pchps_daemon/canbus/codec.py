"""CAN frame codec: the only module that knows the DBC's signal names and layouts.

The DBC (``dbc/pchps.dbc``) is loaded with cantools, strictly, and stays the single definition of
every frame. cantools' own encode/decode costs 5-13 us per frame, too much for several frames per
1 ms control cycle in CPython, so at load time each frame's signal definitions (start bit, length,
signedness, scale, offset, range) are compiled into flat tuples that a small integer-shift codec runs
through in about 1 us. Nothing is laid out by hand: a DBC change changes the fast path with it, and
``tests/canbus`` proves the fast path equal to cantools on every frame.

Every protected frame carries ``<Frame>_CRC`` (byte 0) and ``<Frame>_Counter`` (low nibble of
byte 1); see :mod:`pchps_daemon.canbus.e2e`. Encoders fill both; :meth:`Codec.decode` checks the CRC
and returns the counter under the key ``"Counter"`` (alive checking is the receiver's business).
Values are in the DBC's engineering units (mm, MPa, rpm, Nm); ranges are checked both ways.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import cantools
from cantools.database.can import Database, Message
from cantools.database.conversion import IdentityConversion, LinearIntegerConversion

from pchps_daemon.canbus import e2e

__all__ = [
    "COUNTER_KEY",
    "Codec",
    "DbcError",
    "FrameEncoder",
    "FrameError",
    "SignalSpec",
    "default_dbc_path",
]

COUNTER_KEY = "Counter"
"""Key under which :meth:`Codec.decode` returns a protected frame's alive counter."""

CRC_SUFFIX = "_CRC"
COUNTER_SUFFIX = "_Counter"

# How a signal's physical value maps to its raw integer; mirrors cantools' conversion classes so
# the fast path rounds exactly as cantools does.
_IDENTITY = 0  # scale 1, offset 0: raw = round(value)
_LINEAR_INT = 1  # integral scale and offset: exact integer arithmetic where possible
_LINEAR = 2  # raw = round((value - offset) / scale)


class FrameError(ValueError):
    """A frame that cannot be encoded or decoded; the message says why.

    ``kind`` lets a receiver count causes without parsing text: "unknown_id", "length", "crc",
    "range", "missing", "unknown_signal", "type".
    """

    def __init__(self, message: str, *, kind: str, frame: str | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.frame = frame


class DbcError(ValueError):
    """The DBC violates an assumption of this codec (E2E layout, byte order, range vs bit field)."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One signal as the fast path sees it (taken from cantools, never written by hand)."""

    name: str
    start: int  # little-endian start bit = LSB position in the frame read as a little-endian int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int  # raw limits that decode inside [minimum, maximum]
    raw_max: int
    unit: str
    choices: Mapping[int, str]

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def lsb(self) -> float:
        """Resolution in engineering units per bit."""
        return abs(self.scale)


def default_dbc_path() -> pathlib.Path:
    """``dbc/pchps.dbc`` next to the package directory (a source checkout or an editable install)."""
    here = pathlib.Path(__file__).resolve()
    candidates = (
        here.parents[2] / "dbc" / "pchps.dbc",  # <repo>/pchps_daemon/canbus/codec.py -> <repo>/dbc
        here.parents[1] / "dbc" / "pchps.dbc",  # a copy shipped inside the package, if ever packaged
    )
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        "pchps.dbc not found; looked in " + ", ".join(str(p) for p in candidates) + " -- pass dbc_path"
    )


def _conversion_kind(signal: Any) -> int:
    conversion = signal.conversion
    inner = getattr(conversion, "_conversion", conversion)  # NamedSignalConversion wraps the numeric one
    if isinstance(inner, IdentityConversion):
        return _IDENTITY
    if isinstance(inner, LinearIntegerConversion):
        return _LINEAR_INT
    return _LINEAR


def _unit(spec: SignalSpec) -> str:
    return f" {spec.unit}" if spec.unit else ""


def _raw_limits(minimum: float, maximum: float, scale: float, offset: float) -> tuple[int, int]:
    """Raw values whose decoded value (raw * scale + offset, as cantools computes it) lies in range.

    Checked on the decoded float itself, so a raw value passes the decoder's raw check exactly when
    its physical value passes the encoder's range check: decode -> encode never fails.
    """
    a = (minimum - offset) / scale
    b = (maximum - offset) / scale
    lo = math.floor(min(a, b)) - 1
    hi = math.ceil(max(a, b)) + 1
    while lo <= hi and not minimum <= lo * scale + offset <= maximum:
        lo += 1
    while hi >= lo and not minimum <= hi * scale + offset <= maximum:
        hi -= 1
    return lo, hi


def _signal_spec(message: Message, signal: Any) -> SignalSpec:
    where = f"{message.name}.{signal.name}"
    if signal.byte_order != "little_endian":
        raise DbcError(f"{where}: only little-endian (Intel) signals are supported")
    if signal.conversion.is_float:
        raise DbcError(f"{where}: float signals are not supported")
    if signal.multiplexer_ids or signal.is_multiplexer:
        raise DbcError(f"{where}: multiplexed signals are not supported")
    if signal.minimum is None or signal.maximum is None:
        raise DbcError(f"{where}: needs a [min|max] range")
    scale = signal.scale
    offset = signal.offset
    if scale == 0:
        raise DbcError(f"{where}: scale 0")
    raw_min, raw_max = _raw_limits(signal.minimum, signal.maximum, scale, offset)
    if raw_min > raw_max:
        raise DbcError(f"{where}: no raw value decodes inside [{signal.minimum}, {signal.maximum}]")
    field_lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    field_hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    if raw_min < field_lo or raw_max > field_hi:
        raise DbcError(
            f"{where}: range [{signal.minimum}, {signal.maximum}] needs raw {raw_min}..{raw_max}, "
            f"the {signal.length}-bit field holds {field_lo}..{field_hi}"
        )
    if signal.start + signal.length > 8 * message.length:
        raise DbcError(f"{where}: extends beyond the {message.length}-byte frame")
    choices = {int(k): str(v) for k, v in (signal.choices or {}).items()}
    return SignalSpec(
        name=signal.name,
        start=signal.start,
        length=signal.length,
        signed=bool(signal.is_signed),
        scale=scale,
        offset=offset,
        minimum=signal.minimum,
        maximum=signal.maximum,
        raw_min=raw_min,
        raw_max=raw_max,
        unit=signal.unit or "",
        choices=choices,
    )


# -- the fast path -------------------------------------------------------------------------------
# Each frame gets two small functions generated from its SignalSpecs (the way dataclasses and
# namedtuple build their methods): constants inlined, one shift-and-mask per signal, the CRC loop
# unrolled. This is 5-10x faster than cantools and than a generic loop over signal tuples. The
# generated source is kept on the layout (``_Layout.source``) for reading and debugging.


def _missing(layout: _Layout, values: Mapping[str, Any]) -> None:
    missing = sorted(layout.names.difference(values))
    raise FrameError(
        f"missing signal(s) {', '.join(missing)} for {layout.name}", kind="missing", frame=layout.name
    )


def _unknown(layout: _Layout, values: Mapping[str, Any]) -> None:
    unknown = sorted(set(values).difference(layout.names))
    raise FrameError(
        f"unknown signal(s) {', '.join(unknown)} for {layout.name}", kind="unknown_signal", frame=layout.name
    )


def _type(layout: _Layout, exc: TypeError) -> None:
    raise FrameError(f"non-numeric value for {layout.name}: {exc}", kind="type", frame=layout.name) from exc


def _range(layout: _Layout, name: str, value: Any) -> None:
    spec = layout.specs[name]
    raise FrameError(
        f"value out of range: {name}={value!r} (allowed {spec.minimum:g}..{spec.maximum:g}{_unit(spec)}) "
        f"for {layout.name}",
        kind="range",
        frame=layout.name,
    )


def _raw_range(layout: _Layout, name: str, raw: int) -> None:
    spec = layout.specs[name]
    raise FrameError(
        f"value out of range: {name}={raw * spec.scale + spec.offset:g} (raw {raw}, allowed "
        f"{spec.minimum:g}..{spec.maximum:g}{_unit(spec)}) in {layout.name}",
        kind="range",
        frame=layout.name,
    )


def _length(layout: _Layout, data: bytes | bytearray) -> None:
    raise FrameError(
        f"wrong length {len(data)} for {layout.name} (expected {layout.length})",
        kind="length",
        frame=layout.name,
    )


def _crc(layout: _Layout, data: bytes | bytearray, expected: int) -> None:
    raise FrameError(
        f"bad CRC for {layout.name}: 0x{data[0]:02X}, expected 0x{expected:02X}",
        kind="crc",
        frame=layout.name,
    )


def _linear_int_raw(value: float, scale: int, offset: int) -> int:
    """cantools' LinearIntegerConversion: exact integer division when it divides, else float."""
    shifted = value - offset
    quotient, remainder = divmod(shifted, scale)
    return round(quotient) if remainder == 0 else round(shifted / scale)


def _raw_expr(spec: SignalSpec, kind: int, var: str) -> str:
    """Source of physical -> raw, rounding exactly as cantools does."""
    if kind == _IDENTITY:
        return f"round({var})"
    if kind == _LINEAR_INT:
        return f"_linear_int_raw({var}, {int(spec.scale)!r}, {int(spec.offset)!r})"
    if spec.offset == 0:  # v - 0 == v exactly, so this is cantools' (v - offset) / scale
        return f"round({var} / {spec.scale!r})"
    return f"round(({var} - {spec.offset!r}) / {spec.scale!r})"


def _phys_expr(spec: SignalSpec, kind: int, var: str) -> str:
    """Source of raw -> physical, as cantools' raw * scale + offset."""
    if kind == _IDENTITY:
        return var
    if spec.offset == 0 and spec.scale > 0:  # x + 0 == x (no -0.0 can arise with a positive scale)
        return f"{var} * {spec.scale!r}"
    return f"{var} * {spec.scale!r} + {spec.offset!r}"


def _crc_lines(seed: int, length: int, src: str, indent: str) -> list[str]:
    if length < 2:
        return [f"{indent}crc = {seed ^ e2e.CRC8_XOR_OUT!r}"]
    lines = [f"{indent}crc = T[{seed!r} ^ {src}[1]]"]
    lines += [f"{indent}crc = T[crc ^ {src}[{i}]]" for i in range(2, length)]
    lines.append(f"{indent}crc ^= {e2e.CRC8_XOR_OUT!r}")
    return lines


def _encoder_source(layout: _Layout, kinds: Mapping[str, int]) -> str:
    """``pack_args(counter, v0, ...)`` (values in signal order: the loop's hot path, no mapping built per
    frame) and ``pack(values, counter)`` (by name, checked for missing and unknown signals) on top of it."""
    specs = list(layout.specs.values())
    i4, i8 = " " * 4, " " * 8
    args = "".join(f", v{i}" for i in range(len(specs)))
    lines = [f"def pack_args(counter{args}):", f"{i4}try:"]
    for i, s in enumerate(specs):
        lines += [
            f"{i8}if not {s.minimum!r} <= v{i} <= {s.maximum!r}:",
            f"{i8}    _range(layout, {s.name!r}, v{i})",
        ]
    terms = [f"(counter << {COUNTER_SHIFT})"] if layout.protected else []
    terms += [
        f"(({_raw_expr(s, kinds[s.name], f'v{i}')} & {s.mask!r}) << {s.start})" for i, s in enumerate(specs)
    ]
    lines.append(f"{i8}acc = " + (" | ".join(terms) if terms else "0"))
    lines += [f"{i4}except TypeError as exc:", f"{i8}_type(layout, exc)"]
    if layout.protected:
        lines.append(f"{i4}b = acc.to_bytes({layout.length}, 'little')")
        lines += _crc_lines(layout.seed, layout.length, "b", i4)
        lines.append(f"{i4}return (acc | crc).to_bytes({layout.length}, 'little')")
    else:
        lines.append(f"{i4}return acc.to_bytes({layout.length}, 'little')")
    lines += ["", "def pack(values, counter):", f"{i4}try:"]
    lines += [f"{i8}v{i} = values[{s.name!r}]" for i, s in enumerate(specs)]
    lines += [f"{i4}except KeyError:", f"{i8}_missing(layout, values)"]
    lines += [f"{i4}if len(values) != {len(specs)}:", f"{i8}_unknown(layout, values)"]
    lines.append(f"{i4}return pack_args(counter{args})")
    return "\n".join(lines) + "\n"


def _decoder_source(layout: _Layout, kinds: Mapping[str, int]) -> str:
    specs = list(layout.specs.values())
    i4, i8 = " " * 4, " " * 8
    lines = ["def unpack(data):", f"{i4}if len(data) != {layout.length}:", f"{i8}_length(layout, data)"]
    if layout.protected:
        lines += _crc_lines(layout.seed, layout.length, "data", i4)
        lines += [f"{i4}if data[0] != crc:", f"{i8}_crc(layout, data, crc)"]
    lines.append(f"{i4}acc = int.from_bytes(data, 'little')")
    items = []
    for i, s in enumerate(specs):
        field = f"((acc >> {s.start}) & {s.mask!r})"
        field_lo = -(1 << (s.length - 1)) if s.signed else 0
        field_hi = (1 << (s.length - 1)) - 1 if s.signed else s.mask
        needs_check = s.raw_min > field_lo or s.raw_max < field_hi
        if not s.signed and not needs_check:
            items.append(f"{s.name!r}: {_phys_expr(s, kinds[s.name], field)}")
            continue
        lines.append(f"{i4}r{i} = {field}")
        if s.signed:
            lines += [f"{i4}if r{i} >= {1 << (s.length - 1)!r}:", f"{i8}r{i} -= {1 << s.length!r}"]
        if needs_check:
            lines += [
                f"{i4}if not {s.raw_min!r} <= r{i} <= {s.raw_max!r}:",
                f"{i8}_raw_range(layout, {s.name!r}, r{i})",
            ]
        items.append(f"{s.name!r}: {_phys_expr(s, kinds[s.name], f'r{i}')}")
    if layout.protected:
        items.append(f"{COUNTER_KEY!r}: (acc >> {COUNTER_SHIFT}) & {e2e.COUNTER_MASK!r}")
    lines.append(f"{i4}return {{" + ", ".join(items) + "}")
    return "\n".join(lines) + "\n"


COUNTER_SHIFT = 8  # the alive counter sits in bits 8..11


class _Layout:
    """A frame compiled for the fast path: checked metadata plus generated pack/unpack."""

    __slots__ = (
        "cycle_ms",
        "frame_id",
        "length",
        "name",
        "names",
        "pack",
        "pack_args",
        "protected",
        "seed",
        "source",
        "specs",
        "unpack",
    )

    pack: Callable[[Mapping[str, Any], int], bytes]
    pack_args: Callable[..., bytes]
    unpack: Callable[[bytes | bytearray], dict[str, float | int]]

    def __init__(self, message: Message) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.cycle_ms: int | None = message.cycle_time
        if message.is_extended_frame or message.is_fd or message.length > 8:
            raise DbcError(f"{self.name}: only classic CAN frames with 11-bit IDs are supported")
        if message.is_multiplexed():
            raise DbcError(f"{self.name}: multiplexed frames are not supported")

        by_name = {s.name: s for s in message.signals}
        crc = by_name.pop(self.name + CRC_SUFFIX, None)
        counter = by_name.pop(self.name + COUNTER_SUFFIX, None)
        if (crc is None) != (counter is None):
            raise DbcError(f"{self.name}: has only one of {self.name}_CRC and {self.name}_Counter")
        self.protected = crc is not None and counter is not None
        if message.send_type == "Cyclic" and not self.protected:
            raise DbcError(f"{self.name}: cyclic frame without {self.name}_CRC / {self.name}_Counter")
        if crc is not None and (crc.start, crc.length, crc.byte_order) != (0, 8, "little_endian"):
            raise DbcError(f"{self.name}: {crc.name} must be byte 0 (start bit 0, 8 bits)")
        if counter is not None and (counter.start, counter.length, counter.byte_order) != (
            COUNTER_SHIFT,
            4,
            "little_endian",
        ):
            raise DbcError(f"{self.name}: {counter.name} must be bits 8..11 (low nibble of byte 1)")
        if COUNTER_KEY in by_name:
            raise DbcError(f"{self.name}: a signal may not be called {COUNTER_KEY!r}")
        for s in by_name.values():
            if not s.name.isidentifier():
                raise DbcError(f"{self.name}: signal name {s.name!r} is not an identifier")
        self.seed = e2e.data_id_seed(self.frame_id)

        self.specs: dict[str, SignalSpec] = {n: _signal_spec(message, s) for n, s in by_name.items()}
        self.names = frozenset(self.specs)
        kinds = {n: _conversion_kind(s) for n, s in by_name.items()}
        self.source = _encoder_source(self, kinds) + "\n" + _decoder_source(self, kinds)
        namespace: dict[str, Any] = {
            "T": e2e.CRC8_TABLE,
            "layout": self,
            "_missing": _missing,
            "_unknown": _unknown,
            "_type": _type,
            "_range": _range,
            "_raw_range": _raw_range,
            "_length": _length,
            "_crc": _crc,
            "_linear_int_raw": _linear_int_raw,
        }
        exec(compile(self.source, f"<pchps codec {self.name}>", "exec"), namespace)
        self.pack = namespace["pack"]
        self.pack_args = namespace["pack_args"]
        self.unpack = namespace["unpack"]


class FrameEncoder:
    """Encoder of one frame; owns that frame's alive counter.

    Each :meth:`Codec.encoder` call makes an independent encoder starting at counter 0: give every
    sender of a frame its own. A failed encode raises FrameError and does not advance the counter.
    """

    __slots__ = ("_counter", "_layout", "frame_id", "length", "name")

    def __init__(self, layout: _Layout) -> None:
        self._layout = layout
        self._counter = 0
        self.name = layout.name
        self.frame_id = layout.frame_id
        self.length = layout.length

    @property
    def counter(self) -> int:
        """The alive counter the next frame will carry (settable, e.g. for fault injection)."""
        return self._counter

    @counter.setter
    def counter(self, value: int) -> None:
        if not 0 <= value <= e2e.COUNTER_MASK:
            raise ValueError(f"alive counter {value!r} outside 0..15")
        self._counter = value

    def encode(self, **values: float | int) -> bytes:
        """Encode physical values (every signal except CRC and counter), advance the counter."""
        return self.encode_into(values)

    def encode_into(self, values: Mapping[str, float | int]) -> bytes:
        """As :meth:`encode`, from a mapping the caller may reuse (no kwargs dict per call)."""
        data = self._layout.pack(values, self._counter)
        self._counter = (self._counter + 1) & e2e.COUNTER_MASK
        return data

    @property
    def signal_order(self) -> tuple[str, ...]:
        """The order :meth:`encode_args` takes the values in (the DBC's, CRC and counter left out)."""
        return tuple(self._layout.specs)

    def encode_args(self, *values: float | int) -> bytes:
        """As :meth:`encode`, values by position in :attr:`signal_order` (the control loop's hot path: a
        caller checks the order once, at start-up, then builds no mapping per frame)."""
        data = self._layout.pack_args(self._counter, *values)
        self._counter = (self._counter + 1) & e2e.COUNTER_MASK
        return data


class Codec:
    """All frames of the DBC: encoders, checked decoding and the frames' metadata.

    ``frame_ids`` (name -> arbitration ID), ``cycle_ms`` (name -> GenMsgCycleTime, cyclic frames
    only), ``frame_names`` (ID -> name), ``lengths`` (name -> DLC) and ``database`` (the strict
    cantools database, for tools and cross-checks) are read-only by convention.
    """

    def __init__(self, dbc_path: str | pathlib.Path | None = None) -> None:
        path = pathlib.Path(dbc_path) if dbc_path is not None else default_dbc_path()
        self.dbc_path = path
        database = cantools.database.load_file(str(path), database_format="dbc", strict=True)
        if not isinstance(database, Database):
            raise DbcError(f"{path}: not a CAN database")
        self.database: Database = database
        self._by_name: dict[str, _Layout] = {}
        self._by_id: dict[int, _Layout] = {}
        for message in self.database.messages:
            layout = _Layout(message)
            self._by_name[layout.name] = layout
            self._by_id[layout.frame_id] = layout
        self.frame_ids: dict[str, int] = {n: lay.frame_id for n, lay in self._by_name.items()}
        self.frame_names: dict[int, str] = {lay.frame_id: n for n, lay in self._by_name.items()}
        self.lengths: dict[str, int] = {n: lay.length for n, lay in self._by_name.items()}
        self.cycle_ms: dict[str, int] = {
            n: lay.cycle_ms for n, lay in self._by_name.items() if lay.cycle_ms is not None
        }

    def _layout(self, name: str) -> _Layout:
        try:
            return self._by_name[name]
        except KeyError:
            raise FrameError(f"unknown frame {name!r}", kind="unknown_id") from None

    def encoder(self, name: str) -> FrameEncoder:
        """A new encoder for frame ``name`` (counter starts at 0)."""
        return FrameEncoder(self._layout(name))

    def decoder(self, name: str) -> Callable[[bytes | bytearray], dict[str, float | int]]:
        """The checked decoder of frame ``name`` alone (what :meth:`decode` runs after the ID lookup)."""
        return self._layout(name).unpack

    def decode(self, arbitration_id: int, data: bytes | bytearray) -> tuple[str, dict[str, float | int]]:
        """Check and decode a received frame -> (frame name, physical values + "Counter")."""
        layout = self._by_id.get(arbitration_id)
        if layout is None:
            raise FrameError(f"unknown arbitration ID 0x{arbitration_id:X}", kind="unknown_id")
        return layout.name, layout.unpack(data)

    def is_known(self, arbitration_id: int) -> bool:
        return arbitration_id in self._by_id

    def signals(self, name: str) -> Mapping[str, SignalSpec]:
        """Signal specs of frame ``name`` (without CRC and counter): units, ranges, resolution."""
        return self._layout(name).specs

    def is_protected(self, name: str) -> bool:
        """True when frame ``name`` carries the E2E CRC and alive counter."""
        return self._layout(name).protected
