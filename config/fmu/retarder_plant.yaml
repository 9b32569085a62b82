# The fmu_node's mapping for the FMU `intarder fmu build retarder` builds, in place of retarder_plant (doc/fmi.md):
# `intarder graph SCENARIO --fmu retarder_plant=retarder.fmu` (which sets `fmu:`), or
# `ros2 run intarder_ros fmu_node --ros-args -r __node:=retarder_plant -p mapping:=<this file> -p fmu:=<the FMU>`.
# The same topics, stamps and rates as the node it replaces.
fmu: retarder.fmu
step_s: 0.001
inputs:
  /vehicle/joint_states:
    type: joints
    stamp: previous_step
    fields: {driveshaft.velocity: vehicle.joint_states.driveshaft.velocity}
  /retarder/command:
    type: joints
    stamp: previous_step
    fields:
      proportional_valve.effort: retarder.command.proportional_valve.effort
      booster_valve.effort: retarder.command.booster_valve.effort
outputs:
  /retarder/joint_states:
    type: joints
    fields:
      retarder_rotor.velocity: retarder.joint_states.retarder_rotor.velocity
      driveshaft.velocity: retarder.joint_states.driveshaft.velocity
      retarder_rotor.effort: retarder.joint_states.retarder_rotor.effort
      driveshaft.effort: retarder.joint_states.driveshaft.effort
  /retarder/state:
    type: named_vector
    every: 100
    fields:
      torque_ds_Nm: retarder.state.torque_ds_Nm
      torque_rotor_Nm: retarder.state.torque_rotor_Nm
      rotor_speed_rad_s: retarder.state.rotor_speed_rad_s
      steering_pressure_bar: retarder.state.steering_pressure_bar
      outlet_pressure_bar: retarder.state.outlet_pressure_bar
      pump_pressure_bar: retarder.state.pump_pressure_bar
      turbine_volume_m3: retarder.state.turbine_volume_m3
      booster_volume_m3: retarder.state.booster_volume_m3
      fill: retarder.state.fill
      engaged: retarder.state.engaged
      power_W: retarder.state.power_W
      energy_J: retarder.state.energy_J
      valve_flow_m3_s: retarder.state.valve_flow_m3_s
      booster_flow_m3_s: retarder.state.booster_flow_m3_s
