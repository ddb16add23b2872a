"""Helper of test_nodes_e2e (run as a subprocess in the install environment): plays the arming
sequence the experiment sequencer uses and a few safety events against the two driver nodes,
records what they publish, writes JSON to the file named by argv[1].

Phases (times from the start of the probe, after both change_state services are up):
  arm: force_sensor configure + activate, 1 s of wrench, tare (the sequencer tares before the
       excitation), command_bridge configure, then activate (retried until the bridge holds the
       rig's position and sees controller commands: here zero commands stand in for a
       disengaged controller)
  drive (3 s): controller commands at 200 Hz beyond the limits, plus bad ones (NaN, huge,
       wrong frame, stale stamp) that must be dropped
  estop: Bool true on /hexapod/emergency_stop, 1.5 s of braking, then reset (service)
  rearm: activate again, 1 s of commands, then silence: the bridge's command watchdog stops it
  centre: /hexapod/return_to_centre
"""
import json
import math
import sys
import time

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from slosh_msgs.msg import AccelerationCommand
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from slosh_common import qos, topics

rclpy.init()
node = Node('probe_nodes')
pub = qos.publisher(node, topics.ACCELERATION_COMMAND)
estop_pub = qos.publisher(node, topics.EMERGENCY_STOP)
seen = {'wrench': [], 'cells': 0, 'setpoint': [], 'feedback': 0, 'diagnostics': {}, 'states': [],
        'calls': [], 'phases': {}}
t0 = time.time()


def on_wrench(m):
    f, t = m.wrench.force, m.wrench.torque
    seen['wrench'].append([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.header.frame_id,
                           f.x, f.y, f.z, t.x, t.y, t.z])


def on_diag(m):
    for s in m.status:
        seen['diagnostics'][s.name] = {kv.key: kv.value for kv in s.values}
        seen['diagnostics'][s.name]['_message'] = s.message


def on_state(m):
    if not seen['states'] or seen['states'][-1][1:3] != [m.state_name, m.lifecycle_state]:
        seen['states'].append([time.time(), m.state_name, m.lifecycle_state, m.reason])


qos.subscription(node, topics.WRENCH, on_wrench)
qos.subscription(node, topics.LOAD_CELLS, lambda m: seen.__setitem__('cells', seen['cells'] + 1))
qos.subscription(node, topics.HEXAPOD_SETPOINT, lambda m: seen['setpoint'].append(
    [m.position, m.velocity, m.acceleration, m.limits_active]))
qos.subscription(node, topics.HEXAPOD_FEEDBACK,
                 lambda m: seen.__setitem__('feedback', seen['feedback'] + 1))
qos.subscription(node, topics.DIAGNOSTICS, on_diag)
qos.subscription(node, topics.HEXAPOD_STATE, on_state)
change = {n: node.create_client(ChangeState, f'/{n}/change_state') for n in topics.MANAGED_NODES}
get_state = {n: node.create_client(GetState, f'/{n}/get_state') for n in topics.MANAGED_NODES}
tare = qos.client(node, topics.TARE)
reset = qos.client(node, topics.RESET_EMERGENCY_STOP)
centre = qos.client(node, topics.RETURN_TO_CENTRE)


def call(client, request, what, timeout=10.0):
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    result = future.result()
    ok = bool(result and getattr(result, 'success', True))
    seen['calls'].append([time.time(), what, ok,
                          getattr(result, 'message', '') if result else 'timeout'])
    return result


def transition(name, tid, what):
    return call(change[name], ChangeState.Request(transition=Transition(id=tid)), f'{name} {what}')


def lifecycle_label(name):
    result = call(get_state[name], GetState.Request(), f'{name} get_state')
    return result.current_state.label if result else None


def spin_for(seconds, command=None, bad=False):
    end = time.time() + seconds
    k = 0
    while time.time() < end:
        if command is not None:
            t = time.time() - t0
            msg = AccelerationCommand()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = topics.HEXAPOD_FRAME
            msg.source = AccelerationCommand.SOURCE_CONTROLLER
            msg.acceleration = command(t)
            pub.publish(msg)
            if bad and k % 7 == 0:
                for value, frame, age in ((math.nan, topics.HEXAPOD_FRAME, 0.0),
                                          (1e9, topics.HEXAPOD_FRAME, 0.0),
                                          (6.0, 'world', 0.0), (6.0, topics.HEXAPOD_FRAME, 30.0)):
                    m = AccelerationCommand()
                    m.header.stamp = rclpy.time.Time(seconds=time.time() - age).to_msg()
                    m.header.frame_id = frame
                    m.source = AccelerationCommand.SOURCE_CONTROLLER
                    m.acceleration = value
                    pub.publish(m)
            k += 1
        rclpy.spin_once(node, timeout_sec=0.005)


for n in topics.MANAGED_NODES:
    if not change[n].wait_for_service(timeout_sec=60.0):
        with open(sys.argv[1], 'w') as out:
            json.dump({'error': f'{n}/change_state not up'}, out)
        sys.exit(1)
spin_for(1.0)                                        # unconfigured: nothing may be sent
seen['phases']['configure'] = time.time()
transition('force_sensor', Transition.TRANSITION_CONFIGURE, 'configure')
transition('force_sensor', Transition.TRANSITION_ACTIVATE, 'activate')
spin_for(1.0)
seen['wrench_before_tare'] = len(seen['wrench'])
call(tare, Trigger.Request(), 'tare')
spin_for(0.2)
transition('command_bridge', Transition.TRANSITION_CONFIGURE, 'configure')
armed = False
for _ in range(50):
    spin_for(0.1, lambda t: 0.0)                     # the controller runs (arming needs it)
    result = transition('command_bridge', Transition.TRANSITION_ACTIVATE, 'activate')
    if result and result.success:
        armed = True
        break
seen['phases']['armed'] = time.time() if armed else None
bang = lambda t: 6.0 * math.copysign(1.0, math.sin(2 * math.pi * 1.5 * t))   # noqa: E731 - beyond the limits
spin_for(3.0, bang, bad=True)
seen['phases']['estop'] = time.time()
estop_pub.publish(Bool(data=True))
spin_for(1.5, bang)
seen['lifecycle_after_estop'] = lifecycle_label('command_bridge')
call(reset, Trigger.Request(), 'reset_emergency_stop')
seen['phases']['rearm'] = time.time()
transition('command_bridge', Transition.TRANSITION_ACTIVATE, 'activate again')
spin_for(1.0, lambda t: 0.5)
seen['phases']['silence'] = time.time()
spin_for(2.0)                                        # no commands: the watchdog stops it
seen['lifecycle_after_silence'] = lifecycle_label('command_bridge')
seen['phases']['centre'] = time.time()
call(centre, Trigger.Request(), 'return_to_centre')
spin_for(1.5)
seen['phases']['end'] = time.time()
with open(sys.argv[1], 'w') as out:            # a file, not stdout: the pipe would fill up
    json.dump(seen, out)
node.destroy_node()
rclpy.shutdown()
