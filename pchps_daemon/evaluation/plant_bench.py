"""``pchps bench plant``: how fast and how exact the virtual press's plant is.

Two figures, both printed as JSON by ``pchps bench plant --json``:

* **Real-time factor** (``real_time_factor``): simulated seconds per wall second of :meth:`Plant.step` at the
  1 ms node period, in one run over a full press cycle (fast-down, transfer, slow-down, hold,
  decompression, fast-up). The plant inputs of that cycle are recorded once from the daemon driving the
  virtual press in lockstep (:class:`~pchps_daemon.runtime.simulated.SimulatedBench`), then replayed into
  a fresh plant with the wall clock running, so only the plant is timed. ``virtual_press_rtf`` times the
  whole press node the same way (plant, transducers, node logic, frame encoding onto a bus nobody reads);
  ``lockstep_rtf`` is the recording run itself (daemon + press in one thread). ``real_time_factor_cpu`` divides
  by the thread's CPU time instead of wall time (less sensitive to a busy machine; ``load_average_1min`` says
  how busy it was).
* **Reference comparison** (``reference``): the same model, :func:`pchps_daemon.core.plant.derivatives`,
  integrated by SciPy's ``solve_ivp`` (stiff LSODA/Radau, rtol 1e-8) against the fixed-step
  :meth:`Plant.step`, over a Table 1 slow-down stroke and a hold, with identical sampled inputs
  (:func:`reference_comparison`). SciPy is a test dependency; without it the section says so.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np

from ..core.plant import Plant, PlantFaults, PlantInputs, PlantParams, derivatives
from ..core.plant_params import coefficients
from ..core.trajectory import SCurve, table1

# absolute tolerances of the reference integration, per state (STATE_NAMES order)
REF_ATOL = np.array([1e-10, 1e-10, 1.0, 1.0, 1.0, 1e-7, 1e-7, 1e-7, 1e-13, 1e-10, 1e-10, 1e-10, 1e-10])


@dataclasses.dataclass(frozen=True)
class SlowDownScenario:
    """The slow-down stroke and hold used for the reference comparison.

    1DT open from t = 0 (valve 10 switches in ``valve_s``), then the Table 1 S-curve from ``y0`` with the
    pump speed ``A1 v_ref / D + n_dz + kp (y_ref - y)`` (flow feed-forward plus a weak proportional loop so
    both integrations follow the stroke to its end), sampled every ``segment_s`` and held, then ``hold_s``
    with the pump stopped (check valve and counterbalance valve hold the slide)."""

    condition: int = 1
    y0_m: float = 0.27
    valve_s: float = 0.3
    hold_s: float = 2.0
    segment_s: float = 0.01
    kp_rps_per_m: float = 2000.0

    def profile(self) -> SCurve:
        lim, travel = table1(self.condition)
        return SCurve.plan(self.y0_m, travel, lim)

    @property
    def duration_s(self) -> float:
        return self.valve_s + self.profile().duration + self.hold_s

    def inputs(self, c: Any, curve: SCurve, t: float, y: float) -> PlantInputs:
        ts = t - self.valve_s
        u = 0.0
        if 0.0 <= ts < curve.duration:
            r = curve.sample(ts)
            u = c.a1 * r.vel / c.disp + c.n_dz + self.kp_rps_per_m * (r.pos - y)
            u = max(u, 0.0)
        return PlantInputs(speed_cmd_rps=u, drive_enabled=True, sol=(True, False, False, False))


def integrate_both(params: PlantParams, y0: float, duration_s: float, segment_s: float,
                   inputs: Callable[[float, float], PlantInputs], *, method: str = "LSODA",
                   rtol: float = 1e-8) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Integrate :func:`derivatives` with ``solve_ivp`` and :meth:`Plant.step` (1 ms steps) side by side.

    ``inputs(t, y)`` is sampled at the start of every segment with each integration's own position and held
    over the segment (ZOH, as the daemon's commands are). Returns (segment end times, reference states,
    plant states, reference wall s, plant wall s)."""
    from scipy.integrate import solve_ivp  # test-only dependency

    faults = PlantFaults()
    nseg = round(duration_s / segment_s)
    n_sub = max(1, round(segment_s / 1e-3))
    dt = segment_s / n_sub
    plant = Plant(params, y0=y0)
    x = plant.state_vector()
    t_end = (np.arange(nseg) + 1) * segment_s
    xs_ref = np.zeros((nseg, x.size))
    xs_fix = np.zeros((nseg, x.size))
    w0 = time.perf_counter()
    for k in range(nseg):
        t0 = k * segment_s
        u = inputs(t0, float(x[0]))
        sol = solve_ivp(lambda t, xx, u=u: derivatives(t, xx, u, params, faults), (t0, t0 + segment_s), x,
                        method=method, rtol=rtol, atol=REF_ATOL)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at t = {t0:.3f} s: {sol.message}")
        x = sol.y[:, -1]
        xs_ref[k] = x
    w_ref = time.perf_counter() - w0
    w0 = time.perf_counter()
    for k in range(nseg):
        u = inputs(k * segment_s, plant.y)
        for _ in range(n_sub):
            plant.step(u, dt)
        xs_fix[k] = plant.state_vector()
    return t_end, xs_ref, xs_fix, w_ref, time.perf_counter() - w0


def _errors(xs_ref: np.ndarray, xs_fix: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    d = np.abs(xs_fix[mask] - xs_ref[mask])
    return {"y_m": float(d[:, 0].max()), "v_m_s": float(d[:, 1].max()), "p0_pa": float(d[:, 2].max()),
            "p1_pa": float(d[:, 3].max()), "p2_pa": float(d[:, 4].max())}


def reference_comparison(params: PlantParams | None = None, scenario: SlowDownScenario | None = None, *,
                         method: str = "LSODA", rtol: float = 1e-8) -> dict[str, Any]:
    """Fixed-step plant vs ``solve_ivp`` on the same f, same held inputs (each sees its own y), over a
    slow-down stroke and a hold (:class:`SlowDownScenario`).

    Returns the largest absolute differences over the stroke and over the hold (``y_m``, ``v_m_s``,
    ``p0_pa``, ``p1_pa``, ``p2_pa``), the final positions, the hold drift of each, and wall times."""
    p = params or PlantParams()
    sc = scenario or SlowDownScenario()
    c = coefficients(p)
    curve = sc.profile()
    t_end, xs_ref, xs_fix, w_ref, w_fix = integrate_both(
        p, sc.y0_m, sc.duration_s, sc.segment_s, lambda t, y: sc.inputs(c, curve, t, y), method=method, rtol=rtol)
    t_hold = sc.valve_s + curve.duration
    stroke = t_end <= t_hold + 1e-9
    hold = ~stroke
    k_hold = int(np.argmax(hold)) - 1
    out: dict[str, Any] = {
        "scenario": {"condition": sc.condition, "y0_m": sc.y0_m, "travel_m": curve.travel,
                     "stroke_s": round(curve.duration, 6), "hold_s": sc.hold_s, "segment_s": sc.segment_s},
        "method": method, "rtol": rtol, "substep_s": p.integration.substep_s,
        "max_err_stroke": _errors(xs_ref, xs_fix, stroke), "max_err_hold": _errors(xs_ref, xs_fix, hold),
        "final_y_m": {"reference": float(xs_ref[-1, 0]), "plant": float(xs_fix[-1, 0])},
        "hold_drift_m": {"reference": float(xs_ref[-1, 0] - xs_ref[k_hold, 0]),
                         "plant": float(xs_fix[-1, 0] - xs_fix[k_hold, 0])},
        "peak": {"v_m_s": float(np.abs(xs_ref[:, 1]).max()), "p1_pa": float(xs_ref[:, 3].max()),
                 "p2_pa": float(xs_ref[:, 4].max())},
        "wall_s": {"reference": round(w_ref, 3), "plant": round(w_fix, 4)},
    }
    return out


CYCLE_PHASES: tuple[tuple[str, float, float, tuple[bool, bool, bool, bool]], ...] = (
    ("fast_down", 2.5, 25.0, (True, False, True, True)),  # gravity fall through 4DT, prefill sucks
    ("braking", 1.5, 3.0, (True, False, False, False)),  # prefill closes, rod side back on valve 11
    ("pause", 0.5, 0.0, (False, False, False, False)),  # every solenoid off, pump stopped
    ("fast_up", 2.5, 30.0, (False, True, True, False)),  # pump -> rod side, cap exhausts through the prefill
)
"""Open-loop stages of :func:`cycle_comparison`: (name, seconds, pump speed rev/s, solenoids 1DT..4DT)."""


def cycle_comparison(params: PlantParams | None = None, *, y0_m: float = 0.005, segment_s: float = 0.01,
                     method: str = "LSODA", rtol: float = 1e-8) -> dict[str, Any]:
    """As :func:`reference_comparison`, over the valve-switching stages of a cycle (:data:`CYCLE_PHASES`,
    open loop): fast-down, braking, a pause with everything off, fast-up. Largest differences per stage."""
    p = params or PlantParams()
    bounds = np.cumsum([ph[1] for ph in CYCLE_PHASES])

    def inputs(t: float, y: float) -> PlantInputs:
        i = min(int(np.searchsorted(bounds, t + 1e-9, side="right")), len(CYCLE_PHASES) - 1)
        _, _, n, sol = CYCLE_PHASES[i]
        return PlantInputs(n, True, sol)

    t_end, xs_ref, xs_fix, w_ref, w_fix = integrate_both(p, y0_m, float(bounds[-1]), segment_s, inputs,
                                                         method=method, rtol=rtol)
    out: dict[str, Any] = {"method": method, "rtol": rtol, "substep_s": p.integration.substep_s,
                           "y_range_m": [float(xs_ref[:, 0].min()), float(xs_ref[:, 0].max())],
                           "peak_speed_m_s": float(np.abs(xs_ref[:, 1]).max())}
    t0 = 0.0
    for (name, _dur, _, _), t1 in zip(CYCLE_PHASES, bounds, strict=True):
        out[f"max_err_{name}"] = _errors(xs_ref, xs_fix, (t_end > t0 + 1e-9) & (t_end <= t1 + 1e-9))
        t0 = float(t1)
    out["wall_s"] = {"reference": round(w_ref, 3), "plant": round(w_fix, 4)}
    return out


def record_cycle_inputs(condition: int | None = None) -> tuple[list[tuple[float, bool, tuple[bool, ...]]],
                                                                float, float, Any]:
    """One full press cycle of the daemon on the virtual press (lockstep); the plant inputs per period."""
    from ..runtime.simulated import SimulatedBench

    rec: list[tuple[float, bool, tuple[bool, ...]]] = []
    with SimulatedBench() as bench:
        press = bench.press.press
        step = press.plant.step

        def recording_step(inp: PlantInputs, dt: float) -> None:
            rec.append((inp.speed_cmd_rps, inp.drive_enabled, tuple(inp.sol)))
            step(inp, dt)

        press.plant.step = recording_step  # type: ignore[method-assign,assignment]
        bench.prepare()
        n0 = len(rec)
        w0 = time.perf_counter()
        bench.run_cycle(condition)
        wall = time.perf_counter() - w0
        sim = (len(rec) - n0) * press.period_s
        cfg = bench.press_cfg
    return rec, sim, wall, cfg


def real_time_factor(condition: int | None = None) -> dict[str, Any]:
    """Plant-only and press-node real-time factors over one recorded full cycle (1 ms steps)."""
    from ..canbus.bus import open_bus
    from ..runtime.simulated import virtual_channel
    from ..virtual_press.emulator import VirtualPress

    rec, sim_lock, wall_lock, cfg = record_cycle_inputs(condition)
    dt = cfg.period_s
    plant = Plant(cfg.plant, y0=cfg.initial_position_m, seed=cfg.seed)
    inputs = [PlantInputs(u, en, (s[0], s[1], s[2], s[3])) for u, en, s in rec]
    w0, c0 = time.perf_counter(), time.thread_time()
    for inp in inputs:
        plant.step(inp, dt)
    wall, cpu = time.perf_counter() - w0, time.thread_time() - c0
    sim = len(inputs) * dt
    # the whole node: command frames in (decode, E2E check), node logic, plant, transducers, frames out
    ch = virtual_channel()
    bus, tx = open_bus("virtual", ch), open_bus("virtual", ch)
    try:
        press = VirtualPress(cfg, bus)
        servo, valve = press.codec.encoder("ServoCommand"), press.codec.encoder("ValveCommand")
        ids = press.codec.frame_ids
        frames = [(servo.encode(Enable=int(en), QuickStop=0, FaultReset=0, SpeedSetpoint=round(u * 60.0, 2)),
                   valve.encode(Sol1DT=int(s[0]), Sol2DT=int(s[1]), Sol3DT=int(s[2]), Sol4DT=int(s[3])))
                  for u, en, s in rec]
        ms = can.Message(arbitration_id=ids["ServoCommand"], is_extended_id=False)
        mv = can.Message(arbitration_id=ids["ValveCommand"], is_extended_id=False)
        w0 = time.perf_counter()
        for k, (ds, dv) in enumerate(frames):
            ms.data, mv.data = bytearray(ds), bytearray(dv)
            ms.dlc, mv.dlc = len(ds), len(dv)
            tx.send(ms)
            tx.send(mv)
            press.step(k * dt)
            while tx.recv(timeout=0.0) is not None:
                pass
        wall_vp = time.perf_counter() - w0
    finally:
        bus.shutdown()
        tx.shutdown()
    return {"real_time_factor": round(sim / wall, 2), "simulated_s": round(sim, 3), "wall_s": round(wall, 4),
            "real_time_factor_cpu": round(sim / max(cpu, 1e-9), 2),  # per CPU second: less load-sensitive
            "load_average_1min": round(os.getloadavg()[0], 2),
            "step_s": dt, "substep_s": cfg.plant.integration.substep_s,
            "virtual_press_rtf": round(sim / wall_vp, 2),
            "lockstep_rtf": round(sim_lock / wall_lock, 2),
            "final_y_m": round(plant.y, 6)}


def nominal_mismatch(params: PlantParams | None = None, model: Any = None) -> dict[str, dict[str, float]]:
    """What the virtual press is, against what the daemon's controllers believe (``control.model``).

    ``true`` is the plant's value, ``nominal`` the controller's, ``ratio`` true/nominal. The bulk modulus of
    the plant is the aerated E8 value at 0.3 MPa (slow-down pressure) and at 10 MPa; the leakage is the
    plant's pump case leakage plus cross-piston leakage against the controller's lumped Ci."""
    from ..core.hydraulics import bulk_modulus
    from ..settings import DaemonConfig

    p = params or PlantParams()
    m = model if model is not None else DaemonConfig().control.model
    c = coefficients(p)
    pairs = {
        "mass_kg": (p.mass.moving_mass_kg, m.mass),
        "area_cap_m2": (c.a1, m.area_cap),
        "area_rod_m2": (c.a2, m.area_rod),
        "viscous_n_s_m": (p.friction.viscous_n_s_m, m.viscous),
        "coulomb_n": (p.friction.coulomb_n if p.friction.enabled else 0.0, m.coulomb),
        "static_n": (p.friction.static_n if p.friction.enabled else 0.0, m.static),
        "pump_displacement_m3_rev": (p.pump.displacement_m3_rev, m.pump_displacement),
        "pump_dead_zone_rps": (p.pump.dead_zone_rps, m.pump_dead_zone),
        "bulk_modulus_at_0.3MPa_pa": (bulk_modulus(c, 0.3e6), m.bulk_modulus),
        "bulk_modulus_at_10MPa_pa": (bulk_modulus(c, 10e6), m.bulk_modulus),
        "leakage_m3_s_pa": (p.pump.case_leakage_m3_s_pa + p.leakage.internal_m3_s_pa, m.leakage),
    }
    return {k: {"true": t, "nominal": n, "ratio": (t / n if n else float("inf"))} for k, (t, n) in pairs.items()}


def run_plant_bench(condition: int | None = None, reference: bool = True) -> dict[str, Any]:
    """Everything ``pchps bench plant --json`` prints."""
    out: dict[str, Any] = real_time_factor(condition)
    out["machine"] = {"python": platform.python_version(), "processor": platform.machine(),
                      "node": platform.node()}
    out["mismatch_vs_controller_model"] = {k: round(v["ratio"], 4) for k, v in nominal_mismatch().items()}
    if reference:
        try:
            ref = reference_comparison()
        except ImportError:
            out["reference"] = "scipy not installed (pip install scipy; it is a test dependency)"
        else:
            out["reference"] = ref
            out["reference_cycle_stages"] = cycle_comparison()
    return out
