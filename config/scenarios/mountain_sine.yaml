# Thesis Fig. 6.1: sinusoidal road slope, 40 t, accelerator with gear shifting
# uphill, 100 % manual retarder downhill. Expected: the retarder outlet
# temperature rises, Ip is cut back, the torque drops and the speed keeps
# rising; the second braking starts hotter, so its full-torque period is shorter.
name: mountain_sine
description: Fig. 6.1 downhill/uphill twice, 100 % lever braking on both descents
duration_s: 400.0
vehicle: {mass_kg: 40000.0}
ambient: {temperature_degC: 20.0}
initial: {speed_kmh: 60.0, coolant_temperature_degC: 85.0}
# the thesis's retarder-only lever (0/33/66/100 %, no engine brake), so Fig. 6.1 reproduces
brakes: {lever_mapping: thesis}
road:
  grade_vs_time: {type: sine, amplitude_pct: 6.0, period_s: 200.0, phase_deg: 180.0}
commands:
  - {t_s: 0.0, driver_speed_kmh: 60.0, lever_pct: 0}
  - {t_s: 10.0, lever_pct: 100}
  - {t_s: 95.0, lever_pct: 0}
  - {t_s: 210.0, lever_pct: 100}
  - {t_s: 295.0, lever_pct: 0}
expect:
  - {key: cutback_first_s, max: 100.0}
  - {key: braking_count, equals: 2}
  - {key: nan_detected, equals: false}
  - {key: energy_balance_rel_error, max: 0.02}
