# The smallest useful sweep: 4 cases of 60 s of mountain_sine (the first
# descent at 100 % lever), 2 masses x 2 fan switch-on temperatures. Runs in
# seconds; the tests use it, and it is the one to try first:
#   intarder sweep smoke --out out/sweep_smoke
name: smoke
description: 2 masses x 2 fan switch-on temperatures, 60 s of mountain_sine
base: mountain_sine
design: grid
overrides:
  duration_s: 60.0
axes:
  vehicle.mass_kg: [30000, 50000]
  params.fan_on_degC: [85, 95]
outputs: [max_speed_kmh, max_retarder_outlet_temp_degC, full_torque_first_s, cutback_first_s]
