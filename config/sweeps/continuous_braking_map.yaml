# Continuous-braking map: the steepest constant descent on which the retarder
# alone (Bremsomatic, no service brake) holds the speed within 5 km/h above the
# set speed for 30 minutes, against vehicle mass and ambient temperature, at
# 60 and 80 km/h. Each case bisects the grade (6 runs of 1,800 s: resolution
# 12 % / 2^6 = 0.19 %); each run starts at the set speed with the coolant at
# the base scenario's 85 degC.
#
# Shipped size: 5 masses x 3 ambients x 2 speeds = 30 cases (180 runs of
# 1,800 s, about 2.5 min on one core here). Full size (about 20 min on one
# core, or a Dask cluster): vehicle.mass_kg {min: 20000, max: 60000, n: 9},
# ambient.temperature_degC {min: -10, max: 40, n: 11}, iterations: 7.
name: continuous_braking_map
description: steepest descent held 30 min at 60 / 80 km/h vs mass and ambient (Bremsomatic alone)
base: bremsomatic_descent
design: grid
axes:
  commands[0].bremsomatic_kmh: [60, 80]
  vehicle.mass_kg: {min: 20000, max: 60000, n: 5}
  ambient.temperature_degC: {min: -10, max: 40, n: 3}
outputs: [steepest_grade_held_pct]
steepest_grade:
  tolerance_kmh: 5.0
  hold_s: 1800.0
  max_pct: 12.0
  iterations: 6
