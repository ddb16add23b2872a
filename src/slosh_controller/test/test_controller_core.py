"""controller_core: the controller node's logic on plain values, against closed forms and the
behaviour the node states (filling lost estimates, watchdog, engage, peak-gain check, fade)."""
import math

import control as ct
import numpy as np
import pytest

from slosh_common.params import defaults
from slosh_controller import controller_file
from slosh_controller.controller_core import (MAX_FILL, PARAMETERS, ControllerCore,
                                              ControllerCoreError, disengage_cause)
from slosh_controller.engage_logic import MODE_AT_MAXIMUM, MODE_IMMEDIATE
from slosh_model.plant_case import load_case

RATE = 200.0
DT = 1.0 / RATE


@pytest.fixture(scope='module')
def case():
    return load_case('600L')


def lowpass_file(case, gain, w=50.0, name='test_lowpass'):
    """K(s) = gain / (s / w + 1): DC gain = peak gain = ``gain``."""
    sys_c = ct.ss(ct.tf([gain], [1.0 / w, 1.0]))
    return controller_file.from_document(
        controller_file.make_document(name, 'first', case, sys_c, rates=(RATE,)))


def core_with(case, gain=0.01, **params):
    core = ControllerCore(dict(control_rate_hz=RATE, **params))
    ok, message = core.install(lowpass_file(case, gain))
    assert ok, message
    return core


def engage_now(core, t0=0.0, force=0.0):
    assert core.request(True, MODE_IMMEDIATE)[0]
    step = core.on_estimate(t0, force, True, t0)
    assert step.engaged_now and core.state() == 'engaged'
    return t0


def test_table_defaults_are_the_documented_ones():
    p = defaults(PARAMETERS)
    assert p['estimate_timeout_s'] == 0.05 and p['fade_s'] == 0.3 and p['max_invalid'] == 3
    assert p['control_rate_hz'] == 200.0 and p['case'] == '600L'


def test_steady_state_output_is_the_dc_gain_times_the_force(case):
    """A cold start at constant input F converges to K(0) F = gain F."""
    core = core_with(case, gain=0.01)
    engage_now(core)
    out = [core.on_estimate(k * DT, 200.0, True, k * DT).command for k in range(1, 400)]
    assert out[-1] == pytest.approx(0.01 * 200.0, rel=1e-6)
    assert abs(out[0]) < 0.01 * 200.0 * 0.5          # starts near 0 (cold start)


@pytest.mark.parametrize('missing', [1, 3, MAX_FILL])
def test_lost_estimates_are_filled_so_a_ramp_input_gives_the_uninterrupted_output(case, missing):
    """Interpolation is exact for an input linear in time: the output after a gap equals the
    output of the stream without the gap."""
    ref, gap = core_with(case), core_with(case)
    engage_now(ref), engage_now(gap)
    ramp = lambda k: 5.0 + 30.0 * k * DT              # noqa: E731  N
    lost = set(range(20, 20 + missing))
    for k in range(1, 40):
        r = ref.on_estimate(k * DT, ramp(k), True, k * DT)
        if k not in lost:
            g = gap.on_estimate(k * DT, ramp(k), True, k * DT)
            assert g.command == pytest.approx(r.command, rel=1e-12, abs=1e-15)
    assert gap.counts['filled_steps'] == missing
    assert ref.counts['filled_steps'] == 0


def test_a_gap_longer_than_max_fill_is_not_filled(case):
    core = core_with(case)
    engage_now(core)
    core.on_estimate(DT, 10.0, True, DT)
    core.on_estimate((MAX_FILL + 3) * DT, 10.0, True, (MAX_FILL + 3) * DT)
    assert core.counts['filled_steps'] == 0


def test_duplicate_and_older_stamps_are_dropped(case):
    core = core_with(case)
    assert core.on_estimate(1.0, 0.0, True, 1.0) is not None
    assert core.on_estimate(1.0, 0.0, True, 1.0) is None
    assert core.on_estimate(0.5, 0.0, True, 1.0) is None
    assert core.counts['out_of_order'] == 2 and core.counts['estimates'] == 1


def test_nan_and_invalid_estimates_never_reach_the_command(case):
    core = core_with(case)
    engage_now(core)
    for k, (f, valid) in enumerate([(math.nan, True), (math.inf, True), (10.0, False)], 1):
        assert math.isfinite(core.on_estimate(k * DT, f, valid, k * DT).command)
    assert core.counts['invalid_estimates'] == 3
    # max_invalid (3) in a row: the controller fades out with 'invalid input'
    assert core.state() != 'engaged'
    assert disengage_cause(core.last_disengage_reason) == 'invalid_input'


def test_watchdog_quiet_within_the_timeout(case):
    core = core_with(case, estimate_timeout_s=0.05)
    engage_now(core)
    assert core.watchdog(0.04) is None
    assert core.counts['watchdog_steps'] == 0


def test_watchdog_holds_then_fades_out_within_max_invalid_plus_fade(case):
    """Without estimates: max_invalid held periods, then a fade of fade_s; the watchdog steps
    at most max_invalid + ceil(fade_s / dt) + 1 periods at once and ends disengaged."""
    core = core_with(case, estimate_timeout_s=0.05, fade_s=0.3, max_invalid=3)
    engage_now(core)
    for k in range(1, 100):
        core.on_estimate(k * DT, 100.0, True, k * DT)
    last = 99 * DT
    out, stamp = core.watchdog(last + 1.0)
    assert stamp == last + 1.0            # no sample behind it: stamped when it was computed
    assert out == 0.0
    assert core.state() == 'disengaged' and not core.ctl.active
    assert core.counts['watchdog_steps'] <= 3 + math.ceil(0.3 / DT) + 1
    assert core.counts['watchdog_events'] == 1
    assert disengage_cause(core.last_disengage_reason) == 'estimate_timeout'
    assert core.last_disengage_reason.startswith('no estimate for 1.000 s')
    assert core.watchdog(last + 2.0) is None            # inactive: nothing more to do


def test_fade_out_is_a_raised_cosine_of_fade_s(case):
    """Constant input at steady state y: after a disengage request the command is
    y (1 + cos(pi k dt / fade_s)) / 2, 0 after fade_s."""
    core = core_with(case, gain=0.01, fade_s=0.3)
    engage_now(core)
    for k in range(1, 400):
        y = core.on_estimate(k * DT, 200.0, True, k * DT).command
    assert core.request(False) == (True, 'disengaging (fade-out)')
    n = int(round(0.3 / DT))
    for j in range(1, n + 5):
        out = core.on_estimate((399 + j) * DT, 200.0, True, (399 + j) * DT).command
        expected = y * (1 + math.cos(math.pi * min(j, n) / n)) / 2
        assert out == pytest.approx(expected, abs=1e-9 * abs(y))
    assert core.state() == 'disengaged'
    assert core.counts['disengages'] == 1 and core.counts['fault_disengages'] == 0


def test_engages_at_the_force_maximum_of_a_sine(case):
    """F = A sin(w t): armed at t = 0.1 s, the first maximum of |F| after arming is at
    t = pi / (2 w) (w t = pi/2); the core engages within a sample of it."""
    w, amp = case.omega0, 375.0
    core = core_with(case)
    fired = None
    for k in range(0, int(3.0 / DT)):
        t = k * DT
        if k == int(0.1 / DT):
            assert core.request(True, MODE_AT_MAXIMUM) == (
                True, 'armed: engaging at the next force maximum')
            assert core.state() == 'armed'
        if core.on_estimate(t, amp * math.sin(w * t), True, t).engaged_now:
            fired = t
            break
    assert fired == pytest.approx(math.pi / (2 * w), abs=1.5 * DT)
    assert core.engaged_since == fired and core.counts['engages'] == 1


def test_peak_gain_above_max_gain_is_refused_and_the_controller_in_force_stays(case):
    core = core_with(case, gain=0.05, max_gain=0.1)
    before = core.ctl
    ok, message = core.install(lowpass_file(case, 0.2, name='too_big'))
    assert not ok and 'peak gain 0.2' in message and 'max_gain 0.1' in message
    assert core.ctl is before and core.counts['refused_loads'] == 1
    # 0 = no check
    free = ControllerCore(dict(control_rate_hz=RATE, max_gain=0.0))
    assert free.install(lowpass_file(case, 0.2))[0]


def test_load_refused_while_engaged(case):
    core = core_with(case)
    engage_now(core)
    ok, message = core.install(lowpass_file(case, 0.01, name='other'))
    assert not ok and 'disengage first' in message


def test_emergency_stop_fades_out_with_its_cause(case):
    core = core_with(case)
    engage_now(core)
    core.emergency_stop()
    assert not core.ctl.engaged
    assert disengage_cause(core.last_disengage_reason) == 'emergency_stop'
    assert any('emergency stop' in text for _, text in core.take_log())
    assert core.take_log() == []


def test_hexapod_not_armed_refuses_engage_and_fades_an_engaged_controller(case):
    core = core_with(case)
    engage_now(core)
    core.hexapod(False, 'stopping', 'feedback lost')
    assert not core.ctl.engaged
    assert core.last_disengage_reason == 'hexapod stopping: feedback lost'
    assert disengage_cause(core.last_disengage_reason) == 'hexapod_not_armed'
    ok, message = core.request(True, MODE_IMMEDIATE)
    assert not ok and 'not armed (stopping: feedback lost)' in message
    core.hexapod(True, 'armed')
    assert core.request(True, MODE_IMMEDIATE)[0]
    assert disengage_cause('hexapod emergency_stop: estop topic') == 'emergency_stop'


def test_watchdog_commands_brake_with_the_newest_platform_velocity(case):
    """No estimates, no slosh force (the law's own output is 0): the watchdog's fade-out is the
    exit brake alone, -v / exit_brake_s at the end of the fade with the velocity the setpoints
    last gave, then tapered to 0; every command stamped at its computation time, none twice."""
    v, tau = 0.05, 0.3
    for velocity, expected in ((v, -v / tau), (None, 0.0)):
        core = core_with(case, estimate_timeout_s=0.05, fade_s=0.3, max_invalid=3,
                         exit_brake_s=tau)
        engage_now(core)
        for k in range(1, 100):
            if velocity is not None:
                core.on_setpoint(0.0, 0.0, k * DT, velocity=velocity)
            core.on_estimate(k * DT, 0.0, True, k * DT)
        outs, now = [], 99 * DT + 0.06
        while (result := core.watchdog(now)) is not None:
            out, stamp = result
            assert stamp == now
            assert core.watchdog(now) is None           # no time passed: nothing new
            outs.append(out)
            now += DT
        assert min(outs) == pytest.approx(expected, rel=0.01, abs=1e-12)
        assert max(outs) <= 1e-12 and abs(outs[-1]) < 0.01 * v / tau
        assert core.state() == 'disengaged'


def test_a_fault_stays_the_cause_when_the_bridge_stops_during_the_fade(case):
    """Estimates lost, the watchdog fades out (with the exit brake's tail, the platform velocity
    known from the setpoints); the bridge then stops on its command time-out: the cause
    reported is still the lost estimates, not the stop that followed from them."""
    core = core_with(case, estimate_timeout_s=0.05, fade_s=0.3, exit_brake_s=0.3)
    engage_now(core)
    for k in range(1, 100):
        core.on_setpoint(0.0, 0.0, k * DT, velocity=0.05)
        core.on_estimate(k * DT, 100.0, True, k * DT)
    core.watchdog(99 * DT + 0.1)
    assert core.ctl.mode == 'fading'                    # the tail of the exit brake
    core.hexapod(False, 'stopping', 'no controller command for 1.010 s')
    assert disengage_cause(core.last_disengage_reason) == 'estimate_timeout'


def test_unknown_mode_and_no_controller():
    core = ControllerCore(dict(control_rate_hz=RATE))
    assert core.request(True, MODE_IMMEDIATE)[0] is False
    assert core.on_estimate(0.0, 1.0, True, 0.0).command == 0.0


def test_state_init_checked():
    with pytest.raises(ControllerCoreError, match='zero'):
        ControllerCore(dict(state_init='warm'))
    with pytest.raises(ControllerCoreError, match='engage_ramp_s'):
        ControllerCore(dict(state_init='track', engage_ramp_s=0.0))


def test_diagnostics_name_state_and_disengage_cause(case):
    core = core_with(case)
    engage_now(core)
    core.emergency_stop()
    timing = dict(rate_hz=0.0, max_age_window_s=0.0, deadline_s=DT, deadline_misses=0,
                  missed_samples=0, overruns=0, max_busy_window_s=0.0)
    level, message, values = core.diagnostics(0.01, timing)
    assert level == 'warn' and message == 'fading: emergency stop'
    assert values['state'] == 'fading' and values['disengage_cause'] == 'emergency_stop'
    assert np.isfinite(values['last_command'])


def test_a_scheduled_engage_arms_at_its_sample_time_whenever_the_request_came(case):
    """not_before: the engage instant is the first estimate stamped at or after it, for a
    request that arrived long before or one period before."""
    engaged_at = []
    for request_at in (0.0, 0.5 - DT):
        core = core_with(case)
        for k in range(200):
            t = k * DT
            if abs(t - request_at) < 1e-9:
                ok, message = core.request(True, MODE_IMMEDIATE, not_before=0.5)
                assert ok and 'armed from t=0.5' in message and core.state() == 'armed'
                assert core.busy()
            step = core.on_estimate(t, 10.0, True, t)
            if step.engaged_now:
                engaged_at.append(core.engaged_since)
    assert engaged_at == [pytest.approx(0.5, abs=1e-12)] * 2


def test_a_scheduled_engage_is_cancelled_by_a_disengage_and_bad_times_are_refused(case):
    core = core_with(case)
    assert core.request(True, MODE_AT_MAXIMUM, not_before=1.0)[0]
    assert core.request(False) == (True, 'disengaging (fade-out)')
    assert core.state() == 'disengaged' and not core.busy()
    for t in range(300):
        assert not core.on_estimate(t * DT, 10.0, True, t * DT).engaged_now
    for bad in (math.nan, -1.0, math.inf):
        ok, message = core.request(True, MODE_IMMEDIATE, not_before=bad)
        assert not ok and 'not_before' in message
    # a time already passed: armed at once
    assert core.request(True, MODE_IMMEDIATE, not_before=0.1)[1] == 'engaging at the next estimate'


def test_the_setpoint_feeds_the_stroke_schedule_and_a_stale_one_is_counted(case):
    """A static gain of 2e-3 (m/s^2)/N with a stroke schedule (X_max 30 mm at w = 4 rad/s):
    a constant 1000 N asks for 2 m/s^2, i.e. 125 mm at w; with the platform at rest 10 mm off
    centre the scale is (30 - 10) / 125. The setpoint answering the previous estimate is
    fresh; one that answers an older estimate is counted."""
    doc = controller_file.make_document('static', 'first', case, ct.ss([], [], [], [[2e-3]]),
                                        rates=(RATE,), schedule={
                                            'kind': 'stroke', 'stroke_m': 0.03,
                                            'omega_rad_s': 4.0, 'window_s': 0.05,
                                            'offset_window_s': 0.05})
    core = ControllerCore(dict(control_rate_hz=RATE, engage_ramp_s=0.1, state_init='track'))
    assert core.install(controller_file.from_document(doc))[0]
    engage_now(core, 0.0, 1000.0)
    for k in range(1, 100):
        core.on_setpoint(0.01, 0.0, (k - 1) * DT)
        step = core.on_estimate(k * DT, 1000.0, True, k * DT)
    assert core.ctl.schedule_gain == pytest.approx(0.02 / (2.0 / 16.0), rel=1e-12)
    assert step.command == pytest.approx(0.02 / (2.0 / 16.0) * 2.0, rel=1e-9)
    assert core.counts['stale_positions'] == 0
    core.on_setpoint(0.01, 0.0, 90 * DT)
    core.on_estimate(101 * DT, 1000.0, True, 101 * DT)
    assert core.counts['stale_positions'] == 1
    core.on_setpoint(math.nan, 0.0, 100 * DT)       # ignored: the last good one stays
    assert core.position == (0.01, 0.0)
