"""Values that cross the rings: stages, drive states, valve patterns.

Units inside the product are SI throughout (m, m/s, Pa, N, s). The one exception is the pump
speed command ``u``, in rev/s (see ``airc-spec.md`` section 4.2: the paper's theta_hat0 is only
consistent with rev/s). The CAN adapter converts to the engineering units of the DBC (mm, MPa, rpm).
Position ``y`` is measured downward from top dead centre, so pressing is positive motion.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

GRAVITY = 9.81  # m/s^2


class Stage(IntEnum):
    """Stage of the press cycle (paper section 2.1, spec section 5.2). Values go on the bus."""

    IDLE = 0
    FAST_DOWN = 1
    TRANSFER = 2  # braking from fast-down onto the slow-down start, 1DT only
    SLOW_DOWN = 3  # pressing: closed-loop tracking of the S-curve
    HOLD = 4  # position holding at the target
    DECOMPRESS = 5  # releasing cap pressure before fast-up
    FAST_UP = 6
    JOG = 7
    STOPPING = 8  # controlled stop in progress


class DaemonState(IntEnum):
    """Health state of the daemon, on the daemon status frame."""

    STARTING = 0
    READY = 1  # no latched fault, no motion
    RUNNING = 2  # a cycle or jog owns motion
    STOPPING = 3
    FAULTED = 4  # a latched fault; needs reset, then a new start


class DriveState(IntEnum):
    """Servo drive state machine (a reduced CiA 402), reported on the servo status frame."""

    DISABLED = 0
    READY = 1
    ENABLED = 2
    QUICK_STOP = 3
    FAULT = 4


@dataclass(frozen=True, slots=True)
class Valves:
    """Solenoid pattern. 1DT: pump->cap (down). 2DT: pump->rod (up). 3DT: pilots the charge (prefill)
    valve open. 4DT: bypasses the balance valve through a throttle (gravity fast-down)."""

    sol1: bool = False
    sol2: bool = False
    sol3: bool = False
    sol4: bool = False

    def as_tuple(self) -> tuple[bool, bool, bool, bool]:
        return (self.sol1, self.sol2, self.sol3, self.sol4)


VALVES_OFF = Valves()
"""The safe pattern: every solenoid de-energised, the balance valve holds the slide."""

STAGE_VALVES: dict[Stage, Valves] = {
    Stage.IDLE: VALVES_OFF,
    Stage.FAST_DOWN: Valves(sol1=True, sol3=True, sol4=True),
    Stage.TRANSFER: Valves(sol1=True),
    Stage.SLOW_DOWN: Valves(sol1=True),
    Stage.HOLD: Valves(sol1=True),
    Stage.DECOMPRESS: Valves(sol3=True),
    Stage.FAST_UP: Valves(sol2=True, sol3=True),
    Stage.STOPPING: VALVES_OFF,
}
"""Valve pattern per stage (paper section 2.1; spec section 5.1 table). JOG picks 1DT or 2DT by direction."""
