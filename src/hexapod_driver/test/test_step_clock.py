"""step_clock: steps on the grid t0 + k dt whatever the trigger times; at most one step ahead of
the clock; the watchdog runs a step at its deadline; bounded catch-up (after a stall the missed
steps run unsent, only the newest goes out), re-anchoring after a long stall; re-phasing;
hypothesis: arbitrary trigger sequences keep every invariant."""
import math

import pytest
from hypothesis import given, settings, strategies as st

from hexapod_driver.step_clock import StepClock

DT = 0.005


def test_commands_on_time_step_once_each_half_a_period_ahead():
    clock = StepClock(DT)
    t = 100.0
    steps = clock.on_command(t)
    assert [s.index for s in steps] == [1]
    assert steps[0].stamp == pytest.approx(t + 0.5 * DT, abs=1e-12)    # phase 0.5
    t0 = clock.t0
    for j in range(1, 50):
        now = t + j * DT
        steps = clock.on_command(now)
        assert [s.index for s in steps] == [j + 1]
        assert steps[0].stamp == t0 + (j + 1) * DT
        assert 0.0 < steps[0].stamp - now <= DT
    assert clock.command_steps == 50 and clock.watchdog_steps == 0 and clock.deadline_misses == 0


def test_a_late_command_runs_the_missed_steps_and_an_early_one_none():
    clock = StepClock(DT)
    clock.on_command(0.0)                          # step 1 at 0.0025; t0 = -0.0025
    assert clock.on_command(0.001) == []           # same interval: only stored
    steps = clock.on_command(0.0126)               # (0.0126 + 0.0025) / 0.005 = 3.02 -> ceil 4
    assert [s.index for s in steps] == [2, 3, 4]
    assert [s.stamp for s in steps] == [clock.t0 + k * DT for k in (2, 3, 4)]
    assert steps[-1].stamp - 0.0126 <= DT
    assert clock.catch_up_steps == 2


def test_watchdog_runs_a_step_at_its_deadline_only():
    clock = StepClock(DT, watchdog_periods=1.5)
    clock.on_command(0.0)                          # step 1 valid at 0.0025
    deadline = clock.deadline()                    # of step 2: t1 + 1.5 dt = 0.01
    assert deadline == pytest.approx(0.0025 + 1.5 * DT, abs=1e-12)
    assert clock.on_watchdog(deadline - 1e-6) == []
    steps = clock.on_watchdog(deadline + 1e-6)
    assert [s.index for s in steps] == [2] and not steps[0].late
    assert steps[0].stamp == clock.t0 + 2 * DT
    # the thread wakes 3.2 periods late: the overdue steps back to back, the oldest marked late
    now = clock.deadline() + 3.2 * DT
    steps = clock.on_watchdog(now)
    assert [s.index for s in steps] == [3, 4, 5, 6]
    assert [s.late for s in steps] == [True, True, True, False]
    assert clock.late_steps == 3 and clock.deadline_misses == 3


def test_a_stall_runs_the_missed_steps_but_sends_only_the_newest():
    clock = StepClock(DT, max_catch_up=20)
    for j in range(10):
        clock.on_command(j * DT)
    t0 = clock.t0
    now = 9 * DT + 0.3                             # 300 ms stall: 60 steps due
    steps = clock.on_command(now)
    assert [s.index for s in steps] == list(range(11, 71))          # the grid is kept
    assert [s.stamp for s in steps] == [t0 + k * DT for k in range(11, 71)]
    assert [s.send for s in steps] == [False] * 59 + [True]         # no burst: the newest only
    assert clock.stalls == 1 and clock.skipped_steps == 59 and clock.re_anchors == 0
    assert steps[-1].stamp - now <= DT


def test_a_stall_beyond_max_silent_re_anchors_forward():
    clock = StepClock(DT, max_catch_up=20, max_silent=40)
    for j in range(10):
        clock.on_command(j * DT)
    last = clock.last_stamp
    now = 9 * DT + 1.0                             # 1 s stall: 200 steps due > 20 + 40
    steps = clock.on_command(now)
    assert len(steps) == 1 and steps[0].index == 11 and steps[0].send
    assert steps[0].stamp == pytest.approx(now + 0.5 * DT, abs=1e-12) and steps[0].stamp > last
    assert clock.re_anchors == 1 and clock.gap_steps == 199
    # and the grid goes on from the new anchor
    nxt = clock.on_command(now + DT)
    assert [s.index for s in nxt] == [12]
    assert nxt[0].stamp == pytest.approx(steps[0].stamp + DT, abs=1e-12)


def test_rephase_moves_the_grid_to_the_commands_only_when_off_and_monotonic():
    clock = StepClock(DT)
    clock.on_command(0.0)                          # grid: stamps 0.0025 + k dt
    assert not clock.rephase(0.0052)               # arrives 0.4 into its interval: fine
    assert clock.rephase(0.0074)                   # 0.84 into it: move
    steps = clock.on_command(0.0074)
    assert steps[0].stamp == pytest.approx(0.0074 + 0.5 * DT, abs=1e-12)
    assert clock.rephases == 1


def test_parameters_are_checked():
    with pytest.raises(ValueError, match='dt'):
        StepClock(0.0)
    with pytest.raises(ValueError, match='watchdog_periods'):
        StepClock(DT, watchdog_periods=0.5)
    with pytest.raises(ValueError, match='phase'):
        StepClock(DT, phase=1.0)
    with pytest.raises(ValueError, match='max_catch_up'):
        StepClock(DT, max_catch_up=0)
    with pytest.raises(ValueError, match='max_silent'):
        StepClock(DT, max_silent=-1)


events = st.lists(st.tuples(st.sampled_from(['command', 'command', 'watchdog', 'rephase']),
                            st.one_of(st.floats(0.0, 2.0), st.floats(0.0, 0.2),
                                      st.floats(0.0, 40.0))),
                  min_size=1, max_size=200)


@settings(max_examples=300, deadline=None)
@given(events, st.sampled_from([0.001, 0.002, 0.005, 0.01]), st.floats(1.0, 3.0),
       st.integers(1, 30), st.integers(0, 300))
def test_any_trigger_sequence_keeps_the_grid(evts, dt, wp, max_catch_up, max_silent):
    """Gaps are in periods. Invariants: indices +1 each; stamps increase, by exactly dt except at
    the counted re-anchors; the newest stamp is never more than one dt after the trigger time;
    a command leaves no step that is due undone."""
    clock = StepClock(dt, watchdog_periods=wp, max_catch_up=max_catch_up, max_silent=max_silent)
    now = 1000.0
    prev = None
    moved = False                      # grid re-anchored since the previous step
    for kind, gap in evts:
        now += gap * dt
        before = (clock.re_anchors, clock.rephases)
        if kind == 'rephase':
            clock.rephase(now)
            steps = []
        elif kind == 'command':
            steps = clock.on_command(now)
        else:
            steps = clock.on_watchdog(now)
        moved |= (clock.re_anchors, clock.rephases) != before
        assert sum(s.send for s in steps) <= max_catch_up                 # never a burst
        assert len(steps) <= max_catch_up + max_silent
        assert not steps or steps[-1].send
        for s in steps:
            assert s.stamp == clock.t0 + s.index * dt
            if prev is not None:
                assert s.index == prev.index + 1
                assert s.stamp > prev.stamp
                if not moved:
                    assert s.stamp - prev.stamp == pytest.approx(dt, rel=1e-9, abs=1e-12)
            moved = False
            prev = s
        if steps:
            assert steps[-1].stamp - now <= dt * (1 + 1e-6)  # never more than one step ahead
        if kind == 'command':
            assert clock.t0 + (clock.k + 1) * dt > now - 1e-9 * dt    # nothing due left undone
        if kind == 'watchdog':
            assert clock.deadline() > now - 1e-9 * dt
    assert clock.steps == clock.command_steps + clock.watchdog_steps
    assert math.isfinite(clock.max_late)
