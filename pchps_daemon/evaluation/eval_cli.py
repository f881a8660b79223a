"""``pchps eval``: the paper's Table 1 experiment for pid, pidff and airc, printed against the paper's claims.

Offline (default): :mod:`.experiment` closes the loop around the truth plant directly (no bus, unpaced,
one process per controller x condition). ``--bus``: whole press cycles through the daemon and the virtual
press over CAN frames (:class:`runtime.simulated.SimulatedBench`, lockstep clock), reduced to the
slow-down + hold rows of the telemetry with the same figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .experiment import (
    CONDITIONS,
    CONTROLLER_ORDER,
    PAPER_CLAIM,
    TARGET_NOMINAL,
    TARGET_OFFNOMINAL,
    RunResult,
    Trace,
    eval_plant,
    hold_compliance_limit_mm,
    metrics,
    run_matrix,
    with_disturbance,
)


def _configs(args: argparse.Namespace) -> tuple[Any, Any, str]:
    from .. import config as config_mod
    from ..settings import DaemonConfig
    from ..virtual_press.settings import VirtualPressConfig

    cfg = config_mod.load(DaemonConfig, args.config) if getattr(args, "config", None) else DaemonConfig()
    preset = getattr(args, "airc_preset", None)
    if preset:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, airc_preset=preset))
    dist = getattr(args, "disturbance", None)
    if args.plant:
        plant = config_mod.load(VirtualPressConfig, args.plant)
        label = f"plant {args.plant}"
        if dist:
            plant = with_disturbance(plant, dist)
    else:
        plant = eval_plant(disturbance=dist or "sine")
        label = "built-in eval plant (virtual-press defaults)"
    d = plant.plant.disturbance
    label += (f", disturbance {d.kind} {d.amplitude_n:g} N {d.frequency_hz:g} Hz" if d.kind != "none"
              else ", no disturbance force")
    if cfg.control.airc_preset != "custom":
        label += f", airc preset {cfg.control.airc_preset!r}"
    if getattr(args, "quadrants", 1) == 4:
        ctl = cfg.control
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(ctl, u_min_rps=-ctl.u_max_rps))
        plant = dataclasses.replace(plant, plant=dataclasses.replace(
            plant.plant, pump=dataclasses.replace(plant.plant.pump, check_valve=False)))
        label += ", 4-quadrant pump (no outlet check, u_min = -u_max)"
    else:
        label += ", one-quadrant pump" if plant.plant.pump.check_valve else ", pump without check valve"
    return cfg, plant, label


def run_bus(controllers: Sequence[str], conditions: Sequence[int], plant: Any, cfg: Any, cycles: int,
            keep_trace: bool, jobs: int | None = None) -> list[RunResult]:
    """Full press cycles through the daemon and the virtual press, one bench (and process) per controller;
    the slow-down + hold rows of the telemetry are reduced with :func:`experiment.metrics`."""
    jobs_list = [([c], conditions, plant, cfg, cycles, keep_trace) for c in controllers]
    if jobs == 1 or len(jobs_list) == 1:
        return [r for j in jobs_list for r in _run_bus_one(*j)]
    import concurrent.futures as cf

    with cf.ProcessPoolExecutor(max_workers=min(len(jobs_list), jobs or len(jobs_list))) as ex:
        return [r for rs in ex.map(_run_bus_star, jobs_list) for r in rs]


def _run_bus_star(a: tuple[Any, ...]) -> list[RunResult]:
    return _run_bus_one(*a)


def _run_bus_one(controllers: Sequence[str], conditions: Sequence[int], plant: Any, cfg: Any, cycles: int,
                 keep_trace: bool) -> list[RunResult]:
    from ..core.cycle import TELEMETRY_FIELDS
    from ..core.model import Stage
    from ..runtime.simulated import SimulatedBench

    col = {n: i for i, n in enumerate(TELEMETRY_FIELDS)}
    out: list[RunResult] = []
    for name in controllers:
        c = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, slow_down=name, hold=name))
        with SimulatedBench(c, plant) as bench:
            bench.prepare()
            for cond in conditions:
                for cyc in range(1, cycles + 1):
                    rows = bench.run_cycle(cond, timeout=120.0)
                    st = rows[:, col["stage"]].astype(int)
                    sel = (st == int(Stage.SLOW_DOWN)) | (st == int(Stage.HOLD))
                    seg = rows[sel]
                    faults = bench.daemon.core.sup.latched
                    if len(seg) == 0 or faults:
                        raise RuntimeError(f"{name}, condition {cond}: cycle did not complete "
                                           f"({', '.join(f.code.name for f in faults.values()) or 'no rows'})")
                    t0 = seg[0, col["t"]]
                    t = seg[:, col["t"]] - t0
                    hold = seg[:, col["stage"]].astype(int) == int(Stage.HOLD)
                    t_motion = float(t[np.argmax(hold)]) if hold.any() else float(t[-1])
                    target = bench.daemon.core.seq.target_m
                    y, ref = seg[:, col["y"]], seg[:, col["ref_pos"]]
                    m = metrics(t, ref, y, seg[:, col["p1"]], seg[:, col["ctl_saturated"]], t_motion, target)
                    tr = None
                    if keep_trace and cyc == cycles:
                        tel = {k: seg[:, col[k]] for k in TELEMETRY_FIELDS if k.startswith(("ctl_", "theta"))}
                        tr = Trace(t, ref, y, seg[:, col["u"]], seg[:, col["p1"]], seg[:, col["ctl_saturated"]],
                                   t_motion, target, tel)
                    out.append(RunResult(cond, name, cyc, m, "bus", tr))
    return out


def _fmt(v: float | None, nd: int = 4) -> str:
    if v is None:
        return "never"
    return f"{v:.{nd}f}"


def format_table(results: Sequence[RunResult], show_cycles: Sequence[int]) -> str:
    head = (f"{'cond':>4} {'ctrl':>6} {'cyc':>4} {'max|e| mm':>10} {'rms mm':>8} {'final mm':>9} "
            f"{'over mm':>8} {'settle s':>8} {'p1 MPa':>7} {'sat':>5}")
    lines = [head, "-" * len(head)]
    for r in results:
        if r.cycle not in show_cycles:
            continue
        m = r.metrics
        lines.append(f"{r.condition:>4} {r.controller:>6} {r.cycle:>4} {_fmt(m['max_tracking_error_mm']):>10} "
                     f"{_fmt(m['rms_tracking_error_mm']):>8} {_fmt(m['final_error_mm']):>9} "
                     f"{_fmt(m['overshoot_mm']):>8} {_fmt(m['settling_time_s'], 2):>8} "
                     f"{_fmt(m['peak_p1_mpa'], 3):>7} {_fmt(m['saturated_fraction'], 2):>5}")
    return "\n".join(lines)


def format_markdown(results: Sequence[RunResult], show_cycles: Sequence[int]) -> str:
    """The same figures as a Markdown table (for the README)."""
    lines = ["| cond | controller | cycle | max abs e [mm] | RMS e [mm] | final [mm] | overshoot [mm] | "
             "settle [s] | peak p1 [MPa] | sat |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if r.cycle not in show_cycles:
            continue
        m = r.metrics
        lines.append(f"| {r.condition} | {r.controller} | {r.cycle} | {_fmt(m['max_tracking_error_mm'])} | "
                     f"{_fmt(m['rms_tracking_error_mm'])} | {_fmt(m['final_error_mm'])} | "
                     f"{_fmt(m['overshoot_mm'])} | {_fmt(m['settling_time_s'], 2)} | "
                     f"{_fmt(m['peak_p1_mpa'], 3)} | {_fmt(m['saturated_fraction'], 2)} |")
    return "\n".join(lines)


def claims(results: Sequence[RunResult], cycle: int, offnominal: bool) -> list[str]:
    """One line per check: the paper's claims, the issue's targets, AIRC vs PID and vs PIDFF."""
    by = {(r.condition, r.controller): r.metrics for r in results if r.cycle == cycle}
    conds = sorted({k for k, _ in by})
    out = []

    def worst(ctrl: str, key: str) -> float | None:
        vals = [by[(c, ctrl)][key] for c in conds if (c, ctrl) in by]
        nums = [v for v in vals if v is not None]
        return max(nums) if nums else None

    target = TARGET_OFFNOMINAL if offnominal else TARGET_NOMINAL
    for ctrl in CONTROLLER_ORDER:
        mx, fin = worst(ctrl, "max_tracking_error_mm"), worst(ctrl, "final_error_mm")
        if mx is None or fin is None:
            continue
        ok_p = mx <= PAPER_CLAIM["max_tracking_error_mm"] and fin <= PAPER_CLAIM["final_error_mm"]
        ok_t = mx <= target["max_tracking_error_mm"] and fin <= target["final_error_mm"]
        out.append(f"{ctrl:>6}: worst max|e| {mx:.4f} mm, worst final {fin:.4f} mm | paper's AIRC claim "
                   f"(0.2 / 0.005 mm): {'met' if ok_p else 'NOT met'} | issue target "
                   f"({target['max_tracking_error_mm']} / {target['final_error_mm']} mm): "
                   f"{'met' if ok_t else 'NOT met'}")
    for other in ("pid", "pidff"):
        pairs = [(c, by[(c, 'airc')], by[(c, other)]) for c in conds if (c, "airc") in by and (c, other) in by]
        if not pairs:
            continue
        both = [c for c, a, o in pairs if a["max_tracking_error_mm"] < o["max_tracking_error_mm"]  # type: ignore[operator]
                and a["final_error_mm"] < o["final_error_mm"]]  # type: ignore[operator]
        out.append(f"  airc better than {other} on both figures in {len(both)}/{len(pairs)} conditions"
                   f"{' (' + ', '.join(map(str, both)) + ')' if both else ''}")
    return out


def plot(results: Sequence[RunResult], out_dir: str, title: str) -> list[str]:
    """Per condition: displacement vs reference and deviation, all controllers on the same axes
    (the paper's Figs 6-9)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for cond in sorted({r.condition for r in results}):
        runs = [r for r in results if r.condition == cond and r.trace is not None]
        if not runs:
            continue
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        tr0 = runs[0].trace
        assert tr0 is not None
        ax1.plot(tr0.t, tr0.ref * 1e3, "k--", lw=1.2, label="reference")
        for r in runs:
            tr = r.trace
            assert tr is not None
            ax1.plot(tr.t, tr.y * 1e3, lw=1.0, label=f"{r.controller} (cycle {r.cycle})")
            ax2.plot(tr.t, (tr.y - tr.ref) * 1e3, lw=1.0, label=r.controller)
        for ax in (ax1, ax2):
            ax.axvline(tr0.t_motion, color="0.6", lw=0.8, ls=":")
            ax.grid(True, alpha=0.3)
        ax1.set_ylabel("displacement y [mm, down from TDC]")
        ax2.set_ylabel("deviation y - x1d [mm]")
        ax2.set_xlabel("time since slow-down start [s]")
        ax2.axhspan(-0.005, 0.005, color="g", alpha=0.15, label="+-0.005 mm")
        ax1.legend(loc="lower right", fontsize=8)
        ax2.legend(loc="upper right", fontsize=8)
        fig.suptitle(textwrap.fill(f"Table 1 condition {cond}: {title}", 100), fontsize=9)
        fig.tight_layout()
        p = d / f"table1_condition{cond}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
    return paths


def _parse_list(value: str, allowed: Sequence[Any], cast: Any) -> list[Any]:
    if value == "all":
        return list(allowed)
    out = []
    for part in value.split(","):
        try:
            v = cast(part.strip())
        except ValueError:
            v = None
        if v not in allowed:
            raise SystemExit(f"pchps eval: {part!r} is not allowed; expected one of "
                             f"{', '.join(map(str, allowed))} or all")
        out.append(v)
    return out


def run_eval(args: argparse.Namespace) -> int:
    conditions = _parse_list(str(args.condition), CONDITIONS, int)
    controllers = _parse_list(str(args.controller), CONTROLLER_ORDER, str)
    if args.cycles < 1:
        raise SystemExit(f"pchps eval: --cycles must be >= 1, got {args.cycles}")
    cfg, plant, label = _configs(args)
    keep = bool(args.plot)
    if args.bus:
        results = run_bus(controllers, conditions, plant, cfg, args.cycles, keep, jobs=getattr(args, "jobs", None))
    else:
        results = run_matrix(controllers, conditions, plant, cfg, args.cycles, keep,
                             jobs=getattr(args, "jobs", None))
    order = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    results.sort(key=lambda r: (r.condition, order[r.controller], r.cycle))
    paths = plot(results, args.plot, f"{'bus' if args.bus else 'offline'}, {label}") if args.plot else []
    if args.json:
        rows = []
        for r in results:
            d = r.as_dict()
            d.update({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()})
            rows.append(d)
        print(json.dumps(rows, indent=1))
        return 0
    show = sorted({1, args.cycles})
    print(f"pchps eval: Table 1 slow-down + {cfg.cycle.hold_time_s:g} s hold, "
          f"{'through the daemon and virtual press over CAN (lockstep)' if args.bus else 'offline, plant direct'}")
    print(f"  {label}; controllers {', '.join(controllers)}; cycles {args.cycles} (adaptation carried over)")
    print(format_markdown(results, show) if getattr(args, "markdown", False) else format_table(results, show))
    offnom = bool(args.plant)  # a --plant file is judged against the off-nominal targets
    for cyc in show:
        print(f"claims, cycle {cyc}:")
        for line in claims(results, cyc, offnom):
            print("  " + line)
    if plant.plant.pump.check_valve and cfg.control.u_min_rps >= 0.0:
        lim = max(hold_compliance_limit_mm(plant, cfg, c) for c in conditions)
        print(f"limit: one-quadrant pump (outlet check valve, u >= 0): the pump cannot take oil out of the cap, "
              f"so a {plant.plant.disturbance.amplitude_n:g} N downward push in hold moves the slide up to "
              f"{lim:.4f} mm (cap oil compliance V1/(beta(0.2 MPa) A1^2)) and an overshoot stays; "
              "compare --quadrants 4")
    for p in paths:
        print(f"plot: {p}")
    return 0
