"""The rig at the wire without ROS: setpoint acceptance, limit and latency accounting, datagrams
out, and the real-time loop through a late loop and late setpoints. Loopback sockets on
ephemeral ports, the loop on a scripted clock; nothing depends on machine speed."""
import json
import math
import socket
import threading
import time
import types

import numpy as np
import pytest

from hexapod_driver import wire
from hexapod_driver.load_cells import LoadCellGeometry
from slosh_model.plant_case import load_case
from slosh_sim.drive import DriveLimits
from slosh_sim import rig_server
from slosh_sim.rig import Rig, RigConfig
from slosh_sim.rig_server import RigServer, ServerConfig


def _listener():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 0))
    s.settimeout(2.0)
    return s


@pytest.fixture
def setup():
    lc, fb = _listener(), _listener()
    cfg = ServerConfig(load_cell_address=lc.getsockname(), setpoint_address=('127.0.0.1', 0),
                       feedback_address=fb.getsockname(), feedback_every=2,
                       setpoint_limits=DriveLimits(0.045, 0.35, 3.0))
    rig = Rig(load_case('600L'), RigConfig(noise=0.0, cell_offset=0.0))
    server = RigServer(rig, cfg).open()
    yield server, lc, fb
    server.close()
    lc.close()
    fb.close()


def sp(seq, x=0.0, v=0.0, a=0.0, source=0.0):
    return wire.encode_setpoint(seq, 0.0, x, v, a, source)


def test_setpoints_accepted_checked_and_timed(setup):
    server, _, _ = setup
    peer = ('127.0.0.1', 40000)
    assert server.receive(sp(0, 0.01, 0.1, 1.0, source=100.0), peer, 100.004) is not None
    assert server.receive(sp(1, 0.045, 0.35, 3.0, source=100.001), peer, 100.006)  # at the limit
    assert server.receive(sp(2, 0.046, 0.0, 0.0), peer, 100.01)                     # stroke
    assert server.receive(sp(3, 0.0, -0.4, -3.5), peer, 100.02)                     # v and a
    assert server.receive(sp(3), peer, 100.03) is None                              # duplicate
    assert server.receive(sp(4), ('127.0.0.2', 40000), 100.04) is None              # other host
    assert server.receive(b'HXSP' + bytes(46), peer, 100.05) is None                # bad version
    assert server.setpoints_received == 4
    assert server.limit_violations == 2
    assert server.violations_by_axis == {'stroke': 1, 'velocity': 1, 'acceleration': 1}
    assert server.foreign_datagrams == 1 and server.bad_datagrams == 1
    assert server.dropped_sequence == 1
    assert server.last_setpoint_sequence == 3
    lat = [d for _, d in server.latencies]
    assert lat == pytest.approx([0.004, 0.005], abs=1e-9)       # only those with a source time


def test_tick_sends_load_cells_and_feedback(setup, tmp_path):
    server, lc, fb = setup
    geometry = LoadCellGeometry.load()
    peer = ('127.0.0.1', 40000)
    server.receive(sp(7, 0.0, 0.0, 0.0, source=1.0), peer, 1.002)
    for _ in range(4):
        server.tick()
    cells = [wire.decode(lc.recvfrom(128)[0]) for _ in range(4)]
    feedback = [wire.decode(fb.recvfrom(128)[0]) for _ in range(2)]       # every 2nd tick
    assert [c.sequence for c in cells] == [0, 1, 2, 3]
    assert [f.sequence for f in feedback] == [0, 1]
    assert all(abs(c.time - time.time()) < 60 for c in cells)             # wall clock stamps
    weight = server.rig.total_weight
    vertical = float(np.asarray(cells[-1].forces) @ geometry.axes[:, 2])
    assert vertical == pytest.approx(weight, rel=1e-9)
    assert feedback[-1].setpoint_sequence == 7
    assert feedback[-1].status == wire.STATUS_OK
    assert feedback[-1].position == 0.0
    path = tmp_path / 'lat.json'
    server.write_latency_log(path)
    assert json.loads(path.read_text()) == [[1.002, pytest.approx(0.002)]]


def test_run_loop_receives_over_udp_and_stops(setup):
    server, lc, _ = setup
    stop = threading.Event()
    thread = threading.Thread(target=server.run, args=(stop,))
    thread.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        first = wire.decode(lc.recvfrom(128)[0])                 # the stream runs
        tx.sendto(wire.encode_setpoint(0, time.time(), 0.0, 0.0, 0.0, first.time),
                  server.sock_in.getsockname())
        deadline = time.monotonic() + 5.0
        while server.setpoints_received == 0 and time.monotonic() < deadline:
            lc.recvfrom(128)
    finally:
        stop.set()
        thread.join(5.0)
        tx.close()
    assert not thread.is_alive()
    assert server.setpoints_received == 1
    assert server.latencies[0][1] >= 0.0
    assert server.ticks > 0


def test_setpoint_valid_at_its_send_time(setup):
    """A setpoint sent 8 ms before it arrived runs from its send time plus the drive delay: the
    platform starts moving 8 ms earlier than the arrival plus the delay. The stamps' bookkeeping
    lands in the counters; a zero send time is implausible (counted, arrival used)."""
    server, _, _ = setup
    peer = ('127.0.0.1', 40000)
    rig = server.rig
    delay, dt = rig.drive.delay_s, server.dt
    age = 0.008
    server.receive(wire.encode_setpoint(1, 200.0, 0.01, 0.0, 0.0, 0.0), peer, 200.0 + age)
    positions = [server.tick().position for _ in range(60)]
    # applied at the first tick's start (rig time 0), valid at -age: it enters the drive's
    # reference in the step starting at delay - age, the platform (tracking the reference at the
    # start of each step) moves one step later; without the stamp it would be age / dt later
    first_moving = next(i for i, x in enumerate(positions) if x != 0.0)
    assert first_moving == int(round((delay - age) / dt)) + 1
    c = server.counters()
    assert c['drive_max_stamp_age_ms'] == pytest.approx(age * 1e3)
    assert c['drive_stamp_stale'] == 0 and c['drive_stamp_future'] == 0
    server.receive(sp(2, 0.01), peer, 200.1)             # time 0.0: implausible
    server.tick()
    assert server.counters()['drive_stamp_stale'] == 1


def test_setpoint_drained_late_keeps_its_stamp(setup):
    """A setpoint applied a few steps after it arrived (drained late) is valid at its send time,
    not later: stamped 3 ms before its arrival, which was 7 ms before the step that applies it,
    it enters the drive 10 ms before the delay, as if it had been applied on time. (Clamping
    its arrival into the step moved its stamp by 6 ms too: the drive played it 6 ms late.)"""
    server, _, _ = setup
    peer = ('127.0.0.1', 40000)
    delay, dt = server.rig.drive.delay_s, server.dt
    t0 = time.monotonic()
    age, early = 0.003, 0.007
    server.receive(wire.encode_setpoint(1, 300.0, 0.01, 0.0, 0.0, 0.0), peer, 300.0 + age,
                   t0 - dt - early)
    positions = [server.tick(t0 + k * dt).position for k in range(60)]
    first_moving = next(i for i, x in enumerate(positions) if x != 0.0)
    assert first_moving == int(round((delay - early - age) / dt)) + 1
    c = server.counters()
    assert c['drive_max_stamp_age_ms'] == pytest.approx(age * 1e3)
    assert c['drive_stamp_stale'] == c['drive_stamp_future'] == 0


def test_each_tick_is_taken_once(setup):
    """The truth publisher's timer may fire twice before the loop ticks again (both late): the
    second call gets nothing, so no truth sample is published twice with the same stamp."""
    server, _, _ = setup
    assert server.take_snapshot() is None                  # no tick yet
    t0 = time.monotonic()
    server.tick(t0)
    first = server.take_snapshot()
    assert first is not None and server.take_snapshot() is None
    assert server.snapshot() is first                      # the plain view is unchanged
    server.tick(t0 + server.dt)
    server.tick(t0 + 2 * server.dt)
    newest = server.take_snapshot()
    assert newest[0] > first[0] and newest[1].time == pytest.approx(3 * server.dt)
    assert server.take_snapshot() is None


def test_latency_counted_only_for_a_new_source_sample_time(setup):
    """The bridge's watchdog steps repeat the last controller stamp: such a setpoint's age since
    that stamp is not a loop latency. Only setpoints whose source time changed are timed."""
    server, _, _ = setup
    peer = ('127.0.0.1', 40000)
    arrivals = [(0, 10.000, 10.003), (1, 10.000, 10.008), (2, 10.000, 10.013),   # repeats
                (3, 10.005, 10.009), (4, 0.0, 10.011), (5, 10.005, 10.012)]
    for seq, source, arrival in arrivals:
        server.receive(sp(seq, source=source), peer, arrival)
    # 10.000 -> timed; its two repeats not; 10.005 new -> timed; 0 = no source; 10.005 after
    # the 0 is a change again (the bridge had no stamp in between)
    assert [d for _, d in server.latencies] == pytest.approx([0.003, 0.004, 0.007], abs=1e-9)
    assert server.repeated_source_time == 2
    assert server.latency_stats() == (3, pytest.approx(0.004), pytest.approx(0.007),
                                      pytest.approx(0.007))
    assert server.latency_stats(since_wall=10.009)[0] == 1      # the last one only
    assert server.latency_stats(since_wall=11.0) == (0, 0.0, 0.0, 0.0)


def test_in_simulated_time_the_latency_is_counted_on_the_simulated_clock():
    """Lockstep: the setpoint's source stamp is simulated time, so its age is taken against the
    rig's simulated time (epoch + ticks x dt), not the wall arrival time (which gave 1.8e12 ms
    in the fault campaign's diagnostics)."""
    cfg = ServerConfig(setpoint_address=('127.0.0.1', 0), lockstep_period_ticks=5,
                       sim_epoch_s=1.0)
    server = RigServer(Rig(load_case('600L'), RigConfig(noise=0.0, cell_offset=0.0)), cfg).open()
    try:
        for _ in range(10):
            server.tick_lockstep()
        assert server.sim_time == pytest.approx(1.010)
        wall = time.time()
        server.receive(sp(0, source=1.005), ('127.0.0.1', 40000), wall)
        assert server.latencies == [[wall, pytest.approx(0.005, abs=1e-12)]]
    finally:
        server.close()


def _cells(lc, n):
    return [wire.decode_load_cell(lc.recvfrom(128)[0]) for _ in range(n)] if n else []


def test_nan_burst_sends_nan_cells_the_decoder_refuses_then_recovers(setup):
    server, lc, _ = setup
    t0 = time.monotonic()
    server.tick(t0)
    good = _cells(lc, 1)[0]
    server.set_fault('nan_burst', 0.0035, now_mono=t0)
    for k in range(1, 7):                       # ticks at t0 + k ms: 1, 2, 3 ms inside the burst
        server.tick(t0 + k * 1e-3)
    raw = [lc.recvfrom(128)[0] for _ in range(6)]
    refused = 0
    for data in raw[:3]:
        assert len(data) == wire.LOAD_CELL_SIZE and data[:4] == wire.MAGIC_LOAD_CELL
        with pytest.raises(wire.DatagramError, match='not finite'):
            wire.decode_load_cell(data)
        refused += 1
    after = [wire.decode_load_cell(d) for d in raw[3:]]
    assert refused == 3 and server.fault_ticks['nan_burst'] == 3
    assert [c.sequence for c in after] == [good.sequence + 4, good.sequence + 5, good.sequence + 6]
    assert all(np.isfinite(c.forces).all() for c in after)
    assert server.counters()['fault_nan_burst_started'] == 1


def test_frozen_sensor_repeats_the_last_cells_while_sequence_and_time_advance(setup):
    server, lc, _ = setup
    peer = ('127.0.0.1', 40000)
    server.receive(sp(1, 0.0, 0.0, 2.0), peer, 1.0)     # the tank accelerates: the cells change
    t0 = time.monotonic()
    before = _cells_after_ticks(server, lc, t0, 40)
    assert before[-1].forces != before[-2].forces
    server.set_fault('frozen_sensor', 1.0, now_mono=t0 + 0.041)
    frozen = _cells_after_ticks(server, lc, t0 + 0.042, 20)
    assert all(c.forces == frozen[0].forces for c in frozen)
    assert [c.sequence for c in frozen] == list(range(frozen[0].sequence, frozen[0].sequence + 20))
    assert server.fault_ticks['frozen_sensor'] == 20
    server.set_fault('frozen_sensor', 0.0)
    live = _cells_after_ticks(server, lc, t0 + 0.070, 3)
    assert live[0].forces != frozen[0].forces and live[1].forces != live[2].forces


def _cells_after_ticks(server, lc, t_start, n):
    for k in range(n):
        server.tick(t_start + k * 1e-3)
    return _cells(lc, n)


def test_feedback_loss_stops_hxfb_only(setup):
    server, lc, fb = setup
    t0 = time.monotonic()
    server.set_fault('feedback_loss', 0.0055, now_mono=t0)
    for k in range(10):                          # feedback every 2nd tick
        server.tick(t0 + k * 1e-3)
    assert len(_cells(lc, 10)) == 10
    feedback = [wire.decode_feedback(fb.recvfrom(128)[0]) for _ in range(2)]
    fb.settimeout(0.05)
    with pytest.raises(TimeoutError):
        fb.recvfrom(128)
    assert server.fault_ticks['feedback_loss'] == 3        # ticks 0, 2, 4 lost; 6, 8 sent
    assert [f.sequence for f in feedback] == [0, 1]


def test_fault_requests_are_validated_and_limits_stay_counted(setup):
    server, _, _ = setup
    for name, value, match in (('nan', 1.0, 'unknown fault'), ('nan_burst', -1.0, 'must be in'),
                               ('nan_burst', float('nan'), 'must be in'),
                               ('feedback_loss', 'x', 'not a number'),
                               ('frozen_sensor', 2e6, 'must be in')):
        with pytest.raises(ValueError, match=match):
            server.set_fault(name, value)
    peer = ('127.0.0.1', 40000)
    t0 = time.monotonic()
    for name in ('nan_burst', 'frozen_sensor', 'feedback_loss'):
        server.set_fault(name, 10.0, now_mono=t0)
    assert set(server.active_faults(t0)) == {'nan_burst', 'frozen_sensor', 'feedback_loss'}
    server.receive(sp(1, 0.05), peer, 1.0)       # outside the stroke limit: still counted
    server.tick(t0 + 0.001)
    assert server.limit_violations == 1
    server.set_fault('nan_burst', 0.0)
    assert 'nan_burst' not in server.active_faults()


def test_kernel_drops_of_a_flood_are_counted(setup):
    """More datagrams than the receive buffer holds, none read meanwhile: what the kernel dropped
    is counted (SO_RXQ_OVFL, reported with the next datagram queued after the drops) besides
    what reached the decoder: sent = decoded + dropped."""
    server, _, _ = setup
    server.sock_in.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n = 500
    for _ in range(n):
        tx.sendto(b'junk' + bytes(40), server.sock_in.getsockname())
    server._drain()
    decoded = server.bad_datagrams
    tx.sendto(b'junk' + bytes(40), server.sock_in.getsockname())
    server._drain()
    tx.close()
    assert 0 < decoded < n
    assert server.bad_datagrams == decoded + 1
    assert server.kernel_dropped == n - decoded


# --- the real-time loop on a scripted clock: a late loop, late setpoints ----------------------
# ``RigServer.run`` itself, with its ``time`` and ``select`` replaced by a scripted clock: every
# clock read costs 1 us, ``select`` sleeps until the next datagram or its timeout, the socket
# hands out the datagrams that have arrived (with their kernel receive stamps, like Linux), and
# one hiccup is injected at a chosen place of the loop. Deterministic, no sockets, no sleeping.
WALL0 = 1.8e9             # s, wall clock = monotonic clock + WALL0 (the wire's clock)
H = 0.005                 # s, the bridge's setpoint period (200 Hz)
LEAD = 0.002              # s, a setpoint arrives this long before its stamp (bridge phase 0.5)


class ScriptedLoop:
    """Clock, select and socket of one scripted run. ``datagrams``: (arrival, bytes) on the
    monotonic clock; ``hiccup``: (t, duration, where) - the first time the loop passes ``where``
    after ``t`` it loses the CPU for ``duration``: 'select' (it wakes late from its wait),
    'drain' (right after the drain's last, empty read: the syscall released the GIL and the
    thread waits to get it back), 'send' (inside a tick). ``truth_period``: the node's truth
    timer, run at those same places (where the loop thread lets the executor thread run), every
    period that has passed (a late timer fires back to back)."""

    def __init__(self, datagrams, hiccup=None, end=0.6, truth_period=0.01):
        self.now = 0.0
        self.queue = sorted(datagrams, key=lambda d: d[0])
        self.next = 0
        self.hiccup = hiccup
        self.end = end
        self.truth_period = truth_period
        self.truth_due = truth_period
        self.server = None
        self.published = []          # (stamp, sample) the truth timer took

    # time
    def monotonic(self):
        self.now += 1e-6
        return self.now

    def time(self):
        return self.monotonic() + WALL0

    def thread_time(self):
        return 0.0

    def _other_threads(self, where):
        if self.hiccup is not None and self.hiccup[2] == where and self.now >= self.hiccup[0]:
            self.now += self.hiccup[1]
            self.hiccup = None
        while self.server is not None and self.now >= self.truth_due:
            snap = self.server.take_snapshot()
            if snap is not None:
                self.published.append(snap)
            self.truth_due += self.truth_period

    # select
    def select(self, rlist, wlist, xlist, timeout):
        ready = self.next < len(self.queue) and self.queue[self.next][0] <= self.now + timeout
        self.now = max(self.now, self.queue[self.next][0]) if ready else self.now + timeout
        self._other_threads('select')
        return (rlist if ready else []), [], []

    # sockets
    def recvmsg(self, size, ancillary_size):
        if self.next < len(self.queue) and self.queue[self.next][0] <= self.now:
            arrival, data = self.queue[self.next]
            self.next += 1
            wall = arrival + WALL0
            sec = math.floor(wall)
            stamp = rig_server._TIMESPEC.pack(sec, int(round((wall - sec) * 1e9)))
            return data, [(socket.SOL_SOCKET, rig_server._SO_TIMESTAMPNS, stamp)], 0, \
                ('127.0.0.1', 40000)
        self._other_threads('drain')
        raise BlockingIOError

    def sendto(self, data, address):
        self._other_threads('send')

    # the stop event
    def is_set(self):
        return self.now >= self.end


def scripted_run(monkeypatch, datagrams, hiccup=None, end=0.6):
    """Run the real loop over the script; returns the server, the rig's (time, acceleration) of
    every step and what the truth timer published."""
    loop = ScriptedLoop(datagrams, hiccup, end)
    rig = Rig(load_case('600L'), RigConfig(noise=0.0, cell_offset=0.0))
    server = RigServer(rig, ServerConfig())
    server.sock_in = types.SimpleNamespace(recvmsg=loop.recvmsg)
    server.sock_out = types.SimpleNamespace(sendto=loop.sendto)
    loop.server = server
    monkeypatch.setattr(rig_server, 'time', types.SimpleNamespace(
        monotonic=loop.monotonic, time=loop.time, thread_time=loop.thread_time))
    monkeypatch.setattr(rig_server, 'select', types.SimpleNamespace(select=loop.select))
    steps = []
    rig_step = rig.step

    def step():
        sample = rig_step()
        steps.append((sample.time, sample.acceleration))
        return sample
    rig.step = step
    server.run(loop)
    return server, np.array(steps), loop.published


# The setpoint trajectory: x = A (1 - cos w t'), t' = stamp - T0 (starts at rest, like the
# bench's sine excitation), sampled consistently on the bridge's 200 Hz grid. Jerk <= A w^3.
AMP, W_TRAJ, T0 = 0.02, 2 * math.pi * 0.7, 0.003
JERK = AMP * W_TRAJ ** 3                           # 1.70 m/s^3
T_HICCUP = T0 + 0.5 * math.pi / W_TRAJ            # the largest jerk and velocity (0.088 m/s)


def bridge_stream(end, stall=None, gap=None, bad=None):
    """HXSP datagrams of the trajectory: stamp T0 + k H, arriving LEAD before it. ``stall`` =
    (t, length): the bridge stalls, everything stamped from t on arrives no earlier than
    t + length (a bunch, stamps correct). ``gap`` = (t, length): nothing stamped in it is sent.
    ``bad`` = stamp: that one setpoint is 0.5 mm off its trajectory (an inconsistent sender)."""
    out = []
    k = 0
    bunch = 0
    while T0 + k * H < end:
        stamp = T0 + k * H
        s = stamp - T0
        x = AMP * (1 - math.cos(W_TRAJ * s))
        v = AMP * W_TRAJ * math.sin(W_TRAJ * s)
        a = AMP * W_TRAJ ** 2 * math.cos(W_TRAJ * s)
        arrival = stamp - LEAD
        if stall and stamp >= stall[0] and arrival < stall[0] + stall[1]:
            arrival = stall[0] + stall[1] + 2e-5 * bunch          # in order, 20 us apart
            bunch += 1
        if bad is not None and abs(stamp - bad) < 1e-9:
            x += 0.5e-3
        if not (gap and gap[0] <= stamp < gap[0] + gap[1]):
            out.append((arrival, wire.encode_setpoint(k + 1, stamp + WALL0, x, v, a, 0.0)))
        k += 1
    return out


def ideal_acceleration(t, delay, tau):
    """Independent reference: the drive's nominal chain (delay, first-order low-pass tau) on the
    commanded acceleration A w^2 cos(w t'), switched on at T0 + delay (closed form)."""
    s = np.asarray(t) - T0 - delay
    amp = AMP * W_TRAJ ** 2
    wt = W_TRAJ * tau
    y = amp / (1 + wt ** 2) * (np.cos(W_TRAJ * s) + wt * np.sin(W_TRAJ * s)
                               - np.exp(-np.maximum(s, 0.0) / tau))
    return np.where(s >= 0, y, 0.0)


def hold_bound(jerk, tau, w_track, dt, late_hold=0.0):
    """Bound on |platform acceleration - ideal| from the setpoint sampling alone. Between samples
    the drive holds the newest one (acceleration held) for sigma <= H + dt (its 1 kHz step), so
    its input is off the trajectory by up to J sigma (acceleration), J sigma^2 / 2 (velocity) and
    J sigma^3 / 6 (position), and jumps back by as much at each new sample. Through the low-pass
    (unit gain, positive kernel) and the tracking law (a = a_ff + 2w (v_ref - v) + w^2 e,
    critically damped):
    - acceleration: J sigma;
    - a velocity jump dv adds dv / tau e^{-t/tau} to d/dt v_ref = a_ff; jumps every H sum to at
      most g = 1 / (1 - e^{-H/tau}) times one;
    - a position jump dx makes the reference inconsistent by u = dx / tau e^{-t/tau}
      (d/dt x_ref - v_ref), which the PD turns into acceleration through w^2 s / (s + w)^2,
      whose impulse response has the L1 norm 2 w / e.
    Setpoints later than the drive's delay make one sample held ``late_hold`` longer: its own
    terms, with sigma_late = sigma + late_hold, once."""
    sigma = H + dt
    g = 1.0 / (1.0 - math.exp(-H / tau))
    late = sigma + late_hold if late_hold > 0 else 0.0
    bound = jerk * max(sigma, late)
    bound += jerk * (sigma ** 2 * g + late ** 2) / (2 * tau)
    bound += 2 * w_track / math.e * jerk * (sigma ** 3 * g + late ** 3) / (6 * tau)
    return bound


def deviation(server, steps):
    """|platform acceleration - ideal| per step once the switch-on transient has decayed (the
    closed form switches on at T0 + delay exactly, the drive on its 1 kHz grid: up to 0.012
    m/s^2 there, decaying with tau; 5 tau later it is below 1e-4 m/s^2)."""
    drive = server.rig.drive
    t_mid = steps[:, 0] - 0.5 * server.dt              # the acceleration is held over the step
    error = np.abs(steps[:, 1] - ideal_acceleration(t_mid, drive.delay_s, drive.tau))
    return error[t_mid > T0 + drive.delay_s + 5 * drive.tau]


def strictly_increasing(published):
    stamps = [stamp for stamp, _ in published]
    return all(b > a for a, b in zip(stamps, stamps[1:]))


def test_on_time_stream_follows_the_ideal_chain(monkeypatch):
    """Sanity of the reference and the bound: no hiccup, the platform acceleration is the
    closed-form delayed, low-passed setpoint acceleration within the sampling bound."""
    server, steps, published = scripted_run(monkeypatch, bridge_stream(0.6))
    drive = server.rig.drive
    bound = hold_bound(JERK, drive.tau, drive.w_track, server.dt)
    assert bound < 0.06 * AMP * W_TRAJ ** 2                 # the bound is small: 0.019 m/s^2
    assert np.max(deviation(server, steps)) < bound
    assert np.max(np.abs(steps[:, 1])) > 0.3                # it moves (0.39 m/s^2 commanded)
    assert server.ticks == len(steps) and drive.setpoint_jumps == 0 and drive.brake_events == 0
    assert strictly_increasing(published) and len(published) >= 55


@pytest.mark.parametrize('where', ['select', 'drain', 'send'])
@pytest.mark.parametrize('late', [0.020, 0.030])
@pytest.mark.parametrize('phase_ms', [0, 1, 2, 3, 4])
def test_late_loop_catching_up_moves_smoothly(monkeypatch, where, late, phase_ms):
    """The rig loop loses the CPU for 20-30 ms at the trajectory's largest jerk and velocity
    (wherever in the loop, at any phase of the 5 ms setpoint period) and catches up in a burst of
    ticks. The
    setpoints arrived on time (the kernel stamps say when): the platform acceleration stays
    within the sampling bound of the ideal chain (it spiked by 0.3-0.4 m/s^2 when the setpoints
    that arrived between the drain and the burst were applied late and valid late), the truth
    stamps strictly increase although the truth timer fired several times during the hiccup,
    and no watchdog trips."""
    hiccup = (T_HICCUP + phase_ms * 1e-3, late, where)
    server, steps, published = scripted_run(monkeypatch, bridge_stream(0.6), hiccup)
    drive = server.rig.drive
    assert server.deadline_misses >= int(late * 1e3) - 2     # the hiccup happened
    assert server.ticks == len(steps) and server.overruns == 0
    assert np.max(deviation(server, steps)) < hold_bound(JERK, drive.tau, drive.w_track, server.dt)
    assert drive.setpoint_jumps == 0 and drive.max_setpoint_jump < 1e-6
    assert drive.brake_events == 0 and drive.stamp_future == drive.stamp_stale == 0
    assert strictly_increasing(published)


@pytest.mark.parametrize('late', [0.010, 0.020, 0.030])
@pytest.mark.parametrize('loop_late', [False, True])
def test_late_setpoints_in_a_bunch_move_smoothly(monkeypatch, late, loop_late):
    """The bridge stalls: the setpoints of 10-30 ms arrive in a bunch, their stamps correct (and
    the rig loop is late with them, or not). Within the drive's delay (20 ms) the buffer covers
    it; beyond, the drive holds the last setpoint before the stall that much longer (late -
    delay) and no longer: the platform acceleration stays within the sampling bound plus that
    hold (the drive cannot know the trajectory before it arrives)."""
    stream = bridge_stream(0.6, stall=(T_HICCUP, late))
    hiccup = (T_HICCUP, late, 'drain') if loop_late else None
    server, steps, published = scripted_run(monkeypatch, stream, hiccup)
    drive = server.rig.drive
    late_hold = max(0.0, late - drive.delay_s)
    bound = hold_bound(JERK, drive.tau, drive.w_track, server.dt, late_hold)
    assert np.max(deviation(server, steps)) < bound
    assert drive.max_stamp_age > late - H          # the first of the bunch: stamped < H after
    assert drive.setpoint_jumps == 0 and drive.brake_events == 0
    assert drive.stamp_future == drive.stamp_stale == 0 and drive.dropped_sequence == 0
    assert strictly_increasing(published)


def test_missing_setpoints_still_trip_the_watchdog_through_a_late_loop(monkeypatch):
    """Setpoints genuinely missing for 150 ms (> brake_timeout 100 ms), the loop late by 30 ms
    inside that gap: the drive brakes once, and the stream resumes it."""
    gap = (T_HICCUP, 0.150)
    server, steps, _ = scripted_run(monkeypatch, bridge_stream(0.6, gap=gap),
                                    (T_HICCUP + 0.05, 0.030, 'drain'))
    drive = server.rig.drive
    assert drive.brake_events == 1 and not drive.faulted
    assert server.deadline_misses >= 28


def test_an_inconsistent_setpoint_is_still_counted_and_felt(monkeypatch):
    """One setpoint 0.5 mm off its trajectory (a sender fault) next to a late loop: the drive
    counts the jump (off and back) and the platform shows it, it is not smoothed away."""
    bad = T0 + round((T_HICCUP + 0.05 - T0) / H) * H
    server, steps, _ = scripted_run(monkeypatch, bridge_stream(0.6, bad=bad),
                                    (T_HICCUP, 0.030, 'drain'))
    drive = server.rig.drive
    assert drive.setpoint_jumps == 2
    assert drive.max_setpoint_jump == pytest.approx(0.5e-3, rel=0.01)
    assert np.max(deviation(server, steps)) > 5 * hold_bound(JERK, drive.tau, drive.w_track,
                                                             server.dt)
