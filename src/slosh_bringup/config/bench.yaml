# Parameters every node of the bench graph shares (the wildcard applies them to all nodes).
/**:
  ros__parameters:
    control_rate_hz: 200.0   # Hz, rate of wrench, estimate, controller and setpoint streams
    case: 600L               # plant case (slosh_model/cases/<case>.yaml)
