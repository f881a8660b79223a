"""Parameters of the truth plant (spec section 4.1) and the flat coefficient set derived from them.

Every field carries unit, range, doc and source (``spec`` = airc-spec.md section 4.1/5, ``paper`` = the seed,
``assumption`` = chosen here, with the reason in the doc). Groups are nested frozen dataclasses so the
YAML loader can walk and validate them. :class:`PlantCoeffs` turns one parameter set into the plain floats the
integrator needs (areas, orifice gains, precomputed products), once per parameter set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from .model import GRAVITY
from .params import nested, param


@dataclass(frozen=True)
class CylinderParams:
    bore_m: float = param(0.160, "m", 0.01, 2.0, lo_open=True, doc="piston diameter (cap side area A1)",
                          source="spec")
    rod_m: float = param(0.110, "m", 0.0, 2.0, doc="rod diameter; A2 = pi/4 (bore^2 - rod^2)", source="spec")
    stroke_m: float = param(0.50, "m", 0.01, 5.0, lo_open=True, doc="stroke S, y in [0, S]", source="spec")
    dead_volume_cap_m3: float = param(1.5e-3, "m^3", 0.0, 1.0, lo_open=True,
                                      doc="V01: cap-side dead volume incl. hose and prefill valve body",
                                      source="spec")
    dead_volume_rod_m3: float = param(1.0e-3, "m^3", 0.0, 1.0, lo_open=True,
                                      doc="V02: rod-side dead volume incl. hose", source="spec")
    end_stop_stiffness_n_m: float = param(5e8, "N/m", 0.0, 1e11,
                                          doc="contact stiffness of the mechanical stops at y=0 and y=S",
                                          source="assumption")
    end_stop_damping_n_s_m: float = param(1e5, "N s/m", 0.0, 1e8,
                                          doc="damping of the stops (about 0.1 of critical)",
                                          source="assumption")

    @property
    def a1_m2(self) -> float:
        return math.pi / 4.0 * self.bore_m**2

    @property
    def a2_m2(self) -> float:
        return math.pi / 4.0 * (self.bore_m**2 - self.rod_m**2)


@dataclass(frozen=True)
class MassParams:
    moving_mass_kg: float = param(1000.0, "kg", 1.0, 1e6, doc="slide + piston/rod + upper die", source="spec")


@dataclass(frozen=True)
class FluidParams:
    density_kg_m3: float = param(870.0, "kg/m^3", 500.0, 1200.0, doc="ISO VG 46", source="spec")
    beta_oil_pa: float = param(1.5e9, "Pa", 1e8, 3e9, doc="bulk modulus of air-free oil (E8)", source="spec")
    air_fraction: float = param(1e-3, "-", 0.0, 0.2, doc="X0: entrained air volume fraction at 1 bar (E8)",
                                source="spec")
    kappa: float = param(1.4, "-", 1.0, 1.4, doc="polytropic exponent of the air (E8)", source="spec")
    pressure_dependent_bulk: bool = param(True, "-", doc="True: beta(p) by E8; False: beta_const_pa",
                                          source="spec")
    beta_const_pa: float = param(1.24e9, "Pa", 1e7, 3e9,
                                 doc="constant effective bulk modulus (design-consistent runs)", source="spec")
    vapour_pressure_pa: float = param(-0.09e6, "Pa", -0.1e6, 0.0,
                                      doc="gauge pressure floor (cavitation clamp)", source="spec")


@dataclass(frozen=True)
class PumpParams:
    displacement_m3_rev: float = param(2.2e-5, "m^3/rev", 1e-7, 1e-2, lo_open=True,
                                       doc="D: fixed displacement per revolution", source="spec")
    case_leakage_m3_s_pa: float = param(2.0e-12, "m^3/(s Pa)", 0.0, 1e-9,
                                        doc="C_p: pump leakage, 3 L/min at 25 MPa", source="spec")
    dead_zone_rps: float = param(0.25, "rev/s", 0.0, 5.0, doc="n_dz: no delivery below this speed (15 rpm)",
                                 source="spec")
    check_valve: bool = param(True, "-", doc="outlet check valve: one-quadrant pump (no back-flow)",
                              source="spec")
    outlet_volume_m3: float = param(2e-4, "m^3", 1e-6, 0.1,
                                    doc="oil volume between pump, relief and valve 10 (the P line)",
                                    source="spec")


@dataclass(frozen=True)
class MotorParams:
    max_speed_rps: float = param(2000.0 / 60.0, "rev/s", 0.1, 200.0, lo_open=True,
                                 doc="speed command clamp (+-)", source="spec")
    speed_bandwidth_rad_s: float = param(188.0, "rad/s", 1.0, 1e4, lo_open=True,
                                         doc="w_s of E4: first-order speed response of the drive to the "
                                             "setpoint (reference shaping of the speed loop)", source="spec")
    accel_limit_rps2: float = param(1000.0, "rev/s^2", 1.0, 1e5, lo_open=True,
                                    doc="a_n of E4: speed reference ramp limit", source="spec")
    inertia_kg_m2: float = param(0.012, "kg m^2", 1e-5, 10.0, lo_open=True, doc="motor + pump rotor",
                                 source="spec")
    torque_max_nm: float = param(110.0, "N m", 0.1, 1e4, lo_open=True,
                                 doc="peak torque from the motor data (a 15-20 kW servo: ~97 N m is needed "
                                     "at the 25 MPa relief setting)", source="assumption")
    eta_hm: float = param(0.9, "-", 0.3, 1.0, lo_open=True,
                          doc="pump hydro-mechanical efficiency: torque = D p / (2 pi eta_hm)", source="spec")
    pi_bandwidth_rad_s: float = param(600.0, "rad/s", 1.0, 1e4, lo_open=True,
                                      doc="inner PI speed loop on J (proportional part, with acceleration "
                                          "feed-forward); it rejects the pump torque", source="assumption")
    pi_integral_rad_s: float = param(150.0, "rad/s", 0.0, 1e4,
                                     doc="PI zero Ki/Kp (about a quarter of the PI bandwidth: no overshoot)",
                                     source="assumption")
    viscous_nm_s_rad: float = param(1e-3, "N m s/rad", 0.0, 10.0, doc="bearing/seal drag of motor and pump",
                                    source="assumption")


@dataclass(frozen=True)
class LeakageParams:
    internal_m3_s_pa: float = param(2.0e-14, "m^3/(s Pa)", 0.0, 1e-9, doc="C_i: across the piston",
                                    source="spec")
    external_m3_s_pa: float = param(0.0, "m^3/(s Pa)", 0.0, 1e-9, doc="C_e: each chamber to drain",
                                    source="spec")


@dataclass(frozen=True)
class ValveParams:
    locked: bool = param(False, "-", doc="test rig: every valve path blocked, pump fed straight into the cap "
                                         "chamber (seed eq. 12); for the natural-frequency check",
                         source="assumption")
    relief_pressure_pa: float = param(25e6, "Pa", 1e5, 1e8, doc="p_rv of relief valve 8 at the pump outlet",
                                      source="spec")
    relief_gain_m3_s_pa: float = param(1e-9, "m^3/(s Pa)", 0.0, 1e-6, doc="K_rv", source="spec")
    balance_crack_pa: float = param(1.2e6, "Pa", 0.0, 5e7,
                                    doc="p_cr of counterbalance valve 11 (1.3 x weight pressure)", source="spec")
    balance_gain_m3_s_pa: float = param(3.5e-10, "m^3/(s Pa)", 0.0, 1e-6, doc="K_bv", source="spec")
    balance_pilot_ratio: float = param(0.0, "-", 0.0, 20.0,
                                       doc="k_pilot: p_cr_eff = p_cr - k_pilot p1 (0: plain valve)",
                                       source="spec")
    balance_check_crack_pa: float = param(0.03e6, "Pa", 0.0, 1e6,
                                          doc="cracking pressure of valve 11's free-flow check (2DT path)",
                                          source="spec")
    bypass_cda_m2: float = param(2.8e-5, "m^2", 0.0, 1e-2,
                                 doc="Cd*A of the 4DT throttle (spec 2.3e-5 gives ~80 mm/s once the viscous "
                                     "B is included; 2.8e-5 meets the spec's 90-100 mm/s fall)",
                                 source="assumption")
    prefill_cda_m2: float = param(8e-4, "m^2", 0.0, 1e-1, doc="Cd*A of prefill (charge) valve 12",
                                  source="spec")
    prefill_tank_head_pa: float = param(0.01e6, "Pa", 0.0, 1e6, doc="p_t: head of the overhead prefill tank",
                                        source="spec")
    prefill_crack_pa: float = param(5e3, "Pa", 0.0, 1e6,
                                    doc="the prefill check opens when p1 < p_t - this", source="spec")
    prefill_full_open_pa: float = param(2e4, "Pa", 1.0, 1e6, lo_open=True,
                                        doc="extra suction beyond cracking that opens the check fully",
                                        source="assumption")
    directional_cda_m2: float = param(3e-5, "m^2", 0.0, 1e-2, doc="Cd*A of valve 10 per path", source="spec")
    tau_on_s: float = param(0.030, "s", 1e-4, 1.0, doc="solenoid spool opening time constant", source="spec")
    tau_off_s: float = param(0.025, "s", 1e-4, 1.0, doc="solenoid spool closing time constant", source="spec")
    transition_dp_pa: float = param(0.05e6, "Pa", 1.0, 1e7,
                                    doc="dp_tr: orifice law is linear below this drop (regularisation)",
                                    source="spec")


@dataclass(frozen=True)
class FrictionParams:
    enabled: bool = param(True, "-", doc="LuGre friction on/off (viscous B stays)", source="assumption")
    viscous_n_s_m: float = param(2.0e4, "N s/m", 0.0, 1e7, doc="B", source="spec")
    sigma0_n_m: float = param(1e8, "N/m", 1.0, 1e11, lo_open=True, doc="LuGre bristle stiffness",
                              source="spec")
    sigma1_n_s_m: float = param(1e4, "N s/m", 0.0, 1e8, doc="LuGre bristle damping", source="spec")
    coulomb_n: float = param(2.0e3, "N", 0.0, 1e7, doc="F_c", source="spec")
    static_n: float = param(3.0e3, "N", 0.0, 1e7, doc="F_s (>= F_c)", source="spec")
    stribeck_velocity_m_s: float = param(2e-3, "m/s", 1e-6, 1.0, lo_open=True, doc="v_s", source="spec")


@dataclass(frozen=True)
class WorkpieceParams:
    enabled: bool = param(False, "-", doc="Table 1 runs are unloaded", source="spec")
    stiffness_n_m: float = param(5e7, "N/m", 0.0, 1e10, doc="k_w", source="spec")
    damping_n_s_m: float = param(1e4, "N s/m", 0.0, 1e7, doc="c_w", source="spec")
    contact_y_m: float = param(0.30, "m", 0.0, 5.0, doc="y_c: slide position at first contact",
                               source="assumption")


@dataclass(frozen=True)
class DisturbanceParams:
    kind: str = param("none", "-", doc="extra force on the slide (downward positive): step = amplitude from "
                                       "start_s on; sine = amplitude sin(2 pi f (t - start_s)); random_walk = "
                                       "Gauss-Markov force, std amplitude, corner frequency f",
                      source="assumption", choices=("none", "step", "sine", "random_walk"))
    amplitude_n: float = param(0.0, "N", -1e7, 1e7, source="assumption")
    frequency_hz: float = param(1.0, "Hz", 0.0, 1e3, source="assumption")
    start_s: float = param(0.0, "s", 0.0, 1e6, source="assumption")
    seed: int = param(0, "-", 0, 2**31 - 1, doc="random_walk seed (combined with the Plant seed)",
                      source="assumption")


@dataclass(frozen=True)
class IntegrationParams:
    substep_s: float = param(2.5e-4, "s", 1e-6, 1e-3, lo_open=True,
                             doc="fixed internal step (resolves the 50-110 Hz oil-column/stop modes; the "
                                 "pressure and bristle states are semi-implicit so orifice stiffness does "
                                 "not limit it)", source="assumption")


@dataclass(frozen=True)
class PlantParams:
    """Truth plant of spec 1.4 + the stage valves of spec 5. Defaults: spec section 4.1."""

    cylinder: CylinderParams = nested(CylinderParams)
    mass: MassParams = nested(MassParams)
    fluid: FluidParams = nested(FluidParams)
    pump: PumpParams = nested(PumpParams)
    motor: MotorParams = nested(MotorParams)
    leakage: LeakageParams = nested(LeakageParams)
    valves: ValveParams = nested(ValveParams)
    friction: FrictionParams = nested(FrictionParams)
    workpiece: WorkpieceParams = nested(WorkpieceParams)
    disturbance: DisturbanceParams = nested(DisturbanceParams)
    integration: IntegrationParams = nested(IntegrationParams)


class PlantCoeffs:
    """Plain floats derived from :class:`PlantParams` (what the model equations use)."""

    __slots__ = (
        "a1",
        "a2",
        "a_n",
        "air_a0",
        "b_m2pi",
        "b_vis",
        "beta_c",
        "beta_oil",
        "c_e",
        "c_es",
        "c_i",
        "c_p",
        "c_w",
        "check",
        "d_amp",
        "d_freq",
        "d_kind",
        "d_start",
        "disp",
        "dp_chk",
        "dp_tr",
        "eta",
        "f_c",
        "f_ds",
        "fric",
        "h",
        "inv_kappa",
        "j2pi",
        "k_4",
        "k_bv",
        "k_dv",
        "k_es",
        "k_pf",
        "k_pil",
        "k_rv",
        "k_w",
        "kappa",
        "ki",
        "kp",
        "locked",
        "mass",
        "mg",
        "n_dz",
        "n_max",
        "p_cr",
        "p_rv",
        "p_t",
        "p_vap",
        "pdep",
        "pf_crack",
        "pf_span",
        "s0",
        "s1",
        "sq_tr",
        "stroke",
        "t_max",
        "tau_off",
        "tau_on",
        "v0p",
        "v01",
        "v02",
        "v_s",
        "w_s",
        "wp",
        "y_c",
    )

    def __init__(self, p: PlantParams) -> None:
        cy, fl, pu, mo, va, fr, wp, di = (p.cylinder, p.fluid, p.pump, p.motor, p.valves, p.friction,
                                          p.workpiece, p.disturbance)
        self.a1, self.a2, self.stroke = cy.a1_m2, cy.a2_m2, cy.stroke_m
        self.v01, self.v02 = cy.dead_volume_cap_m3, cy.dead_volume_rod_m3
        self.k_es, self.c_es = cy.end_stop_stiffness_n_m, cy.end_stop_damping_n_s_m
        self.mass = p.mass.moving_mass_kg
        self.mg = self.mass * GRAVITY
        self.beta_oil = fl.beta_oil_pa
        self.air_a0 = fl.air_fraction / (1.0 - fl.air_fraction)
        self.kappa, self.inv_kappa = fl.kappa, 1.0 / fl.kappa
        self.pdep, self.beta_c, self.p_vap = fl.pressure_dependent_bulk, fl.beta_const_pa, fl.vapour_pressure_pa
        self.disp, self.c_p, self.n_dz = pu.displacement_m3_rev, pu.case_leakage_m3_s_pa, pu.dead_zone_rps
        self.check, self.v0p = pu.check_valve, pu.outlet_volume_m3
        self.n_max, self.w_s, self.a_n = mo.max_speed_rps, mo.speed_bandwidth_rad_s, mo.accel_limit_rps2
        self.j2pi = 2.0 * math.pi * mo.inertia_kg_m2  # N m per (rev/s^2)
        self.t_max, self.eta = mo.torque_max_nm, mo.eta_hm
        self.kp = self.j2pi * mo.pi_bandwidth_rad_s  # N m per rev/s
        self.ki = self.kp * mo.pi_integral_rad_s  # N m per rev
        self.b_m2pi = 2.0 * math.pi * mo.viscous_nm_s_rad
        self.c_i, self.c_e = p.leakage.internal_m3_s_pa, p.leakage.external_m3_s_pa
        kr = math.sqrt(2.0 / fl.density_kg_m3)
        self.locked = va.locked
        self.p_rv, self.k_rv = va.relief_pressure_pa, va.relief_gain_m3_s_pa
        self.p_cr, self.k_bv, self.k_pil = va.balance_crack_pa, va.balance_gain_m3_s_pa, va.balance_pilot_ratio
        self.dp_chk = va.balance_check_crack_pa
        self.k_4, self.k_pf, self.k_dv = va.bypass_cda_m2 * kr, va.prefill_cda_m2 * kr, va.directional_cda_m2 * kr
        self.p_t, self.pf_crack, self.pf_span = va.prefill_tank_head_pa, va.prefill_crack_pa, va.prefill_full_open_pa
        self.tau_on, self.tau_off = va.tau_on_s, va.tau_off_s
        self.dp_tr, self.sq_tr = va.transition_dp_pa, math.sqrt(va.transition_dp_pa)
        self.fric, self.b_vis = fr.enabled, fr.viscous_n_s_m
        self.s0, self.s1 = fr.sigma0_n_m, fr.sigma1_n_s_m
        self.f_c, self.f_ds, self.v_s = fr.coulomb_n, max(fr.static_n - fr.coulomb_n, 0.0), fr.stribeck_velocity_m_s
        self.wp, self.k_w, self.c_w, self.y_c = wp.enabled, wp.stiffness_n_m, wp.damping_n_s_m, wp.contact_y_m
        self.d_kind, self.d_amp, self.d_freq, self.d_start = di.kind, di.amplitude_n, di.frequency_hz, di.start_s
        self.h = p.integration.substep_s


@lru_cache(maxsize=16)
def coefficients(p: PlantParams) -> PlantCoeffs:
    """Cached :class:`PlantCoeffs` (parameter sets are frozen and hashable)."""
    return PlantCoeffs(p)
