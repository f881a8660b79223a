"""``pchps plot run.csv -o run.png``: what a controls engineer looks at first.

Position against reference, tracking error, both pressures, pump speed command against the drive's
actual speed, and the stages shaded on every panel.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..evaluation.cycle_report import save_figure, shade_stages
from .record import read_rows

NAME = "plot"
HELP = "plot a recording (pchps record) to PNG: position/reference, error, pressures, command, stages"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help=".csv or .npz written by pchps record")
    p.add_argument("-o", "--output", help="PNG to write (default: the recording's name with .png)")
    p.add_argument("--title", default="", help="figure title")


NEEDED = ("t", "stage", "ref_pos", "y", "error", "p1", "p2", "u", "drive_speed", "mode")


def plot_recording(fields: list[str], rows: np.ndarray, path: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {f: rows[:, i] for i, f in enumerate(fields)}
    t = col["t"] - col["t"][0]
    closed = col["mode"] == 2
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(10, 10), gridspec_kw={"height_ratios": [3, 2, 2, 2]})
    ax1, ax2, ax3, ax4 = axes
    ax1.plot(t, col["y"] * 1e3, label="position", lw=1.2)
    ax1.plot(t, np.where(closed, col["ref_pos"] * 1e3, np.nan), "--", label="reference (closed loop)", lw=1.0)
    ax1.set_ylabel("y (mm, down)")
    ax1.invert_yaxis()
    ax1.legend(loc="best")
    ax2.plot(t, np.where(closed, col["error"] * 1e3, np.nan), lw=0.8, color="C3")
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.set_ylabel("tracking error (mm)")
    ax3.plot(t, col["p1"] / 1e6, label="p1 (cap)", lw=0.8)
    ax3.plot(t, col["p2"] / 1e6, label="p2 (rod)", lw=0.8)
    ax3.set_ylabel("pressure (MPa)")
    ax3.legend(loc="best")
    ax4.plot(t, col["u"] * 60.0, label="speed command", lw=0.8)
    ax4.plot(t, col["drive_speed"] * 60.0, label="drive speed", lw=0.8, alpha=0.8)
    ax4.set_ylabel("pump (rpm)")
    ax4.set_xlabel("time (s)")
    ax4.legend(loc="best")
    shade_stages(axes, t, col["stage"].astype(int))
    fig.suptitle(title or "pchps recording")
    return save_figure(fig, path)


def execute(args: argparse.Namespace) -> int:
    src = Path(args.recording)
    try:
        fields, rows = read_rows(src)
    except (OSError, ValueError) as exc:
        print(f"pchps plot: {src}: cannot read: {exc}", file=sys.stderr)
        return 2
    missing = [f for f in NEEDED if f not in fields]
    if missing:
        print(f"pchps plot: {src}: not a pchps recording (missing columns {', '.join(missing)})", file=sys.stderr)
        return 2
    if len(rows) < 2:
        print(f"pchps plot: {src}: fewer than 2 rows", file=sys.stderr)
        return 2
    out = args.output or str(src.with_suffix(".png"))
    path = plot_recording(fields, rows, out, args.title or src.name)
    print(f"plot: {path} ({len(rows)} rows, {rows[-1, fields.index('t')] - rows[0, fields.index('t')]:.3f} s)")
    return 0
