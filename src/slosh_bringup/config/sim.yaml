# Simulation (loaded after the nodes' own files when the graph runs with rig_sim, on either
# clock). The rig runs on the defaults (docs/parameters.md) and rig_hardware.yaml.
slosh_estimator:
  ros__parameters:
    answer_order: true          # lockstep: a wrench waits for the setpoint that precedes it
