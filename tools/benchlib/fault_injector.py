"""Fault injector of the fault campaign (``benchlib.faults``): one rclpy node in the run's domain
that arms the managed drivers, waits until the controller has engaged, injects one fault a
given time later, watches for a while, writes what it did and exits.

    python -m benchlib.fault_injector SPEC.json

SPEC (JSON): {"fault": kind, "fault_at": s after engage, "observe": s after the fault,
"ready_file": path, "result_file": path, ...kind-specific keys}. Kinds:

- ``kill``: SIGKILL to the process group ``pid`` (a node crashing);
- ``drop``: relay RELAY_WRENCH -> the estimator's remapped input, dropping ``fraction`` of the
  wrenches from the fault on (seeded);
- ``delay``: relay the controller's remapped output -> /hexapod/acceleration_command, each
  command held ``delay`` s from the fault on;
- ``rig_fault``: set the rig simulator's parameter ``parameter`` to ``value`` (set_parameters);
- ``estop``: emergency stop (topic data=true and the Trigger service);
- ``flood``: ``count`` malformed datagrams to 127.0.0.1:``port`` (``kind_of_port`` lcel, hxsp or
  hxfb: each one malformed for that port's decoder), paced at ``rate`` per second;
- ``bad_file``: /controller/load with ``files[0]`` while engaged, and after the run (controller
  disengaged) every file of ``files``: each must be refused and the controller stay.

Relay and fault topics are derived from ``slosh_common.topics`` (RELAY_* below); nothing else
names a topic here. Times are ROS time: the wall clock, or with ``use_sim_time`` in the spec
the graph's simulated clock; a rig fault is then scheduled in the rig at its simulated instant,
and a kill, drop or emergency stop (``HELD_KINDS``) is injected while the rig holds at it: the
injector is one of the rig's paced sources (``topics.INJECTOR_PROGRESS``), its hold point the
fault instant (rounded up to the /clock grid) less the rig's source window, so the rig stops
exactly there until the fault is in and the hold released. The fault then lands at the same
simulated instant in every run.
"""
from collections import deque
import json
import math
import os
from pathlib import Path
import random
import signal
import socket
import struct
import sys
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rosgraph_msgs.msg import Clock

from slosh_common import qos, topics
from slosh_common.stamps import to_seconds, to_time
from hexapod_driver import wire


def relay_topic(topic):
    """The topic a consumer is remapped to so that the injector sits in between."""
    return topics.Topic('/fault_relay' + topic.name, topic.type, topic.qos)


RELAY_WRENCH = relay_topic(topics.WRENCH)                       # estimator's input
RELAY_COMMAND = relay_topic(topics.ACCELERATION_COMMAND)         # controller's output
# simulated time: the faults injected while the rig holds (done in a few ms of wall time; a
# flood is paced in wall time, a load request waits for its answer: longer than the rig's
# source time-out)
HELD_KINDS = ('kill', 'drop', 'estop')
SETTLE_S = 0.05       # wall s between the rig reaching the hold and the fault (rig time-out 0.25 s)


def malformed_datagrams(kind, count, seed=0):
    """``count`` datagrams that the decoder of ``kind`` ('lcel', 'hxsp', 'hxfb') must refuse:
    random bytes of random length, truncated and over-long datagrams, wrong magic, wrong
    version, non-finite fields (encoded unchecked), an unknown status, another kind's datagram."""
    rng = random.Random(seed)
    if kind == 'lcel':
        good = wire.encode_load_cell(1, 1.0, [1.0] * 6)
        nan = wire.encode_load_cell(2, 1.0, [float('nan')] * 6, check=False)
        other = wire.encode_setpoint(1, 1.0, 0.0, 0.0, 0.0)
    elif kind == 'hxsp':
        good = wire.encode_setpoint(1, 1.0, 0.0, 0.0, 0.0)
        nan = wire.encode_setpoint(2, 1.0, float('nan'), 0.0, float('inf'), check=False)
        other = wire.encode_feedback(1, 1.0, 0.0, 0.0, 0.0, 0)
    elif kind == 'hxfb':
        good = wire.encode_feedback(1, 1.0, 0.0, 0.0, 0.0, 0)
        nan = wire.encode_feedback(2, 1.0, float('inf'), 0.0, 0.0, 0, check=False)
        other = wire.encode_load_cell(1, 1.0, [1.0] * 6)
    else:
        raise ValueError(f'unknown datagram kind {kind!r}')
    out = []
    for i in range(count):
        pick = i % 8
        if pick == 0:
            d = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 120)))
        elif pick == 1:
            d = good[:rng.randrange(0, len(good))]                       # truncated
        elif pick == 2:
            d = good + bytes(rng.randrange(1, 16))                       # too long
        elif pick == 3:
            d = b'XXXX' + good[4:]                                       # wrong magic
        elif pick == 4:
            d = good[:4] + struct.pack('<H', rng.randrange(2, 65536)) + good[6:]   # version
        elif pick == 5:
            d = nan
        elif pick == 6:
            d = other
        else:
            d = (good[:-1] + b'\x07') if kind == 'hxfb' else nan[:-8] + struct.pack('<d', -math.inf)
        if d == good:           # a random draw that happens to be valid: not malformed
            d = good[:-1]
        out.append(d)
    return out


class Injector(Node):
    def __init__(self, spec, spec_path=None):
        from rclpy.parameter import Parameter as NodeParameter
        # simulated time: the schedule (fault_at, observe) runs on the graph's /clock
        super().__init__('fault_injector', parameter_overrides=[NodeParameter(
            'use_sim_time', NodeParameter.Type.BOOL, bool(spec.get('use_sim_time', False)))])
        self.spec = spec
        self.spec_path = spec_path
        self.kind = spec['fault']
        self.log = []                 # (ROS time, what)
        self.result = {'fault': spec.get('name', self.kind), 'kind': self.kind, 'ok': False}
        self.status = None
        self.engaged_since = None
        self.done_event = False
        self.fault_time = None
        self.fault_active = False
        self.relayed = 0
        self.dropped = 0
        self._lock = threading.Lock()
        qos.subscription(self, topics.CONTROLLER_STATUS, self._on_status)
        qos.subscription(self, topics.EXPERIMENT_EVENTS, self._on_event)
        self.failed_event = None
        self.hexapod_state = None
        self.rearmed = 0
        try:
            qos.subscription(self, topics.HEXAPOD_STATE, self._on_hexapod_state)
        except (ImportError, AttributeError):
            pass
        self.estop_pub = qos.publisher(self, topics.EMERGENCY_STOP)
        self.hold_pub = (qos.publisher(self, topics.INJECTOR_PROGRESS)
                         if spec.get('use_sim_time') else None)
        if self.kind == 'drop':
            self.seed = int(spec.get('seed', 1))
            self.relay_pub = qos.publisher(self, RELAY_WRENCH)
            # simulated time: the rig learns which blocks will not be answered, so that it
            # does not wait its time-out for each (and stay paced by the wall clock after it)
            self.dropped_pub = (qos.publisher(self, topics.INJECTOR_DROPPED)
                                if spec.get('use_sim_time') else None)
            qos.subscription(self, topics.WRENCH, self._on_wrench)
        if self.kind == 'delay':
            self.relay_pub = qos.publisher(self, topics.ACCELERATION_COMMAND)
            self._queue = deque()
            self._cv = threading.Condition()
            qos.subscription(self, RELAY_COMMAND, self._on_command)
            threading.Thread(target=self._delay_loop, daemon=True).start()

    # --- helpers -------------------------------------------------------------------------------
    def now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def note(self, what):
        self.log.append((self.now(), what))
        self.get_logger().info(what)

    def call(self, client, request, timeout=5.0):
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(request)
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.01)
        return future.result() if future.done() else None

    # --- simulated time: the rig holds at the fault ---------------------------------------------
    def hold_rig_at(self, t_fault):
        """Ask the rig to stop at the first /clock instant at or after ``t_fault`` (its clock
        grid: block ends); returns that instant, or ``t_fault`` if the rig paces no sources."""
        client = self.create_client(GetParameters, '/rig_sim/get_parameters')
        names = ['control_rate_hz', 'lockstep_source_window_periods', 'clock_period_s']
        answer = self.call(client, GetParameters.Request(names=names))
        if answer is None or len(answer.values) != len(names):
            self.note('rig_sim parameters not available: the fault is not held to an instant')
            return t_fault
        rate, window, period = (v.double_value if v.type == ParameterType.PARAMETER_DOUBLE
                                else v.integer_value for v in answer.values)
        if window <= 0:
            return t_fault
        ref = self.now()                  # a /clock instant: on the grid
        t_hold = ref + math.ceil((t_fault - ref) / period - 1e-6) * period
        self._publish_hold(t_hold - window / rate)
        self.note(f'rig held at {t_hold:.3f} s for the fault')
        return t_hold

    def release_rig(self):
        if self.hold_pub is not None:
            time.sleep(0.02)              # wall: a killed process is gone before the rig moves
            self._publish_hold(self.now() + 1.0e5)

    def _publish_hold(self, t):
        self.hold_pub.publish(Clock(clock=to_time(t)))

    # --- subscriptions -------------------------------------------------------------------------
    def _on_status(self, msg):
        self.status = msg
        if msg.state == msg.STATE_ENGAGED and self.engaged_since is None and msg.engaged_since > 0:
            self.engaged_since = msg.engaged_since

    def _on_hexapod_state(self, msg):
        self.hexapod_state = msg

    def rearm_if_dropped(self):
        """Before the fault: a bridge that stopped itself (a watchdog tripped by a stall of this
        shared machine) and holds at rest is armed again, as an operator would; counted."""
        st = self.hexapod_state
        if st is None or st.armed or st.estop_latched or st.lifecycle_state != 'inactive' \
                or st.state_name != 'holding':
            return
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        client = getattr(self, '_bridge_change', None) or self.create_client(
            ChangeState, '/command_bridge/change_state')
        self._bridge_change = client
        answer = self.call(client, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_ACTIVATE)), 2.0)
        if answer and answer.success:
            self.rearmed += 1
            self.note(f'bridge re-armed before the fault (it had stopped: {st.reason})')

    def _on_event(self, msg):
        if msg.phase == 'done':
            self.done_event = True
        elif msg.phase == 'failed':
            self.failed_event = msg.detail

    def _dropped(self, stamp):
        """Is the wrench sampled at ``stamp`` (s) dropped? A function of its sample time and
        the seed alone, for the wrenches sampled after the fault instant: which wrenches the
        relay had received when the fault began (a race with the wire) does not matter."""
        if not self.fault_active or stamp <= self.fault_time:
            return False
        draw = random.Random(f'{self.seed}:{round(stamp * 1e6)}').random()
        return draw < float(self.spec.get('fraction', 0.2))

    def _on_wrench(self, msg):
        if self._dropped(to_seconds(msg.header.stamp)):
            self.dropped += 1
            if self.dropped_pub is not None:
                self.dropped_pub.publish(Clock(clock=msg.header.stamp))
            return
        self.relay_pub.publish(msg)
        self.relayed += 1

    def _on_command(self, msg):
        delay = float(self.spec.get('delay', 0.05)) if self.fault_active else 0.0
        if delay <= 0.0:
            with self._cv:
                if not self._queue:
                    self.relay_pub.publish(msg)
                    self.relayed += 1
                    return
        with self._cv:
            self._queue.append((time.monotonic() + delay, msg))
            self._cv.notify()

    def _delay_loop(self):
        while True:
            with self._cv:
                while not self._queue:
                    self._cv.wait()
                due, msg = self._queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._cv.wait(wait)
                    continue
                self._queue.popleft()
            self.relay_pub.publish(msg)
            self.relayed += 1

    # --- arming --------------------------------------------------------------------------------
    def arm(self, timeout):
        """Arm the managed drivers (topics.MANAGED_NODES) if they are lifecycle nodes nobody armed
        yet: configure both, activate the force sensor, and the bridge once the controller's
        command stream flows (it refuses before: asked again). True when
        armed, or when the drivers are not managed nodes."""
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        end = time.monotonic() + timeout
        clients = {name: self.create_client(GetState, f'/{name}/get_state')
                   for name in topics.MANAGED_NODES}
        while time.monotonic() < end and not all(c.service_is_ready() for c in clients.values()):
            time.sleep(0.1)           # a loaded machine can take many seconds to discover them
        nodes = {name: (get, self.create_client(ChangeState, f'/{name}/change_state'))
                 for name, get in clients.items() if get.service_is_ready()}
        if not nodes:
            self.note('drivers are not lifecycle nodes: nothing to arm')
            return True
        states = {}
        while time.monotonic() < end:
            for name, (get, change) in nodes.items():
                answer = self.call(get, GetState.Request(), 2.0)
                states[name] = answer.current_state.id if answer else None
            if all(s == State.PRIMARY_STATE_ACTIVE for s in states.values()):
                self.note(f'armed: {", ".join(nodes)} active')
                return True
            for name, (get, change) in nodes.items():
                state = states[name]
                if state == State.PRIMARY_STATE_UNCONFIGURED:
                    transition = Transition.TRANSITION_CONFIGURE
                elif state == State.PRIMARY_STATE_INACTIVE and (
                        name != 'command_bridge' or states.get('force_sensor') in (
                            None, State.PRIMARY_STATE_ACTIVE)):
                    # the bridge refuses to arm until the controller's commands flow (they
                    # follow the force data): asked again until it accepts
                    transition = Transition.TRANSITION_ACTIVATE
                else:
                    continue
                request = ChangeState.Request(transition=Transition(id=transition))
                answer = self.call(change, request, 3.0)
                step = 'configure' if transition == Transition.TRANSITION_CONFIGURE else 'activate'
                self.note(f'{name}: {step} -> {"ok" if answer and answer.success else "not yet"}')
            time.sleep(0.3)
        self.note(f'arming failed within {timeout:.0f} s: lifecycle states {states}')
        return False

    # --- the fault -----------------------------------------------------------------------------
    def inject(self, start=None):
        """The fault, now (``start``: a rig fault scheduled at that ROS time, set ahead)."""
        spec, kind = self.spec, self.kind
        self.fault_time = self.now()
        if kind == 'kill':
            if 'pid' not in spec and self.spec_path:     # started after the injector (sequencer)
                spec = self.spec = json.loads(Path(self.spec_path).read_text())
            os.killpg(int(spec['pid']), signal.SIGKILL)
            self.note(f'killed {spec["target"]} (pid {spec["pid"]}, SIGKILL)')
        elif kind in ('drop', 'delay'):
            self.fault_active = True
            if kind == 'drop':
                what = f'{spec.get("fraction", 0.2):.0%} of the wrenches dropped'
            else:
                what = f'controller commands delayed {spec.get("delay", 0.05) * 1e3:.0f} ms'
            self.note(f'{kind} active: {what}')
        elif kind == 'rig_fault':
            client = self.create_client(SetParameters, '/rig_sim/set_parameters')
            params = [Parameter(name=spec['parameter'], value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(spec['value'])))]
            if start is not None:     # simulated time: the rig starts it at that very tick
                params.insert(0, Parameter(name='fault.start_time', value=ParameterValue(
                    type=ParameterType.PARAMETER_DOUBLE, double_value=float(start))))
                self.fault_time = start
            answer = self.call(client, SetParameters.Request(parameters=params))
            ok = bool(answer and answer.results and answer.results[0].successful)
            self.result['parameter_set'] = ok
            why = answer.results[0].reason if answer else 'no answer'
            self.note(f'rig_sim {spec["parameter"]} = {spec["value"]}: '
                      f'{"set" if ok else "REFUSED " + why}')
        elif kind == 'estop':
            from std_msgs.msg import Bool
            from std_srvs.srv import Trigger
            self.estop_pub.publish(Bool(data=True))
            answer = self.call(qos.client(self, topics.TRIGGER_EMERGENCY_STOP), Trigger.Request(),
                               2.0)
            self.result['estop_service'] = answer.message if answer else 'no service'
            self.note(f'emergency stop: topic data=true; service: {self.result["estop_service"]}')
        elif kind == 'flood':
            data = malformed_datagrams(spec['port_kind'], int(spec.get('count', 10000)),
                                       int(spec.get('seed', 1)))
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            rate, sent, errors = float(spec.get('rate', 5000.0)), 0, 0
            start = time.monotonic()
            for i, d in enumerate(data):
                try:
                    sock.sendto(d, ('127.0.0.1', int(spec['port'])))
                    sent += 1
                except OSError:
                    errors += 1
                if i % 50 == 49:
                    wait = start + (i + 1) / rate - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
            sock.close()
            self.result.update(flood_sent=sent, flood_errors=errors,
                               flood_seconds=time.monotonic() - start)
            self.note(f'flooded {spec["port_kind"]} port {spec["port"]} with {sent} malformed '
                      f'datagrams in {time.monotonic() - start:.2f} s')
        elif kind == 'bad_file':
            answer = self._load(spec['files'][0])
            self.result['load_while_engaged'] = answer
            self.note(f'load {Path(spec["files"][0]).name} while engaged: {answer}')
        else:
            raise ValueError(f'unknown fault kind {kind!r}')

    def _load(self, path):
        from slosh_msgs.srv import LoadController
        client = getattr(self, '_load_client', None) or qos.client(self, topics.LOAD_CONTROLLER)
        self._load_client = client
        answer = self.call(client, LoadController.Request(path=str(path)))
        if answer is None:
            return {'answered': False}
        return {'answered': True, 'success': bool(answer.success), 'message': answer.message,
                'controller_in_force': answer.controller_name}

    def after(self):
        """bad_file: once the sequencer disengaged the controller, every bad file again."""
        if self.kind != 'bad_file':
            return
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not (self.status is not None and self.status.state == 0
                                               and self.done_event):
            time.sleep(0.05)
        time.sleep(0.5)             # the fade-out (fade_s) is over
        checks = []
        for path in self.spec['files']:
            answer = self._load(path)
            end = time.monotonic() + 5.0     # still fading out (status says disengaged then)
            while (answer.get('answered') and not answer.get('success')
                   and 'disengage first' in answer.get('message', '') and time.monotonic() < end):
                time.sleep(0.2)
                answer = self._load(path)
            checks.append(dict(file=Path(path).name, **answer))
            self.note(f'load {Path(path).name} while disengaged: {answer}')
        self.result['load_while_disengaged'] = checks


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    spec = json.loads(Path(argv[0]).read_text())
    rclpy.init()
    node = Injector(spec, argv[0])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    code = 1
    try:
        node.result['armed'] = node.arm(float(spec.get('arm_timeout', 60.0)))
        Path(spec['ready_file']).write_text(json.dumps({'armed': node.result['armed']}))
        end = time.monotonic() + float(spec.get('engage_timeout', 120.0))
        last_check = 0.0
        while node.engaged_since is None and node.failed_event is None and time.monotonic() < end:
            time.sleep(0.02)
            if node.result['armed'] and time.monotonic() - last_check > 0.5:
                last_check = time.monotonic()
                node.rearm_if_dropped()
        if node.engaged_since is None:
            node.note(f'the controller never engaged '
                      f'(sequencer: {node.failed_event or "no answer"})')
        else:
            node.result['engaged_since'] = node.engaged_since
            t_fault = node.engaged_since + float(spec.get('fault_at', 2.0))
            scheduled = spec.get('use_sim_time') and node.kind == 'rig_fault'
            if scheduled:
                node.inject(start=t_fault)      # scheduled in the rig: exactly at t_fault
            held = spec.get('use_sim_time') and node.kind in HELD_KINDS
            if held:
                t_fault = node.hold_rig_at(t_fault)
            while node.now() < t_fault - 1e-6:
                time.sleep(0.002)
            if held:
                # the rig is held, the graph is not: the bridge runs a step ahead and the
                # stroke loop answers it; a kill racing that last command decided whether the
                # platform kept ~1 mm/s more (kill_stroke_loop 23.5 or 33.4 mm). Let it settle.
                time.sleep(SETTLE_S)
            if not scheduled:
                node.inject()
                node.release_rig()
            node.result['fault_time'] = node.fault_time
            t_end = node.fault_time + float(spec.get('observe', 8.0))
            while node.now() < t_end:
                time.sleep(0.05)
            node.result['observed_until'] = node.now()
            node.after()
            node.result['ok'] = True
            code = 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as err:  # noqa: BLE001 - the campaign must get a result file whatever happens
        node.note(f'injector error: {err!r}')
    finally:
        node.result.update(relayed=node.relayed, dropped=node.dropped, rearmed=node.rearmed,
                           log=node.log, end_time=node.now())
        tmp = Path(spec['result_file'] + '.tmp')
        tmp.write_text(json.dumps(node.result, indent=1))
        os.replace(tmp, spec['result_file'])
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        spinner.join(timeout=2.0)
        node.destroy_node()
    return code


if __name__ == '__main__':
    sys.exit(main())
