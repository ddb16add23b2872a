# rig_sim, the simulated rig at the wire: deviations from its parameter table's defaults
# (docs/parameters.md). Going to hardware: do not start this node.
rig_sim:
  ros__parameters:
    brake_timeout: 0.25           # s without setpoints -> the drive brakes to rest (0.1 s trips on
                                  # a loaded 2-core bench machine)
    max_setpoint_age: 0.5         # s, later setpoints run from their arrival (a jump); rides
                                  # through the scheduling stalls of a loaded bench machine
