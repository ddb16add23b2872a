"""Parameter declaration with descriptors and ranges, and the graph-wide parameters."""
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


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
