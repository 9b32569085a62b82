# UN ECE R13 Type II-A (endurance braking, doc/r13.md): the laden vehicle on a
# 7 % descent, 30 km/h held for 6 km by the endurance brakes alone (Intarder
# in Bremsomatic plus the engine brake as its further stage; service brake
# off). The first 500 m bring the brakes from idle to their operating point;
# the 6 km after it are judged. 30 km/h is the regulation's speed.
name: r13_type_2a_30kmh
description: R13 Type II-A, 40 t, 7 % descent, 30 km/h for 6 km, endurance brakes alone
duration_s: 800.0
vehicle: {mass_kg: 40000.0}
ambient: {temperature_degC: 20.0}
initial: {speed_kmh: 30.0, coolant_temperature_degC: 85.0}
road:
  grade_vs_time: {type: constant, grade_pct: -7.0}
brakes: {lever_mapping: daf, bremsomatic_engine_brake: true}
commands:
  - {t_s: 0.0, driver_speed_kmh: 30.0, bremsomatic_kmh: 30.0, service_brake: false}
r13: {test: type_II_A, target_speed_kmh: 30.0, tolerance_kmh: 5.0, distance_m: 6000.0, start_distance_m: 500.0}
expect:
  - {key: r13_passed, equals: true}
  - {key: overspeed_detected, equals: false}
  - {key: energy_engine_brake_balance_rel_error, max: 0.02}
  - {key: road_energy_balance_rel_error, max: 0.01}
  - {key: nan_detected, equals: false}
