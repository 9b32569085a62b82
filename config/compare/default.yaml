# The shipped tolerances of `intarder compare` and of a scenario's `reference:` (doc/compare.md).
#
# signals: NAME: {unit, abs, rel, dt_s}. The band around the reference value r is max(abs, rel * |r|);
# a run that is right but up to dt_s early or late passes. They are set so that a node-graph run
# (sim time, composed or separate) passes against the in-process engine's run of the same scenario:
# same model code, but the graph's harness inputs travel as float32 and its 10 Hz cooling rows lie one
# 0.1 s slot ahead of the engine's (a jump of the outlet temperature at a cutback: 1 degC in a slot).
# And so that a 10 % change of a controller gain, or a command 0.2 s later than dt_s allows, fails.
# The engine-brake and per-brake energy columns are not here: a graph run does not log them (the
# energies are judged by the summary figures below).
signals:
  speed:                {unit: km/h, abs: 0.5,  rel: 0.0,   dt_s: 0.2}  # half a km/h: a Bremsomatic limit cycle is 1-3 km/h peak to peak; the graph differs by 1e-4
  distance:             {unit: m,    abs: 2.0,  rel: 0.005, dt_s: 0.2}  # the integral of speed: a constant 0.5 km/h error grows 0.14 m/s, so 0.5 % of the way
  gear:                 {unit: "-",  abs: 0.0,  rel: 0.0,   dt_s: 0.5}  # an integer: the same gear, a shift up to 0.5 s early or late (the driver's shift timing)
  engine_speed:         {unit: rpm,  abs: 25.0, rel: 0.0,   dt_s: 0.5}  # the speed's 0.5 km/h at the engine in 7th gear (48 rpm per km/h); it jumps at a shift: the gear's 0.5 s
  accelerator:          {unit: "-",  abs: 0.05, rel: 0.0,   dt_s: 0.5}  # 5 % pedal: the driver model's speed controller; it steps at a shift: the gear's 0.5 s
  service_brake:        {unit: "-",  abs: 0.05, rel: 0.0,   dt_s: 0.2}  # 5 % pedal, as the accelerator
  ip_cmd:               {unit: A,    abs: 0.03, rel: 0.0,   dt_s: 0.1}  # 0.03 A is 150 Nm on the ECU's valve map (1.948e-4 A/Nm); one ECU cycle of shift
  ip:                   {unit: A,    abs: 0.03, rel: 0.0,   dt_s: 0.1}  # the valve current the plant sees: as ip_cmd
  ib:                   {unit: "-",  abs: 0.0,  rel: 0.0,   dt_s: 0.1}  # the booster valve, 0/1: the same state, switched within one 0.1 s slot
  torque_ds:            {unit: Nm,   abs: 50.0, rel: 0.03,  dt_s: 0.1}  # the retarder's torque: 1.25 % of its 4000 Nm, 3 % above 1670 Nm; a 10 % gain change moves it 10 % (80 Nm at 20 % demand)
  torque_cmd:           {unit: Nm,   abs: 50.0, rel: 0.03,  dt_s: 0.1}  # the ECU's torque request: as torque_ds
  torque_limit:         {unit: Nm,   abs: 50.0, rel: 0.02,  dt_s: 0.2}  # power and temperature limit: 50 Nm is 1 % of the range; it follows the temperatures
  derate:               {unit: "-",  abs: 0.02, rel: 0.0,   dt_s: 0.2}  # the cutback factor: 0.02 is 0.3 degC on its 106-120 degC ramp
  mode:                 {unit: "-",  abs: 0.0,  rel: 0.0,   dt_s: 0.1}  # off / lever / Bremsomatic: the same mode, entered within one slot
  steering_pressure:    {unit: bar,  abs: 0.05, rel: 0.03,  dt_s: 0.1}  # the valve's pressure (0-1.2 bar): 4 % of the range, as the current's 0.03 A
  outlet_pressure:      {unit: bar,  abs: 0.1,  rel: 0.03,  dt_s: 0.1}  # follows the torque (6 bar at 4000 Nm): 0.1 bar is 65 Nm
  fill:                 {unit: "-",  abs: 0.03, rel: 0.0,   dt_s: 0.1}  # the circuit's fill 0-1: 3 %, as the torque
  retarder_power:       {unit: kW,   abs: 10.0, rel: 0.03,  dt_s: 0.1}  # torque x speed: 10 kW is 2 % of the 500 kW limit
  retarder_outlet_temp: {unit: degC, abs: 1.0,  rel: 0.0,   dt_s: 0.2}  # 1 degC: the cutback ramp is 14 degC wide; the graph's rows are a slot ahead (dt_s covers it)
  retarder_inlet_temp:  {unit: degC, abs: 1.0,  rel: 0.0,   dt_s: 0.2}  # as the outlet temperature
  engine_outlet_temp:   {unit: degC, abs: 1.0,  rel: 0.0,   dt_s: 0.2}  # as the outlet temperature
  radiator_temp:        {unit: degC, abs: 1.0,  rel: 0.0,   dt_s: 0.2}  # as the outlet temperature
  retarder_sensor_temp: {unit: degC, abs: 1.0,  rel: 0.0,   dt_s: 0.2}  # what the ECU reads (the NTC's lag): as the outlet temperature
  thermostat:           {unit: "-",  abs: 0.03, rel: 0.0,   dt_s: 0.2}  # opening 0-1 over 83-95 degC: 3 % is 0.4 degC
  fan_speed:            {unit: rpm,  abs: 30.0, rel: 0.03,  dt_s: 0.2}  # the viscous fan follows the temperature: 3 % of its speed
  heat_to_air:          {unit: kW,   abs: 3.0,  rel: 0.03,  dt_s: 0.2}  # the radiator's heat: 3 %, as the fan; it jumps 85 kW in the first slot, which dt_s covers
  lever:                {unit: "%",  abs: 0.0,  rel: 0.0,   dt_s: 0.1}  # the scenario's command: exactly the stage, within the 0.1 s command grid
  set_speed:            {unit: km/h, abs: 0.01, rel: 0.0,   dt_s: 0.1}  # the Bremsomatic set speed: a command (float32 on the graph's harness axes)
  driver_speed:         {unit: km/h, abs: 0.01, rel: 0.0,   dt_s: 0.1}  # the driver's target speed: a command, as set_speed
  driveshaft_speed:     {unit: rpm,  abs: 7.0,  rel: 0.0,   dt_s: 0.2}  # the speed's 0.5 km/h at the driveshaft (14.2 rpm per km/h)
  grade:                {unit: "%",  abs: 0.01, rel: 0.0,   dt_s: 0.1}  # the road: the scenario's, to float32 rounding (5e-6 % on the graph)

# figures: KEY: {abs, rel} of summary.json; within max(abs, rel * |reference|). The maxima, minima, means and
# last values of one signal are taken from both runs' signals on the common grid (the same instants).
figures:
  max_speed_kmh:                 {abs: 0.5}  # as the speed signal
  mean_speed_kmh:                {abs: 0.3}  # a mean over the run: tighter than one sample's 0.5 km/h
  min_speed_kmh:                 {abs: 0.5}  # as the speed signal
  final_speed_kmh:               {abs: 0.5}  # as the speed signal
  max_retarder_outlet_temp_degC: {abs: 1.0}  # as the outlet temperature signal
  max_torque_ds_Nm:              {abs: 50.0, rel: 0.02}  # the peak: as the torque signal, a little tighter
  braking_count:                 {abs: 0}  # as many braking episodes
  full_torque_first_s:           {abs: 1.0}  # how long full torque held before the cutback: 1 s of a 10-100 s span
  full_torque_second_s:          {abs: 1.0}  # as the first
  energy_retarder_driveshaft_J:  {rel: 0.02}  # what the retarder absorbed: 2 %, as the torque; graph and engine agree to 1e-5
  energy_into_coolant_J:         {rel: 0.02}  # as the retarder's energy
  energy_balance_rel_error:      {abs: 0.01}  # the balance closes in both (1e-15): 1 % means energy went missing
  speed_oscillation_pp_kmh:      {abs: 0.3}  # the Bremsomatic limit cycle's size (thesis Fig. 6.3): 10 % of a 3 km/h cycle
  speed_oscillation_period_s:    {abs: 1.0}  # its period (about 15 s): 7 %
  nan_detected:                  {abs: 0}  # true/false: must be equal

# events: KEY: {dt_s}; the run's within +-dt_s of the reference's, as many of them
events:
  cutback_first_s: {dt_s: 1.0}  # the first temperature cutback: 1 s, the outlet temperature rises about 1 degC/s there
  gear_shifts:     {dt_s: 0.5}  # every change of gear, as the gear signal's shift
  braking_starts:  {dt_s: 0.2}  # every start of retarder braking (mode leaves off): two command slots
