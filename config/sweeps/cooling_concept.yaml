# Cooling concept (thesis ch. 5 and 7: open the thermostat earlier, switch the
# fan on at a lower temperature): full-torque time of the two 100 % lever
# brakings of mountain_sine and the first cutback, against the fan switch-on
# temperature and the thermostat opening temperature (full opening stays at
# thermostat_max_degC = 95 degC, full fan at fan_full_degC = 98 degC).
# 6 x 6 = 36 runs of 400 s (full size; about 10 s on one core here).
name: cooling_concept
description: fan switch-on and thermostat opening temperature vs full-torque time and first cutback (mountain_sine)
base: mountain_sine
design: grid
axes:
  params.fan_on_degC: {min: 80, max: 95, n: 6}
  params.thermostat_min_degC: {min: 73, max: 88, n: 6}
outputs: [full_torque_first_s, full_torque_second_s, cutback_first_s, max_speed_kmh]
