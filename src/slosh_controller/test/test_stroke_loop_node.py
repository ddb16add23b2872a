"""The stroke-loop node in-process: a setpoint on the period grid gives a_u = -(w^2 x + 2 zeta w v)
with the setpoint's stamp; ``enabled`` set false at run time (parameter service path) gives 0."""
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from slosh_msgs.msg import AccelerationCommand, HexapodSetpoint  # noqa: E402

from slosh_common import qos, topics  # noqa: E402
from slosh_common.stamps import to_time  # noqa: E402

DEADLINE_S = 30.0   # only a hang fails
OMEGA, ZETA = 2.0, 1.0


@pytest.fixture
def graph():
    rclpy.init(args=['--ros-args', '-p', f'omega:={OMEGA}', '-p', f'zeta:={ZETA}'])
    from slosh_controller.stroke_loop_node import StrokeLoopNode
    node = StrokeLoopNode()
    peer = rclpy.create_node('stroke_loop_peer')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(peer)
    got = []
    pub = qos.publisher(peer, topics.HEXAPOD_SETPOINT)
    qos.subscription(peer, topics.ACCELERATION_COMMAND, got.append)
    yield node, pub, got, executor
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()
    rclpy.shutdown()


def exchange(executor, pub, got, stamp, position, velocity):
    """Publish setpoints at ``stamp`` until the stroke loop's command for it arrives."""
    sp = HexapodSetpoint(position=position, velocity=velocity)
    sp.header.stamp = stamp
    sp.header.frame_id = topics.HEXAPOD_FRAME
    end = time.monotonic() + DEADLINE_S
    while time.monotonic() < end:
        pub.publish(sp)
        for _ in range(5):
            executor.spin_once(0.02)
        mine = [c for c in got if c.source == AccelerationCommand.SOURCE_STROKE_LOOP
                and c.header.stamp == stamp]
        if mine:
            return mine[-1]
    raise AssertionError(f'no stroke-loop command for the setpoint at {stamp}')


def test_command_law_and_enabled_at_run_time(graph):
    node, pub, got, executor = graph
    x, v = 0.01, 0.02
    # 1.0 s and 1.02 s are periods 200 and 204 at 200 Hz: on the every-4th grid
    cmd = exchange(executor, pub, got, to_time(1.0), x, v)
    assert cmd.acceleration == pytest.approx(-(OMEGA ** 2 * x + 2 * ZETA * OMEGA * v), rel=1e-12)
    assert cmd.header.frame_id == topics.HEXAPOD_FRAME
    result = node.set_parameters([Parameter('enabled', Parameter.Type.BOOL, False)])
    assert result[0].successful
    cmd = exchange(executor, pub, got, to_time(1.02), x, v)
    assert cmd.acceleration == 0.0
    node.set_parameters([Parameter('enabled', Parameter.Type.BOOL, True)])
    cmd = exchange(executor, pub, got, to_time(1.04), -x, v)
    assert cmd.acceleration == pytest.approx(-(OMEGA ** 2 * -x + 2 * ZETA * OMEGA * v),
                                             rel=1e-12)
