# can_gateway node (ROS parameters). What each bus role claims and sends is
# in config/can_gateway.yaml (the role/TX config, not a ROS parameter file).
# `intarder graph SCENARIO --can SPEC` sets interface, channel and role on
# the command line; table with units: doc/can.md, "The can_gateway node".
can_gateway:
  ros__parameters:
    interface: ""                  # python-can interface: virtual, socketcan, pcan, kvaser, vector; "" = no bus
    channel: ""                    # can0, PCAN_USBBUS1, 0, ...; "" = "intarder" on virtual
    bitrate: 250000                # [bit/s] J1939-11; socketcan takes it from `ip link`
    role: plant                    # plant (real ECU attached) | ecu (virtual ECU) | both (one process)
    config: ""                     # role/TX YAML; "" = the package's config/can_gateway.yaml
    ecu_timeout_s: 0.3             # [s] ECU silence before the retarder command is forced to zero
    can_log: ""                    # frame log file (.log candump, .asc, .blf); "" = none
    warn_on_timeout: true          # log a warning when watched frames go silent
    allow_raw: false               # offer ~/raw_tx for raw frames (needs an explicit true)
    reference_torque_Nm: 4000.0    # [Nm] 100 % of ERC1 until the ECU answers the RC request
    publish_controller_state: true # plant role: /controller/state from ERC1 (for the harness)
    vehicle_joint_states: false    # plant role: speeds from /vehicle/joint_states (1 kHz) instead of /vehicle/state
    ecu_rate_hz: 100.0             # [Hz] ecu role: rate of ecu/vehicle/joint_states
    exit_on_bus_lost: false        # end the node (exit 6) when the bus is lost for good (intarder ecu sets it)
    rate_hz: 1000.0                # [Hz] plant role: rate of /retarder/command
