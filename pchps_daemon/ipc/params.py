"""``pchps param``: every tunable with unit and range, validated by the config loader's own rules,
persisted as an overlay state file on top of the config file.

The state file holds only what operators changed (nested YAML, same keys as the config file). It is
written atomically (temporary file, fsync, rename, fsync of the directory: config.write_atomic), so a
crash or a power cut leaves the old or the new file, never a torn one. At start-up the daemon reads the
config file, then the state file over it, and validates the merge as a whole: a state file that no
longer fits the schema stops the start with a message naming it, as a bad config file would.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path
from typing import Any

import yaml

from .. import config as config_mod
from ..core.params import describe
from ..errors import ConfigError
from ..settings import DaemonConfig

LIVE_GROUPS = ("cycle", "control", "limits", "jog")
"""Groups the control core takes while running (at standstill). Others need a daemon restart."""
RESTART_GROUPS = ("bus", "loop")
LOCKED_GROUPS = ("socket",)
"""Changed only in the config file: a socket or state path changed over the socket could lock people out."""


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_config(config_path: str | None, state_file: str | None = None) -> tuple[DaemonConfig, dict[str, Any],
                                                                                 dict[str, Any], str]:
    """(config, base mapping, overlay, state file path) for the daemon's start-up.

    ``state_file`` None: the config's ``socket.state_file``; '' = no persistence."""
    base: dict[str, Any] = {}
    if config_path:
        raw = config_mod.read_yaml(config_path)
        if raw is not None and not isinstance(raw, dict):
            raise ConfigError(f"{config_path}: top level: expected a mapping, got {type(raw).__name__}")
        base = raw or {}
    source = config_path or "<defaults>"
    cfg = config_mod.parse(DaemonConfig, base, source)
    path = cfg.socket.state_file if state_file is None else state_file
    overlay: dict[str, Any] = {}
    if path and Path(path).exists():
        raw = config_mod.read_yaml(path)
        if raw is not None and not isinstance(raw, dict):
            raise ConfigError(f"{path}: top level: expected a mapping, got {type(raw).__name__}")
        overlay = raw or {}
        if "socket" in overlay:
            raise ConfigError(f"{path}: unknown key 'socket'; the socket group is set in the config file only")
        cfg = config_mod.parse(DaemonConfig, _merge(base, overlay), f"{source} + {path}")
    return cfg, base, overlay, path


def applies_when(name: str) -> str:
    group = name.split(".", 1)[0]
    if group in LIVE_GROUPS:
        return "standstill"
    return "restart"


def range_text(meta: Any) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(str(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return "any"
    left = "(" if meta.get("lo_open") else "["
    return f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"


class ParamStore:
    """The accepted configuration and its persistence. Not thread-safe: the service serialises calls."""

    def __init__(self, cfg: DaemonConfig, overlay: dict[str, Any] | None = None, state_file: str = "") -> None:
        self.cfg = cfg
        self.overlay: dict[str, Any] = copy.deepcopy(overlay or {})
        self.state_file = state_file
        self._rows = {r["name"]: r for r in describe(DaemonConfig)}

    def names(self) -> list[str]:
        return list(self._rows)

    def row(self, name: str) -> dict[str, Any]:
        r = self._rows.get(name)
        if r is None:
            near = [n for n in self._rows if n.endswith("." + name.rsplit(".", 1)[-1])][:5]
            hint = f"; did you mean {', '.join(near)}?" if near else "; 'pchps param list' shows every name"
            raise ConfigError(f"unknown parameter '{name}'{hint}")
        value = config_mod.get_path(self.cfg, name)
        return {"name": name, "value": config_mod.to_mapping(value), "default": config_mod.to_mapping(r["default"]),
                "unit": r["unit"] or "-", "range": range_text(r), "doc": r["doc"], "source": r["source"],
                "applies": applies_when(name)}

    def list(self) -> list[dict[str, Any]]:
        return [self.row(n) for n in self._rows]

    def prepare(self, name: str, value: Any) -> tuple[DaemonConfig, Any, Any]:
        """Validate ``name = value`` against the schema and the cross-field rules: (new config, old, new)."""
        self.row(name)  # unknown names
        group = name.split(".", 1)[0]
        if group in LOCKED_GROUPS:
            raise ConfigError(f"'{name}' can only be changed in the config file (restart the daemon after)")
        tp, meta = config_mod.field_meta(DaemonConfig, name)
        new = config_mod.check_value(tp, meta, value, name)
        old = config_mod.get_path(self.cfg, name)
        try:
            cfg = config_mod.replace_path(self.cfg, name, new)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{name}: {value!r} is not allowed with the other settings: {exc}") from None
        return cfg, config_mod.to_mapping(old), config_mod.to_mapping(new)

    def commit(self, name: str, cfg: DaemonConfig, value: Any) -> str:
        """Make ``cfg`` the accepted config and persist the change; returns where (or '' if not kept)."""
        overlay = copy.deepcopy(self.overlay)
        node = overlay
        parts = name.split(".")
        for part in parts[:-1]:
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                nxt = {}
                node[part] = nxt
            node = nxt
        node[parts[-1]] = value
        if self.state_file:
            text = ("# pchps parameter changes (pchps param set), applied over the config file at start-up.\n"
                    "# Written atomically by the daemon; edit with the daemon stopped.\n"
                    + yaml.safe_dump(overlay, sort_keys=True, default_flow_style=False))
            p = Path(self.state_file)
            try:
                if not p.parent.exists():
                    os.makedirs(p.parent, mode=0o750, exist_ok=True)
                config_mod.write_atomic(p, text)
            except OSError as exc:
                raise ConfigError(f"cannot persist to {p}: {exc.strerror or exc}; nothing was changed") from None
        self.overlay = overlay
        self.cfg = cfg
        return self.state_file


def live_part(accepted: DaemonConfig, running: DaemonConfig) -> DaemonConfig:
    """What the running core may take: the accepted settings with bus, loop and socket kept as running."""
    return dataclasses.replace(accepted, bus=running.bus, loop=running.loop, socket=running.socket)
