"""The bus contract itself: dbc/pchps.dbc loads strictly, is complete and resolves what the press needs."""

from __future__ import annotations

import logging
import pathlib
import subprocess
import sys
import warnings

import cantools
import pytest
from cantools.database.can import Database, Message

from pchps_daemon.canbus import frames
from pchps_daemon.canbus.codec import Codec, default_dbc_path
from pchps_daemon.core.model import DaemonState, DriveState, Stage

REPO = pathlib.Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "pchps.dbc"

NODES = {"PCHPS_DAEMON", "SERVO_DRIVE", "POS_TRANSDUCER", "P1_TRANSDUCER", "P2_TRANSDUCER", "VALVE_IO"}
# name: (ID, sender, period in ms) as the contract specifies them
EXPECTED = {
    "ServoCommand": (0x100, "PCHPS_DAEMON", 1),
    "ValveCommand": (0x110, "PCHPS_DAEMON", 10),
    "PositionFeedback": (0x180, "POS_TRANSDUCER", 1),
    "PressureP1Feedback": (0x182, "P1_TRANSDUCER", 1),
    "PressureP2Feedback": (0x183, "P2_TRANSDUCER", 1),
    "ServoStatus": (0x190, "SERVO_DRIVE", 1),
    "ValveStatus": (0x1A0, "VALVE_IO", 10),
    "DaemonStatus": (0x300, "PCHPS_DAEMON", 10),
}


@pytest.fixture(scope="module")
def db() -> Database:
    loaded = cantools.database.load_file(str(DBC), database_format="dbc", strict=True)
    assert isinstance(loaded, Database)
    return loaded


def _cantools(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cantools", *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_default_path_is_the_repo_dbc() -> None:
    assert default_dbc_path() == DBC
    assert Codec().dbc_path == DBC


def test_strict_load_has_no_warnings(caplog: pytest.LogCaptureFixture) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with caplog.at_level(logging.DEBUG, logger="cantools"):
            cantools.database.load_file(str(DBC), strict=True)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_cantools_dump_prints_no_warnings() -> None:
    result = _cantools("dump", str(DBC))
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert "warning" not in result.stdout.lower()
    for name in EXPECTED:
        assert f"Name:           {name}" in result.stdout


def test_nodes_ids_senders_and_periods(db: Database) -> None:
    assert {node.name for node in db.nodes} == NODES
    assert {m.name: (m.frame_id, m.senders[0], m.cycle_time) for m in db.messages} == EXPECTED
    assert all(len(m.senders) == 1 for m in db.messages)
    assert {n: v[0] for n, v in EXPECTED.items()} == frames.FRAME_IDS
    assert set(frames.DAEMON_TX) | set(frames.PLANT_TX) == set(EXPECTED)
    assert {n for n in frames.DAEMON_TX} == {n for n, v in EXPECTED.items() if v[1] == "PCHPS_DAEMON"}


def test_priorities_commands_before_feedback_before_status(db: Database) -> None:
    ids = {m.name: m.frame_id for m in db.messages}
    assert max(ids["ServoCommand"], ids["ValveCommand"]) < min(
        ids[n] for n in ("PositionFeedback", "PressureP1Feedback", "PressureP2Feedback", "ServoStatus")
    )
    assert ids["DaemonStatus"] == max(ids.values())
    assert all(not m.is_extended_frame and not m.is_fd and m.length <= 8 for m in db.messages)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_every_frame_is_cyclic_protected_and_commented(db: Database, name: str) -> None:
    msg: Message = db.get_message_by_name(name)
    assert msg.send_type == "Cyclic"
    assert msg.dbc is not None and msg.dbc.attributes["GenMsgCycleTime"].value == EXPECTED[name][2]
    crc = msg.get_signal_by_name(f"{name}_CRC")
    counter = msg.get_signal_by_name(f"{name}_Counter")
    assert (crc.start, crc.length, crc.is_signed) == (0, 8, False)
    assert (counter.start, counter.length, counter.is_signed) == (8, 4, False)
    assert msg.comment
    for sig in msg.signals:
        assert sig.byte_order == "little_endian", sig.name
        assert sig.comment, sig.name
        assert sig.minimum is not None and sig.maximum is not None, sig.name
    names = [s.name for s in msg.signals]
    assert len(names) == len(set(names))


def _resolution(msg: Message, signal: str) -> float:
    sig = msg.get_signal_by_name(signal)
    assert sig.minimum is not None and sig.maximum is not None
    # the whole DBC range must be representable in the field at that resolution
    span_raw = (sig.maximum - sig.minimum) / abs(sig.scale)
    assert span_raw < 2**sig.length
    return abs(sig.scale)


def test_resolutions_cover_the_press(db: Database) -> None:
    pos = db.get_message_by_name("PositionFeedback")
    assert _resolution(pos, "Position") <= 0.001  # mm: <= 1 um
    sig = pos.get_signal_by_name("Position")
    assert sig.unit == "mm" and sig.is_signed
    assert sig.minimum is not None and sig.maximum is not None
    assert sig.minimum <= -10 and sig.maximum >= 1010  # the whole stroke and beyond

    for name in ("PressureP1Feedback", "PressureP2Feedback"):
        p = db.get_message_by_name(name)
        assert _resolution(p, "Pressure") <= 0.01  # MPa
        s = p.get_signal_by_name("Pressure")
        assert s.unit == "MPa" and s.minimum is not None and s.maximum is not None
        assert s.minimum <= -0.1 and s.maximum >= 60

    cmd = db.get_message_by_name("ServoCommand")
    assert _resolution(cmd, "SpeedSetpoint") <= 0.1  # rpm
    sp = cmd.get_signal_by_name("SpeedSetpoint")
    assert (sp.unit, sp.minimum, sp.maximum, sp.length, sp.is_signed) == ("rpm", -4000, 4000, 24, True)
    status = db.get_message_by_name("ServoStatus")
    assert _resolution(status, "ActualSpeed") <= 0.1
    assert _resolution(status, "Torque") <= 0.01


def _choices(db: Database, frame: str, signal: str) -> dict[int, str]:
    sig = db.get_message_by_name(frame).get_signal_by_name(signal)
    assert sig.choices is not None
    return {int(k): str(v) for k, v in sig.choices.items()}


@pytest.mark.parametrize(
    ("frame", "signal", "enum"),
    [
        ("ServoStatus", "DriveState", DriveState),
        ("DaemonStatus", "Stage", Stage),
        ("DaemonStatus", "State", DaemonState),
        ("ServoStatus", "FaultCode", frames.DriveFault),
    ],
)
def test_value_tables_match_the_core_enums(db: Database, frame: str, signal: str, enum: type) -> None:
    assert _choices(db, frame, signal) == {m.value: m.name.lower() for m in enum}  # type: ignore[attr-defined]
    sig = db.get_message_by_name(frame).get_signal_by_name(signal)
    assert sig.minimum == 0
    assert 2**sig.length > max(m.value for m in enum)  # type: ignore[attr-defined]
    if enum is not frames.DriveFault:  # drive faults beyond the table are vendor codes
        assert sig.maximum == max(m.value for m in enum)  # type: ignore[attr-defined]


def test_cantools_decodes_a_candump_log() -> None:
    codec = Codec()
    servo = codec.encoder("ServoCommand")
    pos = codec.encoder("PositionFeedback")
    frames_out = [
        (0x100, servo.encode(Enable=1, QuickStop=0, FaultReset=0, SpeedSetpoint=-1234.56)),
        (0x180, pos.encode(SensorError=0, OutOfRange=0, Position=271.2345)),
    ]
    # `candump vcan0` screen format, and `candump -L` log format
    screen = "".join(f"  vcan0  {i:03X}   [{len(d)}]  {' '.join(f'{b:02X}' for b in d)}\n" for i, d in frames_out)
    log = "".join(f"(1700000000.{n:06d}) vcan0 {i:03X}#{d.hex().upper()}\n" for n, (i, d) in enumerate(frames_out))
    for text in (screen, log):
        result = _cantools("decode", "--single-line", str(DBC), stdin=text)
        assert result.returncode == 0, result.stderr
        assert "ServoCommand(" in result.stdout
        assert "SpeedSetpoint: -1234.56 rpm" in result.stdout
        assert "Position: 271.2345 mm" in result.stdout
