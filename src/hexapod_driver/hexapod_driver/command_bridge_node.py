"""Hexapod command bridge, a managed (lifecycle) node: /hexapod/acceleration_command ->
BridgeCore (CommandShaper on the StepClock, safety state machine) -> HXSP datagrams (UDP) and
/hexapod/setpoint; HXFB datagrams -> /hexapod/feedback; state on /hexapod/state.

Arming is the lifecycle (``/command_bridge/change_state``, lifecycle_msgs/srv/ChangeState):

- UNCONFIGURED: no sockets, nothing is sent.
- ``configure``: opens the sockets and starts the I/O thread. The bridge waits for rig feedback
  showing the platform at rest inside the stroke, takes that position over, then streams
  hold-still setpoints (state HOLDING): a rig controller in external-setpoint mode expects a
  continuous stream, and its own watchdog would fault the drive without one.
- ``activate`` = arm: refused (the transition fails, the node stays INACTIVE, the log says why)
  unless the bridge is HOLDING, the rig's feedback is fresh, at rest, consistent and not FAULT,
  controller commands are arriving and no emergency stop is latched: a sequencer retries it.
  From then on the sources are followed.
- ``deactivate`` = disarm: controlled stop (braking within the acceleration and jerk limits to
  v = 0 without crossing the stroke), then holding where it stopped.
- ``cleanup``: only at rest; closes the sockets. ``shutdown`` (and Ctrl-C): controlled stop,
  waits for rest (``shutdown_stop_timeout``), then closes.
- A watchdog stop or an emergency stop while ACTIVE takes the node to INACTIVE by itself;
  arming again is explicit (activate). ``autostart`` (default false) configures at start and
  activates once the rig is seen at rest: for a bench without a sequencer only.

Safety topics/services (``topics``): /hexapod/emergency_stop (std_msgs/Bool, data=true latches;
false does nothing), /hexapod/emergency_stop (std_srvs/Trigger, latches),
/hexapod/reset_emergency_stop (Trigger; only at rest), /hexapod/return_to_centre (Trigger; slow
return to 0 while disarmed, refused while armed or latched).

Time base (``step_clock``): step k is valid at t0 + k dt (ROS time); a controller command runs
every step due at its arrival (at most one step ahead) in the executor's thread; the I/O thread
runs a step the controller did not run by its deadline and catches up missed steps (after a
stall of more than ``max_catch_up_s`` it runs them but sends only the newest). The
I/O thread blocks on the feedback socket with a time-out equal to the time left until the next
deadline (no rclpy timer on the hot path), drains the socket, then runs the watchdogs (command,
feedback) and the due steps. /hexapod/feedback at most ``feedback_max_rate_hz``; /diagnostics and
/hexapod/state once per ``diagnostics_period`` and /hexapod/state at every state change.
"""
import socket
import threading
import time

from lifecycle_msgs.msg import State as LifecycleStateMsg
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from slosh_msgs.msg import HexapodFeedback, HexapodSetpoint, HexapodState

from slosh_common import qos, topics
from slosh_common.node_main import Hosted, run_nodes
from hexapod_driver import wire
from hexapod_driver.bridge_core import (STATE_ARMED, STATE_EMERGENCY_STOP, STATE_HOLDING,
                                        STATE_NAMES, STATE_WAITING_FOR_RIG, BridgeCore,
                                        SafetyParameters)
from hexapod_driver.bridge_params import PARAMETERS
from hexapod_driver.command_shaper import SOURCE_EXCITATION, SOURCE_STROKE_LOOP, ShaperParameters
from slosh_common.diagnostics import Diagnostics
from slosh_common.node_clock import NodeClock, set_stamp
from slosh_common.params import declare_all
from slosh_common.stamps import set_time, stamp_ok, to_seconds
from slosh_common.udp import udp_socket

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
_LIFECYCLE_LABELS = {LifecycleStateMsg.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
                     LifecycleStateMsg.PRIMARY_STATE_INACTIVE: 'inactive',
                     LifecycleStateMsg.PRIMARY_STATE_ACTIVE: 'active',
                     LifecycleStateMsg.PRIMARY_STATE_FINALIZED: 'finalized'}


class CommandBridgeNode(LifecycleNode):
    def __init__(self, **node_options):
        super().__init__('command_bridge', **node_options)
        p = declare_all(self, PARAMETERS)
        self.control_rate = p['control_rate_hz']
        self.autostart = p['autostart']
        self.rig_address, self.rig_port = p['rig_address'], p['rig_port']
        self.fb_address, self.fb_port = p['feedback_bind_address'], p['feedback_port']
        self.rig_source_port = p['rig_source_port']
        limits = dict(stroke=p['stroke_limit'], velocity=p['velocity_limit'],
                      acceleration=p['acceleration_limit'], jerk=p['jerk_limit'],
                      source_timeout=p['source_timeout'], hold_decay=p['hold_decay_s'],
                      return_velocity=p['return_velocity'],
                      return_acceleration=p['return_acceleration'])
        self.watchdog_periods = p['watchdog_periods']
        max_catch_up_s, max_stall_s = p['max_catch_up_s'], p['max_stall_s']
        source_lag = p['source_lag_periods']
        dt = 1.0 / self.control_rate
        safety = SafetyParameters(
            command_timeout=p['command_timeout_periods'] * dt,
            feedback_timeout=p['feedback_timeout'], feedback_tolerance=p['feedback_tolerance'],
            feedback_lag=p['feedback_lag'],
            feedback_mismatch_samples=p['feedback_mismatch_samples'],
            rest_velocity=p['rest_velocity'], max_command=p['max_command'],
            max_command_age=p['max_command_age'])
        self.frame_id = p['frame_id']
        self.feedback_max_rate = p['feedback_max_rate_hz'] or self.control_rate
        self.feedback_stale_after = p['feedback_stale_after']
        self.shutdown_stop_timeout = p['shutdown_stop_timeout']
        diag_period = p['diagnostics_period']

        self.params = ShaperParameters.from_rate(self.control_rate, **limits)
        self.dt = self.params.dt
        self.core = BridgeCore(self.params, safety, self.watchdog_periods,
                               max(1, round(max_catch_up_s / self.dt)), frame_id=self.frame_id,
                               max_stall=max(max_stall_s, max_catch_up_s),
                               source_lag={SOURCE_STROKE_LOOP: source_lag * self.dt,
                                           SOURCE_EXCITATION: source_lag * self.dt},
                               simulated_time=self.get_parameter('use_sim_time').value)
        self._lock = threading.RLock()
        self._lifecycle = 'unconfigured'
        self.sent = 0
        self.send_errors = 0
        self.publish_errors = 0
        self._fb_published_at = 0.0
        self.fb_published = 0
        self.fb_tracker = wire.SequenceTracker()
        self.fb_received = 0
        self.fb_dropped_peer = 0
        self.fb_dropped_malformed = 0
        self.fb_dropped_sequence = 0
        self.fb_last_error = ''
        self._last_diag = (None, 0, 0, 0, 0)
        self.tx = self.rx = None
        self._io_thread = None
        self._io_running = False

        # plain (not lifecycle-managed) publishers: state, setpoints and diagnostics are wanted
        # in every state
        self.clock = NodeClock(self)
        self.setpoint_pub = qos.publisher(self, topics.HEXAPOD_SETPOINT)
        self.feedback_pub = qos.publisher(self, topics.HEXAPOD_FEEDBACK)
        # one message per stream, filled and published per setpoint (under the lock) and per
        # feedback (I/O thread only); publish serialises it at once
        self.setpoint_msg = HexapodSetpoint()
        self.setpoint_msg.header.frame_id = self.frame_id
        self.feedback_msg = HexapodFeedback()
        self.feedback_msg.header.frame_id = self.frame_id
        self.state_pub = qos.publisher(self, topics.HEXAPOD_STATE)
        self.diagnostics = Diagnostics(self, 'command_bridge: hexapod setpoints',
                                       f'udp://{self.rig_address}:{self.rig_port}')
        qos.subscription(self, topics.ACCELERATION_COMMAND, self._on_command)
        qos.subscription(self, topics.EMERGENCY_STOP, self._on_estop_topic)
        qos.service(self, topics.TRIGGER_EMERGENCY_STOP, self._on_estop_service)
        qos.service(self, topics.RESET_EMERGENCY_STOP, self._on_reset_service)
        qos.service(self, topics.RETURN_TO_CENTRE, self._on_return_service)
        # the I/O thread asks the executor to deactivate after a watchdog stop
        self._disarm_gc = self.create_guard_condition(self._on_disarm_request)
        self.create_timer(diag_period, self._on_diagnostics)
        self._autostart_timer = None
        self._autostart_said = 0.0
        p = self.params
        self.get_logger().info(
            f'command bridge (unconfigured; arm via /{self.get_name()}/change_state configure, '
            f'activate{"; autostart" if self.autostart else ""}): HXSP -> {self.rig_address}:'
            f'{self.rig_port}, HXFB on {self.fb_address}:{self.fb_port}; {self.control_rate:g} Hz; '
            f'limits stroke {p.stroke} m, velocity {p.velocity} m/s, acceleration '
            f'{p.acceleration} m/s^2, jerk {p.jerk} m/s^3')
        self._publish_state()

    def _now(self):
        return self.clock.now()

    # ---- lifecycle ------------------------------------------------------------------------
    def on_configure(self, state):
        try:
            if self.tx is None:
                self.tx = udp_socket()
                self.rx = udp_socket(self.fb_address, self.fb_port, timeout=0.1)
        except OSError as error:
            self.get_logger().error(f'configure failed: feedback socket {self.fb_address}:'
                                    f'{self.fb_port}: {error}')
            self._close_sockets()
            return FAILURE
        with self._lock:
            ok, message = self.core.configure(self._now())
        if not ok:
            self.get_logger().error(f'configure refused: {message}')
            return FAILURE
        self.fb_tracker = wire.SequenceTracker()
        if self._io_thread is None:
            self._io_running = True
            self._io_thread = threading.Thread(target=self._io_loop, name='bridge-io', daemon=True)
            self._io_thread.start()
        self._lifecycle = 'inactive'
        self.get_logger().info(f'configured: HXFB on {self.fb_address}:{self.fb_port}; waiting for '
                               'the rig at rest, then holding (not armed)')
        self._after(publish=True)
        return SUCCESS

    def on_activate(self, state):
        with self._lock:
            ok, message = self.core.arm(self._now())
        if not ok:
            self.get_logger().warning(message)
            self._after(publish=True)
            return FAILURE
        self._lifecycle = 'active'
        self.get_logger().info(message)
        self._after(publish=True)
        return SUCCESS

    def on_deactivate(self, state):
        with self._lock:
            self.core.disarm(self._now(), 'disarmed (deactivate)')
        self._lifecycle = 'inactive'
        self._after(publish=True)
        return SUCCESS

    def on_cleanup(self, state):
        with self._lock:
            ok, message = self.core.cleanup(self._now())
        if not ok:
            self.get_logger().warning(f'cleanup refused: {message}')
            return FAILURE
        self._stop_io()
        self._close_sockets()
        self._lifecycle = 'unconfigured'
        self._after(publish=True)
        return SUCCESS

    def on_shutdown(self, state):
        self.close()
        self._lifecycle = 'finalized'
        return SUCCESS

    def on_error(self, state):
        # a transition raised: latch the emergency stop and keep braking (the I/O thread and the
        # sockets stay until a cleanup at rest)
        with self._lock:
            self.core.emergency_stop(self._now(), 'lifecycle error')
        self.get_logger().error('lifecycle error: emergency stop latched')
        self._lifecycle = 'unconfigured'
        self._after(publish=True)
        return SUCCESS

    def _on_disarm_request(self):
        """Executor thread: the core stopped by itself (watchdog, emergency stop): follow with
        the lifecycle (ACTIVE -> INACTIVE)."""
        with self._lock:
            reason = self.core.take_disarm_request()
            armed = self.core.armed
        if self._lifecycle == 'active' and not armed:
            self.get_logger().warning(f'stopped: {reason or self.core.reason}; deactivating '
                                      '(activate to arm again)')
            self.trigger_deactivate()

    def start_autostart(self):
        """Configure now; activate as soon as the rig is seen at rest (timer, once)."""
        if self._lifecycle == 'unconfigured' and self.trigger_configure() != SUCCESS:
            self.get_logger().error('autostart: configure failed')
            return
        self._autostart_timer = self.create_timer(0.2, self._autostart_tick)

    def _autostart_tick(self):
        if self._lifecycle == 'active':
            self._autostart_timer.cancel()
            return
        if self._lifecycle != 'inactive' or self.core.state != STATE_HOLDING:
            return
        with self._lock:
            ok, message = self.core.arm_check(self._now())
        if not ok:                        # quietly wait (e.g. for the controller to start)
            return
        if self.trigger_activate() == SUCCESS:
            self._autostart_timer.cancel()
            self.get_logger().info('autostart: armed')

    # ---- commands, safety inputs ----------------------------------------------------------
    def _on_command(self, msg):
        with self._lock:
            now = self._now()                 # read under the lock: stamps stay monotonic
            self._send(self.core.command(msg.source, msg.acceleration, now,
                                         to_seconds(msg.header.stamp), msg.header.frame_id,
                                         new_sample=not msg.no_new_sample))
        self._after()

    def _estop(self, reason):
        with self._lock:
            ok, message = self.core.emergency_stop(self._now(), reason)
            self.core.take_disarm_request()
        self.get_logger().error(message)
        if self._lifecycle == 'active':
            self.trigger_deactivate()
        self._after()
        return ok, message

    def _on_estop_topic(self, msg):
        if msg.data:
            self._estop(f'emergency stop ({topics.EMERGENCY_STOP.name} topic)')

    def _on_estop_service(self, request, response):
        response.success, response.message = self._estop(
            f'emergency stop ({topics.TRIGGER_EMERGENCY_STOP.name} service)')
        return response

    def _on_reset_service(self, request, response):
        with self._lock:
            response.success, response.message = self.core.reset_emergency_stop(self._now())
        (self.get_logger().info if response.success else self.get_logger().warning)(
            f'reset emergency stop: {response.message}')
        self._after()
        return response

    def _on_return_service(self, request, response):
        with self._lock:
            response.success, response.message = self.core.return_to_centre(self._now())
        (self.get_logger().info if response.success else self.get_logger().warning)(
            f'return to centre: {response.message}')
        self._after()
        return response

    # ---- sending, state -------------------------------------------------------------------
    def _send(self, setpoints):
        # the graph gets the setpoint (estimator: applied acceleration) before the rig does:
        # the rig's next samples, and the wrench made from them, come after it
        msg = self.setpoint_msg
        for sp in setpoints:
            set_time(msg.header.stamp, sp.stamp)
            msg.sequence = sp.sequence
            set_time(msg.source_sample_time, sp.source_sample_time)
            msg.position = sp.position
            msg.velocity = sp.velocity
            msg.acceleration = sp.acceleration
            msg.requested_acceleration = sp.requested_acceleration
            msg.limits_active = sp.limits_active
            try:
                self.setpoint_pub.publish(msg)
            except Exception:  # noqa: BLE001 - the context goes away at shutdown: keep braking
                self.publish_errors += 1
            try:
                data = wire.encode_setpoint(sp.sequence, sp.stamp, sp.position, sp.velocity,
                                            sp.acceleration, sp.source_sample_time)
                self.tx.sendto(data, (self.rig_address, self.rig_port))
                self.sent += 1
            except (OSError, AttributeError, wire.DatagramError) as error:
                self.send_errors += 1
                self.fb_last_error = f'send: {error}'

    def _after(self, publish=False):
        """Log and publish the state changes the core recorded (``publish``: publish the state
        anyway, e.g. after a lifecycle transition); pass a watchdog's disarm request to the
        executor."""
        with self._lock:
            changes = self.core.take_changes()
            request = self.core._disarm_request is not None
        for change in changes:
            text = f'state {STATE_NAMES[change.old]} -> {STATE_NAMES[change.new]}: {change.reason}'
            if change.new == STATE_EMERGENCY_STOP or (
                    change.old == STATE_ARMED and 'deactivate' not in change.reason):
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        for change in changes:             # one message per change: a quick stop -> rest shows both
            self._publish_state(change)
        if publish and not changes:
            self._publish_state()
        if request:
            try:
                self._disarm_gc.trigger()
            except Exception:  # noqa: BLE001 - at shutdown
                pass

    def _publish_state(self, change=None):
        """/hexapod/state: the present state, or (``change``) that change's new state and reason
        with the present values."""
        core = self.core
        with self._lock:
            msg = HexapodState()
            set_stamp(msg.header.stamp, self.clock.now_ns())
            msg.header.frame_id = self.frame_id
            msg.state = core.state if change is None else change.new
            msg.state_name = STATE_NAMES[msg.state]
            msg.lifecycle_state = self._lifecycle
            msg.armed = core.armed
            msg.estop_latched = core.estop
            msg.at_rest = core.shaper.at_rest
            msg.reason = core.reason if change is None else change.reason
            last = core.last
            if last is not None:
                msg.position, msg.velocity, msg.acceleration = (last.position, last.velocity,
                                                                last.acceleration)
            msg.feedback_error = float(core.feedback_error)
            msg.sequence = core.sequence
            msg.steps = core.clock.steps % wire.SEQUENCE_MODULUS
            msg.deadline_misses = core.clock.deadline_misses % wire.SEQUENCE_MODULUS
            msg.controlled_stops = core.controlled_stops
            msg.watchdog_stops = core.watchdog_stops
            msg.dropped_commands = core.dropped_commands % wire.SEQUENCE_MODULUS
            msg.dropped_feedback = (self.fb_dropped_peer + self.fb_dropped_malformed
                                    + self.fb_dropped_sequence
                                    + core.feedback_drops['range']) % wire.SEQUENCE_MODULUS
            msg.limit_hits = core.limit_hits % wire.SEQUENCE_MODULUS
        try:
            self.state_pub.publish(msg)
        except Exception:  # noqa: BLE001 - at shutdown
            pass

    # ---- I/O thread -----------------------------------------------------------------------
    def _io_loop(self):
        while self._io_running:
            deadline = self.core.deadline()
            wait = 0.1 if deadline is None else deadline - self._now()
            if wait > 0.0:
                try:
                    self.rx.settimeout(min(wait, 0.1))
                    data, addr = self.rx.recvfrom(2048)
                    self._on_datagram(data, addr)
                    self._drain()
                except (TimeoutError, socket.timeout):
                    pass
                except (OSError, AttributeError):
                    if not self._io_running:
                        break
                    time.sleep(0.01)
                    continue
            with self._lock:
                now = self._now()
                if not self.core.simulated_time:     # simulated time: at each step (core)
                    self.core.check_watchdogs(now)
                self._send(self.core.watchdog(now))
            if self.core.changes or self.core._disarm_request is not None:
                self._after()

    def _drain(self):
        """The datagrams queued behind the one just read (after a late wake-up)."""
        self.rx.settimeout(0.0)
        try:
            for _ in range(10000):
                data, addr = self.rx.recvfrom(2048)
                self._on_datagram(data, addr)
        except (BlockingIOError, InterruptedError):
            pass

    def _on_datagram(self, data, addr):
        if addr[0] != self.rig_address or (self.rig_source_port
                                           and addr[1] != self.rig_source_port):
            self.fb_dropped_peer += 1
            self.fb_last_error = f'feedback from {addr[0]}:{addr[1]}, not the rig'
            return
        try:
            fb = wire.decode_feedback(data)
        except wire.DatagramError as error:
            self.fb_dropped_malformed += 1
            self.fb_last_error = str(error)
            return
        if not stamp_ok(fb.time):
            self.fb_dropped_malformed += 1
            self.fb_last_error = f'feedback time {fb.time!r} out of range'
            return
        if not self.fb_tracker.accept(fb.sequence):
            self.fb_dropped_sequence += 1
            return
        with self._lock:
            if not self.core.feedback(fb, self._now()):
                return
        self.fb_received += 1
        now = self._now()
        if 0.0 <= now - self._fb_published_at < 0.999 / self.feedback_max_rate:
            return
        self._fb_published_at = now
        self.fb_published += 1
        msg = self.feedback_msg
        set_time(msg.header.stamp, fb.time)
        msg.sequence = fb.sequence
        msg.setpoint_sequence = fb.setpoint_sequence
        msg.position, msg.velocity, msg.acceleration = fb.position, fb.velocity, fb.acceleration
        msg.status = fb.status
        try:
            self.feedback_pub.publish(msg)
        except Exception:  # noqa: BLE001 - at shutdown
            self.publish_errors += 1

    # ---- diagnostics -----------------------------------------------------------------------
    def _on_diagnostics(self):
        now = self._now()
        last_time, last_steps, last_fb, last_watchdog, last_drops = self._last_diag
        core = self.core
        with self._lock:
            clock = core.clock
            steps = clock.steps
            values = dict(lifecycle=self._lifecycle, sent=self.sent, send_errors=self.send_errors,
                          publish_errors=self.publish_errors)
            values.update(core.counters())
            out = core.shaper.last
            values.update(position=out.position, velocity=out.velocity,
                          acceleration=out.acceleration,
                          requested_acceleration=out.requested_acceleration,
                          limits_active=out.limits_active)
            fb_drops = self.fb_dropped_peer + self.fb_dropped_malformed + self.fb_dropped_sequence
            drops = core.dropped_commands + fb_drops + core.feedback_drops['range']
            if last_time is not None and now > last_time:
                values['step_rate_hz'] = (steps - last_steps) / (now - last_time)
                values['feedback_rate_hz'] = (self.fb_received - last_fb) / (now - last_time)
            values.update(feedback_received=self.fb_received, feedback_published=self.fb_published,
                          feedback_dropped_peer=self.fb_dropped_peer,
                          feedback_dropped_malformed=self.fb_dropped_malformed,
                          feedback_dropped_sequence=self.fb_dropped_sequence,
                          feedback_lost=self.fb_tracker.lost,
                          last_feedback_problem=self.fb_last_error or 'none')
            if core.last_controller_rx is not None:
                values['command_age_s'] = now - core.last_controller_rx
            stroke_silent = core.stroke_loop_silent(now)
            values['stroke_loop_silent_s'] = stroke_silent if stroke_silent is not None else 0.0
            fb = core.last_feedback
            values['feedback_stale'] = (fb is None or core.last_feedback_rx is None
                                        or now - core.last_feedback_rx > self.feedback_stale_after)
            if fb is not None:
                values.update(feedback_age_s=now - core.last_feedback_rx,
                              feedback_position=fb.position,
                              feedback_status=fb.status,
                              setpoint_lag=((core.sequence - fb.setpoint_sequence)
                                            % wire.SEQUENCE_MODULUS))
            state, reason = core.state, core.reason
        name = STATE_NAMES[state]
        if core.shaper.envelope_fallbacks or core.shaper.hard_clamps:
            level, message = Diagnostics.ERROR, 'limit envelope fallback used'
        elif state == STATE_EMERGENCY_STOP:
            level, message = Diagnostics.ERROR, f'emergency stop latched: {reason}'
        elif core.watchdog_stops > last_watchdog:
            level, message = Diagnostics.ERROR, f'{name}: watchdog stop: {core.last_stop_reason}'
        elif self._lifecycle == 'unconfigured':
            level, message = Diagnostics.OK, 'unconfigured (nothing sent)'
        elif state == STATE_WAITING_FOR_RIG:
            level, message = Diagnostics.WARN, f'waiting for the rig ({reason})'
        elif fb is None or now - core.last_feedback_rx > self.feedback_stale_after:
            level, message = Diagnostics.WARN, f'{name}; rig feedback stale'
        elif fb.status != wire.STATUS_OK:
            level, message = Diagnostics.WARN, f'{name}; rig status {fb.status}'
        elif stroke_silent is not None:
            level, message = Diagnostics.WARN, (f'{name}; no stroke-loop command for '
                                                f'{stroke_silent:.1f} s: only the stroke envelope '
                                                'keeps the travel')
        elif drops > last_drops:
            level, message = Diagnostics.WARN, (f'{name}; {drops - last_drops} inputs dropped: '
                                                f'{core.last_problem or self.fb_last_error}')
        else:
            level, message = Diagnostics.OK, name
        try:
            self.diagnostics.publish(level, message, values)
        except Exception:  # noqa: BLE001 - at shutdown
            return
        self._publish_state()
        self._last_diag = (now, steps, self.fb_received, core.watchdog_stops, drops)
        self._on_disarm_request()             # in case a request was missed

    # ---- shutting down ----------------------------------------------------------------------
    def _stop_io(self):
        self._io_running = False
        if self._io_thread is not None:
            self._io_thread.join(timeout=2.0)
        self._io_thread = None

    def _close_sockets(self):
        for sock in (self.rx, self.tx):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        self.rx = self.tx = None

    def close(self):
        """Controlled stop, wait for rest (the I/O thread keeps sending), then close."""
        with self._lock:
            if self.core.configured and not self.core.finalized:
                self.core.disarm(self._now(), 'shutting down')
        # on the wall clock: at shutdown a simulated clock may have stopped with its simulator
        deadline = time.monotonic() + self.shutdown_stop_timeout
        while (self._io_thread is not None and not self.core.at_rest
               and time.monotonic() < deadline):
            time.sleep(0.01)
        with self._lock:
            self.core.finalize(self._now())
        self._stop_io()
        self._close_sockets()


HOSTED = Hosted(CommandBridgeNode, start=lambda n: n.start_autostart() if n.autostart else None,
                close=lambda n: n.close())


def main(args=None):
    run_nodes([HOSTED], args)


if __name__ == '__main__':
    main()
