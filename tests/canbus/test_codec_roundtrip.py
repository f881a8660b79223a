"""Every frame round-trips through the fast codec, and the fast codec agrees with cantools bit for bit.

cantools is the reference nobody here wrote: the generated pack/unpack must produce the bytes cantools
encodes (apart from the CRC byte, which cantools does not know) and decode what cantools decodes.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pchps_daemon.canbus import e2e
from pchps_daemon.canbus.codec import Codec, FrameError

CODEC = Codec()
NAMES = sorted(CODEC.frame_ids)


def _values(name: str) -> st.SearchStrategy[dict[str, float]]:
    """Physical values on the raw grid inside each signal's range."""
    fields = {}
    for sig, spec in CODEC.signals(name).items():
        fields[sig] = st.integers(spec.raw_min, spec.raw_max).map(
            lambda raw, s=spec: round(raw * s.scale + s.offset, 10))
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_round_trip_and_agreement_with_cantools(name: str, data: st.DataObject) -> None:
    values = data.draw(_values(name))
    enc = CODEC.encoder(name)
    counter = data.draw(st.integers(0, 15))
    enc.counter = counter
    frame = enc.encode(**values)
    assert len(frame) == CODEC.lengths[name]
    got_name, got = CODEC.decode(CODEC.frame_ids[name], frame)
    assert got_name == name
    assert got["Counter"] == counter
    for sig, spec in CODEC.signals(name).items():
        assert got[sig] == pytest.approx(values[sig], abs=spec.lsb / 2), sig
    # the reference: cantools decodes our bytes to the same values ...
    msg = CODEC.database.get_message_by_name(name)
    ref = msg.decode(frame, decode_choices=False, scaling=True)
    for sig in CODEC.signals(name):
        assert ref[sig] == pytest.approx(got[sig], abs=CODEC.signals(name)[sig].lsb / 2), sig
    # ... and cantools encodes the same values (CRC and counter given) to the same bytes
    crc_sig = next(s.name for s in msg.signals if s.name.endswith("_CRC"))
    cnt_sig = next(s.name for s in msg.signals if s.name.endswith("_Counter"))
    full = {**values, crc_sig: frame[0], cnt_sig: counter}
    assert msg.encode(full, strict=True) == frame


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_positional_encoding_is_the_named_encoding(name: str, data: st.DataObject) -> None:
    """The loop's encode_args (values by position) gives the bytes encode (by name) gives, counter included."""
    values = data.draw(_values(name))
    by_name, by_pos = CODEC.encoder(name), CODEC.encoder(name)
    assert set(by_pos.signal_order) == set(values)
    for _ in range(2):  # and both advance the counter alike
        assert by_pos.encode_args(*(values[s] for s in by_pos.signal_order)) == by_name.encode(**values)
    bad = next(iter(by_pos.signal_order))
    with pytest.raises(FrameError):  # the same range check
        by_pos.encode_args(*(1e12 if s == bad else values[s] for s in by_pos.signal_order))
    assert by_pos.counter == by_name.counter  # a refused frame does not advance it


@pytest.mark.parametrize("name", NAMES)
def test_corruption_is_refused(name: str) -> None:
    fid = CODEC.frame_ids[name]
    values = {sig: spec.raw_min * spec.scale + spec.offset for sig, spec in CODEC.signals(name).items()}
    frame = bytearray(CODEC.encoder(name).encode(**values))
    for bit in range(8, 8 * len(frame)):  # every single-bit flip outside the CRC byte
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FrameError) as ei:
            CODEC.decode(fid, bytes(bad))
        assert ei.value.kind in ("crc", "range")
    with pytest.raises(FrameError) as ei:
        CODEC.decode(fid, bytes(frame[:-1]))
    assert ei.value.kind == "length"
    with pytest.raises(FrameError) as ei:
        CODEC.decode(0x7FF, bytes(frame))
    assert ei.value.kind == "unknown_id"


def test_encoder_refuses_out_of_range_and_unknown_signals() -> None:
    enc = CODEC.encoder("ServoCommand")
    ok = {"Enable": 1, "QuickStop": 0, "FaultReset": 0, "SpeedSetpoint": 100.0}
    with pytest.raises(FrameError) as ei:
        enc.encode(**{**ok, "SpeedSetpoint": 1e6})
    assert ei.value.kind == "range"
    with pytest.raises(FrameError) as ei:
        enc.encode(**ok, Bogus=1)
    assert ei.value.kind == "unknown_signal"
    with pytest.raises(FrameError) as ei:
        enc.encode(Enable=1)
    assert ei.value.kind == "missing"
    before = enc.counter
    with pytest.raises(FrameError):
        enc.encode(**{**ok, "SpeedSetpoint": float("nan")})
    assert enc.counter == before  # a refused frame does not consume a counter value


def test_counter_wraps_at_16() -> None:
    enc = CODEC.encoder("PositionFeedback")
    seen = []
    for _ in range(20):
        _, v = CODEC.decode(CODEC.frame_ids["PositionFeedback"],
                            enc.encode(Position=1.0, SensorError=0, OutOfRange=0))
        seen.append(int(v["Counter"]))
    assert seen == [k % e2e.COUNTER_MODULO for k in range(20)]
