# Issue 13's runaway case, braked as a DAF driver would: a 55 t truck on a
# 6 % descent with the stalk at C (Intarder 100 % plus the engine brake; the
# gearbox holds the engine brake's gear), no service brake. With the thesis's
# retarder-only lever (`brakes: {lever_mapping: thesis}`) the same run leaves
# the envelope (about 310 km/h, engine about 4,400 rpm) and reports `overspeed`.
name: descent_55t_lever_c
description: 55 t, 6 % descent, DAF lever stage C (Intarder + engine brake), no service brake
duration_s: 600.0
vehicle: {mass_kg: 55000.0}
ambient: {temperature_degC: 20.0}
initial: {speed_kmh: 60.0, coolant_temperature_degC: 85.0}
road:
  grade_vs_time: {type: constant, grade_pct: -6.0}
brakes: {lever_mapping: daf}
commands:
  - {t_s: 0.0, driver_speed_kmh: 60.0, lever_pct: 100}
expect:
  - {key: overspeed_detected, equals: false}
  - {key: energy_engine_brake_balance_rel_error, max: 0.02}
  - {key: road_energy_balance_rel_error, max: 0.01}
  - {key: energy_balance_rel_error, max: 0.02}
  - {key: nan_detected, equals: false}
