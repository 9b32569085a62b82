# retarder_plant node. `model:` holds the retarder model parameters (the only
# place their values live; `intarder sim` reads this same file). Units are in
# the names; ranges and sources are in intarder_ros/models/retarder.py
# (RetarderParams) and in the README's parameter table.
retarder_plant:
  ros__parameters:
    air_pressure_bar: 8.0        # vehicle air supply on the booster [bar] (EU regulator 8-10 bar, doc/parameters.md §1, M)
    model:
      step_up_ratio: 2.0
      prop_valve_tau_s: 0.04
      prop_valve_p0_bar: -0.1
      prop_valve_gain_bar_per_A: 1.4
      steering_pressure_max_bar: 1.3
      switching_pressure_bar: 0.08
      switching_dead_time_s: 0.12
      pump_pressure_max_bar: 9.0
      pump_pressure_gain_bar_s_per_rad: 0.06
      pump_flow_gain_m3_per_rad: 1.2e-5
      oil_density_kg_m3: 870.0
      discharge_coeff: 0.7
      control_valve_area_m2: 2.0e-4
      control_valve_gain: 5.5
      control_valve_band_bar: 0.3
      booster_volume_max_m3: 1.5e-3
      booster_area_m2: 3.0e-4
      booster_refill_area_m2: 5.0e-5
      booster_outlet_pressure_bar: 0.0
      booster_dead_time_s: 0.06
      turbine_volume_max_m3: 6.0e-3
      shape_factor: 0.024
      rotor_diameter_m: 0.38
      viscous_transition_rad_s: 400.0
      outlet_c1_bar_per_Nm: 0.003
      outlet_c2_bar_s_per_rad: 0.002
      outlet_c3_bar_s2_per_rad2: 0.0
      outlet_c4_bar: 0.2
      empty_loss_Nm_s2_per_rad2: 3.0e-4
