"""WaitSetExecutor keeps what the nodes rely on: timers, subscriptions, guard conditions (set from
another thread), lifecycle and parameter services, entities created while spinning, shutdown of
the context, and SIGINT / SIGTERM ending run_node's process cleanly."""
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402

from slosh_common.executor import WaitSetExecutor  # noqa: E402

DEADLINE_S = 30.0   # generous: only a hang fails, never a slow machine


def wait_for(predicate, seconds=DEADLINE_S):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


class Probe(LifecycleNode):
    def __init__(self, context):
        super().__init__('executor_probe', context=context)
        self.declare_parameter('gain', 1.0)
        self.ticks = 0
        self.received = []
        self.guard_calls = 0
        self.configured = False
        self.late_ticks = 0
        self.create_timer(0.01, self._tick)
        self.create_subscription(Time, '/executor_probe/in', self.received.append, 10)
        self.guard = self.create_guard_condition(self._on_guard)

    def _tick(self):
        self.ticks += 1

    def _on_guard(self):
        self.guard_calls += 1

    def _late(self):
        self.late_ticks += 1

    def on_configure(self, state):
        self.configured = True
        self.create_timer(0.01, self._late)   # an entity created inside a service callback
        return TransitionCallbackReturn.SUCCESS


@pytest.fixture
def graph():
    context = Context()
    rclpy.init(context=context)
    probe = Probe(context)
    executor = WaitSetExecutor(context=context)
    executor.add_node(probe)
    errors = []

    def spin():
        try:
            executor.spin()
        except ExternalShutdownException:
            pass
        except Exception as err:  # noqa: BLE001 - reported by the test
            errors.append(err)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    peer = rclpy.create_node('executor_peer', context=context)
    peer_exec = SingleThreadedExecutor(context=context)
    peer_exec.add_node(peer)
    yield probe, peer, peer_exec, thread, context, errors
    if context.ok():
        rclpy.shutdown(context=context)
    thread.join(DEADLINE_S)


def call(peer, peer_exec, srv_type, name, request):
    client = peer.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=DEADLINE_S), f'{name} not offered'
    future = client.call_async(request)
    peer_exec.spin_until_future_complete(future, timeout_sec=DEADLINE_S)
    assert future.done(), f'{name} did not answer'
    return future.result()


def test_timers_subscriptions_and_guard_conditions(graph):
    probe, peer, peer_exec, thread, context, errors = graph
    assert wait_for(lambda: probe.ticks >= 3)
    pub = peer.create_publisher(Time, '/executor_probe/in', 10)
    assert wait_for(lambda: pub.get_subscription_count() == 1)
    for sec in range(5):
        pub.publish(Time(sec=sec))
    assert wait_for(lambda: len(probe.received) == 5)
    assert [m.sec for m in probe.received] == [0, 1, 2, 3, 4]
    for _ in range(3):
        before = probe.guard_calls
        threading.Thread(target=probe.guard.trigger).start()   # as the bridge does
        assert wait_for(lambda: probe.guard_calls == before + 1)
    assert not errors


def test_messages_queued_behind_a_callback_that_adds_an_entity_still_arrive(graph):
    probe, peer, peer_exec, thread, context, errors = graph
    got, made = [], []

    def on_message(msg):
        got.append(msg.sec)
        if not made:   # a new entity mid-burst: the executor looks at the nodes again
            made.append(probe.create_timer(10.0, lambda: None))
            time.sleep(0.05)   # the rest of the burst queues up meanwhile

    probe.create_subscription(Time, '/executor_probe/burst', on_message, 50)
    pub = peer.create_publisher(Time, '/executor_probe/burst', 50)
    assert wait_for(lambda: pub.get_subscription_count() == 1)
    for sec in range(20):
        pub.publish(Time(sec=sec))
    assert wait_for(lambda: len(got) == 20)
    assert got == list(range(20)) and not errors


def test_a_message_that_arrives_during_a_callback_is_taken_in_creation_order(graph):
    """The stock executor's order: what arrived while a callback ran is taken, at the next
    wait, subscription by subscription in creation order. A node that subscribes to a cause
    before its effect (the estimator: setpoint, then the wrench sampled after it) relies on it."""
    probe, peer, peer_exec, thread, context, errors = graph
    got = []
    cause_pub = peer.create_publisher(Time, '/executor_probe/cause', 10)
    effect_pub = peer.create_publisher(Time, '/executor_probe/effect', 10)

    def on_effect(msg):
        got.append(('effect', msg.sec))
        if msg.sec == 0:    # the cause of the next effect, then that effect, while this runs
            cause_pub.publish(Time(sec=1))
            effect_pub.publish(Time(sec=1))
            time.sleep(0.3)

    probe.create_subscription(Time, '/executor_probe/cause',
                              lambda msg: got.append(('cause', msg.sec)), 10)
    probe.create_subscription(Time, '/executor_probe/effect', on_effect, 10)
    assert wait_for(lambda: cause_pub.get_subscription_count() == 1
                    and effect_pub.get_subscription_count() == 1)
    time.sleep(0.2)   # both subscriptions in the executor's plan
    effect_pub.publish(Time(sec=0))
    assert wait_for(lambda: len(got) == 3)
    assert got == [('effect', 0), ('cause', 1), ('effect', 1)] and not errors


def test_lifecycle_and_parameter_services(graph):
    probe, peer, peer_exec, thread, context, errors = graph
    result = call(peer, peer_exec, ChangeState, '/executor_probe/change_state',
                  ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
    assert result.success and probe.configured
    state = call(peer, peer_exec, GetState, '/executor_probe/get_state', GetState.Request())
    assert state.current_state.label == 'inactive'
    assert wait_for(lambda: probe.late_ticks >= 3)   # the timer made inside the transition runs
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.5)
    result = call(peer, peer_exec, SetParameters, '/executor_probe/set_parameters',
                  SetParameters.Request(parameters=[Parameter(name='gain', value=value)]))
    assert result.results[0].successful
    assert probe.get_parameter('gain').value == 2.5
    assert not errors


def test_context_shutdown_ends_spin(graph):
    probe, peer, peer_exec, thread, context, errors = graph
    assert wait_for(lambda: probe.ticks >= 1)
    rclpy.shutdown(context=context)
    thread.join(DEADLINE_S)
    assert not thread.is_alive() and not errors


CHILD = r'''
import sys
from rclpy.node import Node
from slosh_common.node_main import run_node
class N(Node):
    def __init__(self):
        super().__init__('executor_signal_probe')
        self.create_timer(0.01, lambda: None)
def start(node):
    print('spinning', flush=True)
def close(node):
    print('closed', flush=True)
run_node(N, start=start, close=close)
'''


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_run_node_stops_cleanly_on_signal(sig):
    env = dict(os.environ, SLOSH_EXECUTOR='waitset')
    proc = subprocess.Popen([sys.executable, '-c', CHILD], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout.readline().strip() == 'spinning'
        time.sleep(0.2)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert 'closed' in out, out
    assert proc.returncode == 0, out
