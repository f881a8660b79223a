"""Truth plant of the pump-controlled press: f(t, x, u, p) and a fast fixed-step integrator.

Model (spec 1.4 and 5): servo drive (E4 speed reference with acceleration limit, PI speed loop on the rotor
inertia with a torque limit, the pump torque ``D p / (2 pi eta_hm)`` as load), pump with dead zone, case
leakage and outlet check (E5), three oil volumes -- pump outlet (P line), cap and rod chamber -- with
pressure-dependent bulk modulus (E8) and a cavitation floor (E6), the stage valves (valve 10 via 1DT/2DT,
prefill valve 12 piloted by 3DT or sucked open, counterbalance valve 11, 4DT bypass throttle, relief valve 8;
solenoid spools first order), and the slide (E7): gravity, viscous and LuGre friction, work piece, end stops
and a disturbance force.

State vector (``STATE_NAMES``): y, v, p0, p1, p2, n, n_ref, i_pi, z, s1..s4 (SI; n in rev/s, i_pi in N m).

Integration. The orifice laws in their linear region and the LuGre bristle are stiff (``beta/V*G`` up to
~1e5 1/s), so plain explicit RK4 would need microsecond steps. :meth:`Plant.step` uses a staggered,
linearly-implicit scheme with a fixed substep: the slide velocity is advanced first (bristle state by implicit
Euler, velocity-proportional forces implicit), then the position, then the three pressures together by one
linearly-implicit Euler step: every valve and leakage flow is linearised in the pressures at both its ends
and the 3x3 system ``(V_i/(beta_i h) + G_i) dp_i - sum_j g_ij dp_j = q_i`` is solved exactly. Solving the
nodes together matters: updating them one after another loses ``g h dp/dt`` of flow across the stiff valve-10
orifice every substep (0.04 mm of stroke and 10 % of the cap pressure against the reference before this
was fixed). Velocity-then-pressure ordering makes the oil-column oscillation symplectic (no artificial growth
or decay), and the implicit pressure step is stable for any valve conductance. The substep only has to
resolve the 50-110 Hz oil-column and end-stop modes. The loop is written with local floats because it runs
at 1 kHz in CPython; :func:`derivatives` states the same model plainly (via :mod:`.hydraulics`) for
reference integrators (``tests/plant/test_reference.py``: SciPy ``solve_ivp`` LSODA/Radau, the textbook
natural frequency, hand-derived steady states; ``pchps bench plant`` prints the comparison).

The power stage of the drive can be off (``PlantInputs.drive_enabled`` False: DISABLED, READY, FAULT, STO):
then the motor has no torque and coasts against the pump torque and its drag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .hydraulics import bulk_modulus, node_flows, pump_torque
from .plant_params import (
    CylinderParams,
    DisturbanceParams,
    FluidParams,
    FrictionParams,
    IntegrationParams,
    LeakageParams,
    MassParams,
    MotorParams,
    PlantCoeffs,
    PlantParams,
    PumpParams,
    ValveParams,
    WorkpieceParams,
    coefficients,
)

__all__ = [
    "STATE_NAMES",
    "CylinderParams",
    "DisturbanceParams",
    "FluidParams",
    "FrictionParams",
    "IntegrationParams",
    "LeakageParams",
    "MassParams",
    "MotorParams",
    "Plant",
    "PlantFaults",
    "PlantInputs",
    "PlantParams",
    "PumpParams",
    "ValveParams",
    "WorkpieceParams",
    "derivatives",
    "initial_state",
]

STATE_NAMES = ("y", "v", "p0", "p1", "p2", "n", "n_ref", "i_pi", "z", "s1", "s2", "s3", "s4")

_TWO_PI = 2.0 * math.pi
_DIST_KINDS = {"none": 0, "step": 1, "sine": 2, "random_walk": 3}


@dataclass(slots=True)
class PlantInputs:
    speed_cmd_rps: float = 0.0  # speed setpoint reaching the motor's speed loop (drive logic already applied)
    drive_enabled: bool = False  # power stage on; False: no motor torque, the motor coasts (pump load + drag)
    sol: tuple[bool, bool, bool, bool] = (False, False, False, False)  # 1DT..4DT energised


@dataclass
class PlantFaults:
    """Switches the virtual press flips for fault injection (read at every step)."""

    leakage_scale: float = 1.0  # multiplies internal + external leakage
    balance_leak: float = 0.0  # extra leak rod chamber -> tank across valve 11, m^3/(s Pa)
    stuck: tuple[bool | None, ...] = (None, None, None, None)  # None: follows command; True/False: open/closed
    extra_force_n: float = 0.0  # added to the slide force, downward positive


def solenoid_targets(sol: tuple[bool, bool, bool, bool],
                     stuck: tuple[bool | None, ...]) -> tuple[float, float, float, float]:
    """Spool targets 0/1 after stuck-valve faults. Valve 10 is one 4/3 spool: 1DT and 2DT together centre it."""
    c = [bool(s) if k is None else bool(k) for s, k in zip(sol, stuck, strict=False)]
    c += [False] * (4 - len(c))
    return (float(c[0] and not c[1]), float(c[1] and not c[0]), float(c[2]), float(c[3]))


def disturbance_force(c: PlantCoeffs, t: float) -> float:
    """Deterministic disturbances (step, sine); the random walk is a discrete state of :class:`Plant`."""
    if t < c.d_start:
        return 0.0
    if c.d_kind == "step":
        return c.d_amp
    if c.d_kind == "sine":
        return c.d_amp * math.sin(_TWO_PI * c.d_freq * (t - c.d_start))
    return 0.0


def initial_state(params: PlantParams, y0: float = 0.0) -> np.ndarray:
    """At rest at y0, spools closed; cap at the prefill check's closing pressure, rod chamber at the pressure
    that balances weight and cap force (what the counterbalance valve holds), bristles relaxed."""
    c = coefficients(params)
    p1 = max(c.p_t - c.pf_crack, 0.0)
    f = c.a1 * p1 + c.mg + disturbance_force(c, 0.0)
    if c.wp and y0 > c.y_c:
        f -= c.k_w * (y0 - c.y_c)
    if y0 > c.stroke:
        f -= c.k_es * (y0 - c.stroke)
    elif y0 < 0.0:
        f -= c.k_es * y0
    p2 = max(f / c.a2, c.p_vap)
    x = np.zeros(len(STATE_NAMES))
    x[0], x[3], x[4] = y0, p1, p2
    return x


def _volumes(c: PlantCoeffs, y: float) -> tuple[float, float]:
    v1 = c.v01 + c.a1 * y
    v2 = c.v02 + c.a2 * (c.stroke - y)
    return max(v1, 0.05 * c.v01), max(v2, 0.05 * c.v02)


def derivatives(t: float, x: np.ndarray, inputs: PlantInputs, params: PlantParams,
                faults: PlantFaults) -> np.ndarray:
    """The continuous model dx/dt = f(t, x, u, p) (for scipy integrators and linearisation).

    The random-walk disturbance is a discrete state of :class:`Plant` and is not part of f."""
    c = coefficients(params)
    y, v, p0, p1, p2, n, nr, ip, z, s1, s2, s3, s4 = (float(e) for e in x)
    t1, t2, t3, t4 = solenoid_targets(inputs.sol, faults.stuck)
    ds = [(tg - s) / (c.tau_on if tg > s else c.tau_off) for tg, s in ((t1, s1), (t2, s2), (t3, s3), (t4, s4))]
    # drive
    tl = pump_torque(c, n, p1 if c.locked else p0)
    if inputs.drive_enabled:
        n_cmd = min(max(inputs.speed_cmd_rps, -c.n_max), c.n_max)
        a_ref = min(max(c.w_s * (n_cmd - nr), -c.a_n), c.a_n)
        e = nr - n
        tc = c.j2pi * a_ref + c.kp * e + ip
        tm = min(max(tc, -c.t_max), c.t_max)
        wind = (tc > c.t_max and e > 0.0) or (tc < -c.t_max and e < 0.0)
        dip = 0.0 if wind else c.ki * e
        dn = (tm - tl - c.b_m2pi * n) / c.j2pi
    else:  # power stage off: no torque, the reference follows the coasting rotor (bumpless re-enable);
        # Plant.step also clears the PI integrator here, f holds it (a discrete reset, not a rate)
        dn = (-tl - c.b_m2pi * n) / c.j2pi
        a_ref, dip = dn, 0.0
    # slide
    if c.fric:
        r = v / c.v_s
        g = c.f_c + c.f_ds * math.exp(-r * r)
        dz = v - c.s0 * abs(v) * z / g
        ff = c.s0 * z + c.s1 * dz
    else:
        dz, ff = 0.0, 0.0
    f = c.a1 * p1 - c.a2 * p2 + c.mg - c.b_vis * v - ff + faults.extra_force_n + disturbance_force(c, t)
    if c.wp and y > c.y_c:
        f -= max(c.k_w * (y - c.y_c) + c.c_w * v, 0.0)
    if y > c.stroke:
        f -= max(c.k_es * (y - c.stroke) + c.c_es * v, 0.0)
    elif y < 0.0:
        f -= min(c.k_es * y + c.c_es * v, 0.0)
    dv = f / c.mass
    # oil volumes
    fl = node_flows(c, n, p0, p1, p2, s1, s2, s3, s4, faults.leakage_scale, faults.balance_leak)
    v1, v2 = _volumes(c, y)
    dp1 = bulk_modulus(c, p1) / v1 * (fl.q1 - c.a1 * v)
    dp2 = bulk_modulus(c, p2) / v2 * (fl.q2 + c.a2 * v)
    dp0 = 0.0 if c.locked else bulk_modulus(c, p0) / c.v0p * fl.q0
    if p0 <= c.p_vap and dp0 < 0.0:
        dp0 = 0.0
    if p1 <= c.p_vap and dp1 < 0.0:
        dp1 = 0.0
    if p2 <= c.p_vap and dp2 < 0.0:
        dp2 = 0.0
    return np.array([v, dv, dp0, dp1, dp2, dn, a_ref, dip, dz, ds[0], ds[1], ds[2], ds[3]])


class Plant:
    """Fixed-step truth plant; :meth:`step` advances one control period with the inputs held (ZOH).

    Read-outs are plain float attributes updated by :meth:`step`: ``y, v, p0 (pump outlet), p1, p2,
    motor_speed_rps, motor_torque_nm, spool (4 openings 0..1), prefill_open, contact_force_n,
    pump_flow_m3_s, relief_flow_m3_s, balance_flow_m3_s, prefill_flow_m3_s, disturbance_force_n``.
    """

    def __init__(self, params: PlantParams, y0: float = 0.0, seed: int = 0,
                 rng: np.random.Generator | None = None) -> None:
        self.params = params
        self.faults = PlantFaults()
        self.t = 0.0
        self._c = coefficients(params)
        self._rng = rng if rng is not None else np.random.default_rng((params.disturbance.seed, seed))
        self._sub: dict[float, tuple[float, ...]] = {}
        self._rw = 0.0  # random-walk disturbance force
        self.pump_flow_m3_s = self.relief_flow_m3_s = self.balance_flow_m3_s = 0.0
        self.prefill_flow_m3_s = self.contact_force_n = self.motor_torque_nm = 0.0
        self.disturbance_force_n = 0.0
        self.set_state(initial_state(params, y0))

    # ----------------------------------------------------------------------------------------- state
    def set_state(self, x: np.ndarray) -> None:
        """Overwrite the continuous state (order ``STATE_NAMES``)."""
        (self.y, self.v, self.p0, self.p1, self.p2, self.motor_speed_rps, self._nr, self._ip, self._z,
         s1, s2, s3, s4) = (float(e) for e in x)
        self.spool = (s1, s2, s3, s4)
        c = self._c
        self.prefill_open = max(s3, min(max((c.p_t - self.p1 - c.pf_crack) / c.pf_span, 0.0), 1.0))

    def state_vector(self) -> np.ndarray:
        return np.array([self.y, self.v, self.p0, self.p1, self.p2, self.motor_speed_rps, self._nr, self._ip,
                         self._z, *self.spool])

    # ------------------------------------------------------------------------------------ integrator
    def _prepare(self, dt: float) -> tuple[float, ...]:
        c = self._c
        nsub = max(1, math.ceil(dt / c.h - 1e-9))
        h = dt / nsub
        sp = (float(nsub), h, 1.0 / h, 1.0 - math.exp(-c.w_s * h), c.a_n * h, math.exp(-h / c.tau_on),
              math.exp(-h / c.tau_off), h / c.j2pi, h * c.ki)
        self._sub[dt] = sp
        return sp

    def _disturbance_step(self, dt: float) -> float:
        """Advance the random-walk force over one period (exact Gauss-Markov discretisation)."""
        c = self._c
        if c.d_kind != "random_walk" or self.t < c.d_start:
            return 0.0
        w = _TWO_PI * c.d_freq
        if w > 0.0:
            a = math.exp(-w * dt)
            self._rw = a * self._rw + c.d_amp * math.sqrt(1.0 - a * a) * float(self._rng.standard_normal())
        else:
            self._rw += c.d_amp * math.sqrt(dt) * float(self._rng.standard_normal())
        return self._rw

    def step(self, inputs: PlantInputs, dt: float) -> None:
        """Advance by dt seconds with the inputs held; internal substeps of at most ``substep_s``."""
        if dt <= 0.0:
            return
        sp = self._sub.get(dt) or self._prepare(dt)
        nsub_f, h, inv_h, one_m_ews, ramp, e_on, e_off, hj, hki = sp
        c = self._c
        f = self.faults
        # ---- held inputs
        enabled = inputs.drive_enabled
        u = inputs.speed_cmd_rps if enabled else 0.0
        n_max = c.n_max
        n_cmd = n_max if u > n_max else (-n_max if u < -n_max else u)
        t1, t2, t3, t4 = solenoid_targets(inputs.sol, f.stuck)
        leak = f.leakage_scale
        ci, ce, bl = c.c_i * leak, c.c_e * leak, f.balance_leak
        fext = f.extra_force_n + self._disturbance_step(dt)
        dkind = _DIST_KINDS.get(c.d_kind, 0)
        d_amp, d_w, d_start = c.d_amp, _TWO_PI * c.d_freq, c.d_start
        # ---- coefficients to locals
        a1, a2, stroke, v01, v02, k_es, c_es, m, mg = c.a1, c.a2, c.stroke, c.v01, c.v02, c.k_es, c.c_es, c.mass, c.mg
        v1min, v2min = 0.05 * v01, 0.05 * v02
        pdep, bc, pvap = c.pdep, c.beta_c, c.p_vap
        disp, cp, ndz, check, v0p = c.disp, c.c_p, c.n_dz, c.check, c.v0p
        j2pi, tmax, kp, bm = c.j2pi, c.t_max, c.kp, c.b_m2pi
        dtq = disp / _TWO_PI
        inv_eta = 1.0 / c.eta
        inv_nz = 1.0 / (ndz if ndz > 1e-3 else 1e-3)
        locked, prv, krv, pcr, kbv, kpil, dpchk = c.locked, c.p_rv, c.k_rv, c.p_cr, c.k_bv, c.k_pil, c.dp_chk
        k4, kpf, kdv, pt, pfc, inv_span = c.k_4, c.k_pf, c.k_dv, c.p_t, c.pf_crack, 1.0 / c.pf_span
        dptr, gtr = c.dp_tr, 1.0 / c.sq_tr
        fric, bvis, s0, s1f, fc, fds, inv_vs = c.fric, c.b_vis, c.s0, c.s1, c.f_c, c.f_ds, 1.0 / c.v_s
        wp, kw, cw, yc = c.wp, c.k_w, c.c_w, c.y_c
        sqrt, exp = math.sqrt, math.exp
        # ---- state to locals
        y, v, p0, p1, p2, n = self.y, self.v, self.p0, self.p1, self.p2, self.motor_speed_rps
        nr, ip, z = self._nr, self._ip, self._z
        if not enabled:
            ip = 0.0  # the drive clears its speed integrator while the power stage is off
        s1, s2, s3, s4 = self.spool
        t = self.t
        tm = qp = q_rv = q_bv = q_pf = x_pf = fw = fd = 0.0
        for _ in range(int(nsub_f)):
            # -- solenoid spools: exact first order towards the target
            if s1 != t1:
                s1 = t1 + (s1 - t1) * (e_on if t1 > s1 else e_off)
                if -1e-9 < s1 - t1 < 1e-9:
                    s1 = t1
            if s2 != t2:
                s2 = t2 + (s2 - t2) * (e_on if t2 > s2 else e_off)
                if -1e-9 < s2 - t2 < 1e-9:
                    s2 = t2
            if s3 != t3:
                s3 = t3 + (s3 - t3) * (e_on if t3 > s3 else e_off)
                if -1e-9 < s3 - t3 < 1e-9:
                    s3 = t3
            if s4 != t4:
                s4 = t4 + (s4 - t4) * (e_on if t4 > s4 else e_off)
                if -1e-9 < s4 - t4 < 1e-9:
                    s4 = t4
            # -- drive: E4 reference (exact first order, ramp-limited), PI on J, torque limit
            if enabled:
                dnr = (n_cmd - nr) * one_m_ews
                if dnr > ramp:
                    dnr = ramp
                elif dnr < -ramp:
                    dnr = -ramp
                nr += dnr
                e = nr - n
                tc = j2pi * dnr * inv_h + kp * e + ip
                if tc > tmax:
                    tm = tmax
                    if e <= 0.0:
                        ip += hki * e
                elif tc < -tmax:
                    tm = -tmax
                    if e >= 0.0:
                        ip += hki * e
                else:
                    tm = tc
                    ip += hki * e
            else:
                tm = 0.0
            po = p1 if locked else p0
            if check:
                w = n * inv_nz
                tl = 0.0 if w <= 0.0 else dtq * po * inv_eta * (1.0 if w >= 1.0 else w)
            else:
                tl = dtq * po * (1.0 + (inv_eta - 1.0) * math.tanh(n * inv_nz))
            n += hj * (tm - tl - bm * n)
            if not enabled:
                nr = n
            # -- slide: bristles by implicit Euler, velocity-proportional forces implicit
            if fric:
                r = v * inv_vs
                g = fc + fds * exp(-r * r)
                zn = (z + h * v) / (1.0 + h * s0 * (v if v >= 0.0 else -v) / g)
                ff = s0 * zn + s1f * (zn - z) * inv_h
                z = zn
            else:
                ff = 0.0
            fs = a1 * p1 - a2 * p2 + mg + fext - ff - bvis * v
            cd = bvis
            if dkind == 1:
                fd = d_amp if t >= d_start else 0.0
                fs += fd
            elif dkind == 2:
                fd = d_amp * math.sin(d_w * (t - d_start)) if t >= d_start else 0.0
                fs += fd
            fw = 0.0
            if wp and y > yc:
                fw = kw * (y - yc) + cw * v
                if fw > 0.0:
                    fs -= fw
                    cd += cw
                else:
                    fw = 0.0
            if y > stroke:
                fe = k_es * (y - stroke) + c_es * v
                if fe > 0.0:
                    fs -= fe
                    cd += c_es
            elif y < 0.0:
                fe = k_es * y + c_es * v
                if fe < 0.0:
                    fs -= fe
                    cd += c_es
            v += h * fs / (m + h * cd)
            y += h * v
            # -- oil volumes
            vol1 = v01 + a1 * y
            if vol1 < v1min:
                vol1 = v1min
            vol2 = v02 + a2 * (stroke - y)
            if vol2 < v2min:
                vol2 = v2min
            if pdep:  # E8, the same function derivatives() uses
                b0, b1, b2 = bulk_modulus(c, p0), bulk_modulus(c, p1), bulk_modulus(c, p2)
            else:
                b0 = b1 = b2 = bc
            # pump (E5)
            an = n if n >= 0.0 else -n
            if an <= ndz:
                qp = 0.0
            else:
                qp = disp * (an - ndz) if n >= 0.0 else -disp * (an - ndz)
            gp = 0.0
            if po > 0.0:
                qp -= cp * po
                gp = cp
            if check and qp < 0.0:
                qp = gp = 0.0
            qi = ci * (p1 - p2)
            q1 = -qi - ce * p1
            g1 = ci + ce
            q2 = qi - ce * p2 - bl * p2
            g2 = ci + ce + bl
            g01 = g02 = 0.0
            if locked:
                q1 += qp
                g1 += gp
            else:
                q0 = qp
                g0 = gp
                if p0 > prv:  # relief valve 8
                    q_rv = krv * (p0 - prv)
                    q0 -= q_rv
                    g0 += krv
                else:
                    q_rv = 0.0
                if s1 > 0.0:  # valve 10, 1DT: P -> A
                    k = kdv * s1
                    dp = p0 - p1
                    if dp >= dptr:
                        rr = sqrt(dp)
                        q, gg = k * rr, 0.5 * k / rr
                    elif dp <= -dptr:
                        rr = sqrt(-dp)
                        q, gg = -k * rr, 0.5 * k / rr
                    else:
                        gg = k * gtr
                        q = gg * dp
                    q0 -= q
                    q1 += q
                    g0 += gg
                    g1 += gg
                    g01 = gg
                if s2 > 0.0:  # valve 10, 2DT: P -> check of valve 11 -> B, and A -> T
                    k = kdv * s2
                    dp = p0 - p2 - dpchk
                    if dp > 0.0:
                        if dp >= dptr:
                            rr = sqrt(dp)
                            q, gg = k * rr, 0.5 * k / rr
                        else:
                            gg = k * gtr
                            q = gg * dp
                        q0 -= q
                        q2 += q
                        g0 += gg
                        g2 += gg
                        g02 = gg
                    dp = p1
                    if dp >= dptr:
                        rr = sqrt(dp)
                        q, gg = k * rr, 0.5 * k / rr
                    elif dp <= -dptr:
                        rr = sqrt(-dp)
                        q, gg = -k * rr, 0.5 * k / rr
                    else:
                        gg = k * gtr
                        q = gg * dp
                    q1 -= q
                    g1 += gg
                # prefill valve 12: pilot (3DT) or suction check
                dp = pt - p1
                xc = (dp - pfc) * inv_span
                dx = inv_span
                if xc <= 0.0:
                    xc = dx = 0.0
                elif xc >= 1.0:
                    xc, dx = 1.0, 0.0
                if s3 >= xc:
                    x_pf, dx = s3, 0.0
                else:
                    x_pf = xc
                if x_pf > 0.0:
                    if dp >= dptr:
                        rr = sqrt(dp)
                        q, gg = kpf * rr, 0.5 * kpf / rr
                    elif dp <= -dptr:
                        rr = sqrt(-dp)
                        q, gg = -kpf * rr, 0.5 * kpf / rr
                    else:
                        gg = kpf * gtr
                        q = gg * dp
                    q_pf = x_pf * q
                    q1 += q_pf
                    g1 += x_pf * gg + dx * q
                else:
                    q_pf = 0.0
                # counterbalance valve 11 (outlet = B line)
                dp = p2 - pcr + kpil * p1 - s2 * (p0 if p0 > 0.0 else 0.0)
                if dp > 0.0:
                    q_bv = kbv * dp
                    q2 -= q_bv
                    g2 += kbv
                else:
                    q_bv = 0.0
                if s4 > 0.0:  # 4DT bypass throttle: B -> T
                    k = k4 * s4
                    dp = p2
                    if dp >= dptr:
                        rr = sqrt(dp)
                        q, gg = k * rr, 0.5 * k / rr
                    elif dp <= -dptr:
                        rr = sqrt(-dp)
                        q, gg = -k * rr, 0.5 * k / rr
                    else:
                        gg = k * gtr
                        q = gg * dp
                    q2 -= q
                    g2 += gg
            # -- pressures: one linearly-implicit Euler step of the coupled nodes,
            #    (V_i/(beta_i h) + G_i) dp_i - sum_j g_ij dp_j = q_i, solved exactly (3x3, symmetric):
            #    flows between nodes (valve 10 paths, cross-piston leakage) stay conservative
            r1 = q1 - a1 * v
            r2 = q2 + a2 * v
            m11 = vol1 * inv_h / b1 + g1
            m22 = vol2 * inv_h / b2 + g2
            m12 = -ci
            if not locked:
                m00 = v0p * inv_h / b0 + g0
                f1 = g01 / m00
                f2 = g02 / m00
                m11 -= f1 * g01
                m12 -= f1 * g02
                m22 -= f2 * g02
                r1 += f1 * q0
                r2 += f2 * q0
            f12 = m12 / m11
            d2 = (r2 - f12 * r1) / (m22 - f12 * m12)
            d1 = (r1 - m12 * d2) / m11
            if not locked:
                p0 += (q0 + g01 * d1 + g02 * d2) / m00
                if p0 < pvap:
                    p0 = pvap
            p1 += d1
            if p1 < pvap:
                p1 = pvap
            p2 += d2
            if p2 < pvap:
                p2 = pvap
            t += h
        # ---- store
        self.y, self.v, self.p0, self.p1, self.p2, self.motor_speed_rps = y, v, p0, p1, p2, n
        self._nr, self._ip, self._z = nr, ip, z
        self.spool = (s1, s2, s3, s4)
        self.t = t
        self.motor_torque_nm = tm
        self.pump_flow_m3_s, self.relief_flow_m3_s, self.balance_flow_m3_s = qp, q_rv, q_bv
        self.prefill_flow_m3_s, self.prefill_open, self.contact_force_n = q_pf, x_pf, fw
        self.disturbance_force_n = fext - f.extra_force_n + fd
