# Virtual press OFF the controllers' nominal model (issue 4 targets): pump displacement -20 %, leakage x3,
# bulk modulus -30 %, moving mass +30 %, plus the eval plant's unknown disturbance force (500 N, 0.5 Hz). Everything not
# listed keeps the virtual-press defaults (config/virtual-press.yaml). Use: pchps eval --plant THIS_FILE
plant:
  mass:
    moving_mass_kg: 1300.0          # +30 % (1000 kg nominal)
  pump:
    displacement_m3_rev: 1.76e-5    # -20 % (22 cm^3/rev nominal)
    case_leakage_m3_s_pa: 6.0e-12   # x3
  leakage:
    internal_m3_s_pa: 6.0e-14       # x3
  fluid:
    beta_oil_pa: 1.05e9             # -30 % (1.5 GPa nominal; E8 aeration on top)
    beta_const_pa: 8.68e8           # -30 %, used only if pressure_dependent_bulk is false
  valves:
    # a press builder resets the counterbalance valve for the heavier slide (1.3 x weight pressure):
    # 1300 kg on A2 = 1.20 MPa, so the nominal 1.2 MPa would no longer hold it
    balance_crack_pa: 1.56e6
  disturbance:
    kind: sine                      # unknown disturbance force, as in the built-in eval plant
    amplitude_n: 500.0
    frequency_hz: 0.5
