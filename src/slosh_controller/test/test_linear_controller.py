"""linear_controller: the recursion against its closed form, bumpless engage/disengage,
bad input never reaching the output."""
import math

import numpy as np
import pytest

from slosh_controller.linear_controller import (DISENGAGED, ENGAGED, FADING, LinearController,
                                                LinearControllerError, stroke_scale)

DT = 0.005


def first_order(p=0.9, **kw):
    return LinearController([[p]], [[1.0]], [[1.0]], [[0.0]], DT, **kw)


def lead(**kw):
    # a discrete lead-like filter with feed-through: y = 2 u - x, x+ = 0.95 x + 0.05 u
    return LinearController([[0.95]], [[0.05]], [[-1.0]], [[2.0]], DT, **kw)


def test_engaged_recursion_matches_geometric_series():
    p, u = 0.9, 3.0
    ctl = first_order(p)
    ctl.engage()
    ys = [ctl.step(u) for _ in range(40)]
    k = np.arange(40)
    # y_k = x_k with x_0 = 0: x_k = u (1 - p^k) / (1 - p)
    assert np.allclose(ys, u * (1 - p ** k) / (1 - p), rtol=1e-12, atol=1e-12)


def test_disengaged_output_is_zero_and_engage_starts_at_zero_without_jump():
    w, amp = 4.46, 400.0
    ctl = lead()
    t = np.arange(600) * DT
    u = amp * np.sin(w * t + 0.7)
    out = []
    for k, uk in enumerate(u):
        if k == 200:
            ctl.engage()
        out.append(ctl.step(uk))
    out = np.array(out)
    assert np.all(out[:200] == 0.0)
    assert out[200] == pytest.approx(0.0, abs=1e-12)     # starts at 0 despite D u = 2 u != 0
    # the engaged steady output (the same filter run from the start) has this amplitude
    ref = lead()
    ref.engage()
    steady = np.array([ref.step(uk) for uk in u])
    a_ss = np.max(np.abs(steady[400:]))
    assert a_ss > 100.0
    # no jump: every sample-to-sample change after engage is a small fraction of the amplitude
    assert np.max(np.abs(np.diff(out[199:260]))) < 0.05 * a_ss
    # and the controller converges to the steady response (cold start transient decays: 0.95^k)
    assert np.max(np.abs(out[500:] - steady[500:])) < 1e-3 * a_ss


def test_track_mode_gain_ramp_is_raised_cosine():
    ramp = 0.1
    ctl = LinearController([], [], [[]], [[2.0]], DT, engage_ramp_s=ramp, state_init='track')
    ctl.engage()
    n = int(round(ramp / DT))
    out = [ctl.step(1.0) for _ in range(n + 5)]
    k = np.arange(1, n + 6)
    expected = 2.0 * (0.5 - 0.5 * np.cos(np.pi * np.minimum(1.0, k * DT / ramp)))
    assert np.allclose(out, expected, atol=1e-12)
    assert ctl.mode == ENGAGED


def test_disengage_fades_without_jump():
    fade = 0.2
    ctl = LinearController([], [], [[]], [[1.0]], DT, fade_s=fade)
    ctl.engage()           # a pure gain has no state to start at 0: it ramps in over fade_s
    ramp = [ctl.step(5.0) for _ in range(int(round(fade / DT)))]
    assert ramp[0] == pytest.approx(5.0 * (0.5 - 0.5 * math.cos(math.pi * DT / fade)))
    assert ctl.step(5.0) == 5.0
    ctl.disengage()
    assert ctl.mode == FADING
    n = int(round(fade / DT))
    out = [ctl.step(5.0) for _ in range(n + 3)]
    k = np.arange(1, n + 4)
    expected = 5.0 * (0.5 - 0.5 * np.cos(np.pi * np.maximum(0.0, 1.0 - k * DT / fade)))
    assert np.allclose(out, expected, atol=1e-9)
    assert ctl.mode == DISENGAGED
    assert np.max(np.abs(np.diff([5.0] + out))) <= 5.0 * math.pi / 2 * DT / fade + 1e-9


def test_reengage_during_fade_continues_from_current_value():
    ctl = LinearController([], [], [[]], [[1.0]], DT, fade_s=0.2, engage_ramp_s=0.2)
    ctl.engage()
    out = [ctl.step(1.0) for _ in range(60)]
    ctl.disengage()
    out += [ctl.step(1.0) for _ in range(20)]
    ctl.engage()
    out += [ctl.step(1.0) for _ in range(60)]
    assert np.max(np.abs(np.diff(out))) < 0.05
    assert out[-1] == pytest.approx(1.0)


def test_bad_input_holds_then_disengages_never_nan():
    ctl = first_order(0.5, max_invalid=3, fade_s=0.05)    # no hold decay: held as it is
    ctl.engage()
    for _ in range(50):
        y_good = ctl.step(1.0)
    x_before = ctl.x.copy()
    outs = [ctl.step(float('nan')), ctl.step(float('inf'))]
    assert outs == [y_good, y_good]                        # held
    assert np.array_equal(ctl.x, x_before)                 # state held
    assert ctl.engaged
    outs += [ctl.step(None), ctl.step(1.0, valid=False)]
    assert not ctl.engaged and ctl.disengage_reason == 'invalid input'
    outs += [ctl.step(float('nan')) for _ in range(20)]
    assert all(math.isfinite(o) for o in outs)
    assert outs[-1] == 0.0 and ctl.mode == DISENGAGED
    assert np.max(np.abs(np.diff(outs))) < y_good           # faded, no jump


def test_output_held_over_bad_input_decays_and_leaves_a_velocity_of_a0_tau():
    # the output is an acceleration: over a gap of bad input its integral is the velocity the
    # platform keeps. With the decaying hold it is a0 tau (the continuous exponential's integral)
    # however long the gap; a plain hold would leave a0 times the gap.
    tau, n_gap = 0.05, 200                         # 1 s gap, 20 time constants
    ctl = first_order(0.5, max_invalid=10_000, hold_decay_s=tau)
    ctl.engage()
    for _ in range(50):
        a0 = ctl.step(1.0)
    held = [ctl.step(math.nan) for _ in range(n_gap)]
    assert ctl.engaged
    k = np.arange(1, n_gap + 1)
    np.testing.assert_allclose(held, a0 * np.exp(-k * DT / tau), rtol=1e-12)
    # the sampled sum against the continuous integral: within half a sample (rectangle rule)
    assert sum(held) * DT == pytest.approx(a0 * tau, abs=a0 * DT / 2 + 1e-12)
    # good input again: the live output at once (the state was held, so it is the same law)
    assert ctl.step(1.0) == pytest.approx(a0)


def _platform_run(exit_brake_s, n_before=200, n_after=400, u_amp=1.0, w=4.3):
    """A controller on a sine input driving a platform (double integrator of its output), the
    platform velocity fed back as the exit brake's; disengaged after ``n_before`` samples."""
    ctl = first_order(0.9, fade_s=0.3, exit_brake_s=exit_brake_s)
    ctl.engage()
    v, outs, vs = 0.0, [], []
    for k in range(n_before + n_after):
        if k == n_before:
            v_cut = v
            ctl.disengage('test')
        a = ctl.step(u_amp * math.sin(w * k * DT), velocity=v)
        v += a * DT
        outs.append(a)
        vs.append(v)
    return ctl, np.array(outs), np.array(vs), v_cut


def test_exit_brake_takes_the_platform_velocity_out_over_the_fade_and_its_tail():
    # the output is an acceleration: a fade-out at any phase leaves the platform the velocity
    # it had (plus the fade's share); the exit brake (-v / tau, tapered) takes it out
    tau = 0.2
    ctl_off, outs_off, v_off, cut_off = _platform_run(0.0)
    ctl, outs, v, cut = _platform_run(tau)
    assert cut == pytest.approx(cut_off) and abs(cut) > 0.05            # same motion until then
    assert abs(v_off[-1]) > 0.5 * abs(cut)                              # no brake: it stays
    # braked: over the fade (mean weight 1/2) and the tail (raised cosine, mean 1/2) the brake
    # removes about exp(-(0.3 / 2 + 3 tau / 2) / tau) = 0.10 of it
    assert abs(v[-1]) < 0.15 * abs(cut)
    # done after the fade and the tail (3 tau), at 0, without a jump on the way
    n_done = int(math.ceil((0.3 + 3.0 * tau) / DT)) + 2
    assert ctl.mode == DISENGAGED and outs[-1] == 0.0
    assert np.all(outs[200 + n_done:] == 0.0)
    step_max = np.max(np.abs(np.diff(outs_off[150:200])))                # the sine's own steps
    assert np.max(np.abs(np.diff(outs[195:]))) < 2.0 * step_max + abs(cut) / tau * DT * 3


def test_exit_brake_needs_a_velocity_and_a_re_engage_ramps_it_out():
    ctl = first_order(0.9, fade_s=0.3, exit_brake_s=0.2)
    ctl.engage()
    for _ in range(50):
        ctl.step(1.0)                                   # no velocity given: no brake
    ctl.disengage()
    assert [ctl.step(1.0) for _ in range(200)][-1] == 0.0 and ctl.mode == DISENGAGED
    ctl.engage()
    for _ in range(50):
        ctl.step(1.0, velocity=0.1)
    ctl.disengage()
    outs = [ctl.step(1.0, velocity=0.1) for _ in range(80)]      # fade done, in the tail
    assert ctl.mode == FADING and -0.1 / 0.2 < ctl.brake < -0.1     # -v / tau, tapering
    ctl.engage()
    outs += [ctl.step(1.0, velocity=0.1) for _ in range(100)]
    assert ctl.mode == ENGAGED and ctl.brake == 0.0
    # bumpless both ways: no step beyond the re-engage ramp's own steepest, pi/2 y / (0.3 s / dt)
    # with y = 10 (the filter's DC gain)
    assert np.max(np.abs(np.diff(outs))) < 1.1 * math.pi / 2 * 10.0 / (0.3 / DT)


def test_output_saturation():
    ctl = LinearController([], [], [[]], [[1.0]], DT, output_limit=2.0, engage_ramp_s=DT)
    ctl.engage()
    assert ctl.step(5.0) == 2.0 and ctl.saturated
    assert ctl.step(-5.0) == -2.0
    assert ctl.step(1.0) == 1.0 and not ctl.saturated
    assert ctl.saturation_count == 2


def test_invalid_construction():
    with pytest.raises(LinearControllerError, match='non-finite'):
        LinearController([[np.nan]], [[1]], [[1]], [[0]], DT)
    with pytest.raises(LinearControllerError, match='dt'):
        LinearController([[0.5]], [[1]], [[1]], [[0]], 0.0)
    with pytest.raises(LinearControllerError, match='state_init'):
        LinearController([[0.5]], [[1]], [[1]], [[0]], DT, state_init='warm')


def test_reengage_during_fade_without_engage_ramp_ramps_back_at_the_fade_rate():
    """engage_ramp_s = 0 (the shipped configuration): a re-engage while fading must not jump
    the gain back to 1; it climbs back along the raised cosine over fade_s."""
    fade = 0.1
    ctl = LinearController([[0.5]], [[1.0]], [[1.0]], [[0.0]], DT, fade_s=fade)
    ctl.engage()
    for _ in range(50):
        ctl.step(1.0)                        # engaged, steady output x = 1 / (1 - 0.5) = 2
    ctl.disengage()
    outs = [ctl.step(1.0) for _ in range(10)]   # half way down: phase 0.5, gain 0.5
    assert ctl.gain == pytest.approx(0.5)
    ctl.engage()
    outs += [ctl.step(1.0) for _ in range(12)]
    steps = np.abs(np.diff(outs))
    assert np.max(steps) <= 2.0 * math.pi / 2 * DT / fade + 1e-12
    assert outs[-1] == pytest.approx(2.0) and ctl.mode == ENGAGED


def test_engage_ramp_pauses_on_bad_input_and_track_needs_a_ramp():
    ctl = LinearController([], [], [[]], [[1.0]], DT, engage_ramp_s=0.02, state_init='track')
    ctl.engage()
    assert [ctl.step(float('nan')) for _ in range(2)] == [0.0, 0.0]
    assert ctl.gain == 0.0                    # the output it would switch in is unknown
    out = ctl.step(1.0)
    assert out == pytest.approx(0.5 - 0.5 * math.cos(math.pi * DT / 0.02))
    with pytest.raises(LinearControllerError, match='track'):
        LinearController([[0.5]], [[1]], [[1]], [[0]], DT, state_init='track')


def test_amplitude_schedule_caps_the_input_at_the_reference_force():
    """A pure gain (y = 3 u) with schedule F_ref = 100 N over a half-period window: a sine of
    400 N acts as a sine of 100 N once the window holds a whole half period (the window's
    maximum of |sin| is the amplitude), and a sine below F_ref passes unchanged."""
    w = 2 * np.pi * 1.0                  # 1 Hz; half period 100 samples at 200 Hz
    for amp, expect in ((400.0, 100.0), (50.0, 50.0)):
        ctl = LinearController(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[3.0]],
                               DT, schedule_force=100.0, schedule_window=100)
        ctl.engage()
        t = np.arange(400) * DT
        out = np.array([ctl.step(amp * math.sin(w * tk + 0.3)) for tk in t])
        ref = 3.0 * expect * np.sin(w * t + 0.3)
        # the window samples the sine: its maximum is within (1 - cos(pi / 200)) of the peak
        assert np.max(np.abs(out[100:] - ref[100:])) < 3.0 * expect * 2e-4
        assert ctl.schedule_gain == pytest.approx(min(1.0, 100.0 / amp), rel=1e-3)


def test_amplitude_schedule_rejects_bad_parameters():
    with pytest.raises(LinearControllerError):
        first_order(schedule_force=0.0)
    with pytest.raises(LinearControllerError):
        first_order(schedule_window=0)


def test_stroke_scale_closed_forms():
    """s = min(1, max(0, X - |c|) / (a / w^2)): a = 0.5 m/s^2 at w = 4 rad/s moves the platform
    by 0.5 / 16 = 31.25 mm; 30 mm of stroke with 10 mm of offset leaves 20 mm: s = 0.64."""
    assert stroke_scale(0.5, 4.0, 0.03, 0.01) == pytest.approx(0.02 / 0.03125, rel=1e-12)
    assert stroke_scale(0.5, 4.0, 0.03, -0.01) == pytest.approx(0.64, rel=1e-12)
    assert stroke_scale(0.1, 4.0, 0.03, 0.0) == 1.0            # 6.25 mm < 30 mm: no scaling
    assert stroke_scale(0.0, 4.0, 0.03, 0.0) == 1.0            # no command
    assert stroke_scale(0.5, 4.0, 0.03, 0.04) == 0.0           # no stroke left
    got = stroke_scale(np.array([0.5, math.nan, math.inf, 2.0]), 4.0, 0.03,
                       np.array([math.nan, 0.0, 0.0, 0.0]))
    assert got.tolist() == pytest.approx([0.0, 0.0, 0.0, 0.03 / (2.0 / 16.0)])
    rng = np.random.default_rng(3)
    s = stroke_scale(rng.uniform(0, 5, 1000), 4.46, 0.03, rng.normal(0, 0.02, 1000))
    assert np.all((s >= 0) & (s <= 1))


def pure_gain(g=2e-3, **kw):
    return LinearController(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[g]], DT,
                            **kw)


def test_stroke_schedule_of_a_sine_is_the_hand_computed_scale():
    """A pure gain g = 2e-3 (m/s^2)/N on a 400 N sine at w: the command would be 0.8 m/s^2,
    i.e. 0.8 / w^2 of platform motion; with X_max = 30 mm and the platform oscillating about
    c = 8 mm (x = c - (A / w^2) sin, a = A sin: the centre estimate is exactly c), the scale
    is (30 - 8) mm / (0.8 / w^2), and the output is that scale times g u."""
    w, amp, c, A = 4.0, 400.0, 0.008, 0.3
    half = int(round(math.pi / w / DT))
    ctl = pure_gain(schedule_stroke=0.03, schedule_omega=w, schedule_window=half,
                    schedule_offset_window=2 * half)
    ctl.engage()
    t = np.arange(4 * half) * DT
    for tk in t:
        out = ctl.step(amp * math.sin(w * tk), True, c - A / w ** 2 * math.sin(w * tk),
                       A * math.sin(w * tk))
    expect = (0.03 - c) / (2e-3 * amp / w ** 2)
    assert ctl.offset == pytest.approx(c, abs=1e-12)
    # the window samples the sine: its maximum is within 1 - cos(w dt / 2) of the amplitude
    assert ctl.schedule_gain == pytest.approx(expect, rel=1e-4)
    assert out == pytest.approx(expect * 2e-3 * amp * math.sin(w * t[-1]), rel=1e-4)
    # small slosh: the scale is 1
    small = pure_gain(schedule_stroke=0.03, schedule_omega=w, schedule_window=half,
                      schedule_offset_window=half)
    small.engage()
    for tk in t:
        small.step(20.0 * math.sin(w * tk), True, 0.0, 0.0)
    assert small.schedule_gain == 1.0


def test_stroke_schedule_never_exceeds_one_and_survives_bad_input():
    ctl = LinearController([[0.9]], [[1.0]], [[1e-3]], [[0.0]], DT, schedule_stroke=0.03,
                           schedule_omega=4.46, schedule_window=140, schedule_offset_window=280)
    ctl.engage()
    rng = np.random.default_rng(1)
    outs = []
    for k in range(2000):
        u = rng.normal(0, 2000) if k % 97 else math.nan
        pos = rng.normal(0, 0.03) if k % 53 else math.nan
        acc = rng.normal(0, 2.0) if k % 31 else math.inf
        outs.append(ctl.step(u, True, pos, acc))
        assert 0.0 <= ctl.schedule_gain <= 1.0
    assert np.all(np.isfinite(outs))
    # no platform data at all: centred, the scale follows the command alone
    ctl2 = pure_gain(schedule_stroke=0.03, schedule_omega=4.0, schedule_window=10,
                     schedule_offset_window=10)
    ctl2.engage()
    ctl2.step(1000.0)
    assert ctl2.offset == 0.0
    assert ctl2.schedule_gain == pytest.approx(0.03 / (2.0 / 16.0))


def test_stroke_schedule_rejects_bad_parameters():
    for kw in (dict(schedule_stroke=0.0, schedule_omega=4.0),
               dict(schedule_stroke=0.03),                          # no omega
               dict(schedule_stroke=0.03, schedule_omega=-1.0),
               dict(schedule_stroke=0.03, schedule_omega=4.0, schedule_force=100.0),
               dict(schedule_stroke=0.03, schedule_omega=4.0, schedule_offset_window=0)):
        with pytest.raises(LinearControllerError):
            first_order(**kw)


def test_split_engage_leaves_the_platform_no_drift_at_the_slosh_frequency():
    """A sine command switched in through the gain ramp moves a double integrator (the
    platform) by a drift velocity of up to a / w (phase dependent). Half at engage and half
    half a period later: the two transients cancel at w, the mean velocity over the following
    periods is 0 (raised cosine pulses: the ramp's spectrum times (1 + exp(-j w D)) / 2 = 0 at
    w D = pi), whatever the phase; with a plain ramp it is not."""
    w = 4.46
    D = math.pi / w
    period = int(round(2 * math.pi / w / DT))
    plain = []
    for phase in (0.0, 0.7, 1.6, 2.5):
        drifts = {}
        for split in (0.0, D):
            ctl = pure_gain(1.0, engage_ramp_s=0.1, state_init='track', engage_split_s=split)
            for k in range(20):
                ctl.step(math.sin(w * k * DT + phase))
            ctl.engage()
            v, vs = 0.0, []
            for k in range(20, 20 + 6 * period):
                v += ctl.step(math.sin(w * k * DT + phase)) * DT
                vs.append(v)
            drifts[split] = abs(np.mean(vs[-3 * period:]))     # a / w = 0.224 m/s at most
            assert ctl.mode == ENGAGED and ctl.gain == 1.0
        assert drifts[D] < 0.01 * (1 / w)
        plain.append(drifts[0.0])
    assert max(plain) > 0.5 * (1 / w)
    # the split needs a ramp
    with pytest.raises(LinearControllerError, match='split'):
        pure_gain(engage_split_s=0.5)


def test_a_bad_input_while_tracking_restarts_the_state_from_zero():
    """Two tracking controllers with different histories (one saw a large static offset, as
    before a tare) and then one bad sample: from there on both give, sample for sample, what a
    fresh controller gives on the good stream alone, engaged at the same sample."""
    def tracking():
        return LinearController([[0.999, 0.01], [0.0, 0.95]], [[0.01], [0.05]], [[1.0, -0.5]],
                                [[0.2]], DT, state_init='track', engage_ramp_s=0.1,
                                schedule_force=300.0, schedule_window=40)
    t = np.arange(400) * DT
    good = 500.0 * np.sin(4.46 * t)
    runs = []
    for history in (np.full(300, 8000.0), np.sin(np.arange(50)), np.zeros(0)):
        ctl = tracking()
        for u in history:
            ctl.step(float(u))
        if len(history):
            ctl.step(math.nan)                 # the bad sample
        out = []
        for k, u in enumerate(good):
            if k == 150:
                ctl.engage()
            out.append(ctl.step(float(u)))
        runs.append(np.array(out))
    assert np.abs(runs[0][150:]).max() > 10.0                      # it acts after the engage
    assert np.array_equal(runs[0], runs[2]) and np.array_equal(runs[1], runs[2])
