"""A request the control loop never took is withdrawn: "not applied" in its answer is the truth."""

from __future__ import annotations

from collections import deque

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
