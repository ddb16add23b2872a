"""Declarative parameter tables: one table of ``ParamSpec`` per node, from which the node
declares its parameters (``declare_all``) and ``docs/parameters.md`` is generated.

A table is a tuple of specs; the graph-wide parameters (``CONTROL_RATE``, ``CASE``) are specs
defined once here and put into the tables of the nodes that take them. Tables are plain data
(this module imports ROS only inside ``declare_all``), so cores, the batch simulator and the
doc generator read them without a ROS environment.
"""
from dataclasses import dataclass
import math


def _number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default (its type is the parameter's type), a description with the
    unit first, an optional closed range [low, high] for numbers, and whether it is read only
    (read at start only) or may be set at run time (the default, as in ROS)."""
    name: str
    default: object
    description: str
    low: float = None
    high: float = None
    read_only: bool = False

    def __post_init__(self):
        if (self.low is None) != (self.high is None):
            raise ValueError(f'{self.name}: give both low and high, or neither')
        if self.low is not None:
            if not _number(self.default):
                raise ValueError(f'{self.name}: a range needs a numeric default, got '
                                 f'{self.default!r}')
            if not self.low <= self.default <= self.high:
                raise ValueError(f'{self.name}: default {self.default!r} outside '
                                 f'[{self.low!r}, {self.high!r}]')

    def check(self, value):
        """The value if it has the parameter's type and lies in its range; ValueError naming the
        parameter otherwise (what the node's parameter service would refuse)."""
        if isinstance(self.default, bool) or not _number(self.default):
            if not isinstance(value, type(self.default)):
                raise ValueError(f'{self.name}: expected {type(self.default).__name__}, got '
                                 f'{value!r}')
            return value
        if isinstance(self.default, float) and _number(value):
            value = float(value)
        if not isinstance(value, type(self.default)) or not _number(value):
            raise ValueError(f'{self.name}: expected {type(self.default).__name__}, got {value!r}')
        if self.low is not None and not self.low <= value <= self.high:
            raise ValueError(f'{self.name}: {value!r} outside [{self.low:g}, {self.high:g}]')
        return value


CONTROL_RATE = ParamSpec('control_rate_hz', 200.0, 'Hz, rate of the control loop: wrench, '
                         'estimate, controller command and setpoint streams (fixed step '
                         '1 / rate)', 10.0, 2000.0, read_only=True)
CASE = ParamSpec('case', '600L', 'plant case of the run: a name of slosh_model/cases or a YAML '
                 'path', read_only=True)
# one time constant for both places that hold an acceleration command: a held acceleration is a
# velocity ramp, which the slow stroke loop (omega0 / 10) takes back only after a long swing
HOLD_DECAY = ParamSpec('hold_decay_s', 0.05, 's, time constant with which a held acceleration '
                       'command decays to 0 (controller: its output over bad input; bridge: the '
                       "controller's command over steps that got no newer one, from the second)",
                       0.001, 10.0, read_only=True)
SHARED = (CONTROL_RATE, CASE)


def table(*specs):
    """A parameter table; refuses a name given twice."""
    names = [s.name for s in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f'parameter(s) {twice} given twice')
    return tuple(specs)


def spec(table_, name):
    for s in table_:
        if s.name == name:
            return s
    raise KeyError(f'no parameter {name!r} in the table')


def defaults(table_, **overrides):
    """{name: default} of a table, with ``overrides`` (checked: known name, type, range)."""
    values = {s.name: s.default for s in table_}
    for name, value in overrides.items():
        values[name] = spec(table_, name).check(value)
    return values


def declare_all(node, table_):
    """Declare every parameter of the table on an rclpy node (description, range, read_only);
    returns {name: value} as the node got them (defaults, params files, command line)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    out = {}
    for s in table_:
        descriptor = ParameterDescriptor(description=s.description, read_only=s.read_only)
        if s.low is not None and isinstance(s.default, float):
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(s.low), to_value=float(s.high))]
        elif s.low is not None:
            descriptor.integer_range = [
                IntegerRange(from_value=int(s.low), to_value=int(s.high), step=1)]
        out[s.name] = node.declare_parameter(s.name, s.default, descriptor).value
    return out
