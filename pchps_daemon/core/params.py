"""Declaring tunable parameters once: default, unit, allowed range, provenance.

Every physical or tuning parameter of the product is a field of a frozen dataclass declared with
:func:`param`. The config loader, ``pchps param list`` and the README tables all read the same
metadata, so a unit or a range is written in exactly one place.
"""

from __future__ import annotations

import dataclasses
from typing import Any

_MISSING = dataclasses.MISSING


def param(
    default: Any,
    unit: str,
    lo: float | None = None,
    hi: float | None = None,
    doc: str = "",
    source: str = "assumption",
    *,
    lo_open: bool = False,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """A dataclass field carrying unit, range and provenance as metadata.

    ``lo``/``hi`` are inclusive bounds unless ``lo_open`` (then ``value > lo`` is required, which is how a
    window or a gain that must never be zero is declared). ``source`` says where the default comes from
    (``paper``, ``spec``, ``assumption``, ``datasheet``) so the README can tell a reader what is measured
    and what is guessed.
    """
    meta = {"unit": unit, "lo": lo, "hi": hi, "doc": doc, "source": source, "lo_open": lo_open,
            "choices": choices}
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not allowed; use a tuple")
    return dataclasses.field(default=default, metadata=meta)


def nested(cls: type) -> Any:
    """A field holding a nested parameter group with its own defaults."""
    return dataclasses.field(default_factory=cls, metadata={"group": True})


def describe(cls: type) -> list[dict[str, Any]]:
    """Flat list of every parameter (dotted name, default, unit, range, doc, source) of a group class."""
    out: list[dict[str, Any]] = []

    def walk(c: type, prefix: str) -> None:
        inst = c()
        for f in dataclasses.fields(c):
            name = prefix + f.name
            if f.metadata.get("group"):
                walk(type(getattr(inst, f.name)), name + ".")
                continue
            row = {"name": name, "default": getattr(inst, f.name)}
            row.update({k: f.metadata.get(k) for k in ("unit", "lo", "hi", "doc", "source", "lo_open",
                                                       "choices")})
            out.append(row)

    walk(cls, "")
    return out
