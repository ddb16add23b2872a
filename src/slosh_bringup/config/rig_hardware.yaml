# Addresses of the real rig, loaded after force_sensor.yaml / command_bridge.yaml when the graph
# runs without the simulator (launch use_sim:=false). EDIT to the rig's network before use:
# the values below are placeholders of a typical rig LAN, not a tested installation.
force_sensor:
  ros__parameters:
    bind_address: 0.0.0.0       # the amplifier streams LCEL to this machine
    bind_port: 25001
    peer_address: 192.168.10.20 # load-cell amplifier
    autostart: false
command_bridge:
  ros__parameters:
    rig_address: 192.168.10.10  # hexapod controller: HXSP to it, HXFB only from it
    rig_port: 25002
    feedback_bind_address: 0.0.0.0
    feedback_port: 25003
    autostart: false            # on the rig: armed only by an explicit activate
    command_timeout_periods: 20.0   # 0.1 s at 200 Hz without a controller command -> controlled stop
    feedback_timeout: 0.1       # s without rig feedback -> controlled stop
