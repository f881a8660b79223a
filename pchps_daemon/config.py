"""Strict YAML configuration: parse(mapping) -> frozen dataclasses; load(path) reads the file.

The schema *is* the dataclasses declared with :func:`core.params.param`: unknown keys, wrong types and
out-of-range values are refused with one line naming the file, the key, the value given and what is
allowed. Nothing starts on partial defaults: a file that fails to parse fails as a whole.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import re
import tempfile
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .errors import ConfigError

T = TypeVar("T")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def check_value(tp: Any, meta: typing.Mapping[str, Any], value: Any, where: str) -> Any:
    """Check one value against its declared type and range; return it converted (int -> float)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        tp = members[0]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected a whole number{_range(meta)}")
        _check_range(float(value), meta, where, value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected a number{_range(meta)}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected a finite number{_range(meta)}")
        _check_range(v, meta, where, value)
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected text")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{where}: {value!r} is not allowed; expected one of {', '.join(choices)}")
        return value
    if typing.get_origin(tp) is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected a list")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(check_value(args[0], meta, v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: {value!r} is not allowed; expected a list of {len(args)} values")
        return tuple(check_value(a, meta, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    raise ConfigError(f"{where}: unsupported parameter type {_type_name(tp)}")


def _range(meta: typing.Mapping[str, Any]) -> str:
    lo, hi, unit = meta.get("lo"), meta.get("hi"), meta.get("unit") or ""
    unit = f" {unit}" if unit and unit != "-" else ""
    if lo is None and hi is None:
        return ""
    left = "(" if meta.get("lo_open") else "["
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f" in {left}{lo_s}, {hi_s}]{unit}"


def _check_range(v: float, meta: typing.Mapping[str, Any], where: str, raw: Any) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (v <= lo if meta.get("lo_open") else v < lo)) or (hi is not None and v > hi)
    if bad:
        raise ConfigError(f"{where}: {raw!r} is out of range; allowed{_range(meta)}")


def parse(cls: type[T], data: Any, source: str = "<config>", prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a mapping, refusing anything not declared."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        where = prefix.rstrip(".") or "top level"
        raise ConfigError(f"{source}: {where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = [k for k in data if k not in fields]
    if unknown:
        key = f"{prefix}{unknown[0]}"
        raise ConfigError(f"{source}: unknown key '{key}'; allowed here: {', '.join(sorted(fields))}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in data:
            continue
        where = f"{source}: {prefix}{name}"
        if f.metadata.get("group"):
            sub_cls = hints[name]
            kwargs[name] = parse(sub_cls, data[name], source, f"{prefix}{name}.")
        else:
            kwargs[name] = check_value(hints[name], f.metadata, data[name], where)
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:  # cross-field checks in __post_init__
        raise ConfigError(f"{source}: {prefix or 'top level'}: {exc}") from None
    return obj


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``4e-12`` as a float (YAML 1.1 wants ``4.0e-12``; people write both)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)?$|^[-+]?\.(?:inf|Inf|INF)$"
               r"|^\.(?:nan|NaN|NAN)$"),
    list("-+0123456789."),
)


def read_yaml(path: str | os.PathLike[str]) -> Any:
    """Read a YAML file; any read or syntax error becomes a one-line ConfigError naming the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{p}: not valid YAML{at}: {problem}") from None


def load(cls: type[T], path: str | os.PathLike[str]) -> T:
    """Load and validate a whole file into ``cls``."""
    return parse(cls, read_yaml(path), str(path))


def get_path(obj: Any, dotted: str) -> Any:
    """Value at a dotted parameter name ('controllers.airc.k1')."""
    for part in dotted.split("."):
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
            raise ConfigError(f"unknown parameter '{dotted}'")
        obj = getattr(obj, part)
    return obj


def field_meta(cls: type, dotted: str) -> tuple[Any, typing.Mapping[str, Any]]:
    """(type, metadata) of a dotted parameter of ``cls``."""
    parts = dotted.split(".")
    cur: Any = cls
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cur)}
        if part not in fields:
            raise ConfigError(f"unknown parameter '{dotted}'")
        hints = typing.get_type_hints(cur)
        if i == len(parts) - 1:
            if fields[part].metadata.get("group"):
                raise ConfigError(f"'{dotted}' is a group, not a parameter")
            return hints[part], fields[part].metadata
        cur = hints[part]
    raise ConfigError(f"unknown parameter '{dotted}'")


def replace_path(obj: T, dotted: str, value: Any) -> T:
    """A copy of ``obj`` with the dotted parameter replaced (validated by the caller)."""
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(obj, **{head: value})  # type: ignore[type-var]
    return dataclasses.replace(obj, **{head: replace_path(getattr(obj, head), rest, value)})  # type: ignore[type-var]


def to_mapping(obj: Any) -> Any:
    """Plain mapping of a config dataclass (for writing YAML back)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    return obj


def write_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write a file so a crash leaves the old or the new content, never a torn one.

    Temporary file in the same directory, fsync, rename over the target, fsync the directory.
    """
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    done = False
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
        done = True
    finally:
        if not done:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    dfd = os.open(p.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
