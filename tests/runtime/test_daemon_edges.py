"""The daemon's edges to the loop: requests the loop never took are withdrawn; only valid frames trigger."""

from __future__ import annotations

import dataclasses
import logging
from collections import deque

import pytest

from pchps_daemon.runtime.daemon import Daemon
from pchps_daemon.runtime.simulated import for_virtual_bus, virtual_channel
from pchps_daemon.settings import DaemonConfig


def test_a_request_the_loop_did_not_take_is_withdrawn() -> None:
    d = Daemon(for_virtual_bus(DaemonConfig(), virtual_channel()))  # loop not started: nobody takes requests
    try:
        ok, msg = d.request("start", timeout=0.05)
        assert not ok and msg.startswith("not applied") and "0.05 s" in msg
        assert len(d.core.requests) == 0  # withdrawn: a loop starting later will not start a cycle for it
        d.core.step(0.0, d.meas)
        assert not d.core.replies
    finally:
        d.close()


def test_a_request_taken_in_the_race_is_answered_by_its_cycle() -> None:
    d = Daemon(for_virtual_bus(DaemonConfig(), virtual_channel()))
    core = d.core

    class Racing(deque):  # type: ignore[type-arg]
        """The loop takes the request just as the client gives up on it."""

        def remove(self, value: object) -> None:
            core.step(0.0, d.meas)  # pops and answers it
            super().remove(value)  # now absent: ValueError, as in the real race

    core.requests = Racing(core.requests, maxlen=64)
    try:
        ok, msg = d.request("stop", timeout=0.02)
        assert ok and msg == "stopping"  # the answer of the cycle that took it, not a false "not applied"
        assert not core.replies
    finally:
        d.close()


def test_only_a_valid_position_frame_starts_a_cycle() -> None:
    """The frame trigger (Daemon.pump) fires on a position frame the link accepted, never on a bad one."""
    import socket

    from pchps_daemon.canbus.codec import Codec
    from pchps_daemon.canbus.link import FEEDBACK_SOURCES
    from pchps_daemon.canbus.socketpair import SocketPairBus

    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    codec = Codec()
    rx, tx = SocketPairBus(a, [codec.frame_ids[n] for n in FEEDBACK_SOURCES]), SocketPairBus(b)
    d = Daemon(DaemonConfig(), bus=rx, codec=codec)
    try:
        assert d.loop.trigger is d and d.fileno() == a.fileno()  # a descriptor: frame-triggered
        pos = codec.encoder("PositionFeedback")
        fid = codec.frame_ids["PositionFeedback"]
        good = pos.encode(Position=100.0, SensorError=0, OutOfRange=0)
        tx.write_frame(fid, bytes([good[0] ^ 0xFF]) + good[1:])  # CRC broken
        tx.write_frame(codec.frame_ids["PressureP1Feedback"],
                       codec.encoder("PressureP1Feedback").encode(Pressure=5.0, SensorError=0))
        assert d.pump(0.0) == 0 and d.meas.frames_rejected == 1  # dropped and counted: no trigger
        tx.write_frame(fid, pos.encode(Position=100.0, SensorError=0, OutOfRange=0))
        arrival = d.pump(0.0)
        assert arrival > 0 and arrival == d.link.position_arrival_ns  # the frame's own arrival time
    finally:
        d.close()
        tx.shutdown()
        rx.shutdown()


def test_a_refused_pin_is_logged_at_start_and_shown_in_health(caplog: pytest.LogCaptureFixture) -> None:
    base = DaemonConfig()
    cfg = dataclasses.replace(base, loop=dataclasses.replace(base.loop, cpu=4095, cpu_latency_us=-1))
    d = Daemon(for_virtual_bus(cfg, virtual_channel()))
    with caplog.at_level(logging.WARNING, logger="pchps.daemon"):
        d.start()  # returns with the loop thread's pinning applied: no waiting for the note
    try:
        note = d.loop_health()["cpu"]
        assert note.startswith("not pinned: CPU 4095 refused")
        assert any(note in r.getMessage() for r in caplog.records)
        assert d.loop.alive  # the loop runs on, unpinned
    finally:
        d.close()
