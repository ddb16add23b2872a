"""UDP wire protocol between the bench and the rig (documented in docs/wire_protocol.md).

Three fixed-size, little-endian datagrams, packed with ``struct`` (no padding). Each starts with
the common header ``magic (4 bytes) | version (u16) | sequence (u32) | time (float64, s)``:

- ``LCEL`` load-cell sample, rig -> force-sensor driver: time = sample time, six cell forces (N,
  tension positive).
- ``HXSP`` setpoint, command bridge -> rig: time = send time, position (m), velocity (m/s),
  acceleration (m/s^2), source_sample_time (s, sample time of the force data behind it; 0 if none).
- ``HXFB`` feedback, rig -> command bridge: time = rig sample time, position, velocity,
  acceleration, last setpoint sequence received (u32), status (u8: 0 ok, 1 limit, 2 fault).

Times are seconds of the sender's clock (CLOCK_REALTIME = ROS time on the bench).

Decoders accept any bytes-like object and either return a datagram or raise ``DatagramError`` (a
``ValueError``) whose message names the problem: wrong size, magic, version, a non-finite field,
an unknown status. Encoders check the same things unless ``check=False`` (for fault injection:
a simulator that must be able to send a NaN burst).

No rclpy here.
"""
import math
import struct
from dataclasses import dataclass

VERSION = 1
SEQUENCE_MODULUS = 2 ** 32

MAGIC_LOAD_CELL = b'LCEL'
MAGIC_SETPOINT = b'HXSP'
MAGIC_FEEDBACK = b'HXFB'

HEADER = struct.Struct('<4sHId')                 # magic, version, sequence, time
_LOAD_CELL = struct.Struct('<4sHId6d')            # + six cell forces
# + position, velocity, acceleration, source_sample_time
_SETPOINT = struct.Struct('<4sHId4d')
# + position, velocity, acceleration, setpoint_sequence, status
_FEEDBACK = struct.Struct('<4sHId3dIB')

HEADER_SIZE = HEADER.size                        # 18
LOAD_CELL_SIZE = _LOAD_CELL.size                 # 66
SETPOINT_SIZE = _SETPOINT.size                   # 50
FEEDBACK_SIZE = _FEEDBACK.size                   # 47

STATUS_OK = 0
STATUS_LIMIT = 1
STATUS_FAULT = 2
STATUS_VALUES = (STATUS_OK, STATUS_LIMIT, STATUS_FAULT)

N_CELLS = 6


class DatagramError(ValueError):
    """A datagram (or a datagram to be encoded) is malformed; the message names the problem."""


def next_sequence(sequence):
    """The sequence number after ``sequence`` (u32, wraps to 0)."""
    return (int(sequence) + 1) % SEQUENCE_MODULUS


def _check_sequence(kind, value, name='sequence'):
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            as_int = int(value)
        except (TypeError, ValueError, OverflowError):
            raise DatagramError(f'{kind}: {name} {value!r} is not an integer') from None
        if as_int != value:
            raise DatagramError(f'{kind}: {name} {value!r} is not an integer')
        value = as_int
    if not 0 <= value < SEQUENCE_MODULUS:
        raise DatagramError(f'{kind}: {name} {value} is outside u32 [0, 2^32)')
    return value


def _check_finite(kind, **fields):
    for name, value in fields.items():
        if not math.isfinite(value):
            raise DatagramError(f'{kind}: field {name} is not finite ({value!r})')


def _all_finite(values):
    """Fast path: NaN and inf propagate through a sum; only an overflowing sum needs a closer
    look."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


def _as_float(kind, name, value):
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise DatagramError(f'{kind}: field {name} = {value!r} is not a number') from None


def _bytes_of(kind, data, size, magic):
    """Common checks of a received datagram; returns a memoryview of it."""
    try:
        view = memoryview(data).cast('B')
    except TypeError:
        raise DatagramError(f'{kind}: expected a bytes-like object, '
                            f'got {type(data).__name__}') from None
    except ValueError as error:    # non-contiguous buffers and such
        raise DatagramError(f'{kind}: unusable buffer ({error})') from None
    if len(view) != size:
        raise DatagramError(f'{kind}: wrong size {len(view)} bytes, expected {size}')
    got_magic = bytes(view[:4])
    if got_magic != magic:
        raise DatagramError(f'{kind}: wrong magic {got_magic!r}, expected {magic!r}')
    version = int.from_bytes(view[4:6], 'little')
    if version != VERSION:
        raise DatagramError(f'{kind}: unsupported version {version}, expected {VERSION}')
    return view


@dataclass(frozen=True)
class LoadCellDatagram:
    """``LCEL``: one sample of the six load cells (rig -> force-sensor driver)."""
    sequence: int
    time: float                  # s, sample time
    forces: tuple                # six floats, N, tension positive

    KIND = 'LCEL load-cell datagram'

    def __post_init__(self):
        if type(self.forces) is tuple and len(self.forces) == N_CELLS and type(self.time) is float \
                and all(type(f) is float for f in self.forces):
            return                      # as decoded: nothing to convert
        try:
            forces = tuple(float(f) for f in self.forces)
        except (TypeError, ValueError, OverflowError):
            raise DatagramError(f'{self.KIND}: forces must be six numbers, '
                                f'got {self.forces!r}') from None
        if len(forces) != N_CELLS:
            raise DatagramError(f'{self.KIND}: forces must have {N_CELLS} values, '
                                f'got {len(forces)}')
        object.__setattr__(self, 'forces', forces)
        object.__setattr__(self, 'time', _as_float(self.KIND, 'time', self.time))

    def check(self):
        _check_sequence(self.KIND, self.sequence)
        if not _all_finite((self.time,) + self.forces):
            _check_finite(self.KIND, time=self.time,
                          **{f'forces[{i}]': f for i, f in enumerate(self.forces)})
        return self

    def encode(self, check=True):
        if check:
            self.check()
        return _LOAD_CELL.pack(MAGIC_LOAD_CELL, VERSION, int(self.sequence) % SEQUENCE_MODULUS,
                               self.time, *self.forces)

    @classmethod
    def decode(cls, data):
        view = _bytes_of(cls.KIND, data, LOAD_CELL_SIZE, MAGIC_LOAD_CELL)
        _, _, sequence, time, *forces = _LOAD_CELL.unpack(view)
        return cls(sequence, time, tuple(forces)).check()


@dataclass(frozen=True)
class SetpointDatagram:
    """``HXSP``: a consistent setpoint (command bridge -> rig)."""
    sequence: int
    time: float                  # s, send time
    position: float              # m
    velocity: float              # m/s
    acceleration: float          # m/s^2
    source_sample_time: float = 0.0   # s, sample time of the force data behind it (0 if none)

    KIND = 'HXSP setpoint datagram'

    def __post_init__(self):
        for name in ('time', 'position', 'velocity', 'acceleration', 'source_sample_time'):
            object.__setattr__(self, name, _as_float(self.KIND, name, getattr(self, name)))

    def check(self):
        _check_sequence(self.KIND, self.sequence)
        _check_finite(self.KIND, time=self.time, position=self.position, velocity=self.velocity,
                      acceleration=self.acceleration, source_sample_time=self.source_sample_time)
        return self

    def encode(self, check=True):
        if check:
            self.check()
        return _SETPOINT.pack(MAGIC_SETPOINT, VERSION, int(self.sequence) % SEQUENCE_MODULUS,
                              self.time, self.position, self.velocity, self.acceleration,
                              self.source_sample_time)

    @classmethod
    def decode(cls, data):
        view = _bytes_of(cls.KIND, data, SETPOINT_SIZE, MAGIC_SETPOINT)
        _, _, sequence, time, position, velocity, acceleration, source = _SETPOINT.unpack(view)
        return cls(sequence, time, position, velocity, acceleration, source).check()


@dataclass(frozen=True)
class FeedbackDatagram:
    """``HXFB``: measured hexapod state (rig -> command bridge)."""
    sequence: int
    time: float                  # s, rig sample time
    position: float              # m
    velocity: float              # m/s
    acceleration: float          # m/s^2
    setpoint_sequence: int       # last setpoint sequence the rig received
    status: int = STATUS_OK      # STATUS_OK / STATUS_LIMIT / STATUS_FAULT

    KIND = 'HXFB feedback datagram'

    def __post_init__(self):
        if (type(self.time) is float and type(self.position) is float
                and type(self.velocity) is float and type(self.acceleration) is float):
            return                      # as decoded: nothing to convert (the bridge reads 1 kHz)
        for name in ('time', 'position', 'velocity', 'acceleration'):
            object.__setattr__(self, name, _as_float(self.KIND, name, getattr(self, name)))

    def check(self):
        _check_sequence(self.KIND, self.sequence)
        _check_sequence(self.KIND, self.setpoint_sequence, 'setpoint_sequence')
        if not _all_finite((self.time, self.position, self.velocity, self.acceleration)):
            _check_finite(self.KIND, time=self.time, position=self.position, velocity=self.velocity,
                          acceleration=self.acceleration)
        if self.status not in STATUS_VALUES:
            raise DatagramError(f'{self.KIND}: unknown status {self.status!r}, '
                                f'expected one of {STATUS_VALUES}')
        return self

    def encode(self, check=True):
        if check:
            self.check()
        return _FEEDBACK.pack(MAGIC_FEEDBACK, VERSION, int(self.sequence) % SEQUENCE_MODULUS,
                              self.time, self.position, self.velocity, self.acceleration,
                              int(self.setpoint_sequence) % SEQUENCE_MODULUS,
                              int(self.status) & 0xFF)

    @classmethod
    def decode(cls, data):
        view = _bytes_of(cls.KIND, data, FEEDBACK_SIZE, MAGIC_FEEDBACK)
        (_, _, sequence, time, position, velocity, acceleration, sp_seq,
         status) = _FEEDBACK.unpack(view)
        return cls(sequence, time, position, velocity, acceleration, sp_seq, status).check()


# Function forms -----------------------------------------------------------------------------

def encode_load_cell(sequence, time, forces, check=True):
    return LoadCellDatagram(sequence, time, forces).encode(check=check)


def decode_load_cell(data):
    return LoadCellDatagram.decode(data)


def encode_setpoint(sequence, time, position, velocity, acceleration, source_sample_time=0.0,
                    check=True):
    return SetpointDatagram(sequence, time, position, velocity, acceleration,
                            source_sample_time).encode(check=check)


def decode_setpoint(data):
    return SetpointDatagram.decode(data)


def encode_feedback(sequence, time, position, velocity, acceleration, setpoint_sequence,
                    status=STATUS_OK, check=True):
    return FeedbackDatagram(sequence, time, position, velocity, acceleration, setpoint_sequence,
                            status).encode(check=check)


def decode_feedback(data):
    return FeedbackDatagram.decode(data)


_BY_MAGIC = {MAGIC_LOAD_CELL: LoadCellDatagram, MAGIC_SETPOINT: SetpointDatagram,
             MAGIC_FEEDBACK: FeedbackDatagram}


def decode(data):
    """Decode any of the three datagrams by its magic; DatagramError otherwise."""
    try:
        head = bytes(memoryview(data).cast('B')[:4])
    except (TypeError, ValueError):
        raise DatagramError(f'datagram: expected a bytes-like object, '
                            f'got {type(data).__name__}') from None
    cls = _BY_MAGIC.get(head)
    if cls is None:
        raise DatagramError(f'datagram: unknown magic {head!r}, expected one of '
                            f'{", ".join(repr(m) for m in _BY_MAGIC)}')
    return cls.decode(data)


class SequenceTracker:
    """Classifies the sequence numbers of one stream (u32, wrapping).

    ``update(seq)`` returns ``'first'``, ``'next'`` (exactly the successor), ``'gap'`` (newer,
    skipping some: ``lost`` grows by the number skipped), ``'duplicate'`` (equal to the newest) or
    ``'old'`` (older than the newest: out of order). Callers accept 'first', 'next', 'gap' and drop
    the rest. A jump backwards by more than ``reset_window`` is taken as a sender restart
    (``'restart'``, accepted, counted in ``restarts``) so a rebooted rig is not locked out forever.
    """

    HALF = SEQUENCE_MODULUS // 2
    ACCEPTED = ('first', 'next', 'gap', 'restart')

    def __init__(self, reset_window=1000):
        self.reset_window = int(reset_window)
        self.last = None
        self.received = 0      # accepted
        self.lost = 0          # sequence numbers skipped
        self.gaps = 0          # number of gap events
        self.duplicates = 0
        self.out_of_order = 0
        self.restarts = 0

    def update(self, sequence):
        sequence = int(sequence) % SEQUENCE_MODULUS
        if self.last is None:
            result = 'first'
        else:
            ahead = (sequence - self.last) % SEQUENCE_MODULUS
            if ahead == 0:
                self.duplicates += 1
                return 'duplicate'
            if ahead < self.HALF:
                if ahead == 1:
                    result = 'next'
                else:
                    result = 'gap'
                    self.gaps += 1
                    self.lost += ahead - 1
            else:
                behind = SEQUENCE_MODULUS - ahead
                if behind <= self.reset_window:
                    self.out_of_order += 1
                    return 'old'
                result = 'restart'
                self.restarts += 1
        self.last = sequence
        self.received += 1
        return result

    def accept(self, sequence):
        """True if ``sequence`` is new (first, next, gap or restart)."""
        return self.update(sequence) in self.ACCEPTED

    def counters(self):
        return dict(received=self.received, lost=self.lost, gaps=self.gaps,
                    duplicates=self.duplicates, out_of_order=self.out_of_order,
                    restarts=self.restarts)
