"""Component laws of the press circuit (spec 1.4 and 5.3), as plain scalar functions.

Each flow law returns the flow and its derivative with respect to the pressure drop, because the fixed-step
integrator linearises every node's net flow in the node's own pressure (semi-implicit update). The
continuous model :func:`pchps_daemon.core.plant.derivatives` uses the same functions; the integrator in
:class:`pchps_daemon.core.plant.Plant` inlines them for speed, and the reference tests check the two agree.

Node and sign conventions: node 0 = pump outlet (P line), 1 = cap chamber, 2 = rod chamber, tank = 0 Pa gauge.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .plant_params import PlantCoeffs

_sqrt = math.sqrt


def orifice(k: float, dp: float, dp_tr: float, sq_tr: float) -> tuple[float, float]:
    """Regularised orifice (spec 5.3): ``Q = k sgn(dp) sqrt|dp|`` above ``dp_tr``, linear below.

    ``k = Cd A sqrt(2/rho)``; ``sq_tr = sqrt(dp_tr)``. Returns ``(Q, dQ/d dp)``; Q is continuous, its slope
    jumps by 2 at the transition (that is the standard regularisation)."""
    if dp >= dp_tr:
        r = _sqrt(dp)
        return k * r, 0.5 * k / r
    if dp <= -dp_tr:
        r = _sqrt(-dp)
        return -k * r, 0.5 * k / r
    g = k / sq_tr
    return g * dp, g


def bulk_modulus(c: PlantCoeffs, p: float) -> float:
    """Effective bulk modulus (E8) at gauge pressure p, or the constant one."""
    if not c.pdep:
        return c.beta_c
    pa = p + 1e5
    if pa < 1e4:
        pa = 1e4
    a = c.air_a0 * (1e5 / pa) ** c.inv_kappa
    x = a / (1.0 + a)
    return 1.0 / ((1.0 - x) / c.beta_oil + x / (c.kappa * pa))


def pump_flow(c: PlantCoeffs, n: float, p_out: float) -> tuple[float, float]:
    """Delivered flow (E5) with dead zone, case leakage and optional outlet check; ``(Q, -dQ/dp_out)``."""
    an = n if n >= 0.0 else -n
    n_eff = 0.0 if an <= c.n_dz else (an - c.n_dz if n >= 0.0 else c.n_dz - an)
    if p_out > 0.0:
        q, g = c.disp * n_eff - c.c_p * p_out, c.c_p
    else:
        q, g = c.disp * n_eff, 0.0
    if c.check and q < 0.0:
        return 0.0, 0.0
    return q, g


def pump_torque(c: PlantCoeffs, n: float, p_out: float) -> float:
    """Shaft torque the pump asks for, ``D p / (2 pi) / eta_hm`` while pumping.

    One-quadrant pump: the outlet check isolates the pump at standstill, so the torque fades in over the dead
    zone (0 at n <= 0, full at n >= n_dz); this keeps the drive torque continuous through zero speed.
    Four-quadrant pump: the efficiency blends from 1/eta (pumping) to ~eta (motoring) around n = 0."""
    t0 = c.disp * p_out / (2.0 * math.pi)
    nz = c.n_dz if c.n_dz > 1e-3 else 1e-3
    if c.check:
        w = n / nz
        w = 0.0 if w <= 0.0 else (1.0 if w >= 1.0 else w)
        return t0 * w / c.eta
    return t0 * (1.0 + (1.0 / c.eta - 1.0) * math.tanh(n / nz))


class NodeFlows(NamedTuple):
    """Net valve/leakage flows into the three nodes (piston displacement excluded) and the conductances
    ``G_i = -d(flow_i)/d(p_i)`` used by the semi-implicit update, plus named flows for diagnostics."""

    q0: float
    q1: float
    q2: float
    g0: float
    g1: float
    g2: float
    pump: float
    relief: float
    balance: float
    prefill: float
    prefill_open: float


def node_flows(c: PlantCoeffs, n: float, p0: float, p1: float, p2: float,
               s1: float, s2: float, s3: float, s4: float, leak_scale: float, balance_leak: float) -> NodeFlows:
    """Every valve path of spec 5.1/5.3 at the given pressures and spool openings."""
    dp_tr, sq_tr = c.dp_tr, c.sq_tr
    ci, ce = c.c_i * leak_scale, c.c_e * leak_scale
    qi = ci * (p1 - p2)
    if c.locked:  # test rig: pump straight into the cap chamber, no valves
        qp, gp = pump_flow(c, n, p1)
        return NodeFlows(0.0, qp - qi - ce * p1, qi - ce * p2, 0.0, gp + ci + ce, ci + ce,
                         qp, 0.0, 0.0, 0.0, 0.0)
    qp, gp = pump_flow(c, n, p0)
    # relief valve 8 at the pump outlet
    q_rv, g_rv = (c.k_rv * (p0 - c.p_rv), c.k_rv) if p0 > c.p_rv else (0.0, 0.0)
    # valve 10 "down" (1DT): P -> A
    q_pa, g_pa = orifice(c.k_dv * s1, p0 - p1, dp_tr, sq_tr) if s1 > 0.0 else (0.0, 0.0)
    # valve 10 "up" (2DT): P -> B through the free-flow check of valve 11, and A -> T
    q_pb = g_pb = q_at = g_at = 0.0
    if s2 > 0.0:
        dpb = p0 - p2 - c.dp_chk
        if dpb > 0.0:
            q_pb, g_pb = orifice(c.k_dv * s2, dpb, dp_tr, sq_tr)
        q_at, g_at = orifice(c.k_dv * s2, p1, dp_tr, sq_tr)
    # prefill valve 12: piloted open by 3DT, else a suction check from the prefill tank
    dpf = c.p_t - p1
    x_chk = (dpf - c.pf_crack) / c.pf_span
    dx = 1.0 / c.pf_span
    if x_chk <= 0.0:
        x_chk, dx = 0.0, 0.0
    elif x_chk >= 1.0:
        x_chk, dx = 1.0, 0.0
    if s3 >= x_chk:
        x_pf, dx = s3, 0.0
    else:
        x_pf = x_chk
    q_pf = g_pf = 0.0
    if x_pf > 0.0:
        phi, dphi = orifice(c.k_pf, dpf, dp_tr, sq_tr)
        q_pf, g_pf = x_pf * phi, x_pf * dphi + dx * phi
    # counterbalance valve 11 (outlet = B line: tank unless 2DT connects it to the pump)
    dbv = p2 - c.p_cr + c.k_pil * p1 - s2 * (p0 if p0 > 0.0 else 0.0)
    q_bv, g_bv = (c.k_bv * dbv, c.k_bv) if dbv > 0.0 else (0.0, 0.0)
    # 4DT bypass throttle: rod chamber -> tank
    q_4, g_4 = orifice(c.k_4 * s4, p2, dp_tr, sq_tr) if s4 > 0.0 else (0.0, 0.0)
    q0 = qp - q_rv - q_pa - q_pb
    q1 = q_pa - qi - ce * p1 - q_at + q_pf
    q2 = qi - ce * p2 + q_pb - q_bv - q_4 - balance_leak * p2
    return NodeFlows(q0, q1, q2, gp + g_rv + g_pa + g_pb, g_pa + ci + ce + g_at + g_pf,
                     ci + ce + g_pb + g_bv + g_4 + balance_leak, qp, q_rv, q_bv, q_pf, x_pf)
