# Sensitivity of the first cutback time (mountain_sine, the first 100 % lever
# braking from 10 s) to six retarder-cooling and controller parameters: Sobol
# indices (first order S1 and total ST, 95 % bootstrap intervals, SALib).
# Each range lies inside the parameter's documented range (`intarder params`),
# as a plausible band around the default rather than the whole valid span.
# A run without a cutback in its 150 s counts as 150 s (fill_missing).
#
# Shipped size: samples 128 -> 128 x (6 + 2) = 1,024 runs of 150 s (about
# 1.5 min on one core here). Full size for tight intervals: samples 1024
# (8,192 runs).
name: sensitivity_cutback
description: Sobol indices of the first cutback time over six retarder/cooling parameters
base: mountain_sine
design: sobol
samples: 128
seed: 12
overrides:
  duration_s: 150.0
axes:
  params.cutback_start_degC: {min: 100.0, max: 112.0}
  params.retarder_hx_tau_s: {min: 1.0, max: 6.0}
  params.cooling.pump_flow_gain_m3_per_rad: {min: 3.0e-5, max: 5.0e-5}
  params.engine_block_capacity_J_K: {min: 2.0e+5, max: 4.0e+5}
  params.thermostat_min_degC: {min: 78.0, max: 88.0}
  params.sensor_tau_s: {min: 1.0, max: 4.0}
outputs: [cutback_first_s, full_torque_first_s]
fill_missing: {cutback_first_s: 150.0}
