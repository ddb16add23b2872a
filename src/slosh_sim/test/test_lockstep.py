"""The lockstep handshake of the rig simulator in simulated time: the core (``Lockstep``) on a
scripted tick and wall clock, and the rig server's loop on loopback sockets with the test as the
command bridge. A late answer makes the simulator wait (it does not step), a missing one ends in
the counted time-out, duplicates and stale answers are ignored, the simulated clock never runs
backwards. Waits are bounded by generous wall time-outs; no figure depends on machine speed."""
import socket
import threading
import time

import pytest

from hexapod_driver import wire
from slosh_model.plant_case import load_case
from slosh_sim.lockstep import Lockstep
from slosh_sim.rig import Rig, RigConfig
from slosh_sim.rig_server import RigServer, ServerConfig

PERIOD = 5         # rig ticks per control period (1 kHz rig, 200 Hz loop)


def run_ticks(ls, n):
    """Tick while the handshake lets the simulator; at most n ticks. Returns the ticks run."""
    ran = 0
    while ran < n and ls.due():
        ls.ticked(ls.tick + 1)
        ran += 1
    return ran


# ---- the core ---------------------------------------------------------------------------------

def test_unlocked_runs_then_an_answer_locks_and_each_period_waits_for_its_answer():
    ls = Lockstep(PERIOD, timeout_s=1.0)
    assert run_ticks(ls, 12) == 12                  # before the first answer: free running
    assert ls.answer(10, wall=0.0) == 'accepted'    # the loop answered the block ending at 10
    assert ls.locked and ls.awaited == 15           # the next block end not yet answered
    assert run_ticks(ls, 100) == 3                  # up to tick 15, then it waits
    assert not ls.due()
    for k in range(3):                              # one period per answer, never more
        assert ls.answer(15 + PERIOD * k, wall=1.0) == 'accepted'
        assert run_ticks(ls, 100) == PERIOD
    assert ls.tick == 30 and ls.answers == 4


def test_late_answer_waits_and_the_wait_is_measured():
    ls = Lockstep(PERIOD, timeout_s=1.0)
    run_ticks(ls, 5)
    ls.answer(5, wall=0.0)
    assert run_ticks(ls, 100) == PERIOD             # at 10: waits for the answer of 10
    give_up = ls.waiting(100.0)
    assert give_up == pytest.approx(101.0)
    assert ls.waiting(100.5) == pytest.approx(101.0)   # the same wait
    assert not ls.timed_out(100.9) and not ls.due()    # late, not missing: still waiting
    assert run_ticks(ls, 100) == 0
    assert ls.answer(10, wall=100.7) == 'accepted'
    assert ls.longest_wait_s == pytest.approx(0.7) and ls.waits == 1 and ls.timeouts == 0
    assert run_ticks(ls, 100) == PERIOD


def test_missing_answer_ends_in_the_counted_time_out_then_relocks():
    ls = Lockstep(PERIOD, timeout_s=0.5)
    run_ticks(ls, 5)
    ls.answer(5, wall=0.0)
    run_ticks(ls, 100)
    ls.waiting(10.0)
    assert not ls.timed_out(10.4)
    assert ls.timed_out(10.5)
    assert ls.timeouts == 1 and ls.longest_wait_s == pytest.approx(0.5) and not ls.locked
    assert run_ticks(ls, 7) == 7                     # moves on (counted: unlocked ticks)
    assert ls.unlocked_ticks == 7 and ls.tick == 17
    assert ls.answer(15, wall=11.0) == 'accepted'    # the loop is back: locked again
    assert ls.awaited == 20 and run_ticks(ls, 100) == 3


def test_duplicate_stale_future_and_off_grid_answers_are_ignored():
    ls = Lockstep(PERIOD)
    run_ticks(ls, 10)
    assert ls.answer(10) == 'accepted'
    run_ticks(ls, 100)
    assert ls.tick == 15
    assert ls.answer(10) == 'duplicate'              # the bridge's watchdog repeats a stamp
    assert ls.answer(5) == 'stale'
    assert ls.answer(20) == 'future'                 # a block the rig has not sampled
    assert ls.answer(13) == 'off_grid'
    assert run_ticks(ls, 100) == 0                   # none of them let it step
    assert (ls.duplicates, ls.stale, ls.future, ls.off_grid) == (1, 1, 1, 1)
    assert ls.answer(15) == 'accepted' and run_ticks(ls, 100) == PERIOD


def test_a_paced_source_that_falls_behind_holds_the_block_until_it_catches_up():
    """Window 30 ticks: the block ending at e runs only when every seen source reached e - 30."""
    ls = Lockstep(PERIOD, timeout_s=1.0, window_ticks=30)
    run_ticks(ls, 100)                               # unlocked: sources do not hold it
    ls.answer(100, wall=0.0)
    ls.source('stroke_loop', 80)                     # a source's newest stamp
    assert run_ticks(ls, 100) == PERIOD              # block ending at 105 needs 75: runs
    ls.answer(105, wall=0.0)
    assert run_ticks(ls, 100) == PERIOD              # 110 needs 80: runs
    ls.answer(110, wall=0.0)
    assert run_ticks(ls, 100) == 0                   # 115 needs 85: the answer is there, but
    assert ls.lagging() == ['stroke_loop']           # the stroke loop is behind: waits
    ls.waiting(5.0)
    assert ls.source_waits == 1
    ls.source('stroke_loop', 70)                     # an older stamp changes nothing
    assert run_ticks(ls, 100) == 0
    ls.source('stroke_loop', 85)
    assert run_ticks(ls, 100) == PERIOD and ls.tick == 115
    assert ls.source_timeouts == 0 and ls.timeouts == 0


def test_a_silent_paced_source_is_dropped_at_the_time_out_and_readmitted_by_its_next_command():
    ls = Lockstep(PERIOD, timeout_s=0.5, window_ticks=30)
    run_ticks(ls, 100)
    ls.answer(100, wall=0.0)
    ls.source('excitation', 90)
    ls.source('stroke_loop', 100)
    for end in (105, 110, 115, 120):
        assert run_ticks(ls, 100) == PERIOD
        ls.answer(end, wall=0.0)
    assert run_ticks(ls, 100) == 0 and ls.lagging() == ['excitation']   # 125 needs 95
    ls.waiting(10.0)
    assert not ls.timed_out(10.4)
    assert ls.timed_out(10.5)                         # the sequencer ended its run
    assert ls.source_timeouts == 1 and ls.source_timeout_ticks == [(120, 'excitation')]
    assert ls.locked and ls.timeouts == 0             # still in lockstep with the answer
    assert run_ticks(ls, 100) == PERIOD
    ls.source('excitation', 130)                      # back: paced again
    assert ls.counters()['lockstep_paced_sources'] == ['excitation', 'stroke_loop']


def test_without_a_window_sources_are_not_paced():
    ls = Lockstep(PERIOD, window_ticks=0)
    run_ticks(ls, 100)
    ls.answer(100)
    ls.source('stroke_loop', 0)
    assert run_ticks(ls, 100) == PERIOD and ls.sources == {}
    with pytest.raises(ValueError, match='window_ticks'):
        Lockstep(PERIOD, window_ticks=-1)


def test_a_waived_block_stands_in_for_its_answer_and_holds_the_clock_until_a_real_one():
    """The injector dropped the wrench of the block ending at 110: its notice lets the
    simulator on to 115 without a time-out, while /clock stays at 110 (the newest block a
    setpoint answered, 105, plus a period) until a setpoint answers a later block."""
    ls = Lockstep(PERIOD, timeout_s=1.0, window_ticks=30)
    run_ticks(ls, 100)
    ls.answer(100, wall=0.0)
    assert run_ticks(ls, 100) == PERIOD
    ls.answer(105, wall=0.0)
    assert ls.clock_limit() is None                  # nothing waived: any clock
    assert run_ticks(ls, 100) == PERIOD and ls.tick == 110
    assert ls.waive(110, wall=0.1) == 'accepted'
    assert ls.waived == 1 and ls.answers == 2 and ls.timeouts == 0
    assert ls.clock_limit() == 110
    assert ls.answer(105) == 'duplicate'             # the bridge's catch-up step repeats it
    assert run_ticks(ls, 100) == PERIOD and ls.tick == 115     # the next block runs
    assert ls.waive(115) == 'accepted' and ls.clock_limit() == 110
    assert run_ticks(ls, 100) == PERIOD
    assert ls.answer(120) == 'accepted' and ls.clock_limit() is None
    assert ls.waive(120) == 'duplicate' and ls.waived == 2


def test_while_the_clock_is_held_a_source_is_expected_only_as_far_as_it():
    """A source that stamps from /clock cannot pass the held clock: after two waived blocks
    (clock held at 110) the block ending at 120 needs the source at min(120, 110 + 5) - 30 =
    85, not 90; once a setpoint answers (120), the next block needs 125 - 30 = 95 again."""
    ls = Lockstep(PERIOD, timeout_s=1.0, window_ticks=30)
    run_ticks(ls, 100)
    ls.answer(100)
    ls.source('excitation', 85)
    run_ticks(ls, 100)
    ls.answer(105)
    run_ticks(ls, 100)
    ls.waive(110)
    assert run_ticks(ls, 100) == PERIOD                 # 115 needs 85
    ls.waive(115)
    assert ls.lagging() == [] and run_ticks(ls, 100) == PERIOD
    ls.answer(120)
    assert ls.lagging() == ['excitation'] and run_ticks(ls, 100) == 0     # 125 needs 95


def test_a_waive_while_unlocked_is_ignored():
    ls = Lockstep(PERIOD)
    run_ticks(ls, 20)
    assert ls.waive(20) == 'unlocked' and not ls.locked and ls.waived == 0


def test_the_clock_never_runs_backwards():
    ls = Lockstep(PERIOD)
    ls.ticked(1)
    ls.ticked(2)
    with pytest.raises(ValueError, match='backwards'):
        ls.ticked(2)
    with pytest.raises(ValueError):
        Lockstep(0)
    with pytest.raises(ValueError):
        Lockstep(5, timeout_s=float('nan'))


# ---- the server's loop at the wire -------------------------------------------------------------

def _listener():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 0))
    s.settimeout(0.05)
    return s


class Bridge:
    """The test as the command bridge: reads LCEL, answers block ends with HXSP."""

    def __init__(self, server):
        self.cells = _listener()
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.server = server
        self.stamps = []
        self.seq = 0

    def read(self, quiet_s=0.3, max_s=5.0):
        """Every LCEL datagram queued, until none came for ``quiet_s`` (at most ``max_s``: a rig
        that streams on must not hang the test)."""
        last = start = time.monotonic()
        while time.monotonic() - last < quiet_s and time.monotonic() - start < max_s:
            try:
                data, _ = self.cells.recvfrom(256)
            except (TimeoutError, socket.timeout):
                continue
            last = time.monotonic()
            self.stamps.append(wire.decode_load_cell(data).time)

    def answer(self, sample_time):
        self.seq += 1
        self.tx.sendto(wire.encode_setpoint(self.seq, sample_time + 0.0025, 0.0, 0.0, 0.0,
                                            sample_time),
                       tuple(self.server.sock_in.getsockname()))

    def close(self):
        self.cells.close()
        self.tx.close()


@pytest.fixture
def lockstep_rig():
    fb = _listener()
    bridge_cells = _listener()
    cfg = ServerConfig(load_cell_address=bridge_cells.getsockname(),
                       setpoint_address=('127.0.0.1', 0), feedback_address=fb.getsockname(),
                       lockstep_period_ticks=PERIOD, lockstep_timeout_s=0.4, sim_epoch_s=1.0)
    server = RigServer(Rig(load_case('600L'), RigConfig(noise=0.0, cell_offset=0.0)), cfg).open()
    bridge = Bridge(server)
    bridge.cells.close()
    bridge.cells = bridge_cells
    stop = threading.Event()
    thread = threading.Thread(target=server.run_lockstep, args=(stop,), daemon=True)
    thread.start()
    yield server, bridge
    stop.set()
    thread.join(2.0)
    server.close()
    bridge.close()
    fb.close()


def _wait_for(condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.005)
    return condition()


def test_server_steps_one_period_per_answer_with_simulated_stamps(lockstep_rig):
    server, bridge = lockstep_rig
    assert _wait_for(lambda: server.rig.steps >= 20)          # unlocked: wall-paced
    block = server.rig.steps // PERIOD * PERIOD
    bridge.answer(1.0 + block * 0.001)
    assert _wait_for(lambda: server.lockstep.locked)
    awaited = server.lockstep.awaited
    assert _wait_for(lambda: server.rig.steps == awaited)
    time.sleep(0.2)                                           # no answer: no step
    assert server.rig.steps == awaited and server.lockstep.timeouts == 0
    for k in range(4):
        bridge.answer(1.0 + (awaited + PERIOD * k) * 0.001)
        assert _wait_for(lambda k=k: server.rig.steps == awaited + PERIOD * (k + 1))
    bridge.answer(1.0 + (awaited + PERIOD * 3) * 0.001)      # a duplicate: ignored
    time.sleep(0.1)
    assert server.rig.steps == awaited + PERIOD * 4
    assert server.lockstep.duplicates == 1
    bridge.read(quiet_s=0.05)       # well inside the rig's 0.4 s wait: it is still locked
    assert server.lockstep.timeouts == 0
    stamps = bridge.stamps
    assert len(stamps) >= server.rig.steps - server.send_errors - 1   # (UDP on a loaded host)
    assert all(b > a for a, b in zip(stamps, stamps[1:]))     # monotonic simulated clock
    ticks = [(t - 1.0) / 0.001 for t in stamps]
    assert all(abs(k - round(k)) < 1e-6 for k in ticks)       # on the rig's tick grid
    assert stamps[-1] == pytest.approx(1.0 + server.rig.steps * 0.001, abs=1e-12)


def test_server_takes_a_waived_block_as_its_answer_without_a_time_out(lockstep_rig):
    """The injector's notice of a dropped wrench (``waive_block``, from any thread) lets the
    loop on by one period, counted as waived; the next real answer goes on as before."""
    server, bridge = lockstep_rig
    assert _wait_for(lambda: server.rig.steps >= 20)
    bridge.answer(1.0 + server.rig.steps // PERIOD * PERIOD * 0.001)
    assert _wait_for(lambda: server.lockstep.locked)
    awaited = server.lockstep.awaited
    assert _wait_for(lambda: server.rig.steps == awaited)
    server.waive_block(1.0 + awaited * 0.001)
    assert _wait_for(lambda: server.rig.steps == awaited + PERIOD)
    assert server.lockstep.clock_limit() == awaited               # /clock held at the block
    bridge.answer(1.0 + (awaited + PERIOD) * 0.001)
    assert _wait_for(lambda: server.rig.steps == awaited + 2 * PERIOD)
    assert server.lockstep.clock_limit() is None
    assert server.lockstep.waived == 1 and server.lockstep.timeouts == 0
    assert server.answer_results.get('waive_accepted') == 1


def test_server_times_out_a_missing_answer_and_reports_it(lockstep_rig):
    server, bridge = lockstep_rig
    assert _wait_for(lambda: server.rig.steps >= 10)
    bridge.answer(1.0 + server.rig.steps // PERIOD * PERIOD * 0.001)
    assert _wait_for(lambda: server.lockstep.locked)
    assert _wait_for(lambda: server.lockstep.timeouts >= 1)   # nobody answers: 0.4 s, counted
    c = server.counters()
    assert c['lockstep_timeouts'] >= 1
    assert c['lockstep_longest_wait_s'] >= 0.4
    assert _wait_for(lambda: server.lockstep.unlocked_ticks > 0)   # then moves on, counted


def test_a_fault_scheduled_in_simulated_time_acts_from_its_tick():
    cfg = ServerConfig(lockstep_period_ticks=PERIOD, sim_epoch_s=1.0)
    server = RigServer(Rig(load_case('600L'), RigConfig(noise=0.0, cell_offset=0.0)), cfg)
    server.set_fault('nan_burst', 0.010, start=1.020)      # set at 1.000 s: from tick 20 on
    active = []
    for _ in range(40):
        server.tick_lockstep()
        active.append(server.fault_active('nan_burst'))
    ticks = [k + 1 for k, on in enumerate(active) if on]
    assert ticks == list(range(20, 30))                     # [1.020, 1.030) s: ten ticks
    assert server.fault_ticks['nan_burst'] == 10
