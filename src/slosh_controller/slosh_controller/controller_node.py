"""Slosh controller node: runs a controller file on /slosh/estimate, publishes the controller's
acceleration command on /hexapod/acceleration_command (source CONTROLLER) for every estimate,
with the estimate's stamp (the rig sample time travels on); 0 while disengaged.

Services: /controller/engage (slosh_msgs/Engage: now, or at a slosh-force maximum via
``engage_logic``; disengage fades out), /controller/load (slosh_msgs/LoadController: refused
while engaged, armed or fading; atomic: the controller in force stays if the new file is
refused; checked by ``controller_file.load`` for schema, dimensions, finite numbers, stability
and a discretisation at the node's sample time, and here for its peak gain).
/controller/status on every change and at ``status_rate_hz``; /diagnostics with the state, why
the controller last disengaged, rates, ages, deadline misses.

Faults, each ending in a bumpless fade-out (``linear_controller``) and reported:
- invalid estimates (the estimator flags stale, NaN, infinite, out-of-range or frozen force
  data; ``max_invalid`` in a row) -> 'invalid input';
- no estimate for ``estimate_timeout_s`` while active -> the watchdog (a timer at most every
  20 ms) steps the controller with bad input for the elapsed periods (held, then faded out);
- an emergency stop (/hexapod/emergency_stop data=true) -> 'emergency stop';
- the bridge not armed any more (/hexapod/state armed=false: a controlled stop, disarm,
  emergency stop) -> 'hexapod <state>: <reason>'; while the bridge reports itself not armed,
  engage requests are refused.
Lost estimates (a gap of 2..MAX_FILL periods between stamps) are filled by interpolating the
input, so the controller's discrete dynamics stay in time.
"""
import math
import time

from rclpy.node import Node
from slosh_msgs.msg import AccelerationCommand, ControllerStatus
from slosh_msgs.srv import Engage

from slosh_common import qos, topics
from slosh_common.node_main import run_node
from slosh_common.diagnostics import Diagnostics
from slosh_common.params import declare
from slosh_common.stamps import to_seconds
from slosh_controller import controller_file
from slosh_controller.controller_file import ControllerFileError
from slosh_controller.engage_logic import MODE_AT_MAXIMUM, MODE_IMMEDIATE, EngageLogic
from slosh_controller.linear_controller import LinearController, LinearControllerError
from slosh_controller.loop_monitor import LoopMonitor

MAX_FILL = 10            # most missing estimates filled by interpolation (more: a gap)


class ControllerNode(Node):
    def __init__(self):
        super().__init__('slosh_controller')
        d = lambda *a, **k: declare(self, *a, **k)   # noqa: E731
        self.rate = d('control_rate_hz', 200.0, 'Hz, rate of the estimate stream; the controller '
                      'file must have a discretisation at 1/rate', 10.0, 2000.0, read_only=True)
        self.case_name = d('case', '600L', 'plant case of the run (a file designed for another '
                           'case loads with a warning)', read_only=True)
        controller = d('controller', '', 'controller file at start: a shipped name '
                       '(slosh_controller/controllers/<name>.json) or a path; empty = first_<case>',
                       read_only=True)
        self.output_limit = d('output_limit', 3.0, 'm/s^2, saturation of the controller command',
                              0.001, 100.0, read_only=True)
        self.input_limit = d('input_limit', 1.0e5, 'N, |slosh force| above this is bad input '
                             '(held, then disengaged)', 1.0, 1.0e9, read_only=True)
        self.max_gain = d('max_gain', 0.1, '(m/s^2)/N, a controller file whose discretisation has '
                          'a larger peak gain is refused (0 = no check)', 0.0, 1.0e6,
                          read_only=True)
        self.engage_ramp_s = d('engage_ramp_s', 0.0, 's, raised-cosine gain ramp on engage (0: '
                               'the cold-started controller ramps up by itself)', 0.0, 10.0,
                               read_only=True)
        self.fade_s = d('fade_s', 0.3, 's, raised-cosine fade-out on disengage', 0.0, 10.0,
                        read_only=True)
        self.max_invalid = d('max_invalid', 3, 'consecutive invalid estimates before the '
                             'controller disengages (held meanwhile)', 1, 10000, read_only=True)
        self.state_init = d('state_init', 'zero', "state on engage: 'zero' (cold start, output "
                            "starts at 0) or 'track' (state runs while disengaged; needs "
                            "engage_ramp_s > 0)", read_only=True)
        window = d('engage_window_s', 0.1, 's, quadratic-fit window of the force-maximum '
                   'detection', 0.01, 2.0, read_only=True)
        min_force = d('engage_min_force', 20.0, 'N, |slosh force| below this is no maximum',
                      0.0, 1.0e6, read_only=True)
        rise = d('engage_rise_threshold', 100.0, 'N/s, rate of |F| that counts as rising '
                 '(noise hysteresis)', 0.0, 1.0e7, read_only=True)
        timeout = d('engage_timeout_s', 3.0, 's, engage anyway when no maximum came (0 = wait '
                    'forever)', 0.0, 600.0, read_only=True)
        self.estimate_timeout = d('estimate_timeout_s', 0.05, 's without an estimate while '
                                  'active before the watchdog holds and fades the command',
                                  0.001, 10.0, read_only=True)
        deadline = d('deadline_s', 0.0, 's after its sample time by which a command must be out '
                     '(later: a deadline miss, counted; 0 = one period)', 0.0, 1.0, read_only=True)
        status_rate = d('status_rate_hz', 5.0, 'Hz, periodic /controller/status', 0.1, 100.0,
                        read_only=True)
        diag_period = d('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
                        read_only=True)
        if self.state_init not in ('zero', 'track'):
            raise ValueError(f"state_init must be 'zero' or 'track', got {self.state_init!r}")
        if self.state_init == 'track' and self.engage_ramp_s <= 0:
            raise ValueError("state_init 'track' needs engage_ramp_s > 0")
        self.dt = 1.0 / self.rate
        self.logic = EngageLogic(self.dt, window_s=window, min_force=min_force,
                                 rise_threshold=rise, timeout_s=timeout)
        self.monitor = LoopMonitor(self.dt, deadline or None)
        self.cf = None
        self.ctl = None
        self.load_message = ''
        self.load_warned = False     # the controller in force was loaded with a warning
        self.engaged_since = 0.0
        self.last_estimate_rx = None
        self.last_estimate_stamp = None    # rig sample time of the newest estimate
        self.last_input = None             # newest good input (for filling lost estimates)
        self.last_step_time = None         # node time of the newest controller step
        self.watchdog_active = False       # the watchdog stepped since the newest estimate
        self.counts = dict(estimates=0, invalid_estimates=0, out_of_order=0, commands=0,
                           filled_steps=0, watchdog_steps=0, watchdog_events=0, engages=0,
                           disengages=0, fault_disengages=0, emergency_stops=0, loads=0,
                           refused_loads=0)
        self.last_state = None
        self.last_disengage_reason = ''
        self.last_refusal = ''

        self.cmd_pub = qos.publisher(self, topics.ACCELERATION_COMMAND)
        self.status_pub = qos.publisher(self, topics.CONTROLLER_STATUS)
        self.diagnostics = Diagnostics(self, 'slosh_controller: controller', self.case_name)
        qos.subscription(self, topics.SLOSH_ESTIMATE, self._on_estimate)
        qos.subscription(self, topics.EMERGENCY_STOP, self._on_emergency_stop)
        self.hexapod_state = None          # latest /hexapod/state (None: the bridge has none)
        try:
            qos.subscription(self, topics.HEXAPOD_STATE, self._on_hexapod_state)
        except (ImportError, AttributeError) as err:   # an older slosh_msgs without the type
            self.get_logger().warning(f'not following {topics.HEXAPOD_STATE.name}: {err}')
        qos.service(self, topics.ENGAGE, self._on_engage)
        qos.service(self, topics.LOAD_CONTROLLER, self._on_load)

        ok, message = self._load(controller or f'first_{self.case_name}')
        self._log_load(ok, message, self.get_logger().error)
        self.create_timer(1.0 / status_rate, self._publish_status)
        self.create_timer(diag_period, self._publish_diagnostics)
        self.create_timer(min(self.estimate_timeout / 2.0, 0.02), self._watchdog)
        self._publish_status()

    # --- helpers -------------------------------------------------------------------------------
    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _state(self):
        if self.ctl is not None and self.ctl.engaged:
            return ControllerStatus.STATE_ENGAGED
        if self.logic.state == 'armed':
            return ControllerStatus.STATE_ARMED
        return ControllerStatus.STATE_DISENGAGED

    def _busy(self):
        return self.logic.state == 'armed' or (self.ctl is not None and self.ctl.active)

    def _load(self, name):
        """Load and validate; the controller in force is replaced only if all checks pass."""
        if self._busy():
            self.counts['refused_loads'] += 1
            self.last_refusal = (f'refused {name!r}: the controller is engaged, armed or fading; '
                                 'disengage first')
            return False, self.last_refusal
        try:
            path = controller_file.find(name)
            cf = controller_file.load(path, expected_dt=self.dt)
            dz = cf.discrete(self.dt)
            peak = dz.peak_gain()
            if self.max_gain > 0 and not peak <= self.max_gain:
                raise ControllerFileError(
                    f'{path}: peak gain {peak:.4g} (m/s^2)/N of the {1 / self.dt:g} Hz '
                    f'discretisation is above max_gain {self.max_gain:g} (units? a broken design?)')
            ctl = LinearController.from_discretisation(
                dz, output_limit=self.output_limit, engage_ramp_s=self.engage_ramp_s,
                fade_s=self.fade_s, max_invalid=self.max_invalid, state_init=self.state_init,
                input_limit=self.input_limit)
        except (ControllerFileError, LinearControllerError) as err:
            self.counts['refused_loads'] += 1
            self.last_refusal = f'refused {name!r}: {err}'
            return False, self.last_refusal
        self.cf, self.ctl = cf, ctl
        self.counts['loads'] += 1
        warnings = []
        if cf.case_name != self.case_name:
            warnings.append(f'designed for case {cf.case_name}, the run is {self.case_name}')
        higher_modes = cf.higher_mode_warning()
        if higher_modes:
            warnings.append(higher_modes)
        self.load_warned = bool(warnings)
        note = ''.join(f' (warning: {w})' for w in warnings)
        self.load_message = (f'loaded {cf.name} ({cf.structure}, order {cf.order}, dt '
                             f'{self.dt * 1000:g} ms, peak gain {peak:.3g} (m/s^2)/N) from '
                             f'{path}{note}')
        self._publish_status()
        return True, self.load_message

    # --- callbacks -----------------------------------------------------------------------------
    def _on_estimate(self, msg):
        t_start = time.monotonic()
        stamp = to_seconds(msg.header.stamp)
        if self.last_estimate_stamp is not None and stamp <= self.last_estimate_stamp:
            self.counts['out_of_order'] += 1     # duplicate or older: dropped
            return
        self.counts['estimates'] += 1
        now = self._now()
        self.last_estimate_rx = now
        valid = bool(msg.valid) and math.isfinite(msg.slosh_force)
        if not valid:
            self.counts['invalid_estimates'] += 1
        force = msg.slosh_force if valid else float('nan')
        # estimates lost in between (and no watchdog steps): interpolate the input
        if (valid and self.last_input is not None and self.last_estimate_stamp is not None
                and not self.watchdog_active):
            missing = int(round((stamp - self.last_estimate_stamp) / self.dt)) - 1
            if 1 <= missing <= MAX_FILL:
                for i in range(1, missing + 1):
                    u = self.last_input + (force - self.last_input) * i / (missing + 1)
                    self._advance(u, True)
                    self.counts['filled_steps'] += 1
        self.last_estimate_stamp = stamp
        self.last_input = force if valid else None
        self.watchdog_active = False
        out = self._advance(force, valid, stamp)
        self._publish_command(out, msg.header.stamp)
        self.last_step_time = now
        self.monitor.record(stamp, self._now(), time.monotonic() - t_start)

    def _advance(self, force, valid, stamp=None):
        """One controller period: engage logic, controller step; returns the command.
        ``stamp``: the sample time of the estimate (the engage instant), else the node's now."""
        if self.logic.update(force, valid) and self.ctl is not None:
            self.ctl.engage()
            self.engaged_since = stamp if stamp is not None else self._now()
            self.counts['engages'] += 1
            self.last_disengage_reason = ''
            self.get_logger().info(f'engaged ({self.logic.reason})')
        was_engaged = self.ctl is not None and self.ctl.engaged
        out = self.ctl.step(force, valid) if self.ctl is not None else 0.0
        if was_engaged and not self.ctl.engaged:
            self._note_disengage(self.ctl.disengage_reason)
        return out

    def _note_disengage(self, reason):
        self.counts['disengages'] += 1
        if reason != 'requested':
            self.counts['fault_disengages'] += 1
        self.last_disengage_reason = reason
        self.get_logger().warning(f'disengaging (fade-out): {reason}')

    def _publish_command(self, out, stamp):
        cmd = AccelerationCommand()
        cmd.header.stamp = stamp
        cmd.header.frame_id = topics.HEXAPOD_FRAME
        cmd.source = AccelerationCommand.SOURCE_CONTROLLER
        cmd.acceleration = float(out) if math.isfinite(out) else 0.0
        self.cmd_pub.publish(cmd)
        self.counts['commands'] += 1
        if self._state() != self.last_state:
            self._publish_status()

    def _watchdog(self):
        if self.ctl is None or not self.ctl.active:
            return
        now = self._now()
        if self.last_estimate_rx is not None and now - self.last_estimate_rx <= self.estimate_timeout:
            return
        if not self.watchdog_active:
            self.counts['watchdog_events'] += 1
            self.watchdog_active = True
            self.get_logger().warning(f'no estimate for {self.estimate_timeout:g} s: holding, '
                                      'then fading out')
        last = self.last_step_time if self.last_step_time is not None else now - self.dt
        steps = max(1, min(int(round((now - last) / self.dt)),
                           self.max_invalid + int(math.ceil(self.fade_s / self.dt)) + 1))
        was_engaged = self.ctl.engaged
        out = 0.0
        for _ in range(steps):
            out = self.ctl.step(float('nan'), False)
            self.counts['watchdog_steps'] += 1
            if not self.ctl.active:
                break
        if was_engaged and not self.ctl.engaged:
            self._note_disengage(f'no estimate for {now - (self.last_estimate_rx or now):.3f} s '
                                 '(estimator or force data lost)')
        self.last_step_time = now
        # no new sample behind this command: it carries the newest estimate's stamp (the rig's
        # latency meter does not count a repeated stamp)
        stamp = self.get_clock().now().to_msg()
        if self.last_estimate_stamp is not None:
            stamp.sec = int(self.last_estimate_stamp)
            stamp.nanosec = int(round((self.last_estimate_stamp - int(self.last_estimate_stamp))
                                      * 1e9)) % 1000000000
        self._publish_command(out, stamp)

    def _on_emergency_stop(self, msg):
        if not msg.data:
            return
        self.counts['emergency_stops'] += 1
        self.logic.cancel()
        if self.ctl is not None and self.ctl.active:
            was_engaged = self.ctl.engaged
            self.ctl.disengage('emergency stop')
            if was_engaged:
                self._note_disengage('emergency stop')
        self.last_disengage_reason = 'emergency stop'
        self.get_logger().warning('emergency stop: controller disengaging')
        self._publish_status()

    def _on_hexapod_state(self, msg):
        before = self.hexapod_state
        self.hexapod_state = msg
        if msg.armed or self.ctl is None or not self.ctl.active:
            return
        reason = f'hexapod {msg.state_name or msg.state}: {msg.reason or "not armed"}'
        self.logic.cancel()
        if self.ctl.engaged:
            self.ctl.disengage(reason)
            self._note_disengage(reason)
            self._publish_status()
        elif before is None or before.armed:
            self.last_disengage_reason = reason

    def _not_armed(self):
        s = self.hexapod_state
        return None if s is None or s.armed else f'{s.state_name or s.state}: {s.reason or "not armed"}'

    def _on_engage(self, request, response):
        if request.engage and self._not_armed():
            response.success = False
            response.message = f'refused: the hexapod is not armed ({self._not_armed()})'
            self.get_logger().warning(response.message)
            return response
        if not request.engage:
            self.logic.cancel()
            if self.ctl is not None and self.ctl.active:
                if self.ctl.engaged:
                    self.ctl.disengage('requested')
                    self._note_disengage('requested')
            response.success, response.message = True, 'disengaging (fade-out)'
        elif self.ctl is None:
            response.success, response.message = False, f'no controller loaded ({self.load_message})'
        elif self.ctl.engaged:
            response.success, response.message = True, 'already engaged'
        elif request.mode == Engage.Request.MODE_IMMEDIATE:
            self.logic.arm(MODE_IMMEDIATE)
            response.success, response.message = True, 'engaging at the next estimate'
        elif request.mode == Engage.Request.MODE_AT_FORCE_MAXIMUM:
            self.logic.arm(MODE_AT_MAXIMUM)
            response.success, response.message = True, 'armed: engaging at the next force maximum'
        else:
            response.success, response.message = False, f'unknown mode {request.mode}'
        self.get_logger().info(f'engage request (engage={request.engage}, mode={request.mode}): '
                               f'{response.message}')
        self._publish_status()
        return response

    def _on_load(self, request, response):
        try:
            ok, message = self._load(request.path)
        except Exception as err:  # noqa: BLE001 - a bad request must never stop the node
            self.counts['refused_loads'] += 1
            ok, message = False, f'refused {request.path!r}: unexpected error {err!r}'
            self.last_refusal = message
        response.success, response.message = ok, message
        if self.cf is not None:   # the controller in force (the new one if loaded)
            response.controller_name, response.order = self.cf.name, int(self.cf.order)
        self._log_load(ok, message, self.get_logger().warning)
        return response

    def _log_load(self, ok, message, on_failure):
        # a controller loaded with a warning (other case, growing higher modes) is logged as one
        if not ok:
            on_failure(message)
        elif self.load_warned:
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    # --- status --------------------------------------------------------------------------------
    def _publish_status(self):
        msg = ControllerStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state = self._state()
        if self.cf is not None:
            msg.controller_name = self.cf.name
            msg.controller_file = str(self.cf.path)
            msg.order = int(self.cf.order)
            msg.sample_time = self.dt
        msg.last_command = float(self.ctl.output) if self.ctl is not None else 0.0
        msg.engaged_since = self.engaged_since if msg.state == ControllerStatus.STATE_ENGAGED else 0.0
        self.status_pub.publish(msg)
        self.last_state = msg.state

    def _publish_diagnostics(self):
        ctl = self.ctl
        now = self._now()
        timing = self.monitor.snapshot(now)
        age = now - self.last_estimate_rx if self.last_estimate_rx is not None else math.inf
        state = {ControllerStatus.STATE_ENGAGED: 'engaged', ControllerStatus.STATE_ARMED: 'armed'}.get(
            self._state(), 'fading' if ctl is not None and ctl.active else 'disengaged')
        reason = self.last_disengage_reason
        if ctl is None:
            level, message = Diagnostics.ERROR, f'no controller: {self.load_message}'
        elif ctl.fault:
            level, message = Diagnostics.ERROR, f'fault: {ctl.fault}'
        elif state in ('disengaged', 'fading') and reason and reason != 'requested':
            level, message = Diagnostics.WARN, f'{state}: {reason}'
        elif ctl.active and age > self.estimate_timeout:
            level, message = Diagnostics.WARN, f'{state}: no estimates for {age:.2f} s'
        elif ctl.saturated:
            level, message = Diagnostics.WARN, f'{state}: command saturated'
        else:
            level, message = Diagnostics.OK, state
        values = dict(state=state, mode=ctl.mode if ctl else 'none',
                      controller=self.cf.name if self.cf else '', case=self.case_name,
                      controller_case=self.cf.case_name if self.cf else '',
                      dt=self.dt, estimate_age_s=age, last_command=ctl.output if ctl else 0.0,
                      gain=ctl.gain if ctl else 0.0,
                      saturation_count=ctl.saturation_count if ctl else 0,
                      invalid_input_total=ctl.invalid_total if ctl else 0,
                      last_disengage_reason=reason or 'none',
                      last_refusal=self.last_refusal or 'none',
                      hexapod_state=(self.hexapod_state.state_name if self.hexapod_state is not None
                                     else 'unknown'),
                      engage_reason=self.logic.reason,
                      estimate_rate_hz=timing['rate_hz'], max_age_window_s=timing['max_age_window_s'],
                      deadline_s=timing['deadline_s'], deadline_misses=timing['deadline_misses'],
                      missed_estimates=timing['missed_samples'], overruns=timing['overruns'],
                      max_busy_window_s=timing['max_busy_window_s'], **self.counts)
        self.diagnostics.publish(level, message, values)


def main(args=None):
    run_node(ControllerNode, args)


if __name__ == '__main__':
    main()
