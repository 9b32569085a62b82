# CAN gateway configuration (not a ROS parameter file): the J1939 nodes each
# bus role claims, what it may transmit and at which period, what it reads.
# Read by intarder_ros.can.config; checked against the DBC when a role is built.
#
# Safety rules enforced at construction (a wrong entry is an error, not a
# warning): a role transmits only the messages listed under `tx`, only from
# nodes it claims, only messages whose DBC sender list names that node, and
# never faster than the DBC's GenMsgCycleTime (`period_ms` may only slow a
# message down). `on_request` messages go out only as an answer to a Request
# (PGN 59904), through the transport protocol. Protocol frames (address
# claim, request, TP.CM/TP.DT, ACK) are allowed from claimed addresses only.
#
# NAME fields (J1939-81): function codes are assumed values (our reading of
# J1939's NAME function table, not checked against the Digital Annex);
# manufacturer_code 0 because this software has no SAE-assigned code. Set
# your own identity numbers when several rigs share a bus.

dbc: intarder_j1939.dbc
timeout_s: 0.3              # silence of a watched message before the role reacts [s]
startup_grace_s: 2.0        # WARN instead of ERROR while waiting for the first frames [s]
warn_hold_s: 5.0            # a rejected frame keeps the status at WARN this long [s]
warn_on_unknown_id: true    # unknown PGNs count as malformed (turn off on a full truck bus)
raw_passthrough: false      # allow send_raw(); off unless a bench explicitly needs it
answers_per_s: 20.0         # the most one-off answers a role sends [1/s] (NACK, address claim, RC); more requests are counted, not answered
#
# rx entries: `not_available` says what a signal does when its sender keeps sending it as
# "not available" (0xFF..) or "error" (0xFE..) after having sent it as a number: `hold`
# (the default) keeps the last valid value as long as frames come; `safe` keeps it for
# `not_available_s` [s] (default: the message's silence timeout, timeout_s or 3 periods),
# then the signal reads as `safe_values: {Signal: value}` [DBC unit] or, unlisted, as not
# available: the role's safe state (the plant's retarder command goes to zero, reason
# "not available"; the ECU side stops publishing that input). Such values are never used
# as numbers, and only an accepted frame from the expected sender restarts the silence timer.

roles:
  # Plant side: the emulated truck around a real (or virtual) retarder ECU.
  plant:
    nodes:
      Engine:       {address: 0x00, function: 0, identity_number: 0x1001}
      Transmission: {address: 0x03, function: 3, identity_number: 0x1002}
      Brakes:       {address: 0x0B, function: 9, identity_number: 0x1003}
      HIL_Host:     {address: 0xE1, function: 130, identity_number: 0x1004}
      EngineRetarder: {address: 0x0F, function: 12, identity_number: 0x1005}  # the engine brake
    tx:
      - {message: EEC1, sender: Engine}
      - {message: CCVS1, sender: Engine}
      - {message: ET1, sender: Engine}
      - {message: ETC1, sender: Transmission}
      - {message: ETC2, sender: Transmission}
      - {message: EBC1, sender: Brakes}
      - {message: TSC1, sender: Brakes}
      - {message: HILIO, sender: HIL_Host, period_ms: 100}   # NTC set-point, changes slowly
      - {message: ERC1, sender: EngineRetarder}              # the engine brake's state (SA 0x0F); drop to stay silent
    on_request:
      - {message: RC, sender: EngineRetarder}                # the engine brake's reference torque
    rx:
      - {message: ERC1, sender: Retarder, watch: true, not_available: safe}
      - {message: HILIO, sender: HIL_IO, watch: true, not_available: safe}   # Ip not available 0.3 s: command zero
      - {message: RF, sender: Retarder, watch: false}
      - {message: TSC1, sender: null, watch: false}          # to the engine retarder (DA 0x0F), from any controller
    requester: HIL_Host     # source address of our Request for RC (PGN 65249)
    # Terminal 15 (ignition) of the ECU, through HILIO IgnitionTerminal15 (doc/can.md, "Each run starts the
    # ECU fresh"): off for ignition_off_s [s] at the start of every run, then on, so that the ECU resets and
    # the run is judged from its power-on. 0 (or the key left out, as in a config written before it): never
    # switched, sent as "not available", and the ECU stays powered (an old bench). Valid: 0 or 0.5..60 s.
    # 1.0 s is assumed, not measured: longer than an ECU's supply hold-up after terminal 15 drops (tens of
    # ms) plus the 0.3 s the plant allows it to fall silent, and 10 frames of the host's 100 ms HILIO;
    # an ECU with an after-run (storing its state before it powers down) needs the after-run's length.
    ignition_off_s: 1.0
    # The engine retarder's RC (PGN 65249). Assumed values: reference torque =
    # the engine brake model's reference_torque_Nm (config/vehicle_dynamics.param.yaml);
    # type 3 and location 0 are our reading of SPN 901/902 (compression release,
    # engine), not checked against the Digital Annex; speeds are engine speeds
    # and the % points follow the model's curve (exhaust + compression part).
    rc:
      RetarderType: 3
      RetarderLocation: 0
      RetarderControlMethod: 0
      RetarderSpeedAtIdlePoint1: 900.0
      PercentTorqueAtIdlePoint1: -25.0
      MaxRetarderSpeedPoint2: 2600.0
      PercentTorqueAtMaxSpeedPoint2: -84.0
      RetarderSpeedAtPoint3: 1200.0
      PercentTorqueAtPoint3: -50.0
      RetarderSpeedAtPoint4: 1800.0
      PercentTorqueAtPoint4: -84.0
      RetarderSpeedAtPeakTorquePoint5: 2300.0
      ReferenceRetarderTorque: 1200.0      # [Nm] what 100 % in the engine retarder's ERC1 means
      PercentTorqueAtPeakTorquePoint5: -98.0

  # ECU side: a virtual retarder ECU plus the I/O box at its pins.
  ecu:
    nodes:
      Retarder: {address: 0x10, function: 13, identity_number: 0x2001}
      HIL_IO:   {address: 0xE0, function: 131, identity_number: 0x2002}
    tx:
      - {message: ERC1, sender: Retarder}
      - {message: RF, sender: Retarder}
      - {message: HILIO, sender: HIL_IO}
    on_request:
      - {message: RC, sender: Retarder}
    rx:
      - {message: CCVS1, sender: Engine, watch: true, not_available: safe}
      - {message: ETC1, sender: Transmission, watch: true, not_available: safe}
      - {message: EEC1, sender: Engine, watch: true, not_available: safe}
      - {message: ET1, sender: Engine, watch: true}
      - {message: ETC2, sender: Transmission, watch: true}
      - {message: EBC1, sender: Brakes, watch: true}
      - {message: HILIO, sender: HIL_Host, watch: true, period_ms: 100, not_available: safe}
      - {message: TSC1, sender: null, watch: false}          # from any controller
    # Retarder Configuration (PGN 65249) content, DBC signal names and units.
    # Assumed values: 4,000 Nm reference torque from doc/parameters.md (ZF
    # press release); the torque/speed map points are placeholders, not data.
    rc:
      RetarderType: 1                      # assumed: hydraulic
      RetarderLocation: 4                  # 0100b driveline (J1939_NOTES.md)
      RetarderControlMethod: 0             # assumed: continuous
      RetarderSpeedAtIdlePoint1: 0.0
      PercentTorqueAtIdlePoint1: 0.0
      MaxRetarderSpeedPoint2: 3000.0
      PercentTorqueAtMaxSpeedPoint2: -60.0
      RetarderSpeedAtPoint3: 500.0
      PercentTorqueAtPoint3: -80.0
      RetarderSpeedAtPoint4: 2000.0
      PercentTorqueAtPoint4: -75.0
      RetarderSpeedAtPeakTorquePoint5: 1200.0
      ReferenceRetarderTorque: 4000.0      # [Nm] what 100 % in ERC1 means
      PercentTorqueAtPeakTorquePoint5: -100.0
