"""The command bridge node's parameter table (no rclpy).

The bridge's limits are the one source of the stroke envelope: the shaper's defaults, the rig
simulator's ``setpoint_limits`` and the batch simulator read them from here (``LIMITS``).
"""
from slosh_common import topics
from slosh_common.params import CASE, CONTROL_RATE, HOLD_DECAY, ParamSpec, table

PARAMETERS = table(
    CONTROL_RATE, CASE,
    ParamSpec('autostart', False, 'configure at start and arm (activate) as soon as the rig is '
              'seen at rest; false: no motion until armed via change_state', read_only=True),
    ParamSpec('rig_address', '127.0.0.1', 'address of the rig: HXSP goes there, HXFB is accepted '
              'only from there', read_only=True),
    ParamSpec('rig_port', 25002, 'UDP port of the rig for HXSP setpoints', 1, 65535,
              read_only=True),
    ParamSpec('feedback_bind_address', '127.0.0.1', 'local address for HXFB datagrams',
              read_only=True),
    ParamSpec('feedback_port', 25003, 'local UDP port for HXFB datagrams', 1, 65535,
              read_only=True),
    ParamSpec('rig_source_port', 0, 'accept HXFB only from this source port (0 = any)', 0, 65535,
              read_only=True),
    ParamSpec('stroke_limit', 0.045, 'm, |position| limit about the centre of travel', 0.001, 1.0,
              read_only=True),
    ParamSpec('velocity_limit', 0.35, 'm/s, |velocity| limit', 0.001, 10.0, read_only=True),
    ParamSpec('acceleration_limit', 3.0, 'm/s^2, magnitude limit of the NL block', 0.01, 100.0,
              read_only=True),
    ParamSpec('jerk_limit', 60.0, 'm/s^3, rate limit of the NL block on acceleration', 0.1,
              100000.0, read_only=True),
    ParamSpec('source_timeout', 0.5, 's, a source whose latest command is older counts as zero',
              0.001, 60.0, read_only=True),
    HOLD_DECAY,
    ParamSpec('return_velocity', 0.01, 'm/s, speed of the slow return to centre', 0.0001, 1.0,
              read_only=True),
    ParamSpec('return_acceleration', 0.05, 'm/s^2, acceleration bound of the return to centre',
              0.0001, 10.0, read_only=True),
    ParamSpec('watchdog_periods', 1.5, 'the I/O thread runs step k if no controller command did '
              'by t0 + (k - 1 + watchdog_periods) dt', 1.0, 100.0, read_only=True),
    ParamSpec('max_catch_up_s', 0.1, 's; when more steps than this are due at once (a stall), '
              'they are run but only the newest is sent (counted)', 0.001, 10.0, read_only=True),
    ParamSpec('max_stall_s', 1.0, 's; after a longer stall the time grid is re-anchored and an '
              'armed bridge makes a controlled stop', 0.01, 60.0, read_only=True),
    ParamSpec('source_lag_periods', 10.0, 'periods after its stamp a stroke-loop or excitation '
              'command acts (the controller\'s: at once): what a step uses depends on the stamps, '
              'not on which source arrived first (one that comes later is counted as late)',
              0.0, 100.0, read_only=True),
    ParamSpec('command_timeout_periods', 20.0, 'periods without a controller command while armed '
              'before a controlled stop', 1.0, 10000.0, read_only=True),
    ParamSpec('feedback_timeout', 0.1, 's without valid rig feedback while armed before a '
              'controlled stop', 0.001, 60.0, read_only=True),
    ParamSpec('feedback_tolerance', 0.01, 'm, |measured - expected| platform position beyond '
              'which feedback counts as inconsistent', 1e-5, 1.0, read_only=True),
    ParamSpec('feedback_lag', 0.035, 's, the platform trails the setpoint by this (drive delay + '
              'low-pass) in the consistency check', 1e-4, 1.0, read_only=True),
    ParamSpec('feedback_mismatch_samples', 20, 'consecutive inconsistent feedback checks (at most '
              'one per control period) before a controlled stop', 1, 100000, read_only=True),
    ParamSpec('rest_velocity', 0.005, 'm/s, |measured velocity| of a rig at rest (take-over, '
              'arming, reset)', 1e-6, 1.0, read_only=True),
    ParamSpec('max_command', 50.0, 'm/s^2, acceleration commands of larger magnitude are dropped',
              0.01, 1e6, read_only=True),
    ParamSpec('max_command_age', 0.5, 's, commands whose stamp is older are dropped', 0.001, 60.0,
              read_only=True),
    ParamSpec('frame_id', topics.HEXAPOD_FRAME, 'frame of setpoint and feedback; commands in '
              'another frame are dropped', read_only=True),
    ParamSpec('feedback_max_rate_hz', 0.0, 'Hz, most /hexapod/feedback messages per second (0 = '
              'control_rate_hz); datagrams in between are only counted', 0.0, 100000.0,
              read_only=True),
    ParamSpec('feedback_stale_after', 0.1, 's without rig feedback before diagnostics warn', 0.001,
              60.0),
    ParamSpec('shutdown_stop_timeout', 3.0, 's to wait for rest (controlled stop) before the '
              'sockets close at shutdown', 0.0, 60.0, read_only=True),
    ParamSpec('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
              read_only=True),
)
_DEFAULTS = {p.name: p.default for p in PARAMETERS}
# the bridge's default motion limits: stroke (m), velocity (m/s), acceleration (m/s^2), jerk
SOURCE_LAG_PERIODS = _DEFAULTS['source_lag_periods']
LIMITS = dict(stroke=_DEFAULTS['stroke_limit'], velocity=_DEFAULTS['velocity_limit'],
              acceleration=_DEFAULTS['acceleration_limit'], jerk=_DEFAULTS['jerk_limit'])
