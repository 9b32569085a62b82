# vehicle_dynamics node (vehicle + driver). `model:` and `driver:` hold the
# model parameters (the only place their values live; `intarder sim` reads
# this same file). Ranges and sources: intarder_ros/models/vehicle.py
# (VehicleParams), driver.py (DriverParams) and engine_brake.py
# (EngineBrakeParams). Scenarios may override mass_kg.
vehicle_dynamics:
  ros__parameters:
    rate_hz: 1000.0
    model:
      mass_kg: 40000.0
      wheel_radius_m: 0.492
      wheel_inertia_kg_m2: 178.8
      axle_ratio: 2.64
      gear_ratios: [14.93, 11.64, 9.02, 7.04, 5.64, 4.40, 3.39, 2.65, 2.05, 1.60, 1.28, 1.00]
      shift_time_s: 2.0
      gearbox_efficiency: 0.98
      axle_efficiency: 0.96
      rolling_coeff: 0.006
      drag_area_m2: 5.3
      air_density_kg_m3: 1.188
      engine_inertia_kg_m2: 5.147
      engine_idle_rpm: 560.0
      engine_speed_table_rpm: [600.0, 800.0, 1000.0, 1400.0, 1600.0, 1800.0, 2000.0, 2100.0, 2200.0]
      engine_full_load_Nm: [1188.0, 1661.0, 2134.0, 2134.0, 1928.0, 1722.0, 1253.0, 1019.0, 0.0]
      engine_motoring_Nm: [-130.0, -141.0, -152.0, -195.0, -217.0, -248.0, -278.0, -296.0, -314.0]
      service_brake_force_max_N: 240000.0
      engine_max_rpm: 2500.0
    driver:
      accel_kp_s_per_m: 0.3
      accel_ki_1_per_m: 0.05
      brake_kp_s_per_m: 0.5
      brake_margin_mps: 1.4
      upshift_rpm: 1600.0
      downshift_rpm: 1050.0
      shift_interval_s: 3.0
      engine_brake_gear_rpm: 2300.0
      brake_gear_hysteresis_rpm: 100.0
      brake_gear_low_rpm: 1800.0
      lowest_brake_gear: 4.0
      overspeed_margin_rpm: 100.0
    engine_brake:
      speed_table_rpm: [800.0, 1000.0, 1200.0, 1500.0, 1800.0, 2100.0, 2300.0, 2600.0]
      exhaust_torque_Nm: [90.0, 130.0, 180.0, 250.0, 290.0, 320.0, 330.0, 300.0]
      compression_torque_Nm: [120.0, 250.0, 420.0, 600.0, 720.0, 820.0, 850.0, 708.0]
      valve_delay_s: 0.15
      build_up_tau_s: 0.3
      release_tau_s: 0.1
      min_engine_rpm: 900.0
      cut_in_hysteresis_rpm: 200.0
      max_braking_rpm: 2300.0
      coolant_heat_share: 0.1
      reference_torque_Nm: 1200.0
