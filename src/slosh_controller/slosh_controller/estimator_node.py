"""Slosh estimator node: /force_sensor/wrench + /hexapod/setpoint -> /slosh/estimate.

On every wrench (event driven, fixed step dt = 1 / control_rate_hz): the latest applied setpoint
acceleration goes through the actuation-chain model, times m_r, minus the measured x force
(``estimator.SloshEstimator``). The estimate carries the wrench's stamp (the rig's sample time).

valid = false, with the reason in /diagnostics (``last_invalid_reason``), while the wrench is
- non-finite (any component), out of range (|Fx| > force_limit), in the wrong frame;
- stale: older than ``max_age_s`` on arrival, or stamped in the future by more than that
  (needs the rig clock = the ROS clock, true in simulation; on the rig: synchronised clocks);
- frozen: ``frozen_samples`` consecutive wrenches identical in all six components (a live
  sensor's noise never repeats a block average bit for bit);
- after a gap of more than MAX_GAP_STEPS periods in the stream;
or no fresh setpoint is known, or the estimate is implausible (|slosh force| above k * 0.25 m by
default: the actuation model and the rig disagree, e.g. the drive did not follow the setpoints).
Duplicate or older stamps are dropped (counted). The controller disengages on invalid estimates.

/diagnostics once per ``diagnostics_period``: state, rates, wrench age, drops by reason,
deadline misses (``loop_monitor``: an estimate published later than ``deadline_s`` after its
sample). max_age_s, setpoint_timeout_s, force_limit and frozen_samples can be changed at run time
(ranges checked by the parameter service); the rest is read at start.
"""
import math
import time

from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from slosh_msgs.msg import SloshEstimate

from slosh_common import qos, topics
from slosh_common.node_main import run_node
from slosh_common.diagnostics import Diagnostics
from slosh_common.params import declare
from slosh_common.stamps import to_seconds
from slosh_controller.estimator import SloshEstimator
from slosh_controller.loop_monitor import LoopMonitor
from slosh_model.plant_case import load_case

MAX_GAP_STEPS = 20    # periods the model is stepped across a gap in the wrench stream
RUNTIME = ('max_age_s', 'setpoint_timeout_s', 'force_limit', 'frozen_samples')


class EstimatorNode(Node):
    def __init__(self):
        super().__init__('slosh_estimator')
        d = lambda *a, **k: declare(self, *a, **k)   # noqa: E731
        self.rate = d('control_rate_hz', 200.0, 'Hz, rate of the wrench stream and of this '
                      'estimator (fixed step 1/rate)', 10.0, 2000.0, read_only=True)
        case_name = d('case', '600L', 'plant case: m_r and the nominal actuation chain',
                      read_only=True)
        m_r = d('m_r', 0.0, 'kg, rigid mass of the estimator (0 = the case\'s m_r)', 0.0, 1.0e5,
                read_only=True)
        bw = d('drive_bandwidth_hz', 0.0, 'Hz, drive low-pass of the actuation model '
               '(0 = case.rig.drive_bandwidth_hz)', 0.0, 1000.0, read_only=True)
        delay = d('delay_s', -1.0, 's, delay of the actuation model (< 0 = case.rig.drive_delay_s)',
                  -1.0, 1.0, read_only=True)
        sensor_bw = d('sensor_bandwidth_hz', 0.0, 'Hz, first-order low-pass of the force '
                      'measurement in the model (0 = none)', 0.0, 1000.0, read_only=True)
        self.max_age = d('max_age_s', 0.2, 's, a wrench older than this on arrival (or stamped '
                         'further in the future) is stale (0 = no check; needs the rig clock = '
                         'ROS clock)', 0.0, 10.0)
        self.setpoint_timeout = d('setpoint_timeout_s', 0.1, 's without a setpoint before the '
                                  'applied acceleration counts as unknown (estimate invalid)',
                                  0.001, 10.0)
        self.force_limit = d('force_limit', 2.0e4, 'N, |Fx| above this is invalid', 1.0, 1.0e7)
        slosh_limit = d('slosh_force_limit', 0.0, 'N, |slosh estimate| above this is implausible '
                        'and invalid (0 = case k * slosh_displacement_limit)', 0.0, 1.0e7,
                        read_only=True)
        self.slosh_displacement_limit = d('slosh_displacement_limit', 0.25, 'm, first-mode '
                                          'displacement behind the automatic slosh_force_limit',
                                          0.001, 10.0, read_only=True)
        self.frozen_samples = d('frozen_samples', 10, 'consecutive identical wrenches (all six '
                                'components) that mark a frozen sensor (0 = no check)', 0, 100000)
        self.wrench_frame = d('wrench_frame_id', topics.LOAD_CELL_FRAME, 'expected frame_id of '
                              'the wrench (empty = any)', read_only=True)
        self.setpoint_frame = d('setpoint_frame_id', topics.HEXAPOD_FRAME, 'expected frame_id of '
                                'the setpoint (empty = any)', read_only=True)
        deadline = d('deadline_s', 0.0, 's after its sample time by which an estimate must be out '
                     '(later: a deadline miss, counted; 0 = one period)', 0.0, 1.0, read_only=True)
        diag_period = d('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
                        read_only=True)
        self.dt = 1.0 / self.rate
        case = load_case(case_name)
        self.estimator = SloshEstimator.from_case(
            case, self.dt, m_r=m_r if m_r > 0 else None, drive_bandwidth_hz=bw if bw > 0 else None,
            delay_s=delay if delay >= 0 else None, sensor_bandwidth_hz=sensor_bw)
        self.case_name = case.name
        self.slosh_limit = slosh_limit if slosh_limit > 0 else case.k * self.slosh_displacement_limit
        self.monitor = LoopMonitor(self.dt, deadline or None)
        self.accel = 0.0
        self.setpoint_rx = None          # node time of the latest setpoint
        self.last_stamp = None
        self.last_wrench = None
        self.same_count = 0
        self.counts = dict(wrenches=0, published=0, invalid=0, non_finite=0, out_of_range=0,
                           stale=0, future=0, frozen=0, wrong_frame=0, implausible=0,
                           out_of_order=0, gaps=0, no_setpoint=0, setpoints=0, bad_setpoints=0,
                           late_setpoints=0)
        self.last_reason = ''
        self.last_valid = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub = qos.publisher(self, topics.SLOSH_ESTIMATE)
        # the setpoint subscription first: when a setpoint and the wrench after it are both
        # waiting, the executor takes the setpoint first
        qos.subscription(self, topics.HEXAPOD_SETPOINT, self._on_setpoint)
        qos.subscription(self, topics.WRENCH, self._on_wrench)
        self.diagnostics = Diagnostics(self, 'slosh_estimator: slosh force estimate', case.name)
        self.create_timer(diag_period, self._publish_diagnostics)
        self.get_logger().info(
            f'case {case.name}: m_r={self.estimator.m_r:.1f} kg, drive LP '
            f'{bw if bw > 0 else case.rig.drive_bandwidth_hz:g} Hz, delay '
            f'{self.estimator.model.delay_s * 1000:.1f} ms, dt={self.dt * 1000:.2f} ms; stale after '
            f'{self.max_age:g} s, frozen after {self.frozen_samples} samples')

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_set_parameters(self, params):
        """The run-time parameters take effect at once (their ranges were checked already)."""
        for p in params:
            if p.name not in RUNTIME:
                return SetParametersResult(successful=False, reason=(
                    f'{p.name} is read at start only; run-time parameters: {", ".join(RUNTIME)}'))
        for p in params:
            setattr(self, {'max_age_s': 'max_age', 'setpoint_timeout_s': 'setpoint_timeout',
                           'force_limit': 'force_limit', 'frozen_samples': 'frozen_samples'}[p.name],
                    p.value)
            self.get_logger().info(f'{p.name} = {p.value}')
        return SetParametersResult(successful=True)

    def _on_setpoint(self, msg):
        self.counts['setpoints'] += 1
        if not math.isfinite(msg.acceleration) or (
                self.setpoint_frame and msg.header.frame_id != self.setpoint_frame):
            self.counts['bad_setpoints'] += 1
            return
        stamp = to_seconds(msg.header.stamp)
        if self.last_stamp is not None and stamp <= self.last_stamp:
            # valid before the newest wrench, which was estimated without it: it came late
            self.counts['late_setpoints'] += 1
        self.accel = float(msg.acceleration)
        self.setpoint_rx = self._now()

    def _on_wrench(self, msg):
        t_start = time.monotonic()
        c = self.counts
        c['wrenches'] += 1
        stamp = to_seconds(msg.header.stamp)
        f, t = msg.wrench.force, msg.wrench.torque
        wrench = (f.x, f.y, f.z, t.x, t.y, t.z)
        force = f.x
        now = self._now()
        reasons = []
        steps = 1
        if self.last_stamp is not None:
            if stamp <= self.last_stamp:
                c['out_of_order'] += 1
                return                      # duplicate or older sample: dropped
            steps = int(round((stamp - self.last_stamp) / self.dt))
            if steps > MAX_GAP_STEPS:
                c['gaps'] += 1
                reasons.append(f'gap of {stamp - self.last_stamp:.3f} s in the wrench stream')
            steps = min(max(steps, 1), MAX_GAP_STEPS)
        if self.wrench_frame and msg.header.frame_id != self.wrench_frame:
            c['wrong_frame'] += 1
            reasons.append(f'wrench frame {msg.header.frame_id!r}, expected {self.wrench_frame!r}')
        finite = all(math.isfinite(v) for v in wrench)
        if not finite:
            c['non_finite'] += 1
            reasons.append('non-finite force')
        elif abs(force) > self.force_limit:
            c['out_of_range'] += 1
            reasons.append(f'|Fx| = {abs(force):.0f} N above {self.force_limit:g} N')
        if self.max_age > 0 and stamp - now > self.max_age:
            c['future'] += 1                # not taken as the stream's newest stamp
            reasons.append(f'wrench stamped {stamp - now:.3f} s in the future')
        else:
            self.last_stamp = stamp
            if self.max_age > 0 and now - stamp > self.max_age:
                c['stale'] += 1
                reasons.append(f'stale wrench: {now - stamp:.3f} s old (max_age_s {self.max_age:g})')
        if self.frozen_samples > 0:
            self.same_count = self.same_count + 1 if wrench == self.last_wrench else 0
            if self.same_count >= self.frozen_samples:
                c['frozen'] += 1
                reasons.append(f'frozen force sensor ({self.same_count + 1} identical wrenches)')
        self.last_wrench = wrench
        if self.setpoint_rx is None or now - self.setpoint_rx > self.setpoint_timeout:
            c['no_setpoint'] += 1
            reasons.append('no fresh setpoint')
        est = self.estimator.step(force if finite else float('nan'), self.accel,
                                  valid=not reasons, steps=steps)
        if est.valid and abs(est.slosh_force) > self.slosh_limit:
            c['implausible'] += 1
            reasons.append(f'|slosh force| {abs(est.slosh_force):.0f} N above {self.slosh_limit:.0f} N '
                           '(actuation model and rig disagree?)')
            est = est._replace(valid=False)
        if self.last_valid and not est.valid:
            self.get_logger().warning(f'estimate invalid: {"; ".join(reasons) or "invalid input"}')
        elif est.valid and not self.last_valid and c['published']:
            self.get_logger().info('estimate valid again')
        self.last_valid = est.valid
        if not est.valid:
            c['invalid'] += 1
            self.last_reason = '; '.join(reasons) or 'invalid input'
        out = SloshEstimate()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = topics.HEXAPOD_FRAME
        out.measured_force = est.measured_force
        out.rigid_force = est.rigid_force
        out.slosh_force = est.slosh_force
        out.modelled_acceleration = est.modelled_acceleration
        out.valid = est.valid
        self.pub.publish(out)
        c['published'] += 1
        self.monitor.record(stamp, self._now(), time.monotonic() - t_start)

    def _publish_diagnostics(self):
        c = self.counts
        now = self._now()
        setpoint_age = (now - self.setpoint_rx) if self.setpoint_rx is not None else math.inf
        timing = self.monitor.snapshot(now)
        wrench_age = timing['input_age_s']
        stale_after = self.max_age if self.max_age > 0 else 10 * self.dt
        if c['wrenches'] == 0:
            level, message = Diagnostics.WARN, 'no wrench received yet'
        elif wrench_age > max(stale_after, 10 * self.dt):
            level, message = Diagnostics.ERROR, f'no wrench for {wrench_age:.2f} s (force data lost)'
        elif setpoint_age > self.setpoint_timeout:
            level, message = Diagnostics.WARN, 'no fresh setpoint'
        elif not self.last_valid:
            level, message = Diagnostics.WARN, f'invalid: {self.last_reason}'
        else:
            level, message = Diagnostics.OK, 'estimating'
        self.diagnostics.publish(level, message, dict(
            state=message, case=self.case_name, m_r=self.estimator.m_r,
            slosh_force_limit=self.slosh_limit, delay_s=self.estimator.model.delay_s,
            max_age_s=self.max_age, frozen_samples=self.frozen_samples,
            setpoint_age_s=setpoint_age, wrench_age_s=wrench_age,
            estimate_rate_hz=timing['rate_hz'], max_age_window_s=timing['max_age_window_s'],
            deadline_s=timing['deadline_s'], deadline_misses=timing['deadline_misses'],
            missed_samples=timing['missed_samples'], overruns=timing['overruns'],
            max_busy_window_s=timing['max_busy_window_s'], last_valid=self.last_valid,
            last_invalid_reason=self.last_reason, **c))


def main(args=None):
    run_node(EstimatorNode, args)


if __name__ == '__main__':
    main()
