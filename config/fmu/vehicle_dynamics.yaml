# The fmu_node's mapping for the FMU `intarder fmu build vehicle` builds, in place of vehicle_dynamics (doc/fmi.md):
# `intarder graph SCENARIO --fmu vehicle_dynamics=vehicle.fmu` (which sets `fmu:`), or
# `ros2 run intarder_ros fmu_node --ros-args -r __node:=vehicle_dynamics -p mapping:=<this file> -p fmu:=<the FMU>`.
# The same topics, stamps and rates as the node it replaces.
fmu: vehicle.fmu
step_s: 0.001
inputs:
  /retarder/joint_states:
    type: joints
    stamp: previous_step
    fields: {driveshaft.effort: retarder.joint_states.driveshaft.effort}
  /harness/inputs:
    type: joy
    stamp: slot
    fields:
      grade_rad: harness.inputs.grade_rad
      driver_speed_mps: harness.inputs.driver_speed_mps
      lever_pct: harness.inputs.lever_pct
      demand_pct: harness.inputs.demand_pct
      service_brake: harness.inputs.service_brake
outputs:
  /vehicle/joint_states:
    type: joints
    fields:
      vehicle.position: vehicle.joint_states.vehicle.position
      vehicle.velocity: vehicle.joint_states.vehicle.velocity
      driveshaft.velocity: vehicle.joint_states.driveshaft.velocity
      engine.velocity: vehicle.joint_states.engine.velocity
      driveshaft.effort: vehicle.joint_states.driveshaft.effort
      engine.effort: vehicle.joint_states.engine.effort
  /vehicle/state:
    type: named_vector
    every: 100
    fields:
      speed_mps: vehicle.state.speed_mps
      distance_m: vehicle.state.distance_m
      driveshaft_rad_s: vehicle.state.driveshaft_rad_s
      engine_rad_s: vehicle.state.engine_rad_s
      engine_torque_Nm: vehicle.state.engine_torque_Nm
      engine_power_W: vehicle.state.engine_power_W
      engine_load: vehicle.state.engine_load
      gear: vehicle.state.gear
      accel_mps2: vehicle.state.accel_mps2
      retarder_force_N: vehicle.state.retarder_force_N
      drive_torque_ds_Nm: vehicle.state.drive_torque_ds_Nm
      engine_brake_torque_Nm: vehicle.state.engine_brake_torque_Nm
      engine_brake_force_N: vehicle.state.engine_brake_force_N
      clutch_closed: vehicle.state.clutch_closed
      accelerator: vehicle.state.accelerator
      service_brake: vehicle.state.service_brake
      gear_request: vehicle.state.gear_request
  /engine_brake/state:
    type: named_vector
    every: 100
    fields:
      torque_Nm: engine_brake.state.torque_Nm
      power_W: engine_brake.state.power_W
      level: engine_brake.state.level
      request: engine_brake.state.request
      active: engine_brake.state.active
      available_torque_Nm: engine_brake.state.available_torque_Nm
      heat_to_exhaust_W: engine_brake.state.heat_to_exhaust_W
      heat_to_coolant_W: engine_brake.state.heat_to_coolant_W
      energy_J: engine_brake.state.energy_J
      energy_to_coolant_J: engine_brake.state.energy_to_coolant_J
scenario:
  vehicle_dynamics.model.mass_kg: mass_kg
  initial_speed_mps: initial_speed_mps
  lever_mapping: lever_mapping
