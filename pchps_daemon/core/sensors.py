"""Transducer models of the virtual press: what the daemon sees instead of the plant's true state.

A real displacement transducer reports a quantised value with noise; a pressure transducer adds an offset,
noise and its own resolution. The fault fields (``frozen``, ``offset``) are how tests make a sensor lie on
purpose. Pure: the random generator is passed in, so a seed reproduces a run exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import param


@dataclass(frozen=True)
class SensorParams:
    position_resolution_m: float = param(1e-6, "m", 0.0, 1e-4, lo_open=True, source="spec",
                                         doc="displacement transducer resolution (quantisation step)")
    position_noise_m: float = param(0.3e-6, "m", 0.0, 1e-4, doc="white noise, 1 sigma, before quantising")
    pressure_resolution_pa: float = param(1e3, "Pa", 0.0, 1e5, lo_open=True,
                                          doc="pressure transducer resolution (1 kPa = 0.001 MPa)")
    pressure_noise_pa: float = param(5e3, "Pa", 0.0, 1e6, doc="white noise, 1 sigma")
    pressure_max_pa: float = param(40e6, "Pa", 1e6, 6e7, source="spec",
                                   doc="top of the pressure transducers' range (0-40 MPa): readings saturate here")


class _Quantiser:
    """Noise then quantisation; ``frozen`` repeats the last value, ``hold`` (not None) reports that value,
    ``offset`` adds a bias (fault injection)."""

    def __init__(self, resolution: float, noise: float, rng: np.random.Generator) -> None:
        self.resolution = resolution
        self.noise = noise
        self.rng = rng
        self.offset = 0.0
        self.frozen = False
        self.hold: float | None = None
        self._last = 0.0

    def measure(self, true_value: float) -> float:
        if self.frozen:
            return self._last
        if self.hold is not None:
            return self.hold
        x = true_value + self.offset
        if self.noise > 0.0:
            x += self.noise * float(self.rng.standard_normal())
        q = self.resolution
        self._last = math.floor(x / q + 0.5) * q
        return self._last


class PositionSensor(_Quantiser):
    @classmethod
    def from_params(cls, p: SensorParams, rng: np.random.Generator) -> PositionSensor:
        return cls(p.position_resolution_m, p.position_noise_m, rng)


class PressureSensor(_Quantiser):
    @classmethod
    def from_params(cls, p: SensorParams, rng: np.random.Generator) -> PressureSensor:
        return cls(p.pressure_resolution_pa, p.pressure_noise_pa, rng)
