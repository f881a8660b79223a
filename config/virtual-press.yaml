# Virtual press: plant physics (airc-spec.md section 4.1 defaults), sensors and node logic.
# Generated from the schema by tools/gen_config.py; (spec)/(paper) mark where a default comes from.
bus:
  interface: socketcan  # one of socketcan|virtual python-can interface
  channel: vcan0  # CAN channel
period_s: 0.001  # [s] [0.0002, 0.01] node period: plant step and 1 ms frames
initial_position_m: 0.005  # [m] [0, 1] slide position at start
seed: 1  # [0, 2.14748e+09] seed of sensor noise and random disturbances
# Truth plant of spec 1.4 + the stage valves of spec 5. Defaults: spec section 4.1.
plant:
  cylinder:
    bore_m: 0.16  # [m] (0.01, 2] piston diameter (cap side area A1) (spec)
    rod_m: 0.11  # [m] [0, 2] rod diameter; A2 = pi/4 (bore^2 - rod^2) (spec)
    stroke_m: 0.5  # [m] (0.01, 5] stroke S, y in [0, S] (spec)
    dead_volume_cap_m3: 0.0015  # [m^3] (0, 1] V01: cap-side dead volume incl. hose and prefill valve body (spec)
    dead_volume_rod_m3: 0.001  # [m^3] (0, 1] V02: rod-side dead volume incl. hose (spec)
    end_stop_stiffness_n_m: 5e+8  # [N/m] [0, 1e+11] contact stiffness of the mechanical stops at y=0 and y=S
    end_stop_damping_n_s_m: 100000.0  # [N s/m] [0, 1e+08] damping of the stops (about 0.1 of critical)
  mass:
    moving_mass_kg: 1000.0  # [kg] [1, 1e+06] slide + piston/rod + upper die (spec)
  fluid:
    density_kg_m3: 870.0  # [kg/m^3] [500, 1200] ISO VG 46 (spec)
    beta_oil_pa: 1.5e+9  # [Pa] [1e+08, 3e+09] bulk modulus of air-free oil (E8) (spec)
    air_fraction: 0.001  # [0, 0.2] X0: entrained air volume fraction at 1 bar (E8) (spec)
    kappa: 1.4  # [1, 1.4] polytropic exponent of the air (E8) (spec)
    pressure_dependent_bulk: true  # True: beta(p) by E8; False: beta_const_pa (spec)
    beta_const_pa: 1.24e+9  # [Pa] [1e+07, 3e+09] constant effective bulk modulus (design-consistent runs) (spec)
    vapour_pressure_pa: -90000.0  # [Pa] [-100000, 0] gauge pressure floor (cavitation clamp) (spec)
  pump:
    displacement_m3_rev: 2.2e-5  # [m^3/rev] (1e-07, 0.01] D: fixed displacement per revolution (spec)
    case_leakage_m3_s_pa: 2e-12  # [m^3/(s Pa)] [0, 1e-09] C_p: pump leakage, 3 L/min at 25 MPa (spec)
    dead_zone_rps: 0.25  # [rev/s] [0, 5] n_dz: no delivery below this speed (15 rpm) (spec)
    check_valve: true  # outlet check valve: one-quadrant pump (no back-flow) (spec)
    outlet_volume_m3: 0.0002  # [m^3] [1e-06, 0.1] oil volume between pump, relief and valve 10 (the P line) (spec)
  motor:
    max_speed_rps: 33.333333333333336  # [rev/s] (0.1, 200] speed command clamp (+-) (spec)
    speed_bandwidth_rad_s: 188.0  # [rad/s] (1, 10000] w_s of E4: first-order speed response of the drive to the setpoint (reference shaping of the speed loop) (spec)
    accel_limit_rps2: 1000.0  # [rev/s^2] (1, 100000] a_n of E4: speed reference ramp limit (spec)
    inertia_kg_m2: 0.012  # [kg m^2] (1e-05, 10] motor + pump rotor (spec)
    torque_max_nm: 110.0  # [N m] (0.1, 10000] peak torque from the motor data (a 15-20 kW servo: ~97 N m is needed at the 25 MPa relief setting)
    eta_hm: 0.9  # (0.3, 1] pump hydro-mechanical efficiency: torque = D p / (2 pi eta_hm) (spec)
    pi_bandwidth_rad_s: 600.0  # [rad/s] (1, 10000] inner PI speed loop on J (proportional part, with acceleration feed-forward); it rejects the pump torque
    pi_integral_rad_s: 150.0  # [rad/s] [0, 10000] PI zero Ki/Kp (about a quarter of the PI bandwidth: no overshoot)
    viscous_nm_s_rad: 0.001  # [N m s/rad] [0, 10] bearing/seal drag of motor and pump
  leakage:
    internal_m3_s_pa: 2e-14  # [m^3/(s Pa)] [0, 1e-09] C_i: across the piston (spec)
    external_m3_s_pa: 0.0  # [m^3/(s Pa)] [0, 1e-09] C_e: each chamber to drain (spec)
  valves:
    locked: false  # test rig: every valve path blocked, pump fed straight into the cap chamber (seed eq. 12); for the natural-frequency check
    relief_pressure_pa: 2.5e+7  # [Pa] [100000, 1e+08] p_rv of relief valve 8 at the pump outlet (spec)
    relief_gain_m3_s_pa: 1e-9  # [m^3/(s Pa)] [0, 1e-06] K_rv (spec)
    balance_crack_pa: 1.2e+6  # [Pa] [0, 5e+07] p_cr of counterbalance valve 11 (1.3 x weight pressure) (spec)
    balance_gain_m3_s_pa: 3.5e-10  # [m^3/(s Pa)] [0, 1e-06] K_bv (spec)
    balance_pilot_ratio: 0.0  # [0, 20] k_pilot: p_cr_eff = p_cr - k_pilot p1 (0: plain valve) (spec)
    balance_check_crack_pa: 30000.0  # [Pa] [0, 1e+06] cracking pressure of valve 11's free-flow check (2DT path) (spec)
    bypass_cda_m2: 2.8e-5  # [m^2] [0, 0.01] Cd*A of the 4DT throttle (spec 2.3e-5 gives ~80 mm/s once the viscous B is included; 2.8e-5 meets the spec's 90-100 mm/s fall)
    prefill_cda_m2: 0.0008  # [m^2] [0, 0.1] Cd*A of prefill (charge) valve 12 (spec)
    prefill_tank_head_pa: 10000.0  # [Pa] [0, 1e+06] p_t: head of the overhead prefill tank (spec)
    prefill_crack_pa: 5000.0  # [Pa] [0, 1e+06] the prefill check opens when p1 < p_t - this (spec)
    prefill_full_open_pa: 20000.0  # [Pa] (1, 1e+06] extra suction beyond cracking that opens the check fully
    directional_cda_m2: 3e-5  # [m^2] [0, 0.01] Cd*A of valve 10 per path (spec)
    tau_on_s: 0.03  # [s] [0.0001, 1] solenoid spool opening time constant (spec)
    tau_off_s: 0.025  # [s] [0.0001, 1] solenoid spool closing time constant (spec)
    transition_dp_pa: 50000.0  # [Pa] [1, 1e+07] dp_tr: orifice law is linear below this drop (regularisation) (spec)
  friction:
    enabled: true  # LuGre friction on/off (viscous B stays)
    viscous_n_s_m: 20000.0  # [N s/m] [0, 1e+07] B (spec)
    sigma0_n_m: 1e+8  # [N/m] (1, 1e+11] LuGre bristle stiffness (spec)
    sigma1_n_s_m: 10000.0  # [N s/m] [0, 1e+08] LuGre bristle damping (spec)
    coulomb_n: 2000.0  # [N] [0, 1e+07] F_c (spec)
    static_n: 3000.0  # [N] [0, 1e+07] F_s (>= F_c) (spec)
    stribeck_velocity_m_s: 0.002  # [m/s] (1e-06, 1] v_s (spec)
  workpiece:
    enabled: false  # Table 1 runs are unloaded (spec)
    stiffness_n_m: 5e+7  # [N/m] [0, 1e+10] k_w (spec)
    damping_n_s_m: 10000.0  # [N s/m] [0, 1e+07] c_w (spec)
    contact_y_m: 0.3  # [m] [0, 5] y_c: slide position at first contact
  disturbance:
    kind: none  # one of none|step|sine|random_walk extra force on the slide (downward positive): step = amplitude from start_s on; sine = amplitude sin(2 pi f (t - start_s)); random_walk = Gauss-Markov force, std amplitude, corner frequency f
    amplitude_n: 0.0  # [N] [-1e+07, 1e+07]
    frequency_hz: 1.0  # [Hz] [0, 1000]
    start_s: 0.0  # [s] [0, 1e+06]
    seed: 0  # [0, 2.14748e+09] random_walk seed (combined with the Plant seed)
  integration:
    substep_s: 0.00025  # [s] (1e-06, 0.001] fixed internal step (resolves the 50-110 Hz oil-column/stop modes; the pressure and bristle states are semi-implicit so orifice stiffness does not limit it)
sensors:
  position_resolution_m: 1e-6  # [m] (0, 0.0001] displacement transducer resolution (quantisation step) (spec)
  position_noise_m: 3e-7  # [m] [0, 0.0001] white noise, 1 sigma, before quantising
  pressure_resolution_pa: 1000.0  # [Pa] (0, 100000] pressure transducer resolution (1 kPa = 0.001 MPa)
  pressure_noise_pa: 5000.0  # [Pa] [0, 1e+06] white noise, 1 sigma
  pressure_max_pa: 4e+7  # [Pa] [1e+06, 6e+07] top of the pressure transducers' range (0-40 MPa): readings saturate here (spec)
# The servo drive's own logic (not physics): enable handshake, quick stop, command timeout.
drive:
  command_timeout_s: 0.02  # [s] (0.002, 1] no valid ServoCommand for longer: ramp to zero and disable
  quick_stop_decel_rps2: 300.0  # [rev/s^2] [1, 10000] ramp used by quick stop / timeout
  enable_delay_s: 0.005  # [s] [0, 0.5] READY -> ENABLED takes this long
  timeout_reaction: disable  # one of disable|fault after the command-timeout quick stop: disable (READY again once commands return) or fault (FAULT, code 5, until a FaultReset edge)
valves:
  command_timeout_s: 0.05  # [s] (0.005, 1] no valid ValveCommand for longer: every solenoid off
  switch_delay_s: 0.0  # [s] [0, 0.2] solenoid armature dead time before the spool starts to move (the spool travel itself is plant.valves.tau_on_s / tau_off_s)
faults: []  # scripted fault injections, each 'NAME [key=value ...]' with at_s / at_y_m / duration_s triggers (virtual_press/faults.py)
