"""Names and QoS kinds of every topic and service of the bench graph: the one place that says them.

Plain data, no rclpy: nodes turn a QoS kind into a profile with ``slosh_common.qos``.
"""
from dataclasses import dataclass

SENSOR = 'sensor'    # streams: BEST_EFFORT, KEEP_LAST 5, VOLATILE (like qos_profile_sensor_data)
COMMAND = 'command'  # commands: RELIABLE, KEEP_LAST 10, VOLATILE
STATUS = 'status'    # state a late joiner needs: RELIABLE, KEEP_LAST 10, TRANSIENT_LOCAL

QOS_KINDS = {
    SENSOR: dict(reliable=False, depth=5, transient_local=False),
    COMMAND: dict(reliable=True, depth=10, transient_local=False),
    STATUS: dict(reliable=True, depth=10, transient_local=True),
}


@dataclass(frozen=True)
class Topic:
    name: str
    type: str   # 'package/msg/Name'
    qos: str


WRENCH = Topic('/force_sensor/wrench', 'geometry_msgs/msg/WrenchStamped', SENSOR)
LOAD_CELLS = Topic('/force_sensor/cells', 'slosh_msgs/msg/LoadCellSample', SENSOR)
SLOSH_ESTIMATE = Topic('/slosh/estimate', 'slosh_msgs/msg/SloshEstimate', SENSOR)
ACCELERATION_COMMAND = Topic('/hexapod/acceleration_command', 'slosh_msgs/msg/AccelerationCommand',
                             COMMAND)
HEXAPOD_SETPOINT = Topic('/hexapod/setpoint', 'slosh_msgs/msg/HexapodSetpoint', SENSOR)
HEXAPOD_FEEDBACK = Topic('/hexapod/feedback', 'slosh_msgs/msg/HexapodFeedback', SENSOR)
CONTROLLER_STATUS = Topic('/controller/status', 'slosh_msgs/msg/ControllerStatus', STATUS)
EXPERIMENT_EVENTS = Topic('/experiment/events', 'slosh_msgs/msg/ExperimentEvent', STATUS)
SIM_TRUTH = Topic('/sim/truth', 'slosh_msgs/msg/SimTruth', SENSOR)
# Simulated time (rig_sim with clock 'sim'): nodes with use_sim_time read it (rclpy's TimeSource
# subscribes by itself, best effort); nothing in the nodes names it
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', SENSOR)
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', STATUS)
# Simulated time, bench only: the newest wrench stamp the bench's recorder has written; the rig
# simulator paces itself on it, so the recording loses nothing on a busy host
RECORDER_PROGRESS = Topic('/bench/recorder_progress', 'rosgraph_msgs/msg/Clock', COMMAND)
# Simulated time, bench only: the fault injector's hold point; the rig simulator does not run
# past it, so a fault lands at the same simulated instant in every run
INJECTOR_PROGRESS = Topic('/bench/injector_progress', 'rosgraph_msgs/msg/Clock', COMMAND)
# Simulated time, bench only: the sample time of a wrench the fault injector dropped on its way
# to the estimator; the rig simulator takes it as that block's answer (none will come)
INJECTOR_DROPPED = Topic('/bench/injector_dropped', 'rosgraph_msgs/msg/Clock', COMMAND)
# Safety (issue 4): publishing data=true latches the bridge's emergency stop (controlled stop)
EMERGENCY_STOP = Topic('/hexapod/emergency_stop', 'std_msgs/msg/Bool', COMMAND)
HEXAPOD_STATE = Topic('/hexapod/state', 'slosh_msgs/msg/HexapodState', STATUS)

ALL_TOPICS = (WRENCH, LOAD_CELLS, SLOSH_ESTIMATE, ACCELERATION_COMMAND, HEXAPOD_SETPOINT,
              HEXAPOD_FEEDBACK, CONTROLLER_STATUS, EXPERIMENT_EVENTS, SIM_TRUTH, DIAGNOSTICS,
              EMERGENCY_STOP, HEXAPOD_STATE, CLOCK)


@dataclass(frozen=True)
class Service:
    name: str
    type: str


LOAD_CONTROLLER = Service('/controller/load', 'slosh_msgs/srv/LoadController')
ENGAGE = Service('/controller/engage', 'slosh_msgs/srv/Engage')
TARE = Service('/force_sensor/tare', 'std_srvs/srv/Trigger')
# Safety (issue 4). Arming is the lifecycle of the bridge and the force sensor: they are
# managed nodes, `/<node>/change_state` (lifecycle_msgs/srv/ChangeState); ACTIVE = armed.
TRIGGER_EMERGENCY_STOP = Service('/hexapod/emergency_stop', 'std_srvs/srv/Trigger')
RESET_EMERGENCY_STOP = Service('/hexapod/reset_emergency_stop', 'std_srvs/srv/Trigger')
RETURN_TO_CENTRE = Service('/hexapod/return_to_centre', 'std_srvs/srv/Trigger')

ALL_SERVICES = (LOAD_CONTROLLER, ENGAGE, TARE, TRIGGER_EMERGENCY_STOP, RESET_EMERGENCY_STOP,
                RETURN_TO_CENTRE)
MANAGED_NODES = ('force_sensor', 'command_bridge')

# Frame ids (REP 103: x forward along the control axis, z up)
HEXAPOD_FRAME = 'hexapod_base'
LOAD_CELL_FRAME = 'load_cell_frame'


def topic_by_name(name):
    """The Topic with that name; KeyError naming the known topics otherwise."""
    for topic in ALL_TOPICS:
        if topic.name == name or topic.name.lstrip('/') == name.lstrip('/'):
            return topic
    raise KeyError(f'unknown topic {name!r}; known: {", ".join(t.name for t in ALL_TOPICS)}')
