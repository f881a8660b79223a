"""Where a slow cycle's time goes: section timers on a running daemon (``pchps bench loop --sections``).

Why: the compute p99 of the loop is 2-3x its p50, and the question that decides what to do about it is
whether the slowest cycles do *more work* (a burst of frames, an extra frame to send, a dearer control
stage: the code's doing) or the *same work slower* (the machine: a noisy neighbour on the host core, the
hypervisor, caches). The probe wraps each part of the cycle of an unchanged :class:`Daemon` with a
timer (instance attributes over the bound methods, so ``Daemon._cycle`` itself is not copied):

- ``pump``: the frame-triggered wait's drains up to the position frame (``Daemon.pump``);
- ``tick``: ageing the five sources (``DaemonLink.tick``): the same work in every cycle, so its slowdown
  is the machine's slowdown;
- ``drain``: the frames behind the position frame (``DaemonLink.poll`` within the cycle);
- ``core_step``: ``ControlCore.step``;
- ``send``: ``DaemonLink.send_command``;
- ``trailing_drain``: ``DaemonLink.poll_if_waiting`` after the command;
- ``rest``: the remainder of ``_cycle`` (latency ring, status frame, telemetry row).

The timers add about 0.2 us per wrapped call, so compute figures from a ``--sections`` run are a little
higher than from a plain one; the ratios are what the probe is for. :func:`analyse_sections` is pure.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..core.model import Stage
from ..runtime.scheduler import prefaulted

SECTIONS = ("pump", "tick", "drain", "core_step", "send", "trailing_drain", "rest")
# the parts every cycle runs in full (pump and the drains depend on how many frames came)
_BODY = ("tick", "drain", "core_step", "send", "rest")
SLOW_FACTOR = 1.8  # the fixed work (tick) counts as slowed in a cycle when it took this many times its p50


class SectionProbe:
    """Per-cycle section times of a daemon's loop, in ns, indexed like its LoopStats rings."""

    def __init__(self, window: int) -> None:
        self.window = window
        self.rows = prefaulted((window, len(SECTIONS)), np.int64)
        self.stages = prefaulted(window, np.int8)  # the press stage each cycle ended in

    def attach(self, daemon: Any) -> None:
        """Wrap the daemon's cycle parts; call before ``daemon.start()`` (the loop reads them at start)."""
        rows, stages, window, stats, pc = self.rows, self.stages, self.window, daemon.loop.stats, time.perf_counter_ns
        col = {name: k for k, name in enumerate(SECTIONS)}
        flags = {"body": False}

        def timed(fn: Any, k: int, only_in_body: bool = False) -> Any:
            def wrapper(*args: Any, **kwargs: Any) -> Any:
                if only_in_body and not flags["body"]:
                    return fn(*args, **kwargs)
                t = pc()
                r = fn(*args, **kwargs)
                rows[stats.n % window, k] += pc() - t
                return r
            return wrapper

        link, core = daemon.link, daemon.core
        daemon.pump = timed(daemon.pump, col["pump"])
        link.tick = timed(link.tick, col["tick"])
        link.poll = timed(link.poll, col["drain"], only_in_body=True)  # Daemon.pump's own poll is "pump"
        core.step = timed(core.step, col["core_step"])
        link.send_command = timed(link.send_command, col["send"])
        poll_if_waiting = link.poll_if_waiting
        trail, rest = col["trailing_drain"], col["rest"]

        def trailing(now: float) -> int:
            flags["body"] = False  # its poll is the trailing drain's, not the cycle's drain
            t = pc()
            r: int = poll_if_waiting(now)
            rows[stats.n % window, trail] += pc() - t
            return r

        link.poll_if_waiting = trailing
        body = daemon.loop.body

        def whole(now: float) -> None:
            i = stats.n % window
            flags["body"] = True
            t = pc()
            try:
                body(now)
            finally:
                flags["body"] = False
                row = rows[i]
                row[rest] = pc() - t - row[1:rest].sum()  # everything in the body the other timers missed
                stages[i] = core.seq.stage
                rows[(i + 1) % window] = 0  # the next slot's pump adds into a clean row

        daemon.loop.body = whole

    def report(self, compute_ns: np.ndarray, n0: int, n1: int, cycles_per_second: int) -> dict[str, Any]:
        """Analysis of cycles n0..n1 (LoopStats indices) against the same cycles' compute times, and the
        fixed-work ``tick`` section second by second: a gauge of the machine's speed alone."""
        idx = np.arange(n0, n1)
        rows = self.rows[idx % self.window] / 1e3
        out = analyse_sections(rows, compute_ns[idx % len(compute_ns)] / 1e3, self.stages[idx % self.window])
        out["tick_p50_by_second"] = p50_by_second(rows[:, SECTIONS.index("tick")], cycles_per_second)
        return out


def analyse_sections(sections_us: np.ndarray, compute_us: np.ndarray, stages: np.ndarray | None = None,
                     slow_q: float = 99.0) -> dict[str, Any]:
    """Section p50s over all cycles, and how each section behaved in the slowest (1 - slow_q/100) of them.

    Each cycle is held against the p50s of its own press stage (``stages``, one per cycle; the control
    core's work differs by stage), so a slow-down cycle is not "slow" for being a slow-down cycle.
    ``slow_median_ratio``: per body section, the median over the slow cycles of its time over that
    reference, next to ``compute_ratio`` (the same for the whole cycle). Every section near the whole
    cycle's ratio is the same work done slower; a code path that does more work in some cycles shows as
    one section far above the others, and in ``largest_excess`` (in how many slow cycles each section
    grew most in absolute terms). ``fixed_work_slowed``: the share of cycles whose ``tick`` (the same
    work in every cycle) took ``SLOW_FACTOR`` times its p50 or more, among the slow cycles and among all.
    ``by_stage``: each stage's share of all cycles and of the slow ones, its compute p50, and how often
    the fixed work was slowed in it (the machine's speed while the press was in that stage)."""
    n = len(compute_us)
    if n == 0 or sections_us.shape != (n, len(SECTIONS)):
        raise ValueError(f"need one row of {len(SECTIONS)} sections per cycle; got {sections_us.shape} "
                         f"for {n} cycles")
    if stages is None:
        stages = np.zeros(n, np.int8)
    elif len(stages) != n:
        raise ValueError(f"need one stage per cycle; got {len(stages)} for {n} cycles")
    ref = np.empty_like(sections_us)  # each cycle's reference: the section p50s of its stage
    ref_compute = np.empty(n)
    by_stage: dict[str, dict[str, float]] = {}
    threshold = float(np.percentile(compute_us, slow_q))
    is_slow = compute_us >= threshold
    tick = SECTIONS.index("tick")
    tick_ref = max(float(np.median(sections_us[:, tick])), 1e-3)  # the same work in every stage
    tick_slowed = sections_us[:, tick] >= SLOW_FACTOR * tick_ref
    for st in np.unique(stages):
        m = stages == st
        ref[m] = np.median(sections_us[m], axis=0)
        p50_stage = float(np.median(compute_us[m]))
        ref_compute[m] = p50_stage
        by_stage[Stage(int(st)).name.lower()] = {"share": round(float(m.mean()), 3),
                                                 "slow_share": round(float(m[is_slow].mean()), 3),
                                                 "compute_p50_us": round(p50_stage, 1),
                                                 "fixed_work_slowed": round(float(tick_slowed[m].mean()), 3)}
    p50 = np.median(sections_us, axis=0)
    body = [SECTIONS.index(name) for name in _BODY]
    slow, slow_ref = sections_us[is_slow], ref[is_slow]
    ratio = slow[:, body] / np.maximum(slow_ref[:, body], 1e-3)
    excess = np.argmax(slow - slow_ref, axis=1)
    return {
        "cycles": int(n),
        "slow_cycles": len(slow),
        "slow_threshold_us": round(threshold, 1),
        "p50_us": {k: round(float(v), 2) for k, v in zip(SECTIONS, p50, strict=True)},
        "slow_mean_us": {k: round(float(v), 2) for k, v in zip(SECTIONS, slow.mean(axis=0), strict=True)},
        "compute_ratio": round(float(np.median(compute_us[is_slow] / np.maximum(ref_compute[is_slow], 1e-3))), 2),
        "slow_median_ratio": {k: round(float(v), 2) for k, v in zip(_BODY, np.median(ratio, axis=0), strict=True)},
        "largest_excess": {k: int((excess == j).sum()) for j, k in enumerate(SECTIONS)},
        "fixed_work_slowed": {"slow_cycles": round(float(tick_slowed[is_slow].mean()), 3),
                              "all_cycles": round(float(tick_slowed.mean()), 3)},
        "by_stage": by_stage,
    }


def p50_by_second(compute_us: np.ndarray, cycles_per_second: int) -> dict[str, float | None]:
    """The spread of the compute p50 taken second by second: the machine's slow and fast phases.

    Constant work per cycle gives a flat line; a host whose speed drifts under a noisy neighbour moves the
    whole distribution, p50 included, for seconds at a time."""
    whole = len(compute_us) // cycles_per_second
    if whole == 0:
        return {"min": None, "median": None, "max": None, "seconds": 0}
    per = np.median(compute_us[:whole * cycles_per_second].reshape(whole, cycles_per_second), axis=1)
    return {"min": round(float(per.min()), 1), "median": round(float(np.median(per)), 1),
            "max": round(float(per.max()), 1), "seconds": int(whole)}
