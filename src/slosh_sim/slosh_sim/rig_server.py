"""The simulated rig at the wire: UDP in (HXSP setpoints), UDP out (LCEL load cells, HXFB
feedback), a real-time 1 kHz loop around the pure ``rig.Rig`` core. No rclpy here: the node
(``rig_sim_node``) declares parameters, runs ``RigServer.run`` in a thread and publishes what
``take_snapshot()`` (each tick's sample at most once: truth stamps strictly increase) and
``counters()`` give.

The loop keeps an absolute schedule on the monotonic clock (tick k at T_k = t0 + k dt). Between
ticks it waits in ``select`` on the setpoint socket with the time left to the next tick as
timeout, so it sleeps, wakes on a datagram, and never spins. Arrival times are the kernel's
receive timestamps (``SO_TIMESTAMPNS``, CLOCK_REALTIME = ``time.time()``, the wire's clock) where
Linux offers them, else ``time.time()`` when read; so a thread the OS did not schedule for a
while still measures true arrival times and latencies. A tick applies the setpoints that
arrived up to T_k (each at its own arrival time, valid at its own send time ``time``: the drive
runs the stamped trajectory, so arrival jitter does not shift it), steps the rig, sends one LCEL
datagram (sample time = ``time.time()`` of T_k, i.e. the wall clock at the scheduled sample
instant, and its own sequence counter) and, every ``feedback_every`` ticks, one HXFB datagram.
A late wake-up reads the clock, then drains the socket (so every setpoint that arrived by then
is queued) and runs the missed ticks back to back, each applying the setpoints that arrived by
its own T_k: the drive gets the stream as if the loop had been on time, and the sample stream
stays gap free. More than ``max_lag_s`` behind, the schedule restarts from now (counted in
``overruns``; the stream then has a gap).

Every accepted setpoint (right peer, valid datagram, new sequence number) is checked against the
command bridge's limits the simulator is told (``setpoint_limits``) and counted in
``limit_violations`` if any of |x|, |v|, |a| exceeds them; its loop latency is arrival time -
``source_sample_time``, counted only when that is set and differs from the previous setpoint's
(the bridge's watchdog steps repeat the last controller stamp: their age is not a loop latency).
In simulated time the stamps are simulated, so the arrival is the rig's simulated time then:
the latency is how far behind the simulation the answer is (the wall seconds the rig waited for
it are the lockstep counters').

Fault injection (``set_fault``, switchable at run time; the counters above stay exact, they are
the referee of the fault campaign):
- ``nan_burst``: for the given seconds from now the LCEL datagrams carry NaN cell forces (encoded
  unchecked, as a broken amplifier would send them);
- ``frozen_sensor``: the LCEL datagrams repeat the cell forces of the last sample before the
  fault (sequence and sample time still advance);
- ``feedback_loss``: no HXFB datagrams.
A tick that runs more than one period after its scheduled instant counts as a deadline miss.

Simulated time (``lockstep_period_ticks`` > 0, ``run_lockstep``): the rig's tick count is the
clock (sim time = ``sim_epoch_s`` + ticks * dt, in the LCEL and HXFB stamps and the node's
/clock), and the loop advances only as the graph answers (``lockstep.Lockstep``): a setpoint acts
at once at the present rig time, valid at its stamp; one whose ``source_sample_time`` is a block
end answers that block. Faults are then scheduled on the simulated clock.
"""
from collections import deque
from dataclasses import dataclass
import json
import platform
import queue
import resource
import select
import socket
import struct
import sys
import time

from hexapod_driver import wire
from slosh_sim.drive import DriveLimits
from slosh_sim.lockstep import Lockstep

LIMIT_TOLERANCE = 1e-9      # relative: a setpoint exactly at the limit is not a violation
# SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) of asm-generic Linux (x86_64, aarch64); Python does not name it
_SO_TIMESTAMPNS = getattr(socket, 'SO_TIMESTAMPNS', 35)
_KERNEL_STAMPS = sys.platform.startswith('linux') and platform.machine() in ('x86_64', 'aarch64')
_TIMESPEC = struct.Struct('@qq')
# SO_RXQ_OVFL: the kernel reports, with each datagram, how many it dropped on this socket (full
# receive buffer) - a flood's losses are counted too, not only what reached the decoder
_SO_RXQ_OVFL = getattr(socket, 'SO_RXQ_OVFL', 40)
_U32 = struct.Struct('@I')
_WAIVE = object()           # the source queue's marker of a waived block (``waive_block``)
_ANCILLARY = socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)
FAULTS = ('nan_burst', 'frozen_sensor', 'feedback_loss')
MAX_FAULT_S = 1.0e6         # s, longest fault ("until further notice")
_NAN_CELLS = (float('nan'),) * wire.N_CELLS


@dataclass(frozen=True)
class ServerConfig:
    load_cell_address: tuple = ('127.0.0.1', 25001)   # where LCEL goes (force-sensor driver)
    setpoint_address: tuple = ('127.0.0.1', 25002)    # where the rig listens for HXSP
    setpoint_peer: str = '127.0.0.1'                  # only setpoints from this host are taken
    setpoint_peer_port: int = 0                       # and this source port (0: any)
    feedback_address: tuple = ('127.0.0.1', 25003)    # where HXFB goes (command bridge)
    feedback_every: int = 1                           # ticks per HXFB datagram
    setpoint_limits: DriveLimits = DriveLimits(stroke=0.045, velocity=0.35, acceleration=3.0)
    max_lag_s: float = 0.5                            # s behind schedule before a restart
    lockstep_period_ticks: int = 0                    # simulated time: ticks per control period
                                                      # (0: real time on the wall clock)
    lockstep_timeout_s: float = 1.0                   # s (wall) to wait for an answer
    lockstep_source_window_ticks: int = 0             # paced sources' window (0: not paced)
    sim_epoch_s: float = 1.0                          # s, simulated time of rig tick 0


class RigServer:
    def __init__(self, rig, config=ServerConfig()):
        self.rig = rig
        self.config = config
        self.dt = rig.config.dt
        self.tracker = wire.SequenceTracker()
        self._inbox = deque()                # (arrival wall, arrival monotonic, datagram)
        self.latencies = []                  # [arrival wall time, latency s]
        self._last_source_time = None        # source_sample_time of the previous setpoint
        self.repeated_source_time = 0        # setpoints whose source time was not new
        self.deadline_misses = 0             # ticks run more than one period late
        self.fault_until = {name: 0.0 for name in FAULTS}   # end time of each fault
        self.fault_from = {name: 0.0 for name in FAULTS}    # start time of each fault
        self.fault_ticks = {name: 0 for name in FAULTS}     # ticks the fault acted on
        self.faults_started = {name: 0 for name in FAULTS}
        self._frozen_cells = None
        self._last_cells = None
        self.setpoints_received = 0
        self.limit_violations = 0
        self.violations_by_axis = {'stroke': 0, 'velocity': 0, 'acceleration': 0}
        self.worst_setpoint = {'stroke': 0.0, 'velocity': 0.0, 'acceleration': 0.0}
        self.rig_limit_setpoints = 0         # setpoints outside the rig's own limits
        self.bad_datagrams = 0
        self.kernel_dropped = 0              # datagrams the kernel dropped (receive buffer full)
        self.foreign_datagrams = 0
        self.dropped_sequence = 0
        self.send_errors = 0
        self.last_setpoint_sequence = 0
        self.load_cell_sequence = 0
        self.feedback_sequence = 0
        self.ticks = 0
        self.overruns = 0
        self.max_late_s = 0.0
        self.last_error = ''
        self.status = wire.STATUS_OK
        self._limited_since_feedback = False
        self._rig_limit_since_feedback = False
        self.snapshot_value = None           # (wall time, RigSample) of the newest step
        self._taken_stamp = None             # wall time of the newest snapshot taken
        self.thread_cpu_s = 0.0
        self.sock_in = None
        self.sock_out = None
        self.kernel_stamps = False
        # simulated time (lockstep): the rig's tick count is the clock, sim time = epoch + t
        self.lockstep = (Lockstep(config.lockstep_period_ticks, config.lockstep_timeout_s,
                                  config.lockstep_source_window_ticks)
                         if config.lockstep_period_ticks else None)
        # paced sources' stamps come from another thread (the node's executor): queued, and a
        # byte on the wake socket ends a wait in select
        self._source_queue = queue.SimpleQueue()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.epoch = float(config.sim_epoch_s)
        self.on_tick = None                  # lockstep: called with (sim time, RigSample) per tick
        self.on_wait = None                  # lockstep: called with the wall s waited so far
        self.sim_wall_s = 0.0                # lockstep: wall seconds the loop ran
        self.answer_results = {}

    @property
    def sim_time(self):
        """s, simulated time of the newest tick (lockstep)."""
        return self.epoch + self.rig.steps * self.dt

    def _fault_clock(self):
        """The clock faults are scheduled on: simulated time in lockstep, else monotonic."""
        return self.sim_time if self.lockstep is not None else time.monotonic()

    # --- sockets --------------------------------------------------------------------------------
    def open(self):
        self.sock_in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_in.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock_in.bind(tuple(self.config.setpoint_address))
        self.sock_in.setblocking(False)
        self.kernel_stamps = False
        if _KERNEL_STAMPS:
            try:
                self.sock_in.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                pass
            try:
                self.sock_in.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
            except OSError:
                pass
        self.sock_out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_out.setblocking(False)
        return self

    def source_command(self, name, stamp_s):
        """Simulated time, any thread: the paced source ``name`` sent a command stamped
        ``stamp_s`` (s, simulated time)."""
        self._source_queue.put((name, stamp_s))
        try:
            self._wake_w.send(b'\0')
        except (BlockingIOError, OSError):
            pass       # a full wake socket already wakes the loop

    def waive_block(self, stamp_s):
        """Simulated time, any thread: the block whose sample time is ``stamp_s`` will not be
        answered (the fault injector dropped its wrench; ``Lockstep.waive``)."""
        self.source_command(_WAIVE, stamp_s)

    def _drain_sources(self):
        while True:
            try:
                name, stamp = self._source_queue.get_nowait()
            except queue.Empty:
                break
            if name is _WAIVE:
                self._to_block(stamp, self.lockstep.waive, 'waive_')
                continue
            self.lockstep.source(name, (stamp - self.epoch) / self.dt + 1e-6)
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def close(self):
        for sock in (self._wake_r, self._wake_w):
            sock.close()
        for sock in (self.sock_in, self.sock_out):
            if sock is not None:
                sock.close()
        self.sock_in = self.sock_out = None

    # --- setpoints ------------------------------------------------------------------------------
    def receive(self, data, address, arrival_wall, arrival_mono=None):
        """One received datagram: peer check, decode, sequence, queued for the next tick."""
        host, port = address[0], address[1]
        cfg = self.config
        if host != cfg.setpoint_peer or (cfg.setpoint_peer_port and port != cfg.setpoint_peer_port):
            self.foreign_datagrams += 1
            return None
        try:
            sp = wire.decode_setpoint(data)
        except wire.DatagramError as err:
            self.bad_datagrams += 1
            self.last_error = str(err)
            return None
        if not self.tracker.accept(sp.sequence):
            self.dropped_sequence += 1
            return None
        self.setpoints_received += 1
        self.last_setpoint_sequence = sp.sequence
        self._check_limits(sp)
        if sp.source_sample_time > 0.0:
            if sp.source_sample_time != self._last_source_time:
                now = self.sim_time if self.lockstep is not None else arrival_wall
                self.latencies.append([arrival_wall, now - sp.source_sample_time])
            else:
                self.repeated_source_time += 1
        self._last_source_time = sp.source_sample_time
        if self.lockstep is not None:
            self._apply_lockstep(sp)
            return sp
        self._inbox.append((arrival_wall, arrival_mono, sp))
        return sp

    def _apply_lockstep(self, sp):
        """Simulated time: a setpoint acts at once, at the present rig time (the rig waits for
        it), valid at its stamp (the sender's clock is the simulated clock; taken to the
        microsecond, so the trajectory does not depend on rounding in the sender's grid); if
        it carries the sample time of a block end, it answers that block."""
        rig = self.rig
        stamp = round((sp.time - self.epoch) * 1e6) * 1e-6
        rig.setpoint(sp.position, sp.velocity, sp.acceleration, at=rig.time, stamp=stamp,
                     sequence=sp.sequence)
        if sp.source_sample_time > 0.0:
            self._to_block(sp.source_sample_time, self.lockstep.answer)

    def _to_block(self, sample_time, take, prefix=''):
        """Hand the block ending at ``sample_time`` (s) to ``take`` (the lockstep's answer or
        waive), counting the result under ``prefix``; a time off the tick grid is counted, not
        taken."""
        ticks = (sample_time - self.epoch) / self.dt
        block = int(round(ticks))
        if abs(ticks - block) > 1e-3:
            result = 'off_grid'
            self.lockstep.off_grid += 1
        else:
            result = take(block, time.monotonic())
        key = prefix + result
        self.answer_results[key] = self.answer_results.get(key, 0) + 1

    def _check_limits(self, sp):
        violated = False
        rig_limits = self.rig.config.limits
        outside_rig = False
        for axis, value in (('stroke', sp.position), ('velocity', sp.velocity),
                            ('acceleration', sp.acceleration)):
            magnitude = abs(value)
            self.worst_setpoint[axis] = max(self.worst_setpoint[axis], magnitude)
            if magnitude > getattr(self.config.setpoint_limits, axis) * (1 + LIMIT_TOLERANCE):
                self.violations_by_axis[axis] += 1
                violated = True
            if magnitude > getattr(rig_limits, axis) * (1 + LIMIT_TOLERANCE):
                outside_rig = True
        if violated:
            self.limit_violations += 1
        if outside_rig:
            self.rig_limit_setpoints += 1
            self._rig_limit_since_feedback = True

    # --- fault injection -------------------------------------------------------------------------
    def set_fault(self, name, duration_s, now_mono=None, start=None):
        """Start fault ``name`` (one of FAULTS) for ``duration_s`` seconds from now (or from
        ``start``, on the faults' clock, if that is later: a fault scheduled in simulated time
        acts from that very tick); 0 ends it. ValueError for an unknown name or a duration
        outside [0, MAX_FAULT_S]."""
        if name not in FAULTS:
            raise ValueError(f'unknown fault {name!r}; known: {", ".join(FAULTS)}')
        try:
            duration = float(duration_s)
        except (TypeError, ValueError):
            raise ValueError(f'fault {name}: duration {duration_s!r} is not a number') from None
        if not 0.0 <= duration <= MAX_FAULT_S:     # also refuses NaN
            raise ValueError(f'fault {name}: duration must be in [0, {MAX_FAULT_S:g}] s, got '
                             f'{duration_s!r}')
        now = self._fault_clock() if now_mono is None else now_mono
        begin = now if start is None or start <= now else float(start)
        if duration > 0.0:
            if name == 'frozen_sensor' and not self.fault_active(name, now) and begin == now:
                self._frozen_cells = self._last_cells
            elif name == 'frozen_sensor' and begin > now:
                self._frozen_cells = None          # the cells of the tick before it starts
            self.faults_started[name] += 1
        self.fault_from[name] = begin if duration > 0.0 else 0.0
        self.fault_until[name] = begin + duration if duration > 0.0 else 0.0

    def fault_active(self, name, now_mono=None):
        now = self._fault_clock() if now_mono is None else now_mono
        return self.fault_from[name] <= now < self.fault_until[name]

    def active_faults(self, now_mono=None):
        """{name: seconds left} of the faults acting now."""
        now = self._fault_clock() if now_mono is None else now_mono
        return {n: until - now for n, until in self.fault_until.items()
                if self.fault_from[n] <= now < until}

    def _apply_inbox(self, scheduled_mono):
        """Setpoints that arrived up to the end of this step (T_k), each at its arrival (rig time
        at the step's start is T_k - dt; a setpoint applied later than the step it arrived in
        keeps its true arrival, in the past of the drive) and valid at its send time ``time``
        (same clock as the arrival: the rig time of the stamp is arrival - (arrival wall time -
        ``time``)); the drive checks the stamp's plausibility and the sequence. The arrival is
        not clamped into the step: the stamp is derived from it, so a clamped arrival moved the
        stamp too, and the drive played the setpoint that much later, off its trajectory."""
        rig, dt = self.rig, self.dt
        inbox = self._inbox
        while inbox and (inbox[0][1] is None or inbox[0][1] <= scheduled_mono):
            arrival_wall, arrival_mono, sp = inbox.popleft()
            offset = 0.0 if arrival_mono is None else arrival_mono - (scheduled_mono - dt)
            at = rig.time + offset
            rig.setpoint(sp.position, sp.velocity, sp.acceleration, at=at,
                         stamp=at - (arrival_wall - sp.time), sequence=sp.sequence)

    # --- one tick -------------------------------------------------------------------------------
    def tick(self, scheduled_mono=None):
        """Step the rig to the scheduled instant T_k (monotonic clock; default now): apply the
        setpoints that arrived by then, step, send LCEL (and HXFB when due)."""
        now_mono = time.monotonic()
        scheduled_mono = now_mono if scheduled_mono is None else scheduled_mono
        self._apply_inbox(scheduled_mono)
        sample = self.rig.step()
        stamp = time.time() - max(time.monotonic() - scheduled_mono, 0.0)   # wall time of T_k
        return self._emit(sample, stamp, scheduled_mono)

    def _emit(self, sample, stamp, fault_now):
        """After a rig step: LCEL (with the active faults at ``fault_now``, on the faults'
        clock), HXFB when due, the snapshot."""
        scheduled_mono = fault_now
        self.ticks += 1
        self._limited_since_feedback |= sample.drive_limited
        cells = sample.cells
        check = True
        if self.fault_until['nan_burst'] and self.fault_active('nan_burst', scheduled_mono):
            cells, check = _NAN_CELLS, False
            self.fault_ticks['nan_burst'] += 1
        elif self.fault_until['frozen_sensor'] and self.fault_active('frozen_sensor',
                                                                     scheduled_mono):
            if self._frozen_cells is None:
                self._frozen_cells = tuple(cells)
            cells = self._frozen_cells
            self.fault_ticks['frozen_sensor'] += 1
        else:
            self._last_cells = tuple(cells)
        self._send(wire.encode_load_cell(self.load_cell_sequence, stamp, cells, check=check),
                   self.config.load_cell_address)
        self.load_cell_sequence = wire.next_sequence(self.load_cell_sequence)
        feedback_lost = (self.fault_until['feedback_loss']
                         and self.fault_active('feedback_loss', scheduled_mono))
        if feedback_lost and self.ticks % self.config.feedback_every == 0:
            self.fault_ticks['feedback_loss'] += 1
        elif self.ticks % self.config.feedback_every == 0:
            if sample.drive_faulted:
                self.status = wire.STATUS_FAULT
            elif self._limited_since_feedback or self._rig_limit_since_feedback:
                self.status = wire.STATUS_LIMIT
            else:
                self.status = wire.STATUS_OK
            self._limited_since_feedback = self._rig_limit_since_feedback = False
            self._send(wire.encode_feedback(self.feedback_sequence, stamp, sample.position,
                                            sample.velocity, sample.acceleration,
                                            self.last_setpoint_sequence, self.status),
                       self.config.feedback_address)
            self.feedback_sequence = wire.next_sequence(self.feedback_sequence)
        self.snapshot_value = (stamp, sample)
        return sample

    def _send(self, data, address):
        if self.sock_out is None:
            return
        try:
            self.sock_out.sendto(data, tuple(address))
        except OSError as err:
            self.send_errors += 1
            self.last_error = f'send to {address}: {err}'

    def _drain(self):
        while True:
            try:
                data, ancillary, _, address = self.sock_in.recvmsg(2048, _ANCILLARY)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:
                self.last_error = f'receive: {err}'
                return
            wall, mono = time.time(), time.monotonic()
            arrival = wall
            for level, kind, payload in ancillary:
                if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(payload) >= 4:
                    self.kernel_dropped = _U32.unpack_from(payload)[0]    # cumulative
                    continue
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= 16:
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    kernel = sec + nsec * 1e-9
                    if 0.0 <= wall - kernel < 10.0:      # sane: the kernel stamp is the arrival
                        arrival = kernel
            self.receive(data, address, arrival, mono - (wall - arrival))

    # --- the real-time loop ---------------------------------------------------------------------
    def run(self, stop_event):
        """Run until ``stop_event`` is set (call from a dedicated thread)."""
        dt = self.dt
        cpu0 = time.thread_time()
        next_tick = time.monotonic() + dt
        sock = self.sock_in
        while not stop_event.is_set():
            wait = next_tick - time.monotonic()
            if wait > 0:
                ready, _, _ = select.select([sock], [], [], wait)
                if ready:
                    self._drain()
                continue
            # now first, then drain: every setpoint that arrived by now is in the inbox before
            # the ticks up to now run (draining first, a thread that lost the CPU between the
            # drain and reading the clock ran the ticks of that pause without the setpoints
            # that arrived in it, and applied them a burst late)
            now = time.monotonic()
            self._drain()
            late = now - next_tick
            if late > self.config.max_lag_s:
                self.overruns += 1
                self.max_late_s = max(self.max_late_s, late)
                next_tick = now
            self.max_late_s = max(self.max_late_s, late)
            while next_tick <= now:
                if now - next_tick > dt:
                    self.deadline_misses += 1
                self.tick(next_tick)
                next_tick += dt
            self.thread_cpu_s = time.thread_time() - cpu0

    def tick_lockstep(self):
        """Simulated time: one rig step; LCEL stamped with the simulated time of the tick."""
        sample = self.rig.step()
        t = self.sim_time
        self.lockstep.ticked(self.rig.steps)
        self._emit(sample, t, t)
        if self.on_tick is not None:
            self.on_tick(t, sample)
        return sample

    def run_lockstep(self, stop_event):
        """Simulated time, until ``stop_event`` is set: tick as fast as the loop answers
        (``lockstep.Lockstep``); unlocked (before the first answer, after a time-out) at the
        wall clock's pace. Never spins: a blocked wait sleeps in ``select`` on the setpoint
        socket."""
        ls, dt, sock = self.lockstep, self.dt, self.sock_in
        cpu0 = time.thread_time()
        wall0 = time.monotonic()
        next_tick = wall0 + dt
        while not stop_event.is_set():
            self._drain()
            self._drain_sources()
            now = time.monotonic()
            if ls.locked and ls.due():
                self.tick_lockstep()
                next_tick = now + dt
            elif not ls.locked:
                wait = next_tick - now
                if wait > 0:
                    if select.select([sock, self._wake_r], [], [], wait)[0]:
                        continue
                    now = time.monotonic()
                if now - next_tick > self.config.max_lag_s:
                    self.overruns += 1
                    next_tick = now
                self.tick_lockstep()
                next_tick += dt
            else:
                give_up = ls.waiting(now)
                if now < give_up:
                    select.select([sock, self._wake_r], [], [], min(give_up - now, 0.05))
                    if self.on_wait is not None:
                        self.on_wait(ls.waited(now))
                elif ls.timed_out(now):
                    next_tick = now
            self.thread_cpu_s = time.thread_time() - cpu0
            self.sim_wall_s = time.monotonic() - wall0

    # --- what the node publishes ----------------------------------------------------------------
    def snapshot(self):
        return self.snapshot_value

    def take_snapshot(self):
        """The newest tick's (wall time, RigSample) once: None if no tick ran since the last one
        taken (or its stamp is not newer). The truth publisher calls it from its own timer; a
        timer that fires again before the loop ticked (the loop late, a late timer firing back to
        back) would otherwise publish the same sample twice, with the same stamp."""
        snap = self.snapshot_value
        if snap is None or (self._taken_stamp is not None and snap[0] <= self._taken_stamp):
            return None
        self._taken_stamp = snap[0]
        return snap

    def counters(self):
        return {
            'ticks': self.ticks, 'setpoints_received': self.setpoints_received,
            'limit_violations': self.limit_violations,
            **{f'violations_{k}': v for k, v in self.violations_by_axis.items()},
            **{f'max_setpoint_{k}': v for k, v in self.worst_setpoint.items()},
            'setpoints_outside_rig_limits': self.rig_limit_setpoints,
            'drive_limit_steps': self.rig.drive.limit_steps,
            'drive_faulted': self.rig.drive.faulted,
            'drive_brake_events': self.rig.drive.brake_events,
            **{f'drive_{k}': v for k, v in self.rig.drive.counters().items()
               if k in ('dropped_sequence', 'stamp_future', 'stamp_stale', 'max_stamp_age_ms',
                        'setpoint_jumps', 'max_setpoint_jump_mm')},
            'bad_datagrams': self.bad_datagrams, 'kernel_dropped': self.kernel_dropped,
            'foreign_datagrams': self.foreign_datagrams,
            'dropped_sequence': self.dropped_sequence, **{f'setpoint_{k}': v for k, v in
                                                          self.tracker.counters().items()},
            'send_errors': self.send_errors, 'overruns': self.overruns,
            'max_late_ms': self.max_late_s * 1e3, 'loop_thread_cpu_s': self.thread_cpu_s,
            'latency_samples': len(self.latencies),
            'repeated_source_time': self.repeated_source_time,
            'kernel_timestamps': self.kernel_stamps, 'deadline_misses': self.deadline_misses,
            **(self.lockstep_counters() if self.lockstep is not None else {}),
            **{f'fault_{k}_ticks': v for k, v in self.fault_ticks.items()},
            **{f'fault_{k}_started': v for k, v in self.faults_started.items()},
            'last_error': self.last_error,
        }

    def lockstep_counters(self):
        c = self.lockstep.counters()
        sim = self.rig.steps * self.dt
        c.update(sim_time_s=sim, sim_wall_s=self.sim_wall_s,
                 lockstep_source_window_s=self.lockstep.window * self.dt,
                 lockstep_timeout_times_s=[self.epoch + k * self.dt
                                           for k in self.lockstep.timeout_ticks],
                 lockstep_source_timeouts_at=[[self.epoch + k * self.dt, name]
                                              for k, name in self.lockstep.source_timeout_ticks],
                 sim_speed=sim / self.sim_wall_s if self.sim_wall_s > 0 else 0.0)
        return c

    def latency_stats(self, since_wall=None):
        """(count, p50, p99, max) in s of the loop latencies that arrived after ``since_wall``
        (all if None); zeros when there are none."""
        lat = self.latencies
        if since_wall is not None:
            lo, hi = 0, len(lat)            # arrival times are (nearly) increasing: bisect
            while lo < hi:
                mid = (lo + hi) // 2
                if lat[mid][0] <= since_wall:
                    lo = mid + 1
                else:
                    hi = mid
            lat = lat[lo:]
        values = sorted(v for _, v in lat)
        if not values:
            return 0, 0.0, 0.0, 0.0
        n = len(values)
        return n, values[(n - 1) // 2], values[min(n - 1, int(0.99 * (n - 1) + 0.5))], values[-1]

    def write_latency_log(self, path):
        """All loop latencies as a JSON list of [arrival time (s), latency (s)]."""
        with open(path, 'w') as f:
            json.dump(self.latencies, f)


def process_cpu_seconds():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime
