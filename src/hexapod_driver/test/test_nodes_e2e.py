"""The installed force_sensor and command_bridge executables, each its own process, on free UDP
ports, armed through their lifecycle the way the sequencer does it (probe_nodes.py): nothing is
sent before configure and the rig's feedback; a known wrench sent as LCEL datagrams at 1 kHz
comes out on /force_sensor/wrench at the control rate; tare zeroes it; controller commands beyond
the limits become HXSP setpoints that never leave them; bad commands and datagrams (NaN, huge,
wrong frame, stale, malformed, foreign peer) are dropped and counted in /diagnostics; an
emergency stop latches, brakes to rest, deactivates and resets; the command watchdog stops a
silent controller; return to centre. The test plays the rig: it answers each setpoint with
feedback that trails it by 35 ms (like the drive). Localhost discovery in its own domain."""
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hexapod_driver import wire
from hexapod_driver.load_cells import LoadCellGeometry

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[3]
INSTALL = ROOT / 'install'
EXE = INSTALL / 'hexapod_driver' / 'lib' / 'hexapod_driver'
CONFIG = ROOT / 'src' / 'hexapod_driver' / 'config'
WRENCH = np.array([120.0, -30.0, 9000.0, 6.0, -45.0, 3.0])
OFFSETS = np.array([1.0, -2.0, 3.0, 0.5, -0.5, 0.0])
FB_LAG_STEPS = 7            # 35 ms at 200 Hz: the bridge's feedback_lag


def ros_env():
    setup = INSTALL / 'setup.bash'
    if not (setup.is_file() and (EXE / 'force_sensor').exists()):
        pytest.skip('install/ is missing: run ./bench setup')
    out = subprocess.run(['bash', '-c', f'source "{setup}" >/dev/null && env -0'], check=True,
                         capture_output=True).stdout
    env = dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = os.environ.get('ROS_DOMAIN_ID') or str(
        random.Random(os.getpid() ^ int(time.time())).randrange(1, 101))
    env['PYTHONUNBUFFERED'] = '1'
    return env


def free_udp_ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(('127.0.0.1', 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def start(env, args, log):
    return subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def wait_for_line(path, text, proc, timeout=60.0):
    """Nodes start slowly on a loaded machine: wait for their start-up log line."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if text in path.read_text():
            return
        assert proc.poll() is None, f'{path.name}: the node exited: {path.read_text()[-2000:]}'
        time.sleep(0.1)
    raise AssertionError(f'{path.name}: no {text!r} within {timeout} s')


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    env = ros_env()
    logs = tmp_path_factory.mktemp('driver_nodes')
    lcel_port, sp_port, fb_port = free_udp_ports(3)
    procs = []
    rig_rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rig_rx.bind(('127.0.0.1', sp_port))
    rig_rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind(('127.0.0.2', 0))                    # not the configured peer (127.0.0.1)
    geometry = LoadCellGeometry.load()
    cells = geometry.forces(WRENCH) + OFFSETS
    setpoints = []                                    # (arrival time, SetpointDatagram)
    try:
        procs.append(start(env, [str(EXE / 'force_sensor'), '--ros-args', '--params-file',
                                 str(CONFIG / 'force_sensor.yaml'),
                                 '-p', f'bind_port:={lcel_port}'],
                           open(logs / 'force_sensor.log', 'w')))
        procs.append(start(env, [str(EXE / 'command_bridge'), '--ros-args', '--params-file',
                                 str(CONFIG / 'command_bridge.yaml'), '-p', f'rig_port:={sp_port}',
                                 '-p', f'feedback_port:={fb_port}',
                                 '-p', 'command_timeout_periods:=100.0',
                                 '-p', 'feedback_timeout:=0.5'],   # the simulated bench's
                           open(logs / 'command_bridge.log', 'w')))
        wait_for_line(logs / 'force_sensor.log', 'LCEL on', procs[0])
        wait_for_line(logs / 'command_bridge.log', 'HXSP ->', procs[1])
        probe = subprocess.Popen([sys.executable, str(Path(__file__).with_name('probe_nodes.py')),
                                  str(logs / 'probe.json')], env=env,
                                 stdout=open(logs / 'probe.log', 'w'), stderr=subprocess.STDOUT,
                                 start_new_session=True)
        procs.append(probe)
        t0 = time.time()
        k = seq = fb_seq = 0
        history = {}
        last_seq = 0
        while probe.poll() is None and time.time() - t0 < 120:
            target = t0 + k / 1000.0
            now = time.time()
            if target > now:
                time.sleep(target - now)
            elif now - target > 0.5:                  # fell behind (loaded machine): catch up
                k = int((now - t0) * 1000.0)
            seq = wire.next_sequence(seq)
            tx.sendto(wire.encode_load_cell(seq, time.time(), cells), ('127.0.0.1', lcel_port))
            if k % 97 == 0:
                tx.sendto(b'LCEL junk', ('127.0.0.1', lcel_port))
            while True:
                try:
                    data, _ = rig_rx.recvfrom(2048)
                except BlockingIOError:
                    break
                sp = wire.decode_setpoint(data)
                setpoints.append((time.time(), sp))
                history[sp.sequence] = sp
                last_seq = sp.sequence
            if k % 2 == 0:                            # the rig: 500 Hz feedback, 35 ms behind
                lagged = (history.get(last_seq - FB_LAG_STEPS)
                          or history.get(min(history, default=0)))
                x, v = (lagged.position, lagged.velocity) if lagged else (0.0, 0.0)
                fb_seq = wire.next_sequence(fb_seq)
                tx.sendto(wire.encode_feedback(fb_seq, time.time(), x, v, 0.0, last_seq),
                          ('127.0.0.1', fb_port))
            if k % 101 == 0:                          # junk feedback: malformed, foreign peer
                tx.sendto(b'HXFB junk', ('127.0.0.1', fb_port))
                foreign.sendto(wire.encode_feedback(fb_seq + 5, time.time(), 0.0, 0.0, 0.0, 0),
                               ('127.0.0.1', fb_port))
            k += 1
        probe.wait(timeout=20)
        for p in procs[:2]:
            assert p.poll() is None, f'a node died; see {logs}'
        seen = json.loads((logs / 'probe.json').read_text())
        return seen, setpoints, logs
    finally:
        for p in procs:
            stop(p)
        rig_rx.close()
        tx.close()
        foreign.close()


def test_nothing_is_sent_before_configure(run):
    seen, setpoints, _ = run
    assert 'error' not in seen, seen
    assert setpoints and setpoints[0][0] > seen['phases']['configure']
    assert seen['states'][0][1] == 'unconfigured'


def test_wrench_is_the_sent_one_at_the_control_rate(run):
    seen, _, _ = run
    before = np.array([w[2:] for w in seen['wrench'][:seen.get('wrench_before_tare', 0)]])
    assert len(before) > 100                       # 200 Hz for ~1 s before the tare
    np.testing.assert_allclose(before, np.tile(WRENCH + LoadCellGeometry.load().wrench(OFFSETS),
                                               (len(before), 1)), rtol=1e-9, atol=1e-6)
    assert {w[1] for w in seen['wrench']} == {'load_cell_frame'}
    stamps = np.array([w[0] for w in seen['wrench']])
    steps = np.diff(stamps)
    # stamps are sample times of the newest sample of 5-sample blocks: 5 ms apart (sender jitter
    # aside)
    assert np.median(steps) == pytest.approx(0.005, abs=0.001)
    assert seen['cells'] > 100


def test_tare_zeroes_the_wrench(run):
    seen, _, _ = run
    tare = [c for c in seen['calls'] if c[1] == 'tare']
    assert tare and tare[0][2], tare
    after = np.array([w[2:] for w in seen['wrench'][seen['wrench_before_tare']:]])
    assert len(after) > 5
    np.testing.assert_allclose(after[-1], np.zeros(6), atol=1e-6)


def test_setpoints_stay_inside_the_limits_and_bad_input_is_counted(run):
    seen, setpoints, _ = run
    assert seen['phases']['armed'], seen['calls']
    sps = [sp for _, sp in setpoints]
    assert len(sps) > 500
    x = np.array([s.position for s in sps])
    v = np.array([s.velocity for s in sps])
    a = np.array([s.acceleration for s in sps])
    assert np.abs(x).max() <= 0.045 and np.abs(v).max() <= 0.35 and np.abs(a).max() <= 3.0
    assert np.abs(a).max() == pytest.approx(3.0)   # the commands did push it to the limits
    stamps = np.array([s.time for s in sps])
    assert np.all(np.diff(stamps) > 0) and np.all(np.diff([s.sequence for s in sps]) == 1)
    assert seen['feedback'] > 100
    bridge = seen['diagnostics']['command_bridge: hexapod setpoints']
    sensor = seen['diagnostics']['force_sensor: load cells']
    assert int(sensor['dropped_malformed']) > 0                          # LCEL junk
    for key in ('dropped_frame', 'dropped_range', 'dropped_stale', 'dropped_non_finite',
                'feedback_dropped_peer', 'feedback_dropped_malformed'):
        assert int(bridge[key]) > 0, key
    assert int(bridge['envelope_fallbacks']) == 0 and int(bridge['hard_clamps']) == 0


def test_emergency_stop_brakes_latches_deactivates_and_resets(run):
    seen, setpoints, _ = run
    t_stop = seen['phases']['estop']
    braking = [sp for t, sp in setpoints if t_stop < t < seen['phases']['rearm']]
    v = np.array([sp.velocity for sp in braking])
    # at rest within v/A + 2 A/J (+ transport) of the stop: 0.35/3 + 0.1 s, well inside 1.5 s
    assert len(v) > 100 and np.all(np.abs(v[-50:]) < 1e-9)
    assert seen['lifecycle_after_estop'] == 'inactive'
    names = [s[1] for s in seen['states']]
    assert 'emergency_stop' in names
    reset = [c for c in seen['calls'] if c[1] == 'reset_emergency_stop']
    assert reset and reset[0][2], reset
    rearm = [c for c in seen['calls'] if c[1] == 'command_bridge activate again']
    assert rearm and rearm[0][2], rearm


def test_command_watchdog_stops_a_silent_controller_and_return_to_centre(run):
    seen, setpoints, _ = run
    assert seen['lifecycle_after_silence'] == 'inactive'
    silence = seen['phases']['silence']
    stops = [s for s in seen['states'] if 'no controller command' in s[3] and s[0] > silence]
    # stopped after the time-out (100 periods = 0.5 s) plus the machine's scheduling slack; the
    # probe marks the silence just after its last command went out, up to a period after the
    # bridge received it (seen: 0.26 ms early)
    assert stops and silence + 0.5 - 0.005 <= stops[0][0] < silence + 1.5
    centre = [c for c in seen['calls'] if c[1] == 'return_to_centre']
    assert centre and centre[0][2], centre
    late = [sp for t, sp in setpoints if t > seen['phases']['centre'] + 0.3]
    assert late and all(abs(sp.velocity) <= 0.01 * (1 + 1e-9) for sp in late)
    assert any(abs(sp.velocity) > 0 for sp in late)          # it moves (slowly) towards 0
