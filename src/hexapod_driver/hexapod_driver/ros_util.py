"""Small rclpy helpers shared by the nodes: the process main (executor choice), parameter
declaration with descriptors and ranges, time conversion, diagnostics, UDP sockets. Shell code:
the logic lives in the core modules."""
import math
import socket

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from hexapod_driver import ros_qos, topics

MAX_STAMP = 2.0 ** 31     # builtin_interfaces/Time.sec is int32
def run_node(factory, args=None, start=None, close=None):
    """A node process's main: init, build the node, spin until Ctrl-C or shutdown, clean up.
    ``start(node)`` runs once the node is in the executor (lifecycle autostart), ``close(node)``
    before the node is destroyed (sockets, threads); both optional.

    The stock SingleThreadedExecutor: rclpy's experimental EventsExecutor (cheaper per
    callback) was tried here and in this Jazzy build serves no lifecycle services, has no guard
    conditions, and its spin never let the main thread run again in a bare publisher /
    subscriber test."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    rclpy.init(args=args)
    node = None
    executor = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if start is not None:
            start(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if close is not None:
                close(node)
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()


def declare(node, name, default, description, low=None, high=None, read_only=False):
    """Declare a parameter with a description and (for numbers) a range; returns its value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and isinstance(default, float):
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
    elif low is not None and isinstance(default, int) and not isinstance(default, bool):
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    return node.declare_parameter(name, default, descriptor).value


def declare_shared(node):
    """The graph-wide parameters every node accepts (set by the shared `/**:` params file)."""
    rate = declare(node, 'control_rate_hz', 200.0,
                   'Hz, rate of the control loop (wrench, estimate, controller, setpoints)', 10.0, 2000.0,
                   read_only=True)
    case = declare(node, 'case', '600L', 'plant case name (not used by this node)')
    return rate, case


def stamp_ok(seconds):
    """True if ``seconds`` can be a builtin_interfaces/Time (finite, 0 <= t < 2^31)."""
    return math.isfinite(seconds) and 0.0 <= seconds < MAX_STAMP


def to_time(seconds):
    """float seconds -> builtin_interfaces/Time (caller checked stamp_ok)."""
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def to_seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class Diagnostics:
    """Publishes one DiagnosticStatus on /diagnostics."""

    OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                              DiagnosticStatus.STALE)

    def __init__(self, node, name, hardware_id):
        self.node = node
        self.name = name
        self.hardware_id = hardware_id
        self.publisher = ros_qos.publisher(node, topics.DIAGNOSTICS)

    def publish(self, level, message, values):
        status = DiagnosticStatus(level=level, name=self.name, message=message,
                                  hardware_id=self.hardware_id,
                                  values=[KeyValue(key=str(k), value=_text(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array)


def _text(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def udp_socket(bind_address=None, bind_port=None, timeout=None):
    """An IPv4 UDP socket, bound if an address is given; ``timeout`` for blocking reads."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if bind_address is not None:
        sock.bind((bind_address, int(bind_port)))
    if timeout is not None:
        sock.settimeout(timeout)
    return sock


def peer_matches(addr, peer_address, peer_port):
    """The datagram's source is the configured peer (port 0 = any port of that address)."""
    return addr[0] == peer_address and (peer_port == 0 or addr[1] == peer_port)
