"""command_shaper: consistency (trapezoid integration of the velocity output gives the position,
exact for piecewise-constant acceleration), agreement with the closed-form double integral of a
slow sine, limits never exceeded, braking in time before the stroke, controlled stop; hypothesis:
for arbitrary command sequences the output never leaves the limits and stays consistent."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hexapod_driver import command_shaper as cs
from hexapod_driver.command_shaper import CommandShaper, ShaperParameters

P = ShaperParameters()          # 200 Hz, stroke 0.045 m, 0.35 m/s, 3 m/s^2, 60 m/s^3
REL = 1e-9                      # rounding allowance on the limits


def run(shaper, commands, t0=0.0, source=cs.SOURCE_CONTROLLER):
    out = []
    for k, a in enumerate(commands):
        t = t0 + k * shaper.params.dt
        if a is not None:
            shaper.set_command(source, a, t)
        out.append(shaper.step(t))
    return out


def arrays(out):
    return (np.array([o.position for o in out]), np.array([o.velocity for o in out]),
            np.array([o.acceleration for o in out]))


def assert_within_limits(out, p, x0=0.0, v0=0.0, a0=0.0):
    x, v, a = arrays(out)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))
    assert np.max(np.abs(x)) <= p.stroke
    assert np.max(np.abs(v)) <= p.velocity
    assert np.max(np.abs(a)) <= p.acceleration
    jerk = np.abs(np.diff(np.concatenate([[a0], a]))) / p.dt
    assert np.max(jerk) <= p.jerk * (1 + REL)


def assert_consistent(out, p, x0=0.0, v0=0.0):
    x, v, a = arrays(out)
    xp = np.concatenate([[x0], x])
    vp = np.concatenate([[v0], v])
    scale = p.stroke
    # velocity is linear inside a step: the trapezoid rule integrates it exactly
    np.testing.assert_allclose(np.diff(xp), 0.5 * (vp[1:] + vp[:-1]) * p.dt,
                               rtol=0, atol=1e-14 * scale + 1e-16)
    np.testing.assert_allclose(np.diff(vp), a * p.dt, rtol=0, atol=1e-15)


def test_slow_sine_passes_unchanged_and_integrates_to_the_closed_form():
    # a = A0 sin(w t), from rest: v = A0/w (1 - cos w t), x = A0/w (t - sin(w t)/w).
    a0, w = 0.2, 2 * math.pi
    sh = CommandShaper(P)
    n = 200
    mid = (np.arange(n) + 0.5) * P.dt              # midpoint samples: piecewise constant is O(dt^2)
    out = run(sh, a0 * np.sin(w * mid))
    x, v, a = arrays(out)
    t = (np.arange(n) + 1) * P.dt
    assert all(o.limits_active == cs.LIMIT_NONE for o in out)
    np.testing.assert_allclose(a, a0 * np.sin(w * mid), rtol=0, atol=1e-15)
    # midpoint rule: |v error| <= dt^2/24 max|a''| t; x adds the part-step error a0 w dt^2/8 per s
    v_tol = P.dt ** 2 / 24 * a0 * w ** 2 * t
    x_tol = P.dt ** 2 / 24 * a0 * w ** 2 * t ** 2 / 2 + P.dt ** 2 / 8 * a0 * w * t
    assert np.all(np.abs(v - a0 / w * (1 - np.cos(w * t))) <= v_tol)
    assert np.all(np.abs(x - a0 / w * (t - np.sin(w * t) / w)) <= x_tol)
    assert_consistent(out, P)


def test_constant_push_brakes_in_time_and_stops_at_the_stroke():
    sh = CommandShaper(P)
    out = run(sh, [3.0] * 400)
    x, v, a = arrays(out)
    assert_within_limits(out, P)
    assert_consistent(out, P)
    assert x.max() <= P.stroke and x[-1] > P.stroke - 1e-4      # uses the stroke, stops at it
    assert v[-1] == pytest.approx(0.0, abs=1e-9) and a[-1] == pytest.approx(0.0, abs=1e-9)
    # it decelerated at (close to) the limit before arriving: braking started in time
    assert a.min() == pytest.approx(-P.acceleration, rel=1e-6)
    first_brake = np.argmax(a < 0)
    vb, xb = v[first_brake], x[first_brake]
    # at the start of braking the remaining stroke covers at least the constant-deceleration
    # stopping distance v^2 / (2 A) (the jerk limit makes it longer)
    assert P.stroke - xb >= vb ** 2 / (2 * P.acceleration)
    flags = [o.limits_active for o in out]
    assert any(f & cs.LIMIT_STROKE for f in flags) and flags[0] & cs.LIMIT_JERK


def test_velocity_limit_on_a_long_run():
    sh = CommandShaper(P, position=-P.stroke)
    x0 = sh.x
    assert x0 == pytest.approx(-P.stroke, abs=1.1e-9)        # the envelope keeps 1e-9 m inside
    out = run(sh, [3.0] * 400)
    x, v, a = arrays(out)
    assert_within_limits(out, P)
    assert_consistent(out, P, x0=x0)
    assert v.max() == pytest.approx(P.velocity, rel=1e-4)         # reaches, never exceeds
    assert any(o.limits_active & cs.LIMIT_VELOCITY for o in out)
    assert x[-1] > P.stroke - 1e-4 and abs(v[-1]) < 1e-9


def test_magnitude_and_rate_limits_of_the_nl_block():
    sh = CommandShaper(P)
    out = run(sh, [10.0, 10.0, -10.0])
    d = P.jerk * P.dt                                              # 0.3 m/s^2 per step
    assert [o.acceleration for o in out] == pytest.approx([d, 2 * d, d])
    assert out[0].limits_active & cs.LIMIT_ACCELERATION and out[0].limits_active & cs.LIMIT_JERK
    assert out[0].requested_acceleration == 10.0


def test_sources_add_up_and_time_out():
    sh = CommandShaper(ShaperParameters(source_timeout=0.1))
    sh.set_command(cs.SOURCE_CONTROLLER, 0.1, 0.0)
    sh.set_command(cs.SOURCE_STROKE_LOOP, 0.05, 0.0)
    sh.set_command(cs.SOURCE_EXCITATION, -0.02, 0.0)
    assert sh.step(0.0).requested_acceleration == pytest.approx(0.13)
    assert sh.step(0.2).requested_acceleration == 0.0
    assert sh.expired_commands == 3


def test_a_held_controller_command_decays_from_the_second_missed_step():
    # an acceleration held over missed steps is a velocity ramp: the controller's command
    # counts in full for its own step and one more (one period late), then decays with
    # hold_decay per step, so a silent controller leaves a velocity of a (2 dt + tau) however
    # long it stays silent (until source_timeout) instead of a times the silence
    tau, a = 0.05, 0.1
    p = ShaperParameters(hold_decay=tau, source_timeout=1.0)
    sh = CommandShaper(p)
    sh.set_command(cs.SOURCE_CONTROLLER, a, 0.0)
    sh.set_command(cs.SOURCE_STROKE_LOOP, 0.01, 0.0)           # paced: held as it is
    out = [sh.step(k * p.dt) for k in range(180)]
    req = np.array([o.requested_acceleration for o in out]) - 0.01
    k = np.arange(180)
    np.testing.assert_allclose(req, a * np.exp(-np.maximum(k - 1, 0) * p.dt / tau), rtol=0,
                               atol=1e-15)
    v_controller = out[-1].velocity - 0.01 * 180 * p.dt
    assert v_controller == pytest.approx(a * (2 * p.dt + tau), abs=a * p.dt)
    # a newer command restores the full value; steps not sent (a catch-up) do not age it
    sh.set_command(cs.SOURCE_CONTROLLER, a, 1.5)
    req = [sh.step(1.5 + j * p.dt, decay=False).requested_acceleration for j in range(5)]
    assert req == pytest.approx([a] * 5)      # (the stroke loop's command has timed out)


def test_non_finite_commands_are_dropped_and_counted():
    sh = CommandShaper(P)
    assert sh.set_command(0, 0.2, 0.0)
    for bad in (math.nan, math.inf, -math.inf, 'x', None):
        assert not sh.set_command(0, bad, 0.0)
    assert not sh.set_command(0, 0.1, math.nan)
    assert sh.dropped_non_finite == 6
    assert sh.step(0.0).requested_acceleration == 0.2            # the last good one stays


def test_controlled_stop_from_full_speed_towards_the_stroke():
    sh = CommandShaper(P, position=-P.stroke)
    run(sh, [3.0] * 40)
    v0 = sh.v
    assert v0 > 0.3
    sh.controlled_stop()
    out = run(sh, [3.0] * 200, t0=1.0)                             # sources ignored while stopping
    x, v, a = arrays(out)
    assert_within_limits(out, P, a0=out[0].acceleration)
    stop_step = int(np.argmax(np.abs(v) < 1e-9))
    t_stop = (stop_step + 1) * P.dt
    # physics bounds: no faster than v0/A; time-optimal jerk-limited is v0/A + A/J at most
    assert (v0 / P.acceleration <= t_stop
            <= v0 / P.acceleration + 2 * P.acceleration / P.jerk + 3 * P.dt)
    assert sh.mode == cs.MODE_STOPPED and sh.at_rest
    assert all(o.acceleration == 0.0 for o in out[stop_step + 2:])


def test_return_to_centre_is_slow_and_arrives():
    sh = CommandShaper(P)
    run(sh, [3.0] * 200)
    x_start = sh.x
    sh.return_to_centre()
    out = run(sh, [None] * int(15 / P.dt), t0=1.0)
    x, v, a = arrays(out)
    assert np.max(np.abs(v)) <= P.return_velocity * (1 + 1e-9)
    assert np.max(np.abs(a)) <= P.return_acceleration + 1e-12
    assert abs(sh.x) < 1e-4 and x_start > 0.04 and sh.mode == cs.MODE_STOPPED
    assert np.all(x >= -1e-4)                                     # no overshoot to speak of
    sh.resume()
    assert sh.mode == cs.MODE_RUN


def test_parameters_are_checked():
    with pytest.raises(ValueError, match='stroke'):
        ShaperParameters(stroke=-1)
    with pytest.raises(ValueError, match='jerk'):
        ShaperParameters(jerk=math.nan)
    with pytest.raises(ValueError, match='outside the stroke'):
        CommandShaper(P, position=0.05)
    assert ShaperParameters.from_rate(500).dt == 0.002


def test_braking_law_is_deadbeat_on_its_curve():
    # from a = 2D, v chosen on the curve: the law ramps 2D, D, 0 and v ends at exactly 0
    d = P.max_delta
    v = -(2 * d + d) * P.dt
    a_prev = 2 * d
    seq = []
    for _ in range(4):
        a_prev = cs.brake_acceleration(v, a_prev, P)
        v += a_prev * P.dt
        seq.append(a_prev)
    assert seq == pytest.approx([d, 0, 0, 0]) or seq == pytest.approx([2 * d, d, 0, 0])
    assert v == pytest.approx(0.0, abs=1e-15)


# ---- property tests ---------------------------------------------------------------------------

weird = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-20, 20),
    st.sampled_from([0.0, 3.0, -3.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf]),
)
segment = st.tuples(st.integers(0, 2), weird, st.integers(1, 25),
                    st.sampled_from(['run', 'run', 'run', 'stop', 'return', 'resume']))

params = st.builds(
    ShaperParameters.from_rate,
    st.sampled_from([50.0, 100.0, 200.0, 500.0, 1000.0]),
    stroke=st.floats(0.005, 0.1), velocity=st.floats(0.05, 1.0),
    acceleration=st.floats(0.5, 10.0), jerk=st.floats(10.0, 500.0))


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params, st.floats(-1.0, 1.0), st.lists(segment, max_size=12))
def test_any_commands_stay_in_limits_and_consistent(p, start, segments):
    sh = CommandShaper(p, position=start * p.stroke)
    x0, v0, a0 = sh.x, sh.v, sh.a
    t, out = 0.0, []
    for source, value, steps, action in segments:
        if action == 'stop':
            sh.controlled_stop()
        elif action == 'return':
            sh.return_to_centre()
        elif action == 'resume':
            sh.resume()
        sh.set_command(source, value, t)
        for _ in range(steps):
            out.append(sh.step(t))
            t += p.dt
    if not out:
        return
    assert_within_limits(out, p, a0=a0)
    x, v, a = arrays(out)
    xp, vp = np.concatenate([[x0], x]), np.concatenate([[v0], v])
    assert np.all(np.abs(np.diff(xp) - 0.5 * (vp[1:] + vp[:-1]) * p.dt) <= 1e-15 + 1e-13 * p.stroke)
    assert np.all(np.abs(np.diff(vp) - a * p.dt) <= 1e-15 * (1 + p.velocity))
    assert sh.envelope_fallbacks == 0 and sh.hard_clamps == 0
    assert all(math.isfinite(o.requested_acceleration) for o in out)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.floats(-4.0, 4.0), min_size=20, max_size=150), st.floats(-1, 1))
def test_bang_bang_commands_at_the_default_limits(values, start):
    # long sequences near the limits at the bench's own parameters
    sh = CommandShaper(P, position=start * P.stroke)
    out = run(sh, values)
    assert_within_limits(out, P)
    assert sh.envelope_fallbacks == 0 and sh.hard_clamps == 0


def test_hold_at_takes_a_position_over_only_at_rest():
    sh = CommandShaper(P)
    sh.hold_at(0.02)
    assert (sh.x, sh.v, sh.a, sh.mode) == (0.02, 0.0, 0.0, cs.MODE_STOPPED)
    out = run(sh, [3.0] * 10)                                      # sources ignored: holds
    assert all((o.position, o.velocity, o.acceleration) == (0.02, 0.0, 0.0) for o in out)
    with pytest.raises(ValueError, match='outside the stroke'):
        sh.hold_at(P.stroke)
    sh.resume()
    run(sh, [3.0] * 5)
    with pytest.raises(ValueError, match='while moving'):
        sh.hold_at(0.0)
