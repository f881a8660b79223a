"""The README's generated tables are what the code prints today (so the README stays true)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _section(name: str) -> str:
    text = README.read_text(encoding="utf-8")
    m = re.search(rf"<!-- {name}:begin -->\n(.*?)<!-- {name}:end -->", text, re.S)
    assert m, f"README has no {name} section"
    return m.group(1).strip()


@pytest.mark.parametrize(("name", "flag"), [("params", "--list-params"), ("faults", "--list-faults")])
def test_virtual_press_tables_match_the_code(name: str, flag: str) -> None:
    out = subprocess.run([sys.executable, "-m", "pchps_daemon.virtual_press.main", flag, "--markdown"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert _section(name) == out, f"README {name} table is stale: regenerate with pchps-virtual-press {flag} --markdown"


def test_readme_opens_with_the_two_commands() -> None:
    head = README.read_text(encoding="utf-8").splitlines()[:8]
    assert any(line.startswith("make demo") for line in head)
    assert any(line.startswith("make test") for line in head)
