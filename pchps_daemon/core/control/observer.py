"""Third-order extended state observer (spec 3.2, E22): velocity and lumped disturbance from the quantised
position and a model acceleration, so no controller ever differentiates the measured position.

    eo = y_m - y_hat
    y_hat += Ts (v_hat + 3 w eo)
    v_hat += Ts (a_mod + d_hat + 3 w^2 eo)
    d_hat += Ts (w^3 eo)

With ``a_mod`` from the measured cap/rod pressures (AIRC) the observer only has to track the model
error; with ``a_mod = 0`` it is a plain kinematic (position/velocity/acceleration) tracking observer.
All three poles sit at ``-w``; forward Euler needs ``w Ts`` well below 1 (0.15 at 150 rad/s, 1 kHz).
"""

from __future__ import annotations


class ESO:
    """Forward-Euler ESO with poles at ``-w_o`` (rad/s); attributes ``y``, ``v``, ``d`` are the estimates."""

    __slots__ = ("_l1", "_l2", "_l3", "_ts", "d", "v", "y")

    def __init__(self, w_o: float, period_s: float) -> None:
        if not w_o > 0.0:
            raise ValueError(f"observer bandwidth must be positive, got {w_o} rad/s")
        if w_o * period_s > 0.5:
            raise ValueError(f"observer bandwidth {w_o} rad/s too high for a {period_s} s period "
                             "(needs w Ts <= 0.5)")
        self._l1 = 3.0 * w_o
        self._l2 = 3.0 * w_o * w_o
        self._l3 = w_o * w_o * w_o
        self._ts = period_s
        self.y = 0.0
        self.v = 0.0
        self.d = 0.0

    def reset(self, y: float, v: float = 0.0, d: float = 0.0) -> None:
        self.y, self.v, self.d = y, v, d

    def update(self, y_m: float, a_mod: float) -> float:
        """One period with measurement ``y_m`` and model acceleration ``a_mod`` (m/s^2); returns v_hat."""
        eo = y_m - self.y
        ts = self._ts
        v = self.v
        self.y += ts * (v + self._l1 * eo)
        self.v = v + ts * (a_mod + self.d + self._l2 * eo)
        self.d += ts * (self._l3 * eo)
        return self.v
