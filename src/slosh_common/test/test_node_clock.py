"""NodeClock reads the node's ROS time: the /clock time with use_sim_time, the system clock
without; set_stamp gives the stamp rclpy's Time.to_msg() gives."""
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from builtin_interfaces.msg import Time as TimeMsg  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time import Time  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from slosh_common.node_clock import NodeClock, set_stamp, time_msg  # noqa: E402

DEADLINE_S = 30.0   # only a hang fails


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_wall_time_is_the_system_clock_ros_time_reads(context):
    node = rclpy.create_node('node_clock_wall', context=context)
    clock = NodeClock(node)
    for _ in range(100):
        before = node.get_clock().now().nanoseconds
        now = clock.now_ns()
        after = node.get_clock().now().nanoseconds
        assert before <= now <= after
    assert abs(clock.now() - time.time()) < 1.0
    node.destroy_node()


def test_sim_time_is_the_clock_topic(context):
    node = rclpy.create_node('node_clock_sim', context=context, parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    peer = rclpy.create_node('node_clock_source', context=context)
    pub = peer.create_publisher(Clock, '/clock', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)
    clock = NodeClock(node)
    assert clock.now_ns() == 0          # no /clock yet: ROS time 0, as rclpy says
    end = time.monotonic() + DEADLINE_S
    target = 12 * 10**9 + 345_678_901
    while clock.now_ns() != target and time.monotonic() < end:
        pub.publish(Clock(clock=TimeMsg(sec=12, nanosec=345_678_901)))
        executor.spin_once(0.05)
    assert clock.now_ns() == target == node.get_clock().now().nanoseconds
    assert clock.now() == target * 1e-9
    # use_sim_time off at run time: the system clock again
    node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
    assert abs(clock.now() - time.time()) < 1.0
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()


@pytest.mark.parametrize('ns', [0, 1, 999_999_999, 1_000_000_000, 15_002_500_000,
                                1_797_558_275_347_539_588])
def test_set_stamp_matches_time_to_msg(ns):
    stamp = TimeMsg(sec=7, nanosec=7)
    set_stamp(stamp, ns)
    assert stamp == Time(nanoseconds=ns).to_msg() == time_msg(ns)
