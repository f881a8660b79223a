"""Fault injection for the virtual press: named, documented switches that make the press misbehave on purpose.

Every fault is one entry of :data:`FAULTS` (name, what it does, its parameters with unit, default and range).
A :class:`FaultInjection` is one use of a fault: the name, its parameter values and an optional trigger.

Three ways to switch a fault, all with the same text form ``NAME [key=value ...]``:

* at runtime, in Python (tests, the safety suite)::

      press.inject("position_freeze")                       # now, until cleared
      press.inject("valve_stuck", solenoid=4, state="open", duration_s=0.5)
      press.inject("balance_leak", coeff_m3_s_pa=2e-11, at_y_m=0.29)   # armed: when the slide reaches 290 mm
      press.clear("position_freeze")                        # or press.clear() for all
      press.active_faults                                   # names of the faults in effect now

* scripted in ``config/virtual-press.yaml``: ``faults: ["drive_fault code=1 at_s=3.0", ...]``;
* from the command line: ``pchps-virtual-press --fault "estop at_s=5 duration_s=1"`` (repeatable), and at
  runtime through ``--control-socket PATH`` (one text line per datagram: ``inject ...``, ``clear [NAME]``,
  ``list``).

Trigger keys, allowed on every fault: ``at_s`` (press time, s, from the press's start), ``at_y_m`` (the first
time the true slide position reaches this level, in either direction), ``duration_s`` (0 = until cleared).
Without ``at_s``/``at_y_m`` the fault takes effect at the next press period.

The press applies faults where the real component would fail: transducer faults change what is *sent*, not
the plant; valve and leakage faults change the plant; drive faults change the drive node's state machine;
frame faults change the press's transmit side (CRC, alive counter, length, timing).
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass
from typing import Any

from ..canbus.frames import PLANT_TX, DriveFault
from ..errors import PchpsError

__all__ = ["FAULTS", "FaultError", "FaultInjection", "FaultParam", "FaultSpec", "describe_faults"]

TRIGGER_KEYS = ("at_s", "at_y_m", "duration_s")
FRAME_CHOICES = ("all", *PLANT_TX)


class FaultError(PchpsError, ValueError):
    """A fault injection that is not allowed (unknown name, unknown key, value out of range)."""


@dataclass(frozen=True)
class FaultParam:
    default: float | str
    unit: str = "-"
    lo: float | None = None
    hi: float | None = None
    doc: str = ""
    choices: tuple[str, ...] | None = None

    def check(self, fault: str, key: str, raw: Any) -> float | str:
        where = f"fault {fault}: {key}={raw!r}"
        if self.choices is not None:
            v = str(raw)
            if v not in self.choices:
                raise FaultError(f"{where} is not allowed; expected one of {', '.join(self.choices)}")
            return v
        try:
            x = float(raw)
        except (TypeError, ValueError):
            raise FaultError(f"{where} is not allowed; expected a number{self._range()}") from None
        if not math.isfinite(x) or (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise FaultError(f"{where} is out of range; allowed{self._range()}")
        return x

    def _range(self) -> str:
        if self.lo is None and self.hi is None:
            return ""
        unit = f" {self.unit}" if self.unit != "-" else ""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f" in [{lo}, {hi}]{unit}"


@dataclass(frozen=True)
class FaultSpec:
    name: str
    doc: str
    params: tuple[tuple[str, FaultParam], ...] = ()
    target: str | None = None  # the parameter that says *which* component (two injections may differ in it)

    def param(self, key: str) -> FaultParam:
        for k, p in self.params:
            if k == key:
                return p
        raise FaultError(f"fault {self.name}: unknown parameter {key!r}; allowed: "
                         f"{', '.join([k for k, _ in self.params] + list(TRIGGER_KEYS))}")


_SENSOR = FaultParam("p1", doc="which pressure transducer", choices=("p1", "p2"))
_SOLENOID = FaultParam(1.0, "-", 1, 4, doc="solenoid 1..4 = 1DT..4DT")
_FRAME = FaultParam("all", doc="frame name (a frame the press sends) or all", choices=FRAME_CHOICES)

_SPECS = (
    # ---- position transducer
    FaultSpec("position_freeze", "position transducer repeats its last value (frames keep coming, fresh "
                                 "counter and CRC: only a plausibility check can see it)"),
    FaultSpec("position_dropout", "position transducer stops sending PositionFeedback"),
    FaultSpec("position_spike", "position reading jumps by magnitude_m for one sample, every every_s "
                                "(0: a single spike)",
              (("magnitude_m", FaultParam(5e-3, "m", -1.0, 1.0, doc="size of the jump")),
               ("every_s", FaultParam(0.0, "s", 0.0, 100.0, doc="repeat period; 0 = once")))),
    FaultSpec("position_offset", "position reading biased by offset_m (magnet slipped on the rod)",
              (("offset_m", FaultParam(1e-3, "m", -1.0, 1.0, doc="bias added to the reading")),)),
    FaultSpec("position_out_of_range", "magnet outside the measuring range: OutOfRange=1, Position clamped "
                                       "at the range end",
              (("end", FaultParam("high", doc="which end", choices=("high", "low"))),)),
    FaultSpec("position_sensor_error", "transducer reports SensorError=1 (value not valid)"),
    # ---- pressure transducers
    FaultSpec("pressure_open_wire", "4-20 mA loop broken: reading at the bottom of the range (-0.1 MPa) with "
                                    "SensorError=1", (("sensor", _SENSOR),), target="sensor"),
    FaultSpec("pressure_stuck", "pressure reading frozen at its last value (value_pa < -1e5: last value), no "
                                "error flag",
              (("sensor", _SENSOR),
               ("value_pa", FaultParam(-2e5, "Pa", -2e5, 6e7, doc="reading to hold; below -1e5 = last value"))),
              target="sensor"),
    FaultSpec("pressure_offset", "pressure reading biased by offset_pa (drifted zero)",
              (("sensor", _SENSOR), ("offset_pa", FaultParam(0.5e6, "Pa", -6e7, 6e7, doc="bias"))),
              target="sensor"),
    # ---- servo drive
    FaultSpec("drive_fault", "drive trips to FAULT with the given FaultCode (torque off, motor coasts); it "
                             "stays in FAULT while the injection is active and needs a FaultReset after",
              (("code", FaultParam(float(DriveFault.OVERCURRENT), "-", 1, 255,
                                   doc="ServoStatus FaultCode (1 overcurrent ... 9 internal, see the DBC)")),)),
    FaultSpec("drive_disable", "drive leaves the enabled state on its own (STO input, lost enable) and "
                               "refuses to enable while active",
              (("state", FaultParam("disabled", doc="state it drops to",
                                    choices=("disabled", "ready", "quick_stop"))),)),
    FaultSpec("drive_ignore_commands", "drive keeps its last state and setpoint and ignores every command "
                                       "(and its own command timeout): a hung fieldbus interface"),
    # ---- valves
    FaultSpec("valve_stuck", "solenoid valve spool stuck open or closed whatever the command",
              (("solenoid", _SOLENOID), ("state", FaultParam("open", doc="where it sticks",
                                                             choices=("open", "closed")))),
              target="solenoid"),
    FaultSpec("spool_feedback_wrong", "spool position switch reports the opposite of the true spool",
              (("solenoid", _SOLENOID),), target="solenoid"),
    FaultSpec("valve_io_error", "valve I/O node fault: IoError=1 and every solenoid output forced off"),
    FaultSpec("estop", "safety chain opened: EStopOk=0, the chain drops the solenoid supply, and with sto=1 "
                       "the drive's STO input removes torque (drive DISABLED, FaultCode sto_active)",
              (("sto", FaultParam(1.0, "-", 0, 1, doc="1: also safe torque off at the drive")),)),
    # ---- hydraulics / mechanics
    FaultSpec("leakage", "internal + external cylinder leakage multiplied by scale + growth_per_s * (time "
                         "since the fault began): worn seals",
              (("scale", FaultParam(10.0, "-", 0.0, 1e6, doc="multiplier at the start")),
               ("growth_per_s", FaultParam(0.0, "1/s", 0.0, 1e6, doc="increase of the multiplier per second")))),
    FaultSpec("balance_leak", "counterbalance valve 11 leaks rod chamber -> tank (slide drifts down in hold)",
              (("coeff_m3_s_pa", FaultParam(2e-11, "m^3/(s Pa)", 0.0, 1e-8, doc="leak conductance")),)),
    FaultSpec("extra_force", "an external force on the slide (downward positive), e.g. an obstruction",
              (("force_n", FaultParam(5e3, "N", -1e7, 1e7, doc="force")),)),
    # ---- transmit side of the press (frames it sends)
    FaultSpec("frame_bad_crc", "frames sent with a wrong CRC byte",
              (("frame", _FRAME), ("every", FaultParam(1.0, "-", 1, 1e6, doc="every Nth frame"))), target="frame"),
    FaultSpec("frame_repeat_counter", "frames sent with the alive counter of the previous frame (stale data)",
              (("frame", _FRAME),), target="frame"),
    FaultSpec("frame_wrong_length", "frames sent with the wrong DLC (padded with 0 or truncated)",
              (("frame", _FRAME), ("dlc", FaultParam(2.0, "-", 0, 8, doc="length sent"))), target="frame"),
    FaultSpec("frame_delay", "frames held back by delay_s before sending (old data arrives late)",
              (("frame", _FRAME), ("delay_s", FaultParam(0.005, "s", 0.0, 10.0, doc="extra latency"))),
              target="frame"),
    FaultSpec("frame_drop", "frames not sent, each with the given probability (seeded)",
              (("frame", _FRAME), ("probability", FaultParam(1.0, "-", 0.0, 1.0, doc="drop probability"))),
              target="frame"),
)

FAULTS: dict[str, FaultSpec] = {s.name: s for s in _SPECS}
"""Every fault switch of the virtual press, by name."""


def _fmt(v: float | str) -> str:
    return v if isinstance(v, str) else f"{v:g}"


@dataclass(frozen=True)
class FaultInjection:
    """One use of a fault: name, parameter values (all of them, defaults filled in) and trigger."""

    name: str
    params: tuple[tuple[str, float | str], ...] = ()
    at_s: float | None = None
    at_y_m: float | None = None
    duration_s: float = 0.0

    @classmethod
    def make(cls, name: str, *, at_s: float | None = None, at_y_m: float | None = None,
             duration_s: float = 0.0, **params: Any) -> FaultInjection:
        """Validated injection; raises :class:`FaultError` naming what is wrong and what is allowed."""
        spec = FAULTS.get(name)
        if spec is None:
            raise FaultError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        for key in params:
            spec.param(key)
        vals = tuple((k, p.check(name, k, params[k]) if k in params else p.default) for k, p in spec.params)
        trig = {"at_s": at_s, "at_y_m": at_y_m}
        for k, v in trig.items():
            if v is not None and (not math.isfinite(float(v)) or float(v) < (0.0 if k == "at_s" else -1.0)):
                raise FaultError(f"fault {name}: {k}={v!r} is out of range")
        d = float(duration_s)
        if not math.isfinite(d) or d < 0.0:
            raise FaultError(f"fault {name}: duration_s={duration_s!r} is out of range; allowed >= 0 s")
        return cls(name, vals, None if at_s is None else float(at_s), None if at_y_m is None else float(at_y_m), d)

    @classmethod
    def parse(cls, text: str) -> FaultInjection:
        """From the text form ``NAME [key=value ...]`` (YAML, command line, control socket)."""
        try:
            words = shlex.split(text)
        except ValueError as exc:
            raise FaultError(f"fault {text!r}: {exc}") from None
        if not words:
            raise FaultError("empty fault description; expected 'NAME [key=value ...]'")
        name = words[0]
        kw: dict[str, Any] = {}
        for w in words[1:]:
            key, sep, val = w.partition("=")
            if not sep or not key:
                raise FaultError(f"fault {name}: {w!r} is not key=value")
            kw[key] = val
        trig: dict[str, Any] = {}
        for k in TRIGGER_KEYS:
            if k in kw:
                try:
                    trig[k] = float(kw.pop(k))
                except ValueError:
                    raise FaultError(f"fault {name}: {k} must be a number") from None
        return cls.make(name, **trig, **kw)

    def get(self, key: str) -> Any:
        for k, v in self.params:
            if k == key:
                return v
        raise FaultError(f"fault {self.name}: no parameter {key!r}")

    @property
    def key(self) -> tuple[str, float | str | None]:
        """Identity for replacing/clearing: the name plus the targeted component, if the fault has one."""
        t = FAULTS[self.name].target
        return (self.name, self.get(t) if t else None)

    def __str__(self) -> str:
        words = [self.name] + [f"{k}={_fmt(v)}" for k, v in self.params]
        if self.at_s is not None:
            words.append(f"at_s={self.at_s:g}")
        if self.at_y_m is not None:
            words.append(f"at_y_m={self.at_y_m:g}")
        if self.duration_s:
            words.append(f"duration_s={self.duration_s:g}")
        return " ".join(words)


def describe_faults() -> list[dict[str, Any]]:
    """Every fault with its parameters (for the README table and ``--list-faults``)."""
    return [{"name": s.name, "doc": s.doc,
             "params": [{"name": k, "default": p.default, "unit": p.unit, "lo": p.lo, "hi": p.hi, "doc": p.doc,
                         "choices": p.choices} for k, p in s.params]} for s in _SPECS]


def faults_markdown() -> str:
    """The fault switches as a Markdown table (for the README)."""
    lines = ["| fault | what it does | parameters (default, range) |", "|---|---|---|"]
    for r in describe_faults():
        ps = []
        for p in r["params"]:
            if p["choices"]:
                rng = " / ".join(p["choices"])
            else:
                unit = "" if p["unit"] == "-" else f" {p['unit']}"
                rng = f"{p['lo']:g}..{p['hi']:g}{unit}"
            ps.append(f"`{p['name']}`={_fmt(p['default'])} ({rng}): {p['doc']}")
        lines.append(f"| `{r['name']}` | {r['doc']} | {'; '.join(ps) or '-'} |")
    lines.append("")
    lines.append("Every fault also takes `at_s` (press time), `at_y_m` (when the slide reaches that position) and "
                 "`duration_s` (0 = until cleared).")
    return "\n".join(lines)

