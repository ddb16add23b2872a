"""Small stand-ins for `ros2 topic list/echo/hz` (ros2cli is not on PyPI)."""
import time

import rclpy
from rclpy.qos import qos_profile_sensor_data

from slosh_common import qos, topics


def to_dict(msg):
    """A ROS message as plain data (what ros2 topic echo prints)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {f: to_dict(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == 'ndarray':
        return [to_dict(v) for v in msg]
    return msg


def _node(name):
    rclpy.init()
    return rclpy.create_node(name)


def _wait_for_graph(node, seconds=2.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)


def _resolve(node, name):
    try:
        t = topics.topic_by_name(name)
        return t.name, t.type, qos.qos_profile(t.qos)
    except KeyError:
        _wait_for_graph(node)
        for n, types in node.get_topic_names_and_types():
            if n == name:
                return n, types[0], qos_profile_sensor_data
        raise SystemExit(f'no topic {name} in the graph')


def topics_list():
    node = _node('bench_topics')
    _wait_for_graph(node)
    for name, types in sorted(node.get_topic_names_and_types()):
        pubs = node.count_publishers(name)
        subs = node.count_subscribers(name)
        print(f'{name:<34} {", ".join(types):<40} pub {pubs} sub {subs}')
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def echo(name, count=0):
    node = _node('bench_echo')
    name, type_name, profile = _resolve(node, name)
    seen = [0]

    def cb(msg):
        seen[0] += 1
        print('---')
        _print(to_dict(msg), 0)

    node.create_subscription(qos.message_class(type_name), name, cb, profile)
    try:
        while rclpy.ok() and (count == 0 or seen[0] < count):
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _print(d, indent):
    pad = '  ' * indent
    for k, v in d.items():
        if isinstance(v, dict):
            print(f'{pad}{k}:')
            _print(v, indent + 1)
        else:
            print(f'{pad}{k}: {v}')


def hz(name, window=2.0):
    node = _node('bench_hz')
    name, type_name, profile = _resolve(node, name)
    stamps = []
    node.create_subscription(qos.message_class(type_name), name,
                             lambda _m: stamps.append(time.monotonic()), profile)
    start = time.monotonic()
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() - start >= window:
                start = time.monotonic()
                if len(stamps) > 1:
                    import numpy as np
                    d = np.diff(stamps)
                    print(f'average rate: {(len(stamps) - 1) / (stamps[-1] - stamps[0]):.1f} Hz  '
                          f'min {d.min() * 1e3:.2f} ms max {d.max() * 1e3:.2f} ms '
                          f'std {d.std() * 1e3:.2f} ms window {len(stamps)}')
                else:
                    print('no new messages')
                stamps.clear()
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def engage(on=True, now=False):
    from slosh_msgs.srv import Engage
    node = _node('bench_engage')
    client = qos.client(node, topics.ENGAGE)
    if not client.wait_for_service(timeout_sec=5.0):
        raise SystemExit(f'{topics.ENGAGE.name} is not available')
    req = Engage.Request(engage=on, mode=Engage.Request.MODE_IMMEDIATE if now
                         else Engage.Request.MODE_AT_FORCE_MAXIMUM)
    future = client.call_async(req)
    rclpy.spin_until_future_complete(node, future, timeout_sec=5.0)
    res = future.result()
    print(res.message if res else 'no answer')
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if res and res.success else 1


def arm(on=True, retry_s=15.0):
    """Arm (configure + activate) or disarm (deactivate) the managed drivers."""
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    node = _node('bench_arm')
    ok = True
    for name in topics.MANAGED_NODES:
        get = node.create_client(GetState, f'/{name}/get_state')
        change = node.create_client(ChangeState, f'/{name}/change_state')
        if not (get.wait_for_service(timeout_sec=5.0) and change.wait_for_service(timeout_sec=5.0)):
            print(f'{name}: no lifecycle services')
            ok = False
            continue
        # the bridge refuses to activate until controller commands flow, which needs the force
        # sensor active first: retry refused transitions for a while, as the sequencer does
        deadline = time.monotonic() + retry_s
        while True:
            f = get.call_async(GetState.Request())
            rclpy.spin_until_future_complete(node, f, timeout_sec=5.0)
            state = f.result().current_state.id if f.result() else None
            if on and state == State.PRIMARY_STATE_UNCONFIGURED:
                transition = Transition.TRANSITION_CONFIGURE
            elif on and state == State.PRIMARY_STATE_INACTIVE:
                transition = Transition.TRANSITION_ACTIVATE
            elif not on and state == State.PRIMARY_STATE_ACTIVE:
                transition = Transition.TRANSITION_DEACTIVATE
            else:
                break
            f = change.call_async(ChangeState.Request(transition=Transition(id=transition)))
            rclpy.spin_until_future_complete(node, f, timeout_sec=5.0)
            if not (f.result() and f.result().success):
                if time.monotonic() > deadline:
                    print(f'{name}: transition {transition} refused (see its log for why)')
                    ok = False
                    break
                rclpy.spin_once(node, timeout_sec=0.5)
        print(f'{name}: {"armed" if on else "disarmed"} (lifecycle state {state})')
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if ok else 1


def emergency_stop(reset=False):
    from std_srvs.srv import Trigger
    node = _node('bench_estop')
    spec = topics.RESET_EMERGENCY_STOP if reset else topics.TRIGGER_EMERGENCY_STOP
    client = qos.client(node, spec)
    if not client.wait_for_service(timeout_sec=5.0):
        raise SystemExit(f'{spec.name} is not available')
    f = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, f, timeout_sec=5.0)
    print(f.result().message if f.result() else 'no answer')
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if f.result() and f.result().success else 1
