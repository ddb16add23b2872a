"""Stroke loop node: /hexapod/setpoint (applied position, velocity) -> a_u = -(w^2 x + 2 zeta w v)
on /hexapod/acceleration_command (source STROKE_LOOP), on every ``publish_every``-th setpoint
(default 4: 50 Hz, plenty for a loop at omega0 / 10, and a quarter of the messages) or from a
timer at the control rate (``publish_on``). header.stamp = the stamp of the setpoint the command was
computed from (timer: the time of computation); the bridge lets it act a fixed number of
periods after that stamp. Which setpoints are used is fixed by their stamps (every
``publish_every``-th period of the time grid), not by how many arrived.
Setpoints that are non-finite or in another frame than ``setpoint_frame_id`` are dropped
(counted). /diagnostics once per ``diagnostics_period``: state, rate, setpoint age, deadline
misses (a command out later than ``deadline_s`` after its setpoint's stamp), drops. ``enabled``
can be switched at run time.
"""
import math
import time

from rclpy.node import Node
from slosh_msgs.msg import AccelerationCommand

from slosh_common import qos, topics
from slosh_common.node_main import Hosted, run_nodes
from slosh_common.diagnostics import Diagnostics
from slosh_common.node_clock import NodeClock, time_msg
from slosh_common.params import declare_all
from slosh_common.stamps import to_seconds
from slosh_controller.loop_monitor import LoopMonitor
from slosh_model.plant_case import load_case
from slosh_controller.stroke_loop import PARAMETERS, StrokeLoop


class StrokeLoopNode(Node):
    def __init__(self, **node_options):
        super().__init__('stroke_loop', **node_options)
        p = declare_all(self, PARAMETERS)
        self.rate = p['control_rate_hz']
        omega, ratio, zeta, limit = p['omega'], p['omega_ratio'], p['zeta'], p['output_limit']
        self.enabled = p['enabled']
        self.publish_on = p['publish_on']
        self.setpoint_timeout = p['setpoint_timeout_s']
        self.setpoint_frame = p['setpoint_frame_id']
        diag_period = p['diagnostics_period']
        self.monitor = LoopMonitor(1.0 / self.rate, p['deadline_s'] or None)
        self.publish_every = p['publish_every']
        if self.publish_on not in ('setpoint', 'timer'):
            raise ValueError(f"publish_on must be 'setpoint' or 'timer', got {self.publish_on!r}")
        case = load_case(p['case'])
        self.loop = (StrokeLoop(omega, zeta, limit) if omega > 0
                     else StrokeLoop.for_case(case, ratio, zeta, limit))
        self.position = self.velocity = 0.0
        self.setpoint_rx = None
        self.last_command = 0.0
        self.counts = dict(setpoints=0, commands=0, bad_setpoints=0, wrong_frame=0, saturated=0)
        self.clock = NodeClock(self)
        # ``enabled``, the one run-time parameter, is kept here: set by the parameter service
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.pub = qos.publisher(self, topics.ACCELERATION_COMMAND)
        # one command message, filled and published per command (publish serialises it at once)
        self.cmd = AccelerationCommand()
        self.cmd.header.frame_id = topics.HEXAPOD_FRAME
        self.cmd.source = AccelerationCommand.SOURCE_STROKE_LOOP
        qos.subscription(self, topics.HEXAPOD_SETPOINT, self._on_setpoint)
        if self.publish_on == 'timer':
            self.create_timer(1.0 / self.rate, self._on_timer)
        self.diagnostics = Diagnostics(self, 'stroke_loop: centring', case.name)
        self.create_timer(diag_period, self._publish_diagnostics)
        self.get_logger().info(f'omega={self.loop.omega:.4g} rad/s (omega0={case.omega0:.4g}), '
                               f'zeta={self.loop.zeta:g}, limit={limit:g} m/s^2')

    def _now(self):
        return self.clock.now()

    def _on_parameters_set(self, params):
        """After the parameter service set parameters (checked, accepted): keep ``enabled``."""
        for p in params:
            if p.name == 'enabled':
                self.enabled = p.value

    def _on_setpoint(self, msg):
        t_start = time.monotonic()
        self.counts['setpoints'] += 1
        if not (math.isfinite(msg.position) and math.isfinite(msg.velocity)):
            self.counts['bad_setpoints'] += 1
            return
        if self.setpoint_frame and msg.header.frame_id != self.setpoint_frame:
            self.counts['wrong_frame'] += 1
            return
        self.position, self.velocity = msg.position, msg.velocity
        self.setpoint_rx = self._now()
        # which setpoints: fixed by their stamps (period index on the time grid), not by how
        # many arrived or by the sender's counter (which counts from its own start)
        period = math.floor(to_seconds(msg.header.stamp) * self.rate)
        if self.publish_on == 'setpoint' and period % self.publish_every == 0:
            self._publish(msg.header.stamp)
        self.monitor.record(to_seconds(msg.header.stamp), self._now(), time.monotonic() - t_start)

    def _on_timer(self):
        if self.setpoint_rx is not None and self._now() - self.setpoint_rx <= self.setpoint_timeout:
            self._publish()

    def _publish(self, stamp=None):
        enabled = self.enabled
        a = self.loop.command(self.position, self.velocity) if enabled else 0.0
        if enabled and self.loop.saturated:
            self.counts['saturated'] += 1
        if stamp is None:                  # timer: the time of computation
            stamp = time_msg(self.clock.now_ns())
        cmd = self.cmd
        cmd.header.stamp = stamp
        cmd.acceleration = float(a)
        self.pub.publish(cmd)
        self.last_command = a
        self.counts['commands'] += 1

    def _publish_diagnostics(self):
        now = self._now()
        age = now - self.setpoint_rx if self.setpoint_rx is not None else math.inf
        timing = self.monitor.snapshot(now)
        if age > self.setpoint_timeout:
            level, message = Diagnostics.WARN, 'no setpoints'
        elif not self.enabled:
            level, message = Diagnostics.WARN, 'disabled'
        else:
            level, message = Diagnostics.OK, 'centring'
        self.diagnostics.publish(level, message, dict(
            state=message, omega=self.loop.omega, zeta=self.loop.zeta, position=self.position,
            velocity=self.velocity, last_command=self.last_command, setpoint_age_s=age,
            setpoint_rate_hz=timing['rate_hz'], max_age_window_s=timing['max_age_window_s'],
            deadline_s=timing['deadline_s'], deadline_misses=timing['deadline_misses'],
            missed_setpoints=timing['missed_samples'], overruns=timing['overruns'],
            **self.counts))


HOSTED = Hosted(StrokeLoopNode)


def main(args=None):
    run_nodes([HOSTED], args)


if __name__ == '__main__':
    main()
