# The bench's node graph: the one description that drives both `ros2 launch slosh_bringup
# bench.launch.py` (real Jazzy install) and the bench runner (tools/bench.py), which starts each
# node as its own process from install/<package>/lib/<package>/<executable>.
#
# Every node loads, in this order: the shared parameters (slosh_bringup/config/bench.yaml:
# control rate, case), its own file <package>/config/<name>.yaml, then the simulation files
# (sim_params; on the wall clock also sim_wall_clock_params, the looser time-outs a loaded host
# needs, which simulated time does not) or, on the rig, the hardware file (hardware_params: the
# rig's addresses), then the caller's overrides. Parameter files hold only deviations from the
# nodes' defaults (docs/parameters.md). `sim_only` nodes are left out on the rig; going to
# hardware means not starting them and loading rig_hardware.yaml instead of the simulation
# files - nothing else changes.
# Process environment of every node (launch file and runner; a value already set in the caller's
# environment wins). UDPv4 only: with Fast DDS's default shared-memory transport (Jazzy, Fast DDS
# 2.14) a SIGKILLed node stalled its peers' delivery for seconds - in the fault campaign the
# bridge got no controller command for 3 s after the stroke loop was killed (docs/history.md).
environment: {FASTDDS_BUILTIN_TRANSPORTS: UDPv4}
shared_params: {package: slosh_bringup, file: bench.yaml}
sim_params: {package: slosh_bringup, file: sim.yaml}
sim_wall_clock_params: {package: slosh_bringup, file: sim_wall_clock.yaml}
hardware_params: {package: slosh_bringup, file: rig_hardware.yaml}
nodes:
  - {name: rig_sim, package: slosh_sim, executable: rig_sim, sim_only: true}
  - {name: force_sensor, package: hexapod_driver, executable: force_sensor}
  - {name: command_bridge, package: hexapod_driver, executable: command_bridge}
  - {name: slosh_estimator, package: slosh_controller, executable: slosh_estimator}
  - {name: slosh_controller, package: slosh_controller, executable: slosh_controller}
  - {name: stroke_loop, package: slosh_controller, executable: stroke_loop}
  - {name: sequencer, package: slosh_controller, executable: sequencer, experiment: true}
# Process groups (composition, ROS 2's component-container idea): with `--compose` (./bench up,
# demo, cpu, latency) or the launch argument compose:=true, the nodes of a group run in one
# process (slosh_common's node_container) with one executor: less CPU and latency, no process
# isolation (a crash takes the group down). Without it every node is its own process (the
# default; the fault campaign kills single nodes, so it always runs them apart). The sequencer
# runs its own loop and cannot be hosted; the rig simulator stands for hardware and stays apart.
process_groups:
  runtime: [force_sensor, command_bridge, slosh_estimator, slosh_controller, stroke_loop]
