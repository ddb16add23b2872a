# rig_sim: the simulated rig at the wire. The shared parameters (case, control_rate_hz) come from
# slosh_bringup/config/bench.yaml. Going to hardware: do not start this node.
/**:
  ros__parameters:
    rate_hz: 1000.0               # Hz, rig loop and load-cell sample rate
    fluid_model: pendulum         # linear | pendulum | two_mode | (multimodal, cfd when present)
    seed: 0                       # load-cell offsets and noise
    noise: 0.5                    # N, white noise of each cell (standard deviation)
    cell_offset: 2.0              # N, per-cell offsets (standard deviation, drawn once)
    initial_amplitude: 0.0        # m, first-mode slosh displacement at start
    structure_cg_height: 0.5      # m, tank structure's centre of mass above the load-cell frame
    tank_bottom_height: 0.0       # m, tank inner bottom above the load-cell frame
    geometry_file: ''             # load-cell geometry; empty: hexapod_driver's default
    load_cell_address: 127.0.0.1  # LCEL -> force_sensor
    load_cell_port: 25001
    setpoint_address: 127.0.0.1   # HXSP <- command_bridge (listen)
    setpoint_port: 25002
    setpoint_peer: 127.0.0.1      # accept setpoints from this host only
    setpoint_peer_port: 0         # ... and this source port (0: any)
    feedback_address: 127.0.0.1   # HXFB -> command_bridge
    feedback_port: 25003
    feedback_rate_hz: 1000.0
    truth_rate_hz: 100.0          # /sim/truth
    setpoint_limits:              # the bridge's limits: received setpoints beyond them are counted
      stroke: 0.045               # m
      velocity: 0.35              # m/s
      acceleration: 3.0           # m/s^2
    rig_limits:                   # the simulated hexapod's own hard limits
      stroke: 0.10                # m
      velocity: 0.5               # m/s
      acceleration: 6.0           # m/s^2
    brake_timeout: 0.25           # s without setpoints -> the drive brakes to rest (0.1 s trips on
                                  # a loaded 2-core bench machine; set the real rig's value to compare)
    max_setpoint_age: 0.5         # s, later setpoints run from their arrival (a jump); 0.5 s rides
                                  # through the scheduling stalls of a loaded bench machine
    latency_log: ''               # JSON list of [arrival time, latency] written on shutdown
