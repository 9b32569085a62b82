# The benchmark scenario of `intarder bench graph`: the first 60 s of
# mountain_sine (thesis Fig. 6.1) with checks that hold over those 60 s, so
# a benched run that goes wrong stands out (exit code 1) instead of every
# run failing the 400 s scenario's checks when cut short. The 1 kHz loop
# works through all of it: lever braking from 10 s, the cutback near 19 s,
# the speed rising afterwards.
name: bench_descent_60s
description: first 60 s of mountain_sine (benchmark span) with checks for that span
duration_s: 60.0
vehicle: {mass_kg: 40000.0}
brakes: {lever_mapping: thesis}  # the thesis's retarder-only lever, as mountain_sine
ambient: {temperature_degC: 20.0}
initial: {speed_kmh: 60.0, coolant_temperature_degC: 85.0}
road:
  grade_vs_time: {type: sine, amplitude_pct: 6.0, period_s: 200.0, phase_deg: 180.0}
commands:
  - {t_s: 0.0, driver_speed_kmh: 60.0, lever_pct: 0}
  - {t_s: 10.0, lever_pct: 100}
expect:
  - {key: cutback_first_s, min: 12.0, max: 40.0}
  - {key: braking_count, equals: 1}
  - {key: nan_detected, equals: false}
  - {key: energy_balance_rel_error, max: 0.02}
