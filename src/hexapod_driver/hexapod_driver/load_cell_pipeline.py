"""Core of the force-sensor driver: LCEL datagrams in, block-averaged cell forces and wrench out.

Per datagram: peer check, decode (wire.DatagramError -> dropped, counted), sequence check
(duplicates and out-of-order dropped, gaps counted), range check of the cell forces, tare
(offsets subtracted; a tare request averages the next N raw samples), optional first-order
low-pass at the sample rate, box-car block average of ``block_size`` samples (without the
low-pass the offsets are subtracted from the block mean: a tare completing inside a block applies
to the whole block). Blocks are aligned on the sender's sequence counter (a block starts with a
sequence number divisible by ``block_size``; samples before such a start are skipped, counted in
``unaligned``), so which samples make a block does not depend on when the driver started. When
a block is complete, ``feed`` returns a ``Block`` stamped with the sample time of its newest sample.

Thread-safe between one feeding thread and callers of ``request_tare``/``counters``. No rclpy here.
"""
import threading
from dataclasses import dataclass

import numpy as np

from hexapod_driver import wire
from hexapod_driver.filters import BlockAverager, FirstOrderLowPass
from slosh_common import topics
from slosh_common.params import CASE, CONTROL_RATE, ParamSpec, table

MAX_TIME = 2.0 ** 31      # s; sample times must fit builtin_interfaces/Time

# the force-sensor node's parameters
PARAMETERS = table(
    CONTROL_RATE, CASE,
    ParamSpec('autostart', False, 'configure and activate at start (false: publish nothing '
              'until activated via change_state)', read_only=True),
    ParamSpec('sample_rate_hz', 1000.0, 'Hz, load-cell sample rate of the amplifier', 10.0,
              100000.0, read_only=True),
    ParamSpec('bind_address', '127.0.0.1', 'local address to receive LCEL datagrams on',
              read_only=True),
    ParamSpec('bind_port', 25001, 'local UDP port for LCEL datagrams', 1, 65535, read_only=True),
    ParamSpec('peer_address', '127.0.0.1', 'only datagrams from this address are accepted',
              read_only=True),
    ParamSpec('peer_port', 0, 'only datagrams from this source port (0 = any port of the peer)',
              0, 65535, read_only=True),
    ParamSpec('geometry_file', '', 'load-cell geometry YAML (empty: the package default)',
              read_only=True),
    ParamSpec('lowpass_cutoff_hz', 0.0, 'Hz, first-order low-pass on the cell forces at the '
              'sample rate before block averaging (0 = off)', 0.0, 10000.0, read_only=True),
    ParamSpec('tare_samples', 500, 'samples averaged by a tare', 1, 1000000),
    ParamSpec('tare_on_start', False, 'tare on the first tare_samples samples after start',
              read_only=True),
    ParamSpec('max_cell_force', 1.0e5, 'N, samples with a larger cell force are dropped', 1.0,
              1.0e9, read_only=True),
    ParamSpec('frame_id', topics.LOAD_CELL_FRAME, 'frame of the wrench and cell samples',
              read_only=True),
    ParamSpec('publish_cells', True, 'publish block-averaged cell samples on '
              f'{topics.LOAD_CELLS.name}'),
    ParamSpec('stale_after', 0.1, 's without samples before diagnostics warn', 0.001, 60.0),
    ParamSpec('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
              read_only=True),
)


@dataclass(frozen=True)
class Block:
    time: float              # s, sample time of the newest sample in the block
    sequence: int            # its sequence number
    forces: np.ndarray       # (6,) N, mean after tare (and low-pass)
    raw_forces: np.ndarray   # (6,) N, mean as received
    wrench: np.ndarray       # (6,) Fx, Fy, Fz (N), Mx, My, Mz (N m) of the platform on the tank
    samples: int


def block_size_for(sample_rate_hz, control_rate_hz):
    """Samples per published block; the rates must divide (1000 / 200 = 5)."""
    ratio = sample_rate_hz / control_rate_hz
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * ratio:
        raise ValueError(f'sample rate {sample_rate_hz} Hz is not an integer multiple of the '
                         f'control rate {control_rate_hz} Hz')
    return n


class LoadCellPipeline:
    def __init__(self, geometry, block_size, sample_dt, lowpass_cutoff_hz=0.0, max_cell_force=1e6,
                 peer=None):
        """``peer``: (address, port) accepted as source (port 0 = any), None = accept any."""
        self.geometry = geometry
        self.block_size = int(block_size)
        self.sample_dt = float(sample_dt)
        self.max_cell_force = float(max_cell_force)
        self.peer = peer
        self.lowpass = (FirstOrderLowPass(sample_dt, cutoff_hz=lowpass_cutoff_hz)
                        if lowpass_cutoff_hz and lowpass_cutoff_hz > 0 else None)
        self.tracker = wire.SequenceTracker()
        self._forces = BlockAverager(self.block_size)
        self._raw = BlockAverager(self.block_size)
        self._lock = threading.Lock()
        self.offsets = np.zeros(wire.N_CELLS)
        self._tare_needed = 0
        self._tare_sum = np.zeros(wire.N_CELLS)
        self._tare_count = 0
        self._tare_done = threading.Event()
        self._tare_done.set()
        self.accepted = 0
        self.dropped_peer = 0
        self.dropped_malformed = 0
        self.dropped_sequence = 0
        self.dropped_range = 0
        self.blocks = 0
        self.unaligned = 0
        self.last_error = ''
        self.last_sample_time = None

    # ---- tare ---------------------------------------------------------------------------
    def request_tare(self, samples):
        """Start a tare over the next ``samples`` accepted samples; returns the Event set when
        done."""
        with self._lock:
            self._tare_needed = max(1, int(samples))
            self._tare_sum = np.zeros(wire.N_CELLS)
            self._tare_count = 0
            self._tare_done.clear()
            return self._tare_done

    def cancel_tare(self):
        with self._lock:
            self._tare_needed = 0
            self._tare_done.set()

    def set_offsets(self, offsets):
        offsets = np.asarray(offsets, dtype=float)
        if offsets.shape != (wire.N_CELLS,) or not np.all(np.isfinite(offsets)):
            raise ValueError(f'tare offsets must be six finite numbers, got {offsets!r}')
        with self._lock:
            self.offsets = offsets.copy()
        if self.lowpass is not None:
            self.lowpass.reset()

    # ---- samples ------------------------------------------------------------------------
    def _drop(self, counter, message):
        setattr(self, counter, getattr(self, counter) + 1)
        self.last_error = message
        return None

    def feed(self, data, addr=None):
        """One received datagram; returns a Block when it completes one, else None."""
        if self.peer is not None and addr is not None:
            address, port = self.peer
            if addr[0] != address or (port and addr[1] != port):
                return self._drop('dropped_peer', f'datagram from {addr[0]}:{addr[1]}, not the '
                                                  f'peer {address}:{port or "*"}')
        try:
            sample = wire.decode_load_cell(data)
        except wire.DatagramError as error:
            return self._drop('dropped_malformed', str(error))
        if not (0.0 <= sample.time < MAX_TIME):
            return self._drop('dropped_malformed', f'sample time {sample.time!r} out of range')
        raw = sample.forces
        biggest = max(map(abs, raw))
        if biggest > self.max_cell_force:
            return self._drop('dropped_range', f'cell force {biggest:.6g} N beyond '
                                               f'{self.max_cell_force:.6g} N')
        verdict = self.tracker.update(sample.sequence)
        if verdict not in wire.SequenceTracker.ACCEPTED:
            return self._drop('dropped_sequence', f'{verdict} sequence {sample.sequence} '
                                                  f'(newest {self.tracker.last})')
        self.accepted += 1
        self.last_sample_time = sample.time
        if self._tare_needed:
            self._tare_step(raw)
        if self._raw.count == 0 and sample.sequence % self.block_size:
            self.unaligned += 1               # not a block start: wait for the next one
            return None
        raw_mean = self._raw.push(raw)
        if self.lowpass is not None:
            mean = self._forces.push(self.lowpass.step(np.subtract(raw, self.offsets)))
        else:
            mean = None if raw_mean is None else raw_mean - self.offsets
        if mean is None:
            return None
        self.blocks += 1
        return Block(sample.time, sample.sequence, mean, raw_mean, self.geometry.wrench(mean),
                     self.block_size)

    def _tare_step(self, raw):
        with self._lock:
            if not self._tare_needed:
                return
            self._tare_sum += raw
            self._tare_count += 1
            if self._tare_count >= self._tare_needed:
                self.offsets = self._tare_sum / self._tare_count
                self._tare_needed = 0
                if self.lowpass is not None:
                    self.lowpass.reset()
                self._tare_done.set()

    def counters(self):
        c = dict(accepted=self.accepted, blocks=self.blocks, dropped_peer=self.dropped_peer,
                 dropped_malformed=self.dropped_malformed, dropped_sequence=self.dropped_sequence,
                 dropped_range=self.dropped_range, unaligned=self.unaligned)
        c.update({f'sequence_{k}': v for k, v in self.tracker.counters().items()})
        return c

    @property
    def dropped(self):
        return (self.dropped_peer + self.dropped_malformed + self.dropped_sequence
                + self.dropped_range)


def tare_wrench_text(geometry, offsets):
    w = geometry.wrench(offsets)
    return ('offsets [' + ', '.join(f'{o:.3f}' for o in offsets) + '] N; wrench removed '
            f'F=({w[0]:.3f}, {w[1]:.3f}, {w[2]:.3f}) N M=({w[3]:.3f}, {w[4]:.3f}, {w[5]:.3f}) N m')
