# Hexapod command bridge (hexapod_driver/command_bridge), a managed (lifecycle) node: no motion
# until armed. Arm: /command_bridge/change_state configure (sockets; it then holds the rig's
# measured position), then activate (armed). control_rate_hz (fixed step dt = 1 / control_rate_hz;
# default 200) and case come from the shared slosh_bringup/config/bench.yaml (/**) and are
# deliberately not repeated here, so that file (loaded first) stays in force.
# The limits are the bridge's: it never sends a setpoint outside them.
# Watchdog time-outs here are for the simulated bench on a shared, loaded machine (commands and
# feedback there arrive with gaps of up to 0.5 s); rig_hardware.yaml sets the rig's tighter ones.
command_bridge:
  ros__parameters:
    autostart: false            # true: configure at start and arm once the rig is at rest (no sequencer)
    rig_address: 127.0.0.1      # HXSP setpoints go to rig_address:rig_port; HXFB only from there
    rig_port: 25002
    feedback_bind_address: 127.0.0.1
    feedback_port: 25003        # receive HXFB here
    rig_source_port: 0          # accept HXFB only from this source port (0 = any)
    stroke_limit: 0.045         # m, |position| about the centre of travel
    velocity_limit: 0.35        # m/s
    acceleration_limit: 3.0     # m/s^2, magnitude limit of the NL block
    jerk_limit: 60.0            # m/s^3, rate limit of the NL block
    source_timeout: 0.5         # s, a source's command older than this counts as 0
    return_velocity: 0.01       # m/s, slow return to centre (only when asked: /hexapod/return_to_centre)
    return_acceleration: 0.05   # m/s^2
    watchdog_periods: 1.5       # step k runs by t0 + (k - 1 + this) dt if no controller command ran it
    source_lag_periods: 4.0     # a stroke-loop or excitation command acts this many periods after its stamp (order-free)
    max_catch_up_s: 0.1         # s; more steps due at once (a stall): run, only the newest sent (counted)
    max_stall_s: 1.0            # s; a longer stall re-anchors the time grid; armed: controlled stop
    command_timeout_periods: 200.0  # periods (1 s) without a controller command while armed -> controlled stop
    feedback_timeout: 0.5       # s without valid rig feedback while armed -> controlled stop
    feedback_tolerance: 0.01    # m, |measured - expected| platform position counted as inconsistent
    feedback_lag: 0.035         # s, platform behind the setpoint (drive delay + low-pass) for that check
    feedback_mismatch_samples: 20   # inconsistent feedback checks in a row (one per period: 0.1 s) -> controlled stop
    rest_velocity: 0.005        # m/s, rig at rest (take-over, arming, e-stop reset)
    max_command: 50.0           # m/s^2, larger |commands| are dropped (and counted)
    max_command_age: 0.5        # s, commands stamped earlier are dropped as stale
    frame_id: hexapod_base      # of setpoints and feedback; commands in another frame are dropped
    feedback_max_rate_hz: 0.0   # Hz, most /hexapod/feedback per second (0 = control_rate_hz)
    feedback_stale_after: 0.1   # s
    shutdown_stop_timeout: 3.0  # s to wait for rest at shutdown before the sockets close
    diagnostics_period: 1.0     # s
