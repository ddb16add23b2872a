"""Slosh estimator node: /force_sensor/wrench + /hexapod/setpoint -> /slosh/estimate.

On every wrench (event driven, fixed step dt = 1 / control_rate_hz) the input checks
(``estimator.InputChecks``: gap, frame, finiteness, range, age, frozen sensor, fresh setpoint)
judge it, the latest applied setpoint acceleration goes through the actuation-chain model times
m_r, minus the measured x force (``estimator.SloshEstimator``), and an implausible estimate is
flagged. The estimate carries the wrench's stamp (the rig's sample time); valid = false names
its reason in /diagnostics (``last_invalid_reason``; ``frozen_sensor``, ``wrench_lost``,
``setpoint_fresh`` as keys). The controller disengages on invalid estimates.

/diagnostics once per ``diagnostics_period``: state, rates, wrench age, drops by reason,
deadline misses (``loop_monitor``). The parameters with read_only false in the table can be
changed at run time (ranges checked by the parameter service); the rest is read at start.
"""
import math
import time

from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from slosh_msgs.msg import SloshEstimate

from slosh_common import qos, topics
from slosh_common.node_main import Hosted, run_nodes
from slosh_common.diagnostics import Diagnostics
from slosh_common.node_clock import NodeClock
from slosh_common.params import declare_all
from slosh_common.stamps import to_seconds
from slosh_controller.estimator import (PARAMETERS, RUNTIME, AnswerOrder, InputChecks,
                                        SloshEstimator)
from slosh_controller.loop_monitor import LoopMonitor
from slosh_model.plant_case import load_case

# run-time parameter -> attribute of the checks
CHECK_ATTRIBUTES = {'max_age_s': 'max_age', 'setpoint_timeout_s': 'setpoint_timeout',
                    'force_limit': 'force_limit', 'frozen_samples': 'frozen_samples'}
assert sorted(CHECK_ATTRIBUTES) == sorted(RUNTIME)


class EstimatorNode(Node):
    def __init__(self, **node_options):
        super().__init__('slosh_estimator', **node_options)
        p = declare_all(self, PARAMETERS)
        self.rate = p['control_rate_hz']
        self.dt = 1.0 / self.rate
        case = load_case(p['case'])
        bw, delay, m_r = p['drive_bandwidth_hz'], p['delay_s'], p['m_r']
        self.estimator = SloshEstimator.from_case(
            case, self.dt, m_r=m_r if m_r > 0 else None, drive_bandwidth_hz=bw if bw > 0 else None,
            delay_s=delay if delay >= 0 else None, sensor_bandwidth_hz=p['sensor_bandwidth_hz'])
        self.case_name = case.name
        slosh_limit = (p['slosh_force_limit'] if p['slosh_force_limit'] > 0
                       else case.k * p['slosh_displacement_limit'])
        self.checks = InputChecks(
            self.dt, force_limit=p['force_limit'], max_age=p['max_age_s'],
            frozen_samples=p['frozen_samples'], setpoint_timeout=p['setpoint_timeout_s'],
            slosh_limit=slosh_limit, wrench_frame=p['wrench_frame_id'],
            setpoint_frame=p['setpoint_frame_id'])
        # lockstep only: in real time the rig does not wait, and holding would add latency
        lockstep = self.get_parameter('use_sim_time').value
        self.order = AnswerOrder(self.dt) if p['answer_order'] and lockstep else None
        self.monitor = LoopMonitor(self.dt, p['deadline_s'] or None)
        self.counts = dict(published=0, invalid=0)
        self.last_reason = ''
        self.last_valid = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.clock = NodeClock(self)
        self.pub = qos.publisher(self, topics.SLOSH_ESTIMATE)
        # one message, filled and published per wrench (publish serialises it at once)
        self.out = SloshEstimate()
        self.out.header.frame_id = topics.HEXAPOD_FRAME
        # the setpoint subscription first: when a setpoint and the wrench after it are both
        # waiting, the executor takes the setpoint first
        qos.subscription(self, topics.HEXAPOD_SETPOINT, self._on_setpoint)
        qos.subscription(self, topics.WRENCH, self._on_wrench)
        self.diagnostics = Diagnostics(self, 'slosh_estimator: slosh force estimate', case.name)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self.get_logger().info(
            f'case {case.name}: m_r={self.estimator.m_r:.1f} kg, drive LP '
            f'{bw if bw > 0 else case.rig.drive_bandwidth_hz:g} Hz, delay '
            f'{self.estimator.model.delay_s * 1000:.1f} ms, dt={self.dt * 1000:.2f} ms; '
            f'stale after '
            f'{self.checks.max_age:g} s, frozen after {self.checks.frozen_samples} samples')

    def _now(self):
        return self.clock.now()

    def _on_set_parameters(self, params):
        """The run-time parameters take effect at once (their ranges were checked already)."""
        for p in params:
            if p.name not in RUNTIME:
                return SetParametersResult(successful=False, reason=(
                    f'{p.name} is read at start only; run-time parameters: {", ".join(RUNTIME)}'))
        for p in params:
            setattr(self.checks, CHECK_ATTRIBUTES[p.name], p.value)
            self.get_logger().info(f'{p.name} = {p.value}')
        return SetParametersResult(successful=True)

    def _on_setpoint(self, msg):
        self.checks.setpoint(msg.acceleration, msg.header.frame_id, self._now(),
                             to_seconds(msg.header.stamp))
        if self.order is not None:
            released = self.order.setpoint(to_seconds(msg.source_sample_time))
            if released is not None:
                self._estimate(released)

    def _on_wrench(self, msg):
        if self.order is None:
            self._estimate(msg)
            return
        for wrench in self.order.wrench(msg, to_seconds(msg.header.stamp)):
            self._estimate(wrench)

    def _estimate(self, msg):
        t_start = time.monotonic()
        c = self.counts
        stamp = to_seconds(msg.header.stamp)
        f, t = msg.wrench.force, msg.wrench.torque
        verdict = self.checks.wrench(stamp, msg.header.frame_id, (f.x, f.y, f.z, t.x, t.y, t.z),
                                     self._now())
        if verdict is None:
            return                      # duplicate or older sample: dropped
        reasons = verdict.reasons
        est = self.estimator.step(f.x if verdict.finite else float('nan'), self.checks.acceleration,
                                  valid=not reasons, steps=verdict.steps)
        implausible = self.checks.implausible(est.slosh_force) if est.valid else ''
        if implausible:
            reasons.append(implausible)
            est = est._replace(valid=False)
        if self.last_valid and not est.valid:
            self.get_logger().warning(f'estimate invalid: {"; ".join(reasons) or "invalid input"}')
        elif est.valid and not self.last_valid and c['published']:
            self.get_logger().info('estimate valid again')
        self.last_valid = est.valid
        if not est.valid:
            c['invalid'] += 1
            self.last_reason = '; '.join(reasons) or 'invalid input'
        out = self.out
        out.header.stamp = msg.header.stamp
        out.measured_force = est.measured_force
        out.rigid_force = est.rigid_force
        out.slosh_force = est.slosh_force
        out.modelled_acceleration = est.modelled_acceleration
        out.valid = est.valid
        self.pub.publish(out)
        c['published'] += 1
        self.monitor.record(stamp, self._now(), time.monotonic() - t_start)

    def _publish_diagnostics(self):
        c = dict(self.checks.counts, **self.counts)
        if self.order is not None:
            c.update({f'answer_order_{k}': v for k, v in self.order.counts.items()})
        checks = self.checks
        now = self._now()
        setpoint_age = (now - checks.setpoint_rx) if checks.setpoint_rx is not None else math.inf
        timing = self.monitor.snapshot(now)
        wrench_age = timing['input_age_s']
        stale_after = checks.max_age if checks.max_age > 0 else 10 * self.dt
        wrench_lost = c['wrenches'] > 0 and wrench_age > max(stale_after, 10 * self.dt)
        if c['wrenches'] == 0:
            level, message = Diagnostics.WARN, 'no wrench received yet'
        elif wrench_lost:
            level, message = Diagnostics.ERROR, (f'no wrench for {wrench_age:.2f} s '
                                                 f'(force data lost)')
        elif setpoint_age > checks.setpoint_timeout:
            level, message = Diagnostics.WARN, 'no fresh setpoint'
        elif not self.last_valid:
            level, message = Diagnostics.WARN, f'invalid: {self.last_reason}'
        else:
            level, message = Diagnostics.OK, 'estimating'
        self.diagnostics.publish(level, message, dict(
            state=message, case=self.case_name, m_r=self.estimator.m_r,
            slosh_force_limit=checks.slosh_limit, delay_s=self.estimator.model.delay_s,
            max_age_s=checks.max_age, frozen_samples=checks.frozen_samples,
            frozen_sensor=checks.frozen, wrench_lost=wrench_lost,
            setpoint_fresh=setpoint_age <= checks.setpoint_timeout,
            setpoint_age_s=setpoint_age, wrench_age_s=wrench_age,
            estimate_rate_hz=timing['rate_hz'], max_age_window_s=timing['max_age_window_s'],
            deadline_s=timing['deadline_s'], deadline_misses=timing['deadline_misses'],
            missed_samples=timing['missed_samples'], overruns=timing['overruns'],
            max_busy_window_s=timing['max_busy_window_s'], last_valid=self.last_valid,
            last_invalid_reason=self.last_reason, **c))


HOSTED = Hosted(EstimatorNode)


def main(args=None):
    run_nodes([HOSTED], args)


if __name__ == '__main__':
    main()
