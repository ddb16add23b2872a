"""Slosh controller node: a thin shell around ``controller_core.ControllerCore``.

Runs the controller file on /slosh/estimate (and the platform position of /hexapod/setpoint for
a file's stroke schedule) and publishes its acceleration command on
/hexapod/acceleration_command (source CONTROLLER) for every estimate, with the estimate's stamp
(the rig sample time travels on); 0 while disengaged. Without estimates its watchdog holds, then
fades out (and brakes), in commands stamped with their computation time and flagged
``no_new_sample``. Services: /controller/engage (now, or at a slosh-force maximum; disengage
fades out) and /controller/load (refused while engaged, armed or fading; atomic). Follows
/hexapod/emergency_stop and /hexapod/state (a bridge that is not armed any more makes the
controller fade out). /controller/status on every change and at
``status_rate_hz``; /diagnostics with the state, why the controller last disengaged
(``last_disengage_reason``, ``disengage_cause``), rates, ages, deadline misses.
"""
import math
import time

from rclpy.node import Node
from slosh_msgs.msg import AccelerationCommand, ControllerStatus
from slosh_msgs.srv import Engage

from slosh_common import qos, topics
from slosh_common.node_main import Hosted, run_nodes
from slosh_common.diagnostics import Diagnostics
from slosh_common.node_clock import NodeClock, set_stamp
from slosh_common.params import declare_all
from slosh_common.stamps import to_seconds, to_time
from slosh_controller.controller_core import ARMED, ENGAGED, PARAMETERS, ControllerCore
from slosh_controller.engage_logic import MODE_AT_MAXIMUM, MODE_IMMEDIATE
from slosh_controller.loop_monitor import LoopMonitor

STATES = {ENGAGED: ControllerStatus.STATE_ENGAGED, ARMED: ControllerStatus.STATE_ARMED}
LEVELS = {'ok': Diagnostics.OK, 'warn': Diagnostics.WARN, 'error': Diagnostics.ERROR}


class ControllerNode(Node):
    def __init__(self, **node_options):
        super().__init__('slosh_controller', **node_options)
        p = declare_all(self, PARAMETERS)
        self.core = ControllerCore(p)
        self.case_name = self.core.case_name
        self.dt = self.core.dt
        self.monitor = LoopMonitor(self.dt, p['deadline_s'] or None)
        self.last_state = None
        self.clock = NodeClock(self)

        self.cmd_pub = qos.publisher(self, topics.ACCELERATION_COMMAND)
        # one command message, filled and published per estimate (publish serialises it at once)
        self.cmd = AccelerationCommand()
        self.cmd.header.frame_id = topics.HEXAPOD_FRAME
        self.cmd.source = AccelerationCommand.SOURCE_CONTROLLER
        self.status_pub = qos.publisher(self, topics.CONTROLLER_STATUS)
        self.diagnostics = Diagnostics(self, 'slosh_controller: controller', self.case_name)
        self.setpoint_sub = None     # the platform position, for a file's stroke schedule
        ok, message = self.core.load(p['controller'] or f'first_{self.case_name}')
        # before the estimate, as in the estimator: the setpoint answering the previous
        # estimate is taken first
        self._follow_setpoints()
        qos.subscription(self, topics.SLOSH_ESTIMATE, self._on_estimate)
        qos.subscription(self, topics.EMERGENCY_STOP, self._on_emergency_stop)
        try:
            qos.subscription(self, topics.HEXAPOD_STATE, self._on_hexapod_state)
        except (ImportError, AttributeError) as err:   # an older slosh_msgs without the type
            self.get_logger().warning(f'not following {topics.HEXAPOD_STATE.name}: {err}')
        qos.service(self, topics.ENGAGE, self._on_engage)
        qos.service(self, topics.LOAD_CONTROLLER, self._on_load)

        self._log_load(ok, message, self.get_logger().error)
        self.create_timer(1.0 / p['status_rate_hz'], self._publish_status)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self.create_timer(min(p['estimate_timeout_s'] / 2.0, 0.02), self._watchdog)
        # while the watchdog holds and fades out: one command per control period, as the
        # estimates gave (the bridge would decay a command it gets less often); idle otherwise
        self.fast_watchdog = self.create_timer(self.dt, self._watchdog)
        self.fast_watchdog.cancel()
        self._publish_status()

    # --- helpers -------------------------------------------------------------------------------
    def _now(self):
        return self.clock.now()

    def _flush_log(self):
        # one call site per severity: rclpy refuses a call site that changes its severity
        logger = self.get_logger()
        for level, text in self.core.take_log():
            if level == 'warning':
                logger.warning(text)
            else:
                logger.info(text)

    def _state(self):
        return STATES.get(self.core.state(), ControllerStatus.STATE_DISENGAGED)

    # --- callbacks -----------------------------------------------------------------------------
    def _on_estimate(self, msg):
        t_start = time.monotonic()
        stamp = to_seconds(msg.header.stamp)
        step = self.core.on_estimate(stamp, msg.slosh_force, msg.valid, self._now())
        self._flush_log()
        if step is None:
            return                                 # duplicate or older: dropped
        self._publish_command(step.command, msg.header.stamp, new_sample=True)
        self.monitor.record(stamp, self._now(), time.monotonic() - t_start)

    def _follow_setpoints(self):
        """Subscribes to /hexapod/setpoint once a file with a stroke schedule is loaded, or
        with the exit brake on (its platform velocity); else not (~200 callbacks a second
        saved)."""
        ctl = self.core.ctl
        if self.setpoint_sub is None and ctl is not None and (ctl.stroke_schedule
                                                              or ctl.exit_brake_s > 0):
            self.setpoint_sub = qos.subscription(self, topics.HEXAPOD_SETPOINT, self._on_setpoint)

    def _on_setpoint(self, msg):
        self.core.on_setpoint(msg.position, msg.acceleration, to_seconds(msg.source_sample_time),
                              msg.velocity)

    def _publish_command(self, out, stamp, new_sample):
        cmd = self.cmd
        cmd.header.stamp = stamp
        cmd.no_new_sample = not new_sample
        cmd.acceleration = float(out) if math.isfinite(out) else 0.0
        self.cmd_pub.publish(cmd)
        if self._state() != self.last_state:
            self._publish_status()

    def _watchdog(self):
        result = self.core.watchdog(self._now())
        self._flush_log()
        stepping = self.core.watchdog_stepping()
        if stepping == self.fast_watchdog.is_canceled():
            (self.fast_watchdog.reset if stepping else self.fast_watchdog.cancel)()
        if result is None:
            return
        out, computed = result
        # no new sample behind this command: stamped with its computation time and flagged, so
        # the bridge takes it (a repeated sample stamp it would refuse) but not as a sample time
        self._publish_command(out, to_time(computed), new_sample=False)

    def _on_emergency_stop(self, msg):
        if not msg.data:
            return
        self.core.emergency_stop()
        self._flush_log()
        self._publish_status()

    def _on_hexapod_state(self, msg):
        was = self.core.state()
        self.core.hexapod(msg.armed, msg.state_name or str(msg.state), msg.reason)
        self._flush_log()
        if was == ENGAGED and self.core.state() != ENGAGED:
            self._publish_status()

    def _on_engage(self, request, response):
        modes = {Engage.Request.MODE_IMMEDIATE: MODE_IMMEDIATE,
                 Engage.Request.MODE_AT_FORCE_MAXIMUM: MODE_AT_MAXIMUM}
        refused_unarmed = bool(request.engage and self.core.not_armed())
        response.success, response.message = self.core.request(
            bool(request.engage), modes.get(request.mode, request.mode),
            not_before=to_seconds(request.not_before))
        self._flush_log()
        if refused_unarmed:
            return response
        self.get_logger().info(f'engage request (engage={request.engage}, mode={request.mode}): '
                               f'{response.message}')
        self._publish_status()
        return response

    def _on_load(self, request, response):
        try:
            ok, message = self.core.load(request.path)
        except Exception as err:  # noqa: BLE001 - a bad request must never stop the node
            self.core.counts['refused_loads'] += 1
            ok, message = False, f'refused {request.path!r}: unexpected error {err!r}'
            self.core.last_refusal = message
        if ok:
            self._follow_setpoints()
            self._publish_status()
        response.success, response.message = ok, message
        if self.core.cf is not None:   # the controller in force (the new one if loaded)
            response.controller_name, response.order = self.core.cf.name, int(self.core.cf.order)
        self._log_load(ok, message, self.get_logger().warning)
        return response

    def _log_load(self, ok, message, on_failure):
        # a controller loaded with a warning (other case, growing higher modes) is logged as one
        if not ok:
            on_failure(message)
        elif self.core.load_warned:
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    # --- status --------------------------------------------------------------------------------
    def _publish_status(self):
        core = self.core
        msg = ControllerStatus()
        set_stamp(msg.header.stamp, self.clock.now_ns())
        msg.state = self._state()
        if core.cf is not None:
            msg.controller_name = core.cf.name
            msg.controller_file = str(core.cf.path)
            msg.order = int(core.cf.order)
            msg.sample_time = self.dt
        msg.last_command = float(core.ctl.output) if core.ctl is not None else 0.0
        msg.engaged_since = (core.engaged_since if msg.state == ControllerStatus.STATE_ENGAGED
                             else 0.0)
        self.status_pub.publish(msg)
        self.last_state = msg.state

    def _publish_diagnostics(self):
        now = self._now()
        level, message, values = self.core.diagnostics(now, self.monitor.snapshot(now))
        self.diagnostics.publish(LEVELS[level], message, values)


HOSTED = Hosted(ControllerNode)


def main(args=None):
    run_nodes([HOSTED], args)


if __name__ == '__main__':
    main()
