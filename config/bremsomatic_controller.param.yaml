# bremsomatic_controller node: the EST42 emulator. `model:` holds the ECU
# parameters (the only place their values live; `intarder sim` reads this
# same file). Ranges and sources: intarder_ros/models/ecu.py (EcuParams) and
# blending.py (BlendingParams: lever stages -> retarder demand + engine brake).
bremsomatic_controller:
  ros__parameters:
    rate_hz: 1000.0
    model:
      cycle_s: 0.01
      reference_torque_Nm: 4000.0
      max_power_W: 500000.0
      ip_zero_torque_A: 0.149
      ip_per_torque_A_per_Nm: 1.948e-4
      ip_max_A: 1.0
      booster_min_torque_Nm: 2000.0
      booster_pulse_s: 1.5
      cutback_start_degC: 106.0
      cutback_end_degC: 120.0
      bremso_ramp_A_per_s: 0.06
      bremso_kp_nl_A_s_per_m: 0.04
      pi_kp_A_s_per_m: 0.3
      pi_ki_A_per_m: 0.03
      ntc_r25_ohm: 10000.0
      ntc_beta_K: 3950.0
    blending:
      daf_retarder_pct: [0.0, 40.0, 80.0, 100.0]
      daf_engine_brake: [0.0, 0.0, 0.0, 1.0]
      thesis_retarder_pct: [0.0, 33.0, 66.0, 100.0]
      thesis_engine_brake: [0.0, 0.0, 0.0, 0.0]
      bremso_eb_on_mps: 0.3
      bremso_eb_ramp_per_s: 0.5
      bremso_eb_saturated: 0.98
      bremso_eb_preselect_hold_s: 20.0
