"""The rig at the wire without ROS: setpoint acceptance, limit and latency accounting, datagrams
out. Loopback sockets on ephemeral ports; nothing depends on machine speed."""
import json
import socket
import threading
import time

import numpy as np
import pytest

from hexapod_driver import wire
from hexapod_driver.load_cells import LoadCellGeometry
from slosh_controller.plant_case import load_case
from slosh_sim.drive import DriveLimits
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
    lat = [l for _, l in server.latencies]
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
    assert float(np.asarray(cells[-1].forces) @ geometry.axes[:, 2]) == pytest.approx(weight, rel=1e-9)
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
    assert [l for _, l in server.latencies] == pytest.approx([0.003, 0.004, 0.007], abs=1e-9)
    assert server.repeated_source_time == 2
    assert server.latency_stats() == (3, pytest.approx(0.004), pytest.approx(0.007),
                                      pytest.approx(0.007))
    assert server.latency_stats(since_wall=10.009)[0] == 1      # the last one only
    assert server.latency_stats(since_wall=11.0) == (0, 0.0, 0.0, 0.0)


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
