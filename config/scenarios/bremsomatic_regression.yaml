# A regression check by signals (doc/compare.md): the first 120 s of bremsomatic_descent (Fig. 6.3,
# Bremsomatic on a 4 % descent with the nonlinear EST42 controller), judged against the reference
# recorded with the shipped EST42 parameters (config/references/bremsomatic_regression) under the
# shipped tolerances (config/compare/default.yaml). `intarder sim` and `intarder graph` compare the
# run with it at the end: summary.json `reference`, a report in compare/, exit 1 when a signal, a
# summary figure or an event leaves its tolerance. A controller gain 10 % higher fails on the torque.
name: bremsomatic_regression
description: first 120 s of bremsomatic_descent, judged by its signals against the shipped EST42 reference
duration_s: 120.0
vehicle: {mass_kg: 40000.0}
ambient: {temperature_degC: 20.0}
initial: {speed_kmh: 61.0, coolant_temperature_degC: 85.0}
road:
  grade_vs_time: {type: constant, grade_pct: -4.0}
commands:
  - {t_s: 0.0, driver_speed_kmh: 55.0, bremsomatic_kmh: 61.4, controller: nonlinear}
expect:
  - {key: nan_detected, equals: false}
reference: {run: bremsomatic_regression, tolerances: default}
