"""Experiment sequencer: arming, tare, then the scenario's timeline (excitation, free motion,
engage, control; ``experiment_schedule``, on a fixed slot grid so that its commands and events
carry the same stamps however late its timer fires); publishes the phases as events and exits
when the scenario is done and its end hold is over, with the disengage answered (exit code 0), or
with 1 when the graph does not answer."""
import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from slosh_msgs.msg import AccelerationCommand, ControllerStatus, ExperimentEvent
from slosh_msgs.srv import Engage
from std_srvs.srv import Trigger
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState

from slosh_common import qos, topics
from slosh_common.params import CASE, CONTROL_RATE, ParamSpec, declare_all, table
from slosh_common.stamps import to_time
from slosh_controller.experiment_schedule import ExperimentSchedule
from slosh_model.scenario import load_scenario
from slosh_model.plant_case import load_case

# s (wall) to wait for a lifecycle service's answer before asking again: a transport time-out,
# not a property of the experiment (an answer takes milliseconds; the arming itself may take
# many seconds and has its own limit, startup_timeout)
ANSWER_TIMEOUT_S = 2.0

PARAMETERS = table(
    CASE, CONTROL_RATE,
    ParamSpec('excitation_rate_hz', 100.0, 'Hz, rate of the excitation command; the bridge holds '
              'the latest value', 10.0, 1000.0),
    ParamSpec('scenario', 'standard', 'scenario name (slosh_model/scenarios) or path'),
    ParamSpec('run_id', '', 'id written into events'),
    ParamSpec('startup_timeout', 30.0, 's to wait for the graph (setpoints flowing, engage '
              'service up)', 1.0, 600.0),
    ParamSpec('engage_timeout', 5.0, 's to wait for the controller to engage after the engage '
              'instant', 0.1, 60.0),
    ParamSpec('engage_lead_s', 0.5, 's before the engage instant the request goes out (it '
              'carries the instant: when it arrives within the lead does not matter)', 0.0, 10.0),
    ParamSpec('start_time', 0.0, 'ROS time (s) at which the excitation starts, once the graph is '
              'armed and tared (0: as soon as it is); a later start is logged as such (event '
              'detail "late_start")', 0.0, 2.0 ** 31),
    ParamSpec('end_hold_s', 2.0, 's the sequencer stays after done (zero commands; in simulated '
              'time the clock runs on with it), so that every node reports its counters once '
              'after the end of the run (diagnostics_period 1 s)', 0.0, 60.0),
    ParamSpec('tare', True, 'zero the load cells before the excitation (the liquid is at rest '
              'then)'),
    ParamSpec('arm', True, 'arm the managed drivers (lifecycle configure + activate) before the '
              'run'),
)


class Sequencer(Node):
    def __init__(self):
        super().__init__('sequencer')
        p = declare_all(self, PARAMETERS)
        case = load_case(p['case'])
        self.scenario = load_scenario(p['scenario'], case)
        self.run_id = p['run_id']
        self.rate = p['excitation_rate_hz']

        self.events = qos.publisher(self, topics.EXPERIMENT_EVENTS)
        self.commands = qos.publisher(self, topics.ACCELERATION_COMMAND)
        self.engage_client = qos.client(self, topics.ENGAGE)
        self.tare_client = qos.client(self, topics.TARE)
        self.tare_future = None
        # arming: the drivers are managed nodes; ACTIVE = armed (slosh_common/topics.py)
        self.lifecycle = {name: {'get': self.create_client(GetState, f'/{name}/get_state'),
                                 'change': self.create_client(ChangeState, f'/{name}/change_state'),
                                 'future': None, 'state': None}
                          for name in topics.MANAGED_NODES}
        self.setpoints_seen = 0
        self.status = None
        # only to see that the loop runs: dropped once it does (it is a 200 Hz stream)
        self.setpoint_sub = qos.subscription(self, topics.HEXAPOD_SETPOINT, self._on_setpoint)
        qos.subscription(self, topics.CONTROLLER_STATUS, self._on_status)

        self.schedule = None
        self.engage_future = None
        self.disengage_future = None
        self.end_since = None        # monotonic s at the schedule's end (waiting for the answer)
        self.start_detail = {}
        self.phase = 'arming' if p['arm'] else 'waiting'
        self.phase_start = self._now()
        self.exit_code = None
        self.timer = self.create_timer(1.0 / self.rate, self._tick)

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_setpoint(self, _msg):
        self.setpoints_seen += 1

    def _on_status(self, msg):
        self.status = msg

    def _event(self, phase, stamp=None, **detail):
        msg = ExperimentEvent()
        msg.header.stamp = self.get_clock().now().to_msg() if stamp is None else to_time(stamp)
        msg.run_id = self.run_id
        msg.phase = phase
        msg.detail = json.dumps(detail)
        self.events.publish(msg)
        self.get_logger().info(f'{phase} {msg.detail}')

    def _enter(self, phase, **detail):
        self.phase, self.phase_start = phase, self._now()
        self._event(phase, **detail)

    def _hold_source(self):
        """Before the excitation, from the first tick on (while arming, before the bridge runs
        any step): a zero command, so the excitation source is alive (and, in simulated time,
        paced by the rig) before its first real command; a sequencer on a busy host would
        otherwise send that one unpaced, and it could reach the bridge after its step. Never at
        or after the excitation's first stamp (a source's stamps must increase)."""
        now = self._now()
        start = self.get_parameter('start_time').value
        if start > 0.0 and now >= start - 0.5 / self.rate:
            return
        self._command(0.0, now)

    def _command(self, acceleration, stamp):
        msg = AccelerationCommand()
        msg.header.stamp = to_time(stamp)
        msg.header.frame_id = topics.HEXAPOD_FRAME
        msg.source = AccelerationCommand.SOURCE_EXCITATION
        msg.acceleration = float(acceleration)
        self.commands.publish(msg)

    def _fail(self, why):
        self._event('failed', reason=why)
        self.get_logger().error(why)
        self.exit_code = 1

    def _start_excitation(self, **detail):
        start = self.get_parameter('start_time').value
        if start > 0.0 and self._now() < start - 1e-9:
            if self.phase != 'ready':
                self._enter('ready', start_time=start, **detail)
            return
        if start > 0.0 and self._now() > start + 0.5 / self.rate:
            detail['late_start'] = self._now() - start
        if self.setpoint_sub is not None:
            self.destroy_subscription(self.setpoint_sub)
            self.setpoint_sub = None
        self.start_detail = detail
        self.schedule = ExperimentSchedule(
            self.scenario, self.rate, start if start > 0.0 else self._now(),
            engage_lead_s=self.get_parameter('engage_lead_s').value,
            engage_timeout_s=self.get_parameter('engage_timeout').value,
            end_hold_s=self.get_parameter('end_hold_s').value)
        self.phase = 'running'
        self._run_schedule()

    def _run_schedule(self):
        """Carry out the timeline's actions of every slot up to now (catching up if the timer
        came late: each action carries its slot's time)."""
        sched = self.schedule
        if self.status and self.status.state == ControllerStatus.STATE_ENGAGED:
            control = sched.engaged(self.status.engaged_since)
            if control is not None:
                self._event('control', control.t, controller=self.status.controller_name,
                            **control.detail)
        for a in sched.due(self._now()):
            if a.kind == 'command':
                self._command(a.acceleration, a.t)
            elif a.kind == 'event':
                detail = dict(a.detail, **self.start_detail) if a.phase == 'excitation' \
                    else a.detail
                self._event(a.phase, a.t, **detail)
            elif a.kind == 'engage':
                self.engage_future = self.engage_client.call_async(Engage.Request(
                    engage=True, not_before=to_time(a.not_before), mode=(
                        Engage.Request.MODE_AT_FORCE_MAXIMUM if a.mode == 'at_force_maximum'
                        else Engage.Request.MODE_IMMEDIATE)))
            elif a.kind == 'disengage':
                self.disengage_future = self.engage_client.call_async(
                    Engage.Request(engage=False))
            elif a.kind == 'end':
                self.end_since = time.monotonic()
            elif a.kind == 'fail':
                answer = (self.engage_future.result() if self.engage_future is not None
                          and self.engage_future.done() else None)
                self._fail(f'{a.detail["reason"]} (answer: '
                           f'{answer.message if answer else "none"})')

    def _finish(self):
        """After the end hold: exit once the disengage is answered (a lost answer is given up
        after ANSWER_TIMEOUT_S: the run is over either way)."""
        future = self.disengage_future
        if future is not None and future.done():
            self.exit_code = 0
        elif time.monotonic() - self.end_since > ANSWER_TIMEOUT_S:
            self.get_logger().warning(f'the disengage request had no answer in '
                                      f'{ANSWER_TIMEOUT_S:g} s; ending anyway')
            self.exit_code = 0

    def _arm_step(self):
        """Advance each managed driver one lifecycle transition towards ACTIVE; True when all
        are. A request without an answer after ANSWER_TIMEOUT_S is given up and the state asked
        again: a service can drop a response (rmw: 'failed to send response (timeout)' while
        the client's reader is not matched yet), and the future then never completes."""
        for name, lc in self.lifecycle.items():
            if lc['state'] == State.PRIMARY_STATE_ACTIVE:
                continue
            future = lc['future']
            if future is not None and not future.done():
                if time.monotonic() - lc['asked_at'] > ANSWER_TIMEOUT_S:
                    for client in (lc['get'], lc['change']):
                        client.remove_pending_request(future)
                    lc['future'], lc['state'] = None, None     # a transition may have happened
                    lc['lost_answers'] = lc.get('lost_answers', 0) + 1
                    self.get_logger().warning(f'{name}: no answer in {ANSWER_TIMEOUT_S:g} s; '
                                              'asking its state again')
                continue
            if future is not None:
                result = future.result()
                lc['future'] = None
                if isinstance(result, GetState.Response):
                    lc['state'] = result.current_state.id
                else:
                    # the bridge refuses activate until it holds the rig's position, feedback
                    # is fresh and commands arrive: ask again a little later
                    if result is None or not result.success:
                        lc['retry_at'] = self._now() + 0.2
                    lc['state'] = None
                continue
            if self._now() < lc.get('retry_at', 0.0):
                continue
            if not (lc['get'].service_is_ready() and lc['change'].service_is_ready()):
                continue
            lc['asked_at'] = time.monotonic()
            if lc['state'] is None:
                lc['future'] = lc['get'].call_async(GetState.Request())
            elif lc['state'] == State.PRIMARY_STATE_UNCONFIGURED:
                lc['future'] = lc['change'].call_async(ChangeState.Request(
                    transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
            elif lc['state'] == State.PRIMARY_STATE_INACTIVE:
                lc['future'] = lc['change'].call_async(ChangeState.Request(
                    transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
            elif lc['state'] == State.PRIMARY_STATE_FINALIZED:
                raise RuntimeError(f'{name} is finalized, cannot arm it')
            else:   # in a transition: look again shortly
                lc['state'], lc['retry_at'] = None, self._now() + 0.2
        return all(lc['state'] == State.PRIMARY_STATE_ACTIVE for lc in self.lifecycle.values())

    def _tick(self):
        if self.exit_code is not None:
            return
        elapsed = self._now() - self.phase_start
        if self.phase == 'arming':
            try:
                if self._arm_step():
                    self._enter('waiting', armed=list(self.lifecycle))
            except RuntimeError as err:
                self._fail(f'arming failed: {err}')
                return
            if elapsed > self.get_parameter('startup_timeout').value:
                states = {n: lc['state'] for n, lc in self.lifecycle.items()}
                self._fail(f'drivers not armed after {elapsed:.0f} s (lifecycle states {states})')
        elif self.phase == 'waiting':
            tare = self.get_parameter('tare').value
            if (self.setpoints_seen > 10 and self.engage_client.service_is_ready() and self.status
                    and (not tare or self.tare_client.service_is_ready())):
                if tare:
                    self.tare_future = self.tare_client.call_async(Trigger.Request())
                    self._enter('tare')
                else:
                    self._start_excitation()
            elif elapsed > self.get_parameter('startup_timeout').value:
                self._fail(f'graph not ready after {elapsed:.0f} s (setpoints seen: '
                           f'{self.setpoints_seen}, engage service ready: '
                           f'{self.engage_client.service_is_ready()}, tare service ready: '
                           f'{self.tare_client.service_is_ready()}, '
                           f'status: {self.status is not None})')
        elif self.phase == 'tare':
            if self.tare_future.done():
                answer = self.tare_future.result()
                if answer is None or not answer.success:
                    self._fail(f'tare failed: {answer.message if answer else "no answer"}')
                else:
                    self._start_excitation(tare=answer.message)
            elif elapsed > 10.0:
                self._fail('the force sensor did not answer the tare request within 10 s')
        elif self.phase == 'ready':
            self._start_excitation()
        elif self.phase == 'running':
            if self.end_since is None:
                self._run_schedule()
            if self.end_since is not None and self.exit_code is None:
                self._finish()
        if self.exit_code is None and self.phase in ('arming', 'waiting', 'tare', 'ready'):
            self._hold_source()


def main(args=None):
    rclpy.init(args=args)
    node = Sequencer()
    try:
        while rclpy.ok() and node.exit_code is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        # let the last event and the disengage request go out
        for _ in range(10):
            rclpy.spin_once(node, timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    code = node.exit_code if node.exit_code is not None else 1
    node.destroy_node()
    rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
