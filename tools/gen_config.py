"""Write config/pchps.yaml and config/virtual-press.yaml from the schema defaults, with units,
ranges and sources as comments, so the shipped files and the code cannot disagree.

    .venv/bin/python tools/gen_config.py          # rewrite both files
    .venv/bin/python tools/gen_config.py --check  # exit 1 if a file differs from what would be written
"""

from __future__ import annotations

import dataclasses
import sys
import typing
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pchps_daemon.settings import DaemonConfig  # noqa: E402
from pchps_daemon.virtual_press.settings import VirtualPressConfig  # noqa: E402

OVERRIDES: dict[str, dict[str, Any]] = {
    "pchps.yaml": {},
    "virtual-press.yaml": {},
}


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"' if v == "" or any(c in v for c in ":#{}[],&*?|-<>=!%@`") else v
    if isinstance(v, float):
        if (1e-3 <= abs(v) < 1e6) or v == 0.0:
            return repr(v)
        return f"{v:.6g}".replace("e+0", "e+").replace("e-0", "e-")
    if isinstance(v, tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    return str(v)


def _range(meta: typing.Mapping[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    if meta.get("choices"):
        return "one of " + "|".join(str(c) for c in meta["choices"])
    if lo is None and hi is None:
        return ""
    return ("(" if meta.get("lo_open") else "[") + f"{'-inf' if lo is None else f'{lo:g}'}, " \
        f"{'inf' if hi is None else f'{hi:g}'}]"


def render(obj: Any, indent: int = 0) -> list[str]:
    out: list[str] = []
    pad = "  " * indent
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if f.metadata.get("group"):
            raw = type(v).__doc__ or ""
            auto = raw.startswith(type(v).__name__ + "(")  # dataclass' generated signature, not prose
            doc = [] if auto else raw.strip().splitlines()
            if doc and indent == 0:
                out.append(f"{pad}# {doc[0]}")
            out.append(f"{pad}{f.name}:")
            out.extend(render(v, indent + 1))
            continue
        m = f.metadata
        unit = m.get("unit") or "-"
        bits = [b for b in (f"[{unit}]" if unit != "-" else "", _range(m), m.get("doc", ""),
                            f"({m.get('source')})" if m.get("source") not in (None, "assumption") else "") if b]
        out.append(f"{pad}{f.name}: {_scalar(v)}  # {' '.join(bits)}")
    return out


def build(name: str) -> str:
    if name == "pchps.yaml":
        cfg: Any = DaemonConfig()
        head = ("# pchps daemon configuration. Every key, its unit and allowed range is listed; the loader\n"
                "# refuses unknown keys, wrong types and out-of-range values (pchps check config FILE).\n"
                "# Generated from the schema by tools/gen_config.py; positions are downward from TDC.\n")
    else:
        cfg = VirtualPressConfig()
        head = ("# Virtual press: plant physics (airc-spec.md section 4.1 defaults), sensors and node logic.\n"
                "# Generated from the schema by tools/gen_config.py; (spec)/(paper) mark where a default comes from.\n")
    return head + "\n".join(render(cfg)) + "\n"


def main() -> int:
    check = "--check" in sys.argv
    bad = 0
    for name in OVERRIDES:
        path = ROOT / "config" / name
        text = build(name)
        if check:
            if not path.exists() or path.read_text() != text:
                print(f"{path} is not what tools/gen_config.py writes; run it")
                bad = 1
        else:
            path.write_text(text)
            print(f"wrote {path}")
    return bad


if __name__ == "__main__":
    sys.exit(main())
