# Simulation on the wall clock only (loaded after sim.yaml): time-outs for the simulated bench on
# a shared, loaded 2-core machine, where the whole graph runs in real time in Python and streams
# arrive with gaps of up to 0.5 s. In simulated time (lockstep: the rig waits for the graph) the
# streams have no such gaps, and the graph runs on the rig's time-outs, the nodes' defaults.
command_bridge:
  ros__parameters:
    command_timeout_periods: 200.0  # periods (1 s at 200 Hz) without a controller command -> controlled stop
    feedback_timeout: 0.5       # s without rig feedback while armed -> controlled stop
slosh_estimator:
  ros__parameters:
    setpoint_timeout_s: 0.25    # s without a setpoint -> estimate invalid
slosh_controller:
  ros__parameters:
    estimate_timeout_s: 0.25    # s, watchdog on the estimate stream while active
