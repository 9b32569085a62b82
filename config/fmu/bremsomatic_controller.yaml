# The fmu_node's mapping for the FMU `intarder fmu build est42` builds, in place of bremsomatic_controller (doc/fmi.md):
# `intarder graph SCENARIO --fmu bremsomatic_controller=est42.fmu` (which sets `fmu:`), or
# `ros2 run intarder_ros fmu_node --ros-args -r __node:=bremsomatic_controller -p mapping:=<this file> -p fmu:=<the FMU>`.
# The same topics, stamps and rates as the node it replaces.
fmu: est42.fmu
step_s: 0.001
inputs:
  /vehicle/joint_states:
    type: joints
    stamp: previous_step
    fields:
      vehicle.velocity: vehicle.joint_states.vehicle.velocity
      driveshaft.velocity: vehicle.joint_states.driveshaft.velocity
  /cooling/state:
    type: named_vector
    stamp: slot
    fields: {ntc_ohm: cooling.state.ntc_ohm}
  /harness/inputs:
    type: joy
    stamp: slot
    fields:
      lever_pct: harness.inputs.lever_pct
      demand_pct: harness.inputs.demand_pct
      bremsomatic_set_mps: harness.inputs.bremsomatic_set_mps
      controller_linear: harness.inputs.controller_linear
outputs:
  /retarder/command:
    type: joints
    fields:
      proportional_valve.effort: retarder.command.proportional_valve.effort
      booster_valve.effort: retarder.command.booster_valve.effort
  /controller/state:
    type: named_vector
    every: 100
    fields:
      ip_A: controller.state.ip_A
      ib: controller.state.ib
      torque_cmd_Nm: controller.state.torque_cmd_Nm
      torque_limit_Nm: controller.state.torque_limit_Nm
      derate: controller.state.derate
      coolant_ecu_degC: controller.state.coolant_ecu_degC
      mode: controller.state.mode
scenario:
  lever_mapping: lever_mapping
