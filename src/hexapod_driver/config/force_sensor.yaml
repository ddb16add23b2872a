# Force-sensor driver (hexapod_driver/force_sensor), a managed (lifecycle) node: configure binds
# the socket, activate publishes (/force_sensor/change_state). control_rate_hz (publish rate: blocks of
# sample_rate_hz / control_rate_hz samples; default 200) and case come from the shared
# slosh_bringup/config/bench.yaml (/**) and are deliberately not repeated here, so that file
# (loaded first) stays in force.
force_sensor:
  ros__parameters:
    autostart: false            # true: configure and activate at start
    sample_rate_hz: 1000.0      # Hz, LCEL rate of the amplifier / rig simulator
    bind_address: 127.0.0.1     # receive LCEL here
    bind_port: 25001
    peer_address: 127.0.0.1     # accept datagrams from this address only
    peer_port: 0                # and this source port (0 = any)
    geometry_file: ""           # load-cell geometry YAML ("" = package data/load_cell_geometry.yaml)
    lowpass_cutoff_hz: 0.0      # Hz, first-order low-pass at the sample rate (0 = off)
    tare_samples: 500           # samples averaged by /force_sensor/tare
    tare_on_start: false        # tare on the first tare_samples samples
    max_cell_force: 100000.0    # N, samples with a larger |cell force| are dropped
    frame_id: load_cell_frame
    publish_cells: true         # block-averaged LoadCellSample on /force_sensor/cells
    stale_after: 0.1            # s without samples before /diagnostics reports stale data
    diagnostics_period: 1.0     # s
