"""The experiment timeline: slot-grid stamps whatever the timer does, the engage scheduled
ahead with its instant, done after the control time."""
import math

import pytest

from slosh_controller.experiment_schedule import ExperimentSchedule, ScheduleError
from slosh_model.plant_case import load_case
from slosh_model.scenario import load_scenario

RATE = 100.0
T0 = 15.0


@pytest.fixture(scope='module')
def scenario():
    return load_scenario('standard', load_case('600L'))


def run(schedule, calls, engaged_since=None):
    out = []
    for now in calls:
        if engaged_since is not None and now >= engaged_since + 0.02:
            control = schedule.engaged(engaged_since)
            if control is not None:
                out.append(('event', 'control'))
        out.extend((a.kind, a.phase, a.t, a.acceleration, a.not_before)
                   for a in schedule.due(now))
    return out


def test_a_late_or_irregular_timer_gives_the_same_actions_with_the_same_stamps(scenario):
    end = T0 + scenario.excitation.duration + scenario.free_motion + scenario.control + 2.0
    on_time = [T0 + k / RATE for k in range(int((end - T0) * RATE))]
    # a timer that skips up to 7 slots at a time and fires off the grid
    irregular, t = [], T0 - 0.003
    while t < end:
        irregular.append(t)
        t += (1 + (len(irregular) * 7919) % 7) / RATE + 0.0013
    irregular.append(end)
    a = run(ExperimentSchedule(scenario, RATE, T0), on_time + [end], engaged_since=27.345)
    b = run(ExperimentSchedule(scenario, RATE, T0), irregular, engaged_since=27.345)
    strip = [x for x in a if x[0] != 'event' or x[1] != 'control']
    assert strip == [x for x in b if x[0] != 'event' or x[1] != 'control']
    stamps = [x[2] for x in strip if x[0] == 'command']
    # one command per slot, on the grid t0 + j / rate
    assert stamps == pytest.approx([T0 + j / RATE for j in range(len(stamps))], abs=1e-9)


def test_the_timeline_follows_the_scenario(scenario):
    sched = ExperimentSchedule(scenario, RATE, T0, engage_lead_s=0.5)
    actions = sched.due(T0 + 100.0)    # not engaged: runs until the engage deadline
    events = {a.phase: a.t for a in actions if a.kind == 'event'}
    t_free = T0 + scenario.excitation.duration
    assert events['excitation'] == T0
    # the first slot at or after the end of the profile
    assert events['free_motion'] == pytest.approx(
        T0 + math.ceil(scenario.excitation.duration * RATE) / RATE, abs=1e-9)
    engage = [a for a in actions if a.kind == 'engage']
    assert len(engage) == 1
    t_engage = events['free_motion'] + scenario.free_motion
    assert engage[0].not_before == pytest.approx(t_engage, abs=1e-9)
    assert engage[0].t == pytest.approx(t_engage - 0.5, abs=1e-9)
    assert engage[0].mode == scenario.engage_mode
    fail = [a for a in actions if a.kind == 'fail']
    assert len(fail) == 1 and fail[0].t == pytest.approx(t_engage + 5.0, abs=1e-9)
    assert 'did not engage' in fail[0].detail['reason']
    # the excitation's commands are its profile at the slot times, zero from free motion on
    commands = [a for a in actions if a.kind == 'command']
    for a in commands:
        expected = (scenario.excitation.acceleration(a.t - T0) if a.t < t_free - 1e-9 else 0.0)
        assert a.acceleration == pytest.approx(expected, abs=1e-12)
    # the held samples end near rest: the profile's integral is zero, and the rectangle rule
    # of a smooth profile that vanishes at both ends errs by far less than 1 um/s
    assert abs(sum(a.acceleration for a in commands)) / RATE < 1e-6


def test_done_follows_the_engage_instant_by_the_control_time(scenario):
    sched = ExperimentSchedule(scenario, RATE, T0)
    sched.due(27.0)
    control = sched.engaged(27.3456)
    assert control.phase == 'control' and control.detail['engaged_since'] == 27.3456
    assert sched.engaged(27.4) is None
    actions = sched.due(27.3456 + scenario.control + 1.0)
    done = [a for a in actions if a.kind == 'event' and a.phase == 'done']
    assert len(done) == 1
    assert done[0].t == pytest.approx(math.ceil((27.3456 + scenario.control) * RATE) / RATE,
                                      abs=1e-9)
    assert [a.kind for a in actions if a.t == done[0].t] == ['command', 'disengage', 'event',
                                                             'end']
    assert sched.finished and sched.due(1e6) == []


def test_the_end_hold_sends_zero_commands_for_its_time_after_done(scenario):
    """end_hold_s = 2 s at 100 Hz: 200 more slots of zero commands after done's own, then
    'end' on the last; no second disengage."""
    sched = ExperimentSchedule(scenario, RATE, T0, end_hold_s=2.0)
    sched.due(27.0)
    sched.engaged(27.3456)
    actions = sched.due(1e6)
    t_done = next(a.t for a in actions if a.kind == 'event' and a.phase == 'done')
    after = [a for a in actions if a.t > t_done + 1e-9]
    assert [a.kind for a in after].count('command') == 200
    assert all(a.acceleration == 0.0 for a in after if a.kind == 'command')
    assert [a.kind for a in actions].count('disengage') == 1
    assert after[-1].kind == 'end' and after[-1].t == pytest.approx(t_done + 2.0, abs=1e-9)
    assert sched.finished


@pytest.mark.parametrize('bad', [dict(rate_hz=0.0), dict(t0=math.nan), dict(engage_lead_s=-1.0),
                                 dict(end_hold_s=-0.5)])
def test_bad_arguments_are_refused_by_name(scenario, bad):
    args = dict(dict(rate_hz=RATE, t0=T0), **bad)
    with pytest.raises(ScheduleError, match=next(iter(bad))):
        ExperimentSchedule(scenario, **args)
