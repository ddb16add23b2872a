sequencer:
  ros__parameters:
    scenario: standard        # slosh_model/scenarios/<name>.yaml or a path
    startup_timeout: 30.0     # s
    engage_timeout: 5.0       # s
