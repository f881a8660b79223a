# pchps daemon configuration. Every key, its unit and allowed range is listed; the loader
# refuses unknown keys, wrong types and out-of-range values (pchps check config FILE).
# Generated from the schema by tools/gen_config.py; positions are downward from TDC.
bus:
  interface: socketcan  # one of socketcan|virtual python-can interface
  channel: can0  # CAN channel (can0, vcan0; any name on the virtual interface)
  bitrate: 1000000  # [bit/s] [10000, 1e+06] nominal bitrate (set by networkd)
  receive_filters: true  # kernel receive filters: only the DBC's feedback IDs
loop:
  period_s: 0.001  # [s] [0.0005, 0.01] control period (1 kHz default)
  realtime_priority: 0  # [0, 99] SCHED_FIFO priority of the loop thread; 0 = normal
  timer_slack_ns: 1000  # [ns] [1, 1e+06] prctl timer slack of the loop thread
  cpu_latency_us: 0  # [us] [-1, 10000] PM QoS limit on CPU wake-up latency while the daemon runs (/dev/cpu_dma_latency): 0 keeps the CPUs out of deep idle states, as cyclictest does; -1 leaves the system's setting
  cpu: -1  # [-1, 4095] pin the loop thread to this CPU, best one kept free of other work (isolcpus=, nohz_full=); -1 = not pinned
  trigger: position  # one of position|deadline what starts a cycle: the position frame's arrival, with the deadline as guard (needs a bus with a descriptor, e.g. SocketCAN), or the deadline alone
  align_to_position: true  # phase-lock the cycle just after the position frame's arrival (only when the loop period equals the frame's cycle time)
  align_margin_s: 3e-5  # [s] [0, 0.0005] wake this long after the position frame's usual (99.5 %) arrival time
# The press cycle (paper section 2.1; spec section 5.2). Positions downward from TDC.
cycle:
  top_m: 0.005  # [m] [0, 0.1] park position at the top (end of fast-up)
  slow_down_start_m: 0.27  # [m] [0.01, 0.9] changeover fast-down -> slow-down (spec)
  condition: 1  # [0, 4] paper Table 1 condition for slow-down; 0 = custom profile below
  custom_jerk: 0.005  # [m/s^3] (0.0001, 1] custom S-curve jerk
  custom_accel: 0.005  # [m/s^2] [0.0001, 1] custom S-curve max acceleration
  custom_speed: 0.005  # [m/s] [0.0001, 0.05] custom S-curve max speed
  custom_travel_m: 0.02  # [m] [0.0005, 0.3] custom slow-down travel
  fast_down_speed_rps: 20.0  # [rev/s] [0, 33.3] pump speed during fast-down (open loop)
  brake_distance_m: 0.01  # [m] [0, 0.1] fast-down ends this far above the changeover
  transfer_speed_rps: 5.0  # [rev/s] [0.5, 10] max pump speed while creeping onto the changeover
  transfer_gain_rps_m: 20000.0  # [rev/s/m] [10, 100000] creep speed per metre still to go
  transfer_tolerance_m: 0.0001  # [m] (1e-06, 0.005] the S-curve starts this close to the changeover point
  transfer_settled_speed_m_s: 0.001  # [m/s] (1e-05, 0.01] and with the slide slower than this
  hold_time_s: 2.0  # [s] [0, 600] position holding time (paper)
  decompress_pressure_pa: 500000.0  # [Pa] [0, 5e+06] fast-up only below this cap pressure
  decompress_timeout_s: 1.0  # [s] [0.01, 10] decompression must finish within
  fast_up_speed_rps: 30.0  # [rev/s] [1, 33.3] pump speed during fast-up
  fast_up_slow_zone_m: 0.03  # [m] [0.001, 0.2] fast-up slows down linearly in this zone
  fast_up_min_speed_rps: 3.0  # [rev/s] [0.5, 10] pump speed at the end of fast-up
  stage_timeout_s: 30.0  # [s] (1, 600] any open-loop stage must end within
control:
  slow_down: airc  # one of pid|pidff|airc controller in slow-down
  hold: airc  # one of pid|pidff|airc controller in position hold
  airc_preset: custom  # one of custom|spec|stiff|paper 'custom' uses the airc gains below; else a named preset
  u_min_rps: 0.0  # [rev/s] [-33.4, 0] 0: one-quadrant pump with outlet check valve
  u_max_rps: 33.333333333333336  # [rev/s] [1, 50] max pump speed command
  slew_rps_per_s: 1000.0  # [rev/s^2] [1, 100000] command slew limit (drive accel)
  model:
    mass: 1000.0  # [kg] (1, 1e+06] total moving mass m (spec)
    area_cap: 0.020106  # [m^2] (0, 1] cap (rodless) piston area A1 (spec)
    area_rod: 0.010603  # [m^2] (0, 1] rod-side annulus area A2 (spec)
    stroke: 0.5  # [m] (0, 10] stroke S (y in [0, S], downward from TDC) (spec)
    dead_volume_cap: 0.0015  # [m^3] (0, 1] cap-side dead volume V01 (spec)
    dead_volume_rod: 0.001  # [m^3] (0, 1] rod-side dead volume V02 (spec)
    viscous: 20000.0  # [N s/m] [0, 1e+08] viscous friction B (b = B/m) (spec)
    coulomb: 1600.0  # [N] [0, 1e+06] Coulomb friction Fc_hat (20 % below the press) (spec)
    static: 2400.0  # [N] [0, 1e+06] static (breakaway) friction Fs_hat (spec)
    stribeck_speed: 0.002  # [m/s] (0, 1] Stribeck speed vs_hat (spec)
    friction_smoothing: 0.0005  # [m/s] (0, 0.1] eps_v of tanh(v/eps_v) in F_hat (spec 3.6) (spec)
    pump_displacement: 2.2e-5  # [m^3/rev] (0, 0.01] pump displacement D (spec)
    bulk_modulus: 1.24e+9  # [Pa] (0, 1e+10] effective bulk modulus beta_e (theta2_hat0) (paper)
    leakage: 4e-12  # [m^3/(s Pa)] [0, 1e-09] lumped leakage Ci (theta3_hat0/theta2_hat0 of the seed) (paper)
    pump_dead_zone: 0.25  # [rev/s] [0, 10] pump low-speed dead zone n_dz (15 rpm) (spec)
  pid:
    kp: 20000.0  # [rev/s per m] [0, 1e+07] proportional gain (tuned, see module doc) (spec)
    ki: 300000.0  # [rev/s per (m s)] [0, 1e+08] integral gain (tuned; spec 8: 4e4)
    kd: 50.0  # [rev/s per (m/s)] [0, 100000] derivative gain (tuned) (spec)
    derivative_filter_hz: 20.0  # [Hz] (0, 400] first-order low-pass on the derivative (spec)
    derivative_on: error  # one of error|measurement 'error': d(ref - y)/dt with analytic ref_vel; 'measurement': -dy/dt only (no reference term)
    derivative_source: difference  # one of difference|observer 'difference': filtered backward difference of y; 'observer': kinematic 3rd-order observer (then filtered)
    observer_bandwidth: 150.0  # [rad/s] (0, 500] kinematic observer poles (if used) (spec)
    integral_limit: 33.333333333333336  # [rev/s] (0, 1000] clamp on the integral term
  pidff:
    kp: 80000.0  # [rev/s per m] [0, 1e+07] proportional gain (tuned, see module doc)
    ki: 100000.0  # [rev/s per (m s)] [0, 1e+08] integral gain (tuned)
    kd: 100.0  # [rev/s per (m/s)] [0, 100000] derivative gain (tuned)
    derivative_filter_hz: 20.0  # [Hz] (0, 400] first-order low-pass on the derivative (spec)
    derivative_on: error  # one of error|measurement 'error': d(ref - y)/dt with analytic ref_vel; 'measurement': -dy/dt only (no reference term)
    derivative_source: difference  # one of difference|observer 'difference': filtered backward difference of y; 'observer': kinematic 3rd-order observer (then filtered)
    observer_bandwidth: 150.0  # [rad/s] (0, 500] kinematic observer poles (if used) (spec)
    integral_limit: 33.333333333333336  # [rev/s] (0, 1000] clamp on the integral term
    feedforward: 1.0  # [0, 2] fraction of the flow feed-forward A1 ref_vel / D (spec)
    dead_zone_inverse: false  # one of False|True add n_dz tanh(ref_vel/eps) to the feed-forward
    dead_zone_eps: 0.0002  # [m/s] (0, 0.1] smoothing speed of the dead-zone inverse
  airc:
    k1: 60.0  # [1/s] (0, 10000] position error gain (e2 = de1 + k1 e1); spec 30, 60 measured better in pchps eval (worst max|e| 0.016 -> 0.012 mm)
    k2: 40.0  # [1/s] (0, 10000] e2 gain in alpha2a (spec)
    kr: 80.0  # [1/s] (0, 10000] linear robust gain on e2 (and kr k2 in the RISE term) (spec)
    k3: 100.0  # [1/s] (0, 1e+06] e3 gain of us (spec)
    beta: 20.0  # [m/s^3] [0, 100000] RISE integral-of-sign gain (spec)
    w_o: 300.0  # [rad/s] (0, 500] ESO bandwidth (poles at -w_o); spec 150, 300 measured better in pchps eval (worst tracking error 0.105 -> 0.041 mm) (spec)
    gamma1: 0.0001  # [normalised] [0, inf] adaptation gain, Gamma1 = gamma1 theta1_0^2 (spec)
    gamma2: 0.0001  # [normalised] [0, inf] adaptation gain, Gamma2 = gamma2 theta2_0^2 (spec)
    gamma3: 0.003999999999999999  # [normalised] [0, inf] adaptation gain, Gamma3 = gamma3 theta3_0^2 (spec: Gamma3 = 1e-7 absolute) (spec)
    rate_limit1: 0.1  # [1/s] (0, inf] max |dtheta1/dt| as a fraction of theta1_0 per s (spec)
    rate_limit2: 0.1  # [1/s] (0, inf] max |dtheta2/dt| / theta2_0 (spec)
    rate_limit3: 0.1  # [1/s] (0, inf] max |dtheta3/dt| / theta3_0 (spec)
    theta1_0: 26990.0  # [Pa m^3/rev] (0, inf] initial theta1 = Dpe beta_e (paper)
    theta2_0: 1.24e+9  # [Pa] (0, inf] initial theta2 = beta_e (paper)
    theta3_0: 0.005  # [m^3/s] [0, inf] initial theta3 = Ci beta_e (paper)
    theta1_min: 8097.0  # [Pa m^3/rev] (0, inf] projection box (spec)
    theta1_max: 40485.0  # [Pa m^3/rev] (0, inf] projection box (spec)
    theta2_min: 4e+8  # [Pa] (0, inf] projection box (spec)
    theta2_max: 1.6e+9  # [Pa] (0, inf] projection box (spec)
    theta3_min: 0.0  # [m^3/s] [0, inf] projection box (spec)
    theta3_max: 0.02  # [m^3/s] [0, inf] projection box (spec)
    i_max: 600.0  # [m/s^2] (0, inf] clamp on the RISE integral I_s ((F_max + m g)/m) (spec)
    desired_compensation: true  # one of False|True velocity-carrying model terms on the reference (3.6)
    sign_eps: 0.0  # [m/s] [0, 1] tanh(e2/eps) instead of sgn(e2); 0 = exact sign (spec)
    variant: S  # one of S|O design model: 'S' closed circuit (seed), 'O' cap chamber only
    use_eso_disturbance: true  # one of False|True use a_hat + d_hat (ESO) in dalpha2c/dt (spec 3.3 option; on by default: 0.15 -> 0.11 mm worst tracking error in pchps eval)
    eso_bumpless: true  # one of False|True start the ESO disturbance at the value that makes the model acceleration zero (else 0, spec E22)
    dead_zone_inverse: false  # one of False|True add n_dz tanh(dx1d/eps) to ua: the pump dead zone of the nominal model, inverted while the reference moves (measured, no disturbance: worst final 0.0087 -> 0.0064 mm with eps 1 mm/s; no change with the sine)
    dead_zone_eps: 0.0002  # [m/s] (0, 0.1] smoothing speed of the dead-zone inverse
    literal_us: false  # one of False|True seed's us = -k3 e3/f1 instead of -k3 e3/(th1 f1) (E17)
    a2dot_filter_tau: 0.002  # [s] [0, 0.1] low-pass on dalpha2c/dt (spec 3.3 option); 0 = none (spec)
    aw_holdoff_s: 0.1  # [s] [0, 10] the RISE integral also holds until the command has been inside its limits for this long (a catch-up after saturation, where the loop keeps touching the limit, must not integrate into an overshoot; 0 = spec E24 only)
    bumpless: output  # one of output|state 'output': first u = u_prev; 'state': alpha2(0) = x3(0) (3.4)
# Supervisor limits. A window of zero would switch a monitor off, so none may be zero.
limits:
  stale_cycles: 3  # [cycles] [1, 100] a source with no valid frame for longer is lost
  soft_min_m: 0.0  # [m] [-0.01, 1] soft travel limit, top
  soft_max_m: 0.32  # [m] [0, 1] soft travel limit, bottom
  following_error_min_m: 0.002  # [m] (0, 0.05] following error floor
  following_error_per_speed_s: 0.05  # [s] [0, 1] following error allowance per unit of reference speed
  following_error_window_s: 0.02  # [s] (0, 1] error must persist this long
  overspeed_m_s: 0.15  # [m/s] (0, 1] slide speed limit
  pressure_work_limit_pa: 2e+7  # [Pa] (0, 4e+07] pump to zero, pressing stops
  pressure_trip_pa: 2.3e+7  # [Pa] (0, 4e+07] safe stop
  relief_setting_pa: 2.5e+7  # [Pa] (0, 4e+07] the press's relief valve setting
  hold_drift_m: 0.0005  # [m] (0, 0.01] slide drift allowed in hold / idle
  spool_mismatch_s: 0.1  # [s] (0, 2] spool feedback may lag the command
  drive_enable_timeout_s: 0.1  # [s] (0, 2] a drive must report ENABLED this long after enable, and leave it this long after disable (set above the drive's own disable ramp)
  drive_speed_tolerance_rps: 3.0  # [rev/s] (0, 33.3] enabled drive: |actual - commanded speed| allowed ...
  drive_speed_window_s: 0.1  # [s] (0, 2] ... for at most this long
  frame_error_limit: 10  # [frames] [1, 10000] more rejected frames than this per window: warning
  frame_error_window_s: 1.0  # [s] (0, 60] window of frame_error_limit
  position_jump_margin_m: 0.0005  # [m] (0, 0.05] a position step beyond overspeed * dt + this is a spike
  position_spike_limit: 2  # [spikes] [1, 100] this many spikes within the window is a fault (fewer: filtered, counted)
  position_spike_window_s: 1.0  # [s] (0, 60] window of position_spike_limit
  frozen_min_speed_rps: 3.0  # [rev/s] (0, 33.3] pump speed above which, with 1DT or 2DT on, the slide must move
  frozen_band_m: 0.0002  # [m] (0, 0.01] position change below this counts as frozen
  frozen_window_s: 0.25  # [s] (0, 5] frozen this long while driven: fault
  pressure_min_valid_pa: -50000.0  # [Pa] [-100000, 0] a reading below this is an open wire (4-20 mA below 4 mA)
  pressure_stuck_window_s: 1.0  # [s] (0, 60] a bit-identical reading of the pump-fed chamber this long while the pump delivers (longer for transducers quieter than 1 LSB)
  torque_check_min_speed_rps: 1.0  # [rev/s] (0, 33.3] pressure-vs-torque check only above this pump speed ...
  torque_check_max_accel_rps: 1.0  # [rev/s] (0, 33.3] ... and with |actual - commanded speed| below this
  pump_efficiency: 0.9  # (0.3, 1] hydro-mechanical: T = D p / (2 pi eta)
  torque_tolerance_nm: 20.0  # [N m] (0, 500] allowed |measured - expected| drive torque, absolute part
  torque_tolerance_rel: 0.25  # [0, 2] ... plus this fraction of the expected torque
  torque_window_s: 0.2  # [s] (0, 5] implausible this long: fault
  hold_drift_settle_s: 0.5  # [s] (0, 10] in idle the drift reference is taken this long after stopping
  changeover_overrun_m: 0.002  # [m] (0, 0.05] fast stages may pass the changeover point by at most this
  fast_up_cap_margin_pa: 500000.0  # [Pa] (0, 1e+07] in fast-up the cap pressure may exceed the decompression pressure by
  escalate: ""  # comma-separated fault names whose reaction is raised to safe_stop (e.g. 'soft_limit,hold_drift'); reactions can never be lowered below their floor
# Hold-to-run jog: open-loop pump speed from the nominal model, ramped, inside the soft limits.
jog:
  speed_max_m_s: 0.01  # [m/s] (0, 0.05] reduced speed: no jog is faster (requests above are capped)
  speed_default_m_s: 0.005  # [m/s] (0, 0.05] jog speed when none is asked
  accel_m_s2: 0.05  # [m/s^2] (0, 1] jog speed ramp, up and down
  lease_s: 0.15  # [s] [0.02, 1] a jog stops unless its client renews it within this
  limit_margin_m: 0.001  # [m] [0, 0.05] jog stops this far inside the soft limits
  arrive_tolerance_m: 0.0002  # [m] (1e-06, 0.005] a jog of a given distance ends this close to its end point
  creep_speed_m_s: 0.001  # [m/s] (0, 0.01] slowest braking speed: keeps the pump above its dead zone to the end
# The operator's control socket (ipc/) and where accepted parameter changes persist.
socket:
  path: /run/pchps/pchps.sock  # control socket (Unix domain)
  group: ""  # group owning the socket (mode 0660); empty = process group
  state_file: /var/lib/pchps/params.yaml  # accepted 'pchps param set' changes, on top of the config; empty = not kept
  audit_file: ""  # audit log of every change (JSON lines); empty = the journal only
  max_clients: 8  # [1, 64] connections served at once; more are refused
  max_request_rate_hz: 50.0  # [1/s] [1, 10000] requests per second served per connection (more wait)
