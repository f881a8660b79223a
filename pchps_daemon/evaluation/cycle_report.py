"""Per-stage figures of one recorded press cycle, and its plot.

Rows are telemetry rows (core.cycle.TELEMETRY_FIELDS). Tracking error exists only where the
stage runs closed loop; the final position error of a stage is measured against what that stage
aims for (changeover point, slow-down target, top).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..core.cycle import TELEMETRY_FIELDS
from ..core.model import Stage
from ..settings import DaemonConfig

COL = {name: i for i, name in enumerate(TELEMETRY_FIELDS)}


def stage_table(rows: np.ndarray, cfg: DaemonConfig, target_m: float) -> list[dict[str, Any]]:
    c = cfg.cycle
    aims = {Stage.FAST_DOWN: c.slow_down_start_m - c.brake_distance_m, Stage.TRANSFER: c.slow_down_start_m,
            Stage.SLOW_DOWN: target_m, Stage.HOLD: target_m, Stage.FAST_UP: c.top_m}
    out: list[dict[str, Any]] = []
    if len(rows) == 0:
        return out
    stage = rows[:, COL["stage"]].astype(int)
    edges = np.flatnonzero(np.diff(stage)) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(stage)]))
    for a, b in zip(starts, ends, strict=True):
        st = Stage(int(stage[a]))
        if st is Stage.IDLE:
            continue
        seg = rows[a:b]
        closed = seg[:, COL["mode"]] == 2
        err = np.abs(seg[closed, COL["error"]]) if closed.any() else None
        aim = aims.get(st)
        out.append({
            "stage": st.name.lower(),
            "duration_s": round(float(seg[-1, COL["t"]] - seg[0, COL["t"]] + (seg[1, 0] - seg[0, 0]
                                                                              if len(seg) > 1 else 0)), 3),
            "max_tracking_error_mm": None if err is None else round(float(err.max()) * 1e3, 4),
            "final_position_error_mm": None if aim is None else round((float(seg[-1, COL["y"]]) - aim) * 1e3, 4),
        })
    return out


def format_table(table: list[dict[str, Any]]) -> str:
    def f(v: Any) -> str:
        return "-" if v is None else f"{v:.4f}" if isinstance(v, float) else str(v)

    lines = [f"{'stage':<12}{'duration s':>12}{'max |track err| mm':>20}{'final pos err mm':>18}"]
    for r in table:
        lines.append(f"{r['stage']:<12}{f(r['duration_s']):>12}{f(r['max_tracking_error_mm']):>20}"
                     f"{f(r['final_position_error_mm']):>18}")
    return "\n".join(lines)


STAGE_COLORS = {Stage.FAST_DOWN: "#cfe2ff", Stage.TRANSFER: "#e2d9f3", Stage.SLOW_DOWN: "#d1e7dd",
                Stage.HOLD: "#fff3cd", Stage.DECOMPRESS: "#f8d7da", Stage.FAST_UP: "#e9ecef",
                Stage.STOPPING: "#f5c2c7", Stage.JOG: "#ffe5d0"}


def plot_cycle(rows: np.ndarray, path: str | Path, title: str = "press cycle") -> Path:
    """Position and reference over time, tracking error below, stages shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rows[:, COL["t"]] - rows[0, COL["t"]]
    stage = rows[:, COL["stage"]].astype(int)
    closed = rows[:, COL["mode"]] == 2
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, sharex=True, figsize=(10, 8),
                                        gridspec_kw={"height_ratios": [3, 2, 2]})
    ax1.plot(t, rows[:, COL["y"]] * 1e3, label="position", lw=1.2)
    ref = np.where(closed, rows[:, COL["ref_pos"]] * 1e3, np.nan)
    ax1.plot(t, ref, "--", label="reference (closed loop)", lw=1.0)
    ax1.set_ylabel("y (mm, down)")
    ax1.invert_yaxis()
    ax1.legend(loc="best")
    err = np.where(closed, rows[:, COL["error"]] * 1e3, np.nan)
    ax2.plot(t, err, lw=0.8, color="C3")
    ax2.set_ylabel("tracking error (mm)")
    ax2.axhline(0.0, color="k", lw=0.5)
    ax3.plot(t, rows[:, COL["p1"]] / 1e6, label="p1 (cap)", lw=0.8)
    ax3.plot(t, rows[:, COL["p2"]] / 1e6, label="p2 (rod)", lw=0.8)
    ax3.set_ylabel("pressure (MPa)")
    ax3.set_xlabel("time (s)")
    ax3.legend(loc="best")
    shade_stages((ax1, ax2, ax3), t, stage)
    fig.suptitle(title)
    return save_figure(fig, path)


def shade_stages(axes: Any, t: np.ndarray, stage: np.ndarray) -> None:
    """Shade each stage's time span on every axis and name it at the bottom of the first; stage numbers
    this build does not know (a recording from another version) are left unshaded."""
    edges = np.flatnonzero(np.diff(stage)) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(stage) - 1]))
    for a, b in zip(starts, ends, strict=True):
        try:
            st = Stage(int(stage[a]))
        except ValueError:
            continue
        color = STAGE_COLORS.get(st)
        if color is None:
            continue
        for ax in axes:
            ax.axvspan(t[a], t[b], color=color, alpha=0.6, lw=0)
        axes[0].text((t[a] + t[b]) / 2, 0.02, st.name.lower().replace("_", "-"),
                     transform=axes[0].get_xaxis_transform(), ha="center", va="bottom", fontsize=8)


def save_figure(fig: Any, path: str | Path) -> Path:
    """Lay out, write as PNG (creating the directory), close; the written path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
