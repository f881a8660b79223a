"""Slide velocity from the quantised position, without raw differences.

A second-order kinematic observer (position/velocity, critically damped) gives the sequencer and the
supervisor a velocity that is smooth at 1 um quantisation. The AIRC has its own force-driven ESO.
"""

from __future__ import annotations

import math


class KinematicObserver:
    """x_hat' = v_hat + l1 e, v_hat' = l2 e with e = y - x_hat; poles both at -w (rad/s)."""

    __slots__ = ("_init", "_l1", "_l2", "_ts", "v", "x")

    def __init__(self, bandwidth_hz: float, period_s: float) -> None:
        w = 2.0 * math.pi * bandwidth_hz
        if w * period_s > 0.5:
            raise ValueError(f"observer bandwidth {bandwidth_hz} Hz too high for a {period_s} s period")
        self._l1, self._l2, self._ts = 2.0 * w, w * w, period_s
        self._init = False
        self.x = 0.0
        self.v = 0.0

    def reset(self, y: float) -> None:
        self.x, self.v, self._init = y, 0.0, True

    def update(self, y: float) -> float:
        if not self._init:
            self.reset(y)
        e = y - self.x
        self.x += self._ts * (self.v + self._l1 * e)
        self.v += self._ts * self._l2 * e
        return self.v
