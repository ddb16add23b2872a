# The real rig (loaded after the nodes' own files when the graph runs without the simulator,
# launch use_sim:=false): its network addresses. EDIT to the rig's network before use: the values
# below are placeholders of a typical rig LAN, not a tested installation. The time-outs are the
# nodes' defaults, which are the rig's (docs/parameters.md); the simulator's looser ones are in
# sim.yaml and not loaded here.
force_sensor:
  ros__parameters:
    bind_address: 0.0.0.0       # the amplifier streams LCEL to this machine
    peer_address: 192.168.10.20 # load-cell amplifier
command_bridge:
  ros__parameters:
    rig_address: 192.168.10.10  # hexapod controller: HXSP to it, HXFB only from it
    feedback_bind_address: 0.0.0.0
