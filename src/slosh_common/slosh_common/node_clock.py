"""A node's ROS time at a fraction of the cost of ``node.get_clock().now()``.

``Clock.now()`` builds an rclpy ``Time`` (argument checks, a clock-type lookup) per call: tens of
microseconds in a node's hot path. ``NodeClock`` reads the same clock: when ROS time is active
(``use_sim_time``: the time of /clock) it asks rcl for it directly; otherwise ROS time is the
system clock (CLOCK_REALTIME, what rcl reads then) and it returns ``time.time_ns()``. The node
may switch ``use_sim_time`` at run time: the override is looked at on every read.
"""
import time

NS_PER_S = 1_000_000_000


class NodeClock:
    """``now_ns()`` / ``now()``: the node's ROS time, integer ns / float s (= ns * 1e-9)."""

    def __init__(self, node):
        self._handle = node.get_clock().handle

    def now_ns(self):
        handle = self._handle
        if handle.get_ros_time_override_is_enabled():
            return handle.get_now().nanoseconds
        return time.time_ns()

    def now(self):
        return self.now_ns() * 1e-9


def set_stamp(stamp, ns):
    """Set a builtin_interfaces/Time in place to ``ns`` (>= 0), as ``Time.to_msg()`` would."""
    stamp.sec, stamp.nanosec = divmod(ns, NS_PER_S)


def time_msg(ns):
    """A new builtin_interfaces/Time of ``ns`` (>= 0), as ``Time.to_msg()`` makes it."""
    from builtin_interfaces.msg import Time
    sec, nanosec = divmod(ns, NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)
