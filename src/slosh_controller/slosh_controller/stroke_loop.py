"""Outer stroke loop (no rclpy): low-bandwidth position + velocity feedback of the hexapod
(from the bridge's applied setpoint) towards the centre of travel, paper Fig. "upper level ctr":

    a_u = -(omega^2 x + 2 zeta omega v),   |a_u| <= output_limit

With the bridge's double integrator (x'' = a_u) this is a second-order loop with natural
frequency ``omega`` and damping ``zeta`` (critically damped for zeta = 1). ``omega`` is kept
well below the slosh frequency (default omega0 / 10) so the loop removes the terminal velocity
and the offset the damping leaves, without undoing the damping.
"""
import math

from slosh_common import topics
from slosh_common.params import CASE, CONTROL_RATE, ParamSpec, table

DEFAULT_RATIO = 10.0     # omega = omega0 / DEFAULT_RATIO
DEFAULT_ZETA = 1.0       # critically damped
DEFAULT_LIMIT = 0.5      # m/s^2

# the stroke-loop node's parameters
PARAMETERS = table(
    CONTROL_RATE, CASE,
    ParamSpec('omega', 0.0, 'rad/s, natural frequency of the stroke loop (0 = case omega0 / '
              'omega_ratio)', 0.0, 100.0, read_only=True),
    ParamSpec('omega_ratio', DEFAULT_RATIO, 'omega0 / omega when omega = 0 (keep the loop well '
              'below the slosh frequency)', 2.0, 1000.0, read_only=True),
    ParamSpec('zeta', DEFAULT_ZETA, 'damping ratio of the stroke loop (1 = critically damped)',
              0.1, 10.0, read_only=True),
    ParamSpec('output_limit', DEFAULT_LIMIT, 'm/s^2, |a_u| limit', 0.001, 100.0, read_only=True),
    ParamSpec('enabled', True, 'false: publish 0 (loop open)'),
    ParamSpec('publish_on', 'setpoint', "'setpoint': one command per setpoint; 'timer': at "
              'control_rate_hz from the latest setpoint', read_only=True),
    ParamSpec('setpoint_timeout_s', 0.1, 's without a setpoint before the timer mode stops '
              'publishing', 0.001, 10.0, read_only=True),
    ParamSpec('setpoint_frame_id', topics.HEXAPOD_FRAME, 'expected frame_id of the setpoint '
              '(empty = any)', read_only=True),
    ParamSpec('deadline_s', 0.0, 's after the setpoint stamp by which the command must be out '
              '(later: a deadline miss, counted; 0 = one period)', 0.0, 1.0, read_only=True),
    ParamSpec('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
              read_only=True),
    ParamSpec('publish_every', 4, "publish_on 'setpoint': one command per this many setpoints "
              "(the loop is slow: omega << slosh frequency; the bridge holds a source's latest "
              'command)', 1, 100, read_only=True),
)


class StrokeLoopError(ValueError):
    pass


class StrokeLoop:
    def __init__(self, omega, zeta=1.0, output_limit=math.inf, centre=0.0):
        if not (math.isfinite(omega) and omega > 0):
            raise StrokeLoopError(f'omega must be positive and finite, got {omega!r}')
        if not (math.isfinite(zeta) and zeta > 0):
            raise StrokeLoopError(f'zeta must be positive and finite, got {zeta!r}')
        if not (output_limit > 0):
            raise StrokeLoopError(f'output_limit must be positive, got {output_limit!r}')
        if not math.isfinite(centre):
            raise StrokeLoopError(f'centre must be finite, got {centre!r}')
        self.omega = float(omega)
        self.zeta = float(zeta)
        self.output_limit = float(output_limit)
        self.centre = float(centre)
        self.saturated = False

    @classmethod
    def for_case(cls, case, ratio=DEFAULT_RATIO, zeta=DEFAULT_ZETA, output_limit=math.inf):
        """omega = case.omega0 / ratio."""
        if not (math.isfinite(ratio) and ratio > 0):
            raise StrokeLoopError(f'ratio must be positive, got {ratio!r}')
        return cls(case.omega0 / ratio, zeta, output_limit)

    def command(self, position, velocity):
        """Acceleration command (m/s^2) from the applied position (m) and velocity (m/s);
        0.0 for non-finite input (the node reports it)."""
        if not (_finite(position) and _finite(velocity)):
            self.saturated = False
            return 0.0
        w = self.omega
        a = -(w * w * (position - self.centre) + 2.0 * self.zeta * w * velocity)
        self.saturated = abs(a) > self.output_limit
        return max(-self.output_limit, min(self.output_limit, a))

    def transfer_function(self):
        """The law as (num, den) from x to a_u including the velocity term: -(2 zeta w s + w^2)."""
        w = self.omega
        return [-2.0 * self.zeta * w, -w * w], [1.0]


def _finite(x):
    try:
        return math.isfinite(x)
    except TypeError:
        return False
