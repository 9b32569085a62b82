# The fmu_node's mapping for the FMU `intarder fmu build cooling` builds, in place of cooling_system (doc/fmi.md):
# `intarder graph SCENARIO --fmu cooling_system=cooling.fmu` (which sets `fmu:`), or
# `ros2 run intarder_ros fmu_node --ros-args -r __node:=cooling_system -p mapping:=<this file> -p fmu:=<the FMU>`.
# The same topics, stamps and rates as the node it replaces.
fmu: cooling.fmu
step_s: 0.1
inputs:
  /retarder/state:  # the period's end: its mean power is the energy's difference over the step
    type: named_vector
    stamp: this_step
    fields: {energy_J: retarder.state.energy_J}
  /vehicle/state:
    type: named_vector
    stamp: this_step
    fields:
      engine_rad_s: vehicle.state.engine_rad_s
      engine_power_W: vehicle.state.engine_power_W
      engine_load: vehicle.state.engine_load
      speed_mps: vehicle.state.speed_mps
  /harness/inputs:
    type: joy
    stamp: previous_step
    fields: {ambient_degC: harness.inputs.ambient_degC}
outputs:
  /cooling/state:
    type: named_vector
    fields:
      retarder_outlet_degC: cooling.state.retarder_outlet_degC
      retarder_inlet_degC: cooling.state.retarder_inlet_degC
      engine_outlet_degC: cooling.state.engine_outlet_degC
      engine_inlet_degC: cooling.state.engine_inlet_degC
      radiator_degC: cooling.state.radiator_degC
      retarder_sensor_degC: cooling.state.retarder_sensor_degC
      engine_sensor_degC: cooling.state.engine_sensor_degC
      ntc_ohm: cooling.state.ntc_ohm
      heat_to_coolant_W: cooling.state.heat_to_coolant_W
      heat_to_air_W: cooling.state.heat_to_air_W
      coolant_flow_m3_s: cooling.state.coolant_flow_m3_s
      thermostat_opening: cooling.state.thermostat_opening
      fan_speed_rad_s: cooling.state.fan_speed_rad_s
      energy_into_coolant_J: cooling.state.energy_into_coolant_J
      engine_block_degC: cooling.state.engine_block_degC
      hx_stored_J: cooling.state.hx_stored_J
  /cooling/retarder_outlet_temperature:
    type: temperature
    frame_id: retarder_outlet
    fields: {temperature: cooling.state.retarder_outlet_degC}
scenario:
  initial_coolant_degC: initial_coolant_degC
