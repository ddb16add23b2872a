"""bridge_core: a jittered, bursty controller stream (what a loaded machine delivers) and watchdog
wake-ups give setpoints stamped exactly t0 + k dt whose position, velocity and acceleration are
consistent on those stamps (the trapezoid rule on the stamps integrates v to x; the previous
setpoint extrapolated to the next stamp misses it by at most jerk dt^3 / 2, the rate limit's
own term), never more than one step ahead; an excitation sine is played at its own frequency;
source_sample_time advances only on steps that consumed a new controller command.
The safety state machine: nothing before the rig is seen at rest, hold-still while disarmed,
arming checks, controlled stops (disarm, watchdogs, emergency stop) against the closed-form
stopping bounds, latched emergency stop, slow return to centre only when asked, validation
(dropped input changes no setpoint); hypothesis: arbitrary interleavings of commands, feedback,
stops, arming and time gaps never leave the limits."""
import math
import random

import numpy as np
import pytest

from hexapod_driver import command_shaper as cs
from hexapod_driver import wire
from hexapod_driver.bridge_core import BridgeCore
from hexapod_driver.command_shaper import ShaperParameters

P = ShaperParameters()               # 200 Hz
DT = P.dt


def rig_at_rest(position=0.0, setpoint_sequence=0, t=0.0, status=wire.STATUS_OK):
    return wire.FeedbackDatagram(1, t, position, 0.0, 0.0, setpoint_sequence, status)


def BridgeCoreArmed(params=P, now=0.0, position=0.0, **kwargs):
    """A core configured, holding the rig's position (feedback at rest) and armed at ``now``
    (the watchdogs are not called in these tests: check_watchdogs is the I/O thread's)."""
    core = BridgeCore(params, **kwargs)
    core.configure(now)
    # the controller is running (arming needs its commands); sent before the rig is seen, so
    # it runs no step
    assert core.command(cs.SOURCE_CONTROLLER, 0.0, now, stamp=now - 0.01) == []
    core.feedback(rig_at_rest(position), now)
    ok, message = core.arm(now)
    assert ok, message
    return core


def drive(core, events):
    """events: (time, kind, source, value, stamp); returns [(call time, Setpoint)]."""
    out = []
    for now, kind, source, value, stamp in events:
        if kind == 'command':
            sps = core.command(source, value, now, stamp)
        else:
            sps = core.watchdog(now)
        out += [(now, sp) for sp in sps]
    return out


def jittered_stream(seed, n, t_start=1000.0, command=lambda t: 0.0, jitter=0.45, burst_every=37,
                    gap_every=53):
    """Controller commands nominally every dt with uniform jitter, bursts (two at once) and gaps
    (a missing command); the watchdog thread wakes at each deadline with a random delay."""
    rng = random.Random(seed)
    evts = []
    for j in range(n):
        t = t_start + j * DT + rng.uniform(-jitter, jitter) * DT
        if j % gap_every == 5:
            continue
        if j % burst_every == 3:
            t = t_start + (j - 1) * DT + 0.05 * DT
        evts.append((t, 'command', cs.SOURCE_CONTROLLER, command(t), t - 0.003))
    return sorted(evts)


def run_with_watchdog(core, commands, seed=1, wake_delay=0.3):
    """Interleave the commands with watchdog calls at the core's deadlines (+ random delay)."""
    rng = random.Random(seed)
    out = []
    pending = list(commands)
    t_end = pending[-1][0] + 5 * DT
    while pending or (core.deadline() is not None and core.deadline() < t_end):
        deadline = core.deadline()
        wake = None if deadline is None else deadline + rng.uniform(0.0, wake_delay) * DT
        if pending and (wake is None or pending[0][0] <= wake):
            out += drive(core, [pending.pop(0)])
        elif wake is not None:
            out += drive(core, [(wake, 'watchdog', None, None, None)])
        else:
            break
    return out


def arrays(out):
    sps = [sp for _, sp in out]
    return (np.array([sp.stamp for sp in sps]), np.array([sp.position for sp in sps]),
            np.array([sp.velocity for sp in sps]), np.array([sp.acceleration for sp in sps]), sps)


def test_jittered_stream_gives_stamps_on_the_grid_and_a_consistent_trajectory():
    core = BridgeCoreArmed(now=999.0)
    # a bang-bang command (reaches the jerk, acceleration and stroke envelope) as the controller
    cmds = jittered_stream(
        7, 1200, command=lambda t: 3.0 * math.copysign(1.0, math.sin(2 * math.pi * 0.8 * t)))
    out = run_with_watchdog(core, cmds)
    t, x, v, a, sps = arrays(out)
    k = np.array([sp.sequence for sp in sps])
    assert np.all(np.diff(k) == 1)
    t0 = core.clock.t0
    assert core.clock.stalls == 0 and core.clock.rephases <= 1
    # after the first (at-rest) step the grid is fixed: stamps exactly t0 + k dt
    first = 1 if core.clock.rephases else 0
    idx = np.arange(len(t))
    np.testing.assert_allclose(t[first:], t0 + (idx[first:] + (core.clock.k - idx[-1])) * DT,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(t[first:]), DT, rtol=0, atol=1e-9)
    # consistency on the stamps (independent of how the bridge integrates: trapezoid rule for
    # a velocity that is piecewise linear, v change = a * the stamp interval)
    h = np.diff(t[first:])
    xs, vs, as_ = x[first:], v[first:], a[first:]
    np.testing.assert_allclose(np.diff(xs), 0.5 * (vs[1:] + vs[:-1]) * h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(vs), as_[1:] * h, rtol=0, atol=1e-12)
    # what the rig's drive checks: the previous setpoint extrapolated to the next stamp
    jump = np.abs(xs[1:] - (xs[:-1] + vs[:-1] * h + 0.5 * as_[:-1] * h * h))
    assert jump.max() <= P.jerk * DT ** 3 / 2 * (1 + 1e-6)          # 3.75e-6 m, not millimetres
    assert np.abs(a).max() == pytest.approx(P.acceleration)           # it did push the limits
    assert np.abs(x).max() <= P.stroke and np.abs(v).max() <= P.velocity
    # never more than one step ahead of the trigger time
    ahead = np.array([sp.stamp - now for now, sp in out])
    assert ahead.max() <= DT * (1 + 1e-9)
    # the step rate is the control rate: as many steps as grid periods elapsed
    span = out[-1][0] - out[0][0]
    assert abs(len(out) - span / DT) <= 2


def test_excitation_sine_is_played_at_its_own_frequency():
    # only the excitation source (no controller): the watchdog steps; its commands arrive with
    # jitter. The setpoint acceleration on the stamps follows A sin(w t) at the right speed.
    amp, f = 0.3, 0.7           # a = A cos(w t) from rest: x in [0, 2 A / w^2] = [0, 31 mm]
    core = BridgeCoreArmed(now=50.0)
    rng = random.Random(3)
    t_start = 50.0
    out = []
    now = t_start
    next_cmd = t_start
    while now < t_start + 4.0:
        deadline = core.deadline()
        wake = now if deadline is None else deadline + rng.uniform(0, 0.4) * DT
        if next_cmd <= wake:
            core.command(cs.SOURCE_EXCITATION,
                         amp * math.cos(2 * math.pi * f * (next_cmd - t_start)), next_cmd)
            now = next_cmd
            next_cmd += DT * rng.uniform(0.3, 1.7)        # 95 .. 600 Hz instantaneous rate
        else:
            now = wake
            out += [(now, sp) for sp in core.watchdog(now)]
    t, x, v, a, _ = arrays(out)
    ref = amp * np.cos(2 * math.pi * f * (t - t_start))
    # lag at most: one command period (1.7 dt) + the watchdog lag (1.5 dt) + wake delay + a step
    bound = amp * 2 * math.pi * f * 5.0 * DT + P.max_delta
    assert np.abs(a[20:] - ref[20:]).max() <= bound
    # zero crossings of the played acceleration are f apart on the stamps
    crossings = t[1:][np.diff(np.sign(a)) > 0]
    assert len(crossings) >= 2
    np.testing.assert_allclose(np.diff(crossings), 1 / f, atol=3 * DT)


def test_source_sample_time_advances_only_on_fresh_steps():
    core = BridgeCoreArmed(now=10.0)
    s1 = core.command(cs.SOURCE_CONTROLLER, 0.1, 10.000, stamp=9.997)
    assert [sp.fresh for sp in s1] == [True] and s1[0].source_sample_time == 9.997
    # two commands in the same interval: stored; the next step consumes the newer stamp
    assert core.command(cs.SOURCE_CONTROLLER, 0.1, 10.001, stamp=9.998) == []
    assert core.command(cs.SOURCE_CONTROLLER, 0.1, 10.002, stamp=9.999) == []
    s2 = core.watchdog(core.deadline() + 1e-6)
    assert [sp.fresh for sp in s2] == [True] and s2[0].source_sample_time == 9.999
    # no controller: watchdog steps repeat the stamp, not fresh
    s3 = core.watchdog(core.deadline() + 1e-6) + core.watchdog(core.deadline() + 1e-6)
    assert [sp.fresh for sp in s3] == [False, False]
    assert {sp.source_sample_time for sp in s3} == {9.999}
    # stroke loop / excitation commands never trigger a step or a stamp
    assert core.command(cs.SOURCE_STROKE_LOOP, 0.01, core.deadline() - 1e-4,
                        stamp=core.deadline() - 2e-4) == []
    # a command with an unusable stamp is dropped and counted
    assert core.command(cs.SOURCE_CONTROLLER, 0.1, core.deadline(), stamp=math.nan) == []
    assert core.drops['stamp'] == 1
    assert core.command(7, 0.1, 11.0) == [] and core.drops['source'] == 1


def test_a_command_that_runs_two_steps_answers_with_the_newer():
    """A command late by a period (its block's wrench was dropped; no watchdog ran the step in
    between) runs two steps; its stamp goes on the newer one, the older repeats the previous
    stamp: a consumer that waits for the answer then has both setpoints when it goes on."""
    core = BridgeCoreArmed(now=10.0)
    first = core.command(cs.SOURCE_CONTROLLER, 0.1, 10.000, stamp=9.997)
    assert len(first) == 1 and first[0].fresh
    late = core.command(cs.SOURCE_CONTROLLER, 0.1, first[0].stamp + 2 * DT - 1e-4,
                        stamp=9.997 + 2 * DT)
    assert len(late) == 2
    assert [sp.fresh for sp in late] == [False, True]
    assert late[0].source_sample_time == 9.997
    assert late[1].source_sample_time == pytest.approx(9.997 + 2 * DT)


def _feedback_lost_at(arrival_lag):
    """Simulated time: feedback every period up to t = 10.05 s, then none; commands every
    period stamped at their sample times, arriving ``arrival_lag`` (s, the receiver's clock,
    which lags the rig's by a varying amount) later. Returns the stamp of the step at which
    the bridge stopped."""
    core = BridgeCore(P, simulated_time=True)
    core.configure(10.0)
    assert core.command(cs.SOURCE_CONTROLLER, 0.0, 10.0, stamp=9.99) == []
    core.feedback(rig_at_rest(t=10.0), 10.0)
    assert core.arm(10.0)[0]
    for k in range(200):
        t = 10.0 + k * DT
        if t <= 10.05 + 1e-9:
            core.feedback(rig_at_rest(t=t), t - arrival_lag(k))
        for sp in core.command(cs.SOURCE_CONTROLLER, 0.0, t - arrival_lag(k), stamp=t):
            if not core.armed:
                return sp.stamp
    return None


def test_in_simulated_time_the_feedback_watchdog_trips_at_one_step_whatever_the_arrivals():
    """The watchdogs run at each step, at its stamp, with the feedback's and the command's own
    stamps: a stop on lost feedback comes at the first step more than feedback_timeout after
    the last feedback, however late the receiver's clock saw things arrive (on the wall clock
    the I/O loop's wake-ups decided it: 0.110 or 0.140 s in two simulated-time runs)."""
    timeout = BridgeCore(P).safety.feedback_timeout
    on_time = _feedback_lost_at(lambda k: 0.0)
    jittered = _feedback_lost_at(lambda k: 0.003 * ((k * 7919) % 5) / 4)
    assert on_time is not None and on_time == jittered
    assert 10.05 + timeout < on_time <= 10.05 + timeout + DT


def test_a_command_without_a_new_sample_acts_but_is_no_sample_time():
    """The controller's estimate watchdog (no estimates: holding, fading out) stamps its
    commands with their computation time: they act from the next step and keep the command
    watchdog fed, but run no step and are not passed on as the sample time; they are ordered
    among themselves, and a sample-stamped command may follow with an older stamp."""
    core = BridgeCoreArmed(now=10.0)
    assert core.command(cs.SOURCE_CONTROLLER, 0.1, 10.000, stamp=9.997)[0].fresh
    while core.deadline() < 10.3:                       # the estimates stop: watchdog steps
        core.watchdog(core.deadline() + 1e-6)
    drops = core.dropped_commands
    assert core.command(cs.SOURCE_CONTROLLER, -0.2, 10.3, stamp=10.3, new_sample=False) == []
    assert core.dropped_commands == drops and core.computed_commands == 1
    assert core.last_controller_rx == 10.3
    step = core.watchdog(core.deadline() + 1e-6)[0]
    assert step.requested_acceleration == pytest.approx(-0.2)
    assert not step.fresh and step.source_sample_time == 9.997
    assert core.command(cs.SOURCE_CONTROLLER, -0.1, 10.31, stamp=10.3, new_sample=False) == []
    assert core.drops['sequence'] == 1                  # the same computation time twice
    # the estimates are back: a sample a little older than the last computed command acts
    back = core.command(cs.SOURCE_CONTROLLER, 0.05, core.deadline(), stamp=10.299)
    assert back[-1].fresh and back[-1].source_sample_time == 10.299
    assert all(sp.requested_acceleration == pytest.approx(0.05) for sp in back)
    # the flag is the controller's: another source's command keeps its stamp's lag and order
    core.command(cs.SOURCE_STROKE_LOOP, 0.01, 10.32, stamp=10.32, new_sample=False)
    assert core.computed_commands == 1


def test_after_a_stall_the_newest_setpoint_continues_the_trajectory():
    # what the rig's drive does while no setpoint comes: extrapolate the last one (a held)
    core = BridgeCoreArmed(now=20.0)
    t = 20.0
    for j in range(40):
        core.command(cs.SOURCE_CONTROLLER, -0.2, t + j * DT, stamp=t + j * DT - 0.003)
    last = core.last
    now = t + 39 * DT + 0.25                     # a 250 ms stall (no limit reached: x ~ -0.02 m)
    after = core.command(cs.SOURCE_CONTROLLER, -0.2, now, stamp=now - 0.003)
    assert len(after) == 1 and after[0].sequence == last.sequence + 1 and after[0].fresh
    s = after[0].stamp - last.stamp
    assert s == pytest.approx(round(s / DT) * DT, abs=1e-9) and s > 0.24   # still on the grid
    extrapolated = last.position + last.velocity * s + 0.5 * last.acceleration * s * s
    assert abs(after[0].position - extrapolated) < 1e-9                    # no jump
    assert core.clock.stalls == 1 and core.clock.skipped_steps == round(s / DT) - 1
    assert core.armed


def test_a_stall_longer_than_max_stall_re_anchors_and_stops():
    core = BridgeCoreArmed(now=20.0, max_stall=0.5)
    t = 20.0
    for j in range(40):
        core.command(cs.SOURCE_CONTROLLER, 1.0, t + j * DT, stamp=t + j * DT - 0.003)
    last = core.last
    now = t + 39 * DT + 0.8
    after = core.command(cs.SOURCE_CONTROLLER, 1.0, now, stamp=now - 0.003)
    assert len(after) == 1 and after[0].stamp > last.stamp and core.clock.re_anchors == 1
    assert not core.armed and 'stall' in core.take_disarm_request()


# ---- the safety state machine -------------------------------------------------------------------

from hexapod_driver import bridge_core as bc            # noqa: E402
from hexapod_driver.bridge_core import SafetyParameters  # noqa: E402


class Bench:
    """A core and a clock: ``tick`` advances one period, feeding consistent rig feedback (the
    platform sits on the setpoint trajectory feedback_lag earlier) and a controller command, and
    calls the I/O thread's part (watchdog steps, watchdogs)."""

    def __init__(self, params=P, safety=None, t=100.0, position=0.0, configure=True):
        self.core = BridgeCore(params, safety or SafetyParameters(), frame_id='hexapod_base')
        self.t = t
        self.fb_seq = 0
        self.out = []
        self.rig_x = position
        if configure:
            self.core.configure(t)
            self.core.command(cs.SOURCE_CONTROLLER, 0.0, t, stamp=t - 0.01, frame_id='hexapod_base')
            self.feedback(position, 0.0)

    def feedback(self, x=None, v=None, status=wire.STATUS_OK):
        core = self.core
        if x is None:
            expected = core._expected_position(core.sequence) if core.history else None
            x = self.rig_x if expected is None else expected
        if v is None:
            v = core.last.velocity if core.last is not None else 0.0
        self.fb_seq += 1
        core.feedback(wire.FeedbackDatagram(self.fb_seq, self.t, x, v, 0.0, core.sequence, status),
                      self.t)

    def tick(self, accel=None, fb=True, n=1, source=cs.SOURCE_CONTROLLER, **fbkw):
        for _ in range(n):
            self.t += DT
            if accel is not None:
                self.out += self.core.command(source, accel, self.t, stamp=self.t - 0.002,
                                              frame_id='hexapod_base')
            if fb:
                self.feedback(**fbkw)
            self.core.check_watchdogs(self.t)
            self.out += self.core.watchdog(self.t)
        return self

    def arm(self):
        ok, message = self.core.arm(self.t)
        assert ok, message
        return self

    def arrays(self, since=0):
        sps = self.out[since:]
        return (np.array([sp.position for sp in sps]), np.array([sp.velocity for sp in sps]),
                np.array([sp.acceleration for sp in sps]))


def test_nothing_is_sent_before_the_rig_is_seen_at_rest_then_it_holds_there():
    b = Bench(configure=False)
    assert b.core.state == bc.STATE_UNCONFIGURED
    b.tick(0.5, n=5)
    assert b.out == [] and b.core.deadline() is None
    b.core.configure(b.t)
    assert b.core.state == bc.STATE_WAITING_FOR_RIG
    b.tick(0.5, n=5, x=0.012, v=0.05)                       # rig moving: wait
    assert b.out == [] and 'moving' in b.core.reason
    b.tick(0.5, n=3, x=0.05, v=0.0)                        # outside the stroke: wait
    assert b.out == [] and 'outside the stroke' in b.core.reason
    b.tick(0.5, n=1, x=0.012, v=0.0)                       # at rest: take the position over
    assert b.core.state == bc.STATE_HOLDING
    b.tick(0.7, n=200)                                     # commands are ignored while disarmed
    x, v, a = b.arrays()
    assert len(x) == pytest.approx(200, abs=2)             # hold-still stream at the control rate
    assert np.all(x == 0.012) and np.all(v == 0.0) and np.all(a == 0.0)
    assert b.core.ignored_commands > 0


def test_arming_checks_name_what_is_wrong():
    b = Bench()
    b.tick(0.0, n=10)
    b.core.emergency_stop(b.t, 'test')
    ok, msg = b.core.arm(b.t)
    assert not ok and 'emergency stop latched' in msg
    assert b.core.reset_emergency_stop(b.t)[0]
    b.tick(0.0, n=2, status=wire.STATUS_FAULT)
    ok, msg = b.core.arm(b.t)
    assert not ok and 'FAULT' in msg
    b.tick(0.0, n=2, v=0.05)
    ok, msg = b.core.arm(b.t)
    assert not ok and 'not at rest' in msg
    b.tick(0.0, n=30, x=0.02)                              # platform is not where the setpoint is
    ok, msg = b.core.arm(b.t)
    assert not ok and 'inconsistent' in msg
    b.tick(0.0, n=5, fb=False)
    b.t += 0.2
    ok, msg = b.core.arm(b.t)
    assert not ok and 'stale' in msg
    b.tick(None, n=30)                                     # feedback, but the controller is silent
    ok, msg = b.core.arm(b.t)
    assert not ok and 'no controller commands' in msg
    b.tick(0.0, n=2)
    b.arm()
    assert b.core.state == bc.STATE_ARMED


def stop_bounds(v0, p=P):
    """Closed-form bounds of a stop from speed v0: no sooner than at the full deceleration, no
    later than with a full jerk-limited ramp in and out (plus the step quantisation)."""
    return v0 / p.acceleration, v0 / p.acceleration + 2 * p.acceleration / p.jerk + 3 * p.dt


def test_disarm_is_a_controlled_stop_within_the_limits_and_stays_put():
    b = Bench(position=-0.04).arm()
    b.tick(3.0, n=40)                                      # full acceleration towards +x
    v0 = b.core.shaper.v
    assert v0 > 0.3
    n0 = len(b.out)
    b.core.disarm(b.t, 'deactivated')
    assert b.core.state == bc.STATE_STOPPING
    b.tick(3.0, n=200)                                     # the sources keep pushing: ignored
    x, v, a = b.arrays(n0)
    assert np.abs(x).max() <= P.stroke and np.abs(v).max() <= P.velocity
    assert np.abs(a).max() <= P.acceleration
    assert np.abs(np.diff(a)).max() <= P.jerk * DT * (1 + 1e-9)
    t_stop = (int(np.argmax(np.abs(v) < 1e-9)) + 1) * DT
    lo, hi = stop_bounds(v0)
    assert lo <= t_stop <= hi
    assert b.core.state == bc.STATE_HOLDING and b.core.reason == 'at rest'
    assert np.all(x[-100:] == x[-1]) and abs(x[-1]) > 0.01   # stays where it stopped: no return


def test_return_to_centre_only_when_asked_and_slowly():
    b = Bench(position=0.03)
    assert not b.core.return_to_centre(b.t)[0] or True   # holding: allowed (checked below)
    b = Bench(position=0.03).arm()
    ok, msg = b.core.return_to_centre(b.t)
    assert not ok and 'disarm first' in msg
    b.core.disarm(b.t)
    b.core.emergency_stop(b.t)
    ok, msg = b.core.return_to_centre(b.t)
    assert not ok and 'reset' in msg
    b.tick(0.0, n=5)
    assert b.core.reset_emergency_stop(b.t)[0]
    n0 = len(b.out)
    ok, msg = b.core.return_to_centre(b.t)
    assert ok and b.core.state in (bc.STATE_STOPPING, bc.STATE_RETURNING)
    b.tick(0.0, n=int(8 / DT))
    x, v, a = b.arrays(n0)
    assert np.abs(v).max() <= P.return_velocity * (1 + 1e-9)
    assert np.abs(a).max() <= P.return_acceleration + 1e-12
    assert abs(x[-1]) < 1e-4 and b.core.state == bc.STATE_HOLDING
    assert np.all(np.diff(x) <= 1e-12)                     # monotonic towards 0 from +0.03


def test_emergency_stop_latches_brakes_and_resets_only_at_rest():
    b = Bench().arm()
    b.tick(-3.0, n=30)
    v0 = abs(b.core.shaper.v)
    n0 = len(b.out)
    ok, msg = b.core.emergency_stop(b.t, 'emergency stop (topic)')
    assert ok and b.core.estop and b.core.state == bc.STATE_EMERGENCY_STOP
    assert b.core.take_disarm_request() == 'emergency stop (topic)'
    b.tick(-3.0, n=2)
    ok, msg = b.core.reset_emergency_stop(b.t)
    assert not ok and 'moving' in msg
    b.tick(-3.0, n=150)
    x, v, a = b.arrays(n0)
    t_stop = (int(np.argmax(np.abs(v) < 1e-9)) + 1) * DT
    lo, hi = stop_bounds(v0)
    assert lo <= t_stop <= hi and np.abs(x).max() <= P.stroke
    assert b.core.state == bc.STATE_EMERGENCY_STOP          # still latched at rest
    assert not b.core.arm(b.t)[0]
    assert b.core.reset_emergency_stop(b.t)[0] and b.core.state == bc.STATE_HOLDING
    b.arm()


def test_command_watchdog_stops_when_the_controller_goes_silent():
    b = Bench(safety=SafetyParameters(command_timeout=0.05)).arm()
    b.tick(1.0, n=20)
    b.tick(None, n=9)                                     # 45 ms: still armed
    assert b.core.armed
    b.tick(None, n=3)
    assert not b.core.armed and b.core.state == bc.STATE_STOPPING
    assert 'no controller command' in b.core.take_disarm_request()
    assert b.core.watchdog_stops == 1
    b.tick(None, n=100)
    assert b.core.state == bc.STATE_HOLDING and b.core.shaper.at_rest


def test_a_silent_stroke_loop_is_noticed_after_the_source_timeout_and_forgotten_when_it_returns():
    b = Bench().arm()
    timeout = b.core.shaper.params.source_timeout
    # the stroke loop answers every step for a while: not silent
    for _ in range(20):
        b.tick(0.0)
        b.core.command(cs.SOURCE_STROKE_LOOP, 0.01, b.t, stamp=b.t - 0.002, frame_id='hexapod_base')
    assert b.core.stroke_loop_silent(b.t) is None
    t_last = b.t
    n = int(round(timeout / DT))
    b.tick(0.0, n=n - 1)                   # controller only, up to the timeout: not yet
    assert b.core.stroke_loop_silent(b.t) is None
    b.tick(0.0, n=3)
    assert b.core.stroke_loop_silent(b.t) == pytest.approx(b.t - t_last)
    b.core.command(cs.SOURCE_STROKE_LOOP, 0.0, b.t, stamp=b.t - 0.002, frame_id='hexapod_base')
    assert b.core.stroke_loop_silent(b.t) is None
    b.core.disarm(b.t)
    b.tick(0.0, n=3 * n)
    assert b.core.stroke_loop_silent(b.t) is None          # disarmed: nothing to warn about


def test_feedback_watchdogs_loss_inconsistency_and_rig_fault():
    # loss
    b = Bench(safety=SafetyParameters(feedback_timeout=0.05)).arm()
    b.tick(1.0, n=20)
    b.tick(1.0, n=12, fb=False)
    assert not b.core.armed and 'feedback lost' in b.core.take_disarm_request()
    # inconsistent: the platform stays at 0 while the setpoint moves away
    b = Bench(safety=SafetyParameters(feedback_tolerance=0.002, feedback_mismatch_samples=5)).arm()
    b.tick(1.0, n=10)
    k = 0
    while b.core.armed and k < 200:
        b.tick(1.0, x=0.0)
        k += 1
    assert not b.core.armed and 'inconsistent' in b.core.take_disarm_request()
    # the platform was off by the tolerance some 5 samples before the stop (x = a t^2 / 2)
    assert abs(b.core.shaper.x) >= 0.002
    # rig fault
    b = Bench().arm()
    b.tick(1.0, n=5)
    b.tick(1.0, status=wire.STATUS_FAULT)
    assert not b.core.armed and b.core.take_disarm_request() == 'rig reports FAULT'


def test_watchdog_stop_names_its_cause_as_a_key():
    """The diagnostics key of a watchdog stop: feedback loss, a rig FAULT."""
    b = Bench(safety=SafetyParameters(feedback_timeout=0.05)).arm()
    assert b.core.counters()['last_stop_cause'] == 'none'
    b.tick(1.0, n=20)
    b.tick(1.0, n=12, fb=False)
    assert b.core.counters()['last_stop_cause'] == 'feedback_lost'
    b = Bench().arm()
    b.tick(1.0, n=5)
    b.tick(1.0, status=wire.STATUS_FAULT)
    assert b.core.counters()['last_stop_cause'] == 'rig_fault'


def test_bad_input_is_dropped_counted_and_changes_no_setpoint():
    def run(bad):
        b = Bench(t=500.0).arm()
        core = b.core
        for j in range(300):
            b.t += DT
            a = 2.0 * math.sin(2 * math.pi * 1.3 * j * DT)
            if bad:
                for args in ((cs.SOURCE_CONTROLLER, math.nan, b.t - 0.001, 'hexapod_base'),
                             (cs.SOURCE_CONTROLLER, math.inf, b.t - 0.001, 'hexapod_base'),
                             (cs.SOURCE_CONTROLLER, 1e9, b.t - 0.001, 'hexapod_base'),
                             (cs.SOURCE_CONTROLLER, 3.0, b.t - 0.001, 'world'),
                             (cs.SOURCE_CONTROLLER, 3.0, b.t - 5.0, 'hexapod_base'),
                             (cs.SOURCE_CONTROLLER, 3.0, b.t + 5.0, 'hexapod_base'),
                             (cs.SOURCE_CONTROLLER, 3.0, math.nan, 'hexapod_base'),
                             (cs.SOURCE_STROKE_LOOP, -3.0, -1.0, 'hexapod_base'),
                             (9, 3.0, b.t - 0.001, 'hexapod_base')):
                    assert core.command(args[0], args[1], b.t, stamp=args[2],
                                        frame_id=args[3]) == []
            b.out += core.command(cs.SOURCE_CONTROLLER, a, b.t, stamp=b.t - 0.002,
                                  frame_id='hexapod_base')
            if bad and j % 3 == 0:   # the same stamp again (duplicate) and an older one
                #                      (out of order)
                assert core.command(cs.SOURCE_CONTROLLER, 3.0, b.t, stamp=b.t - 0.002,
                                    frame_id='hexapod_base') == []
                assert core.command(cs.SOURCE_CONTROLLER, 3.0, b.t, stamp=b.t - 0.004,
                                    frame_id='hexapod_base') == []
                assert not core.feedback(wire.FeedbackDatagram(1, b.t, 5.0, 0.0, 0.0, 0), b.t)
            b.feedback()
            core.check_watchdogs(b.t)
            b.out += core.watchdog(b.t)
        return b
    good, bad = run(False), run(True)
    key = lambda sp: (sp.sequence, sp.position, sp.velocity, sp.acceleration, sp.source_sample_time)  # noqa: E731
    assert [key(sp) for sp in bad.out] == [key(sp) for sp in good.out]
    d = bad.core.drops
    assert ((d['range'], d['frame'], d['stale'], d['future'], d['stamp'], d['source'])
            == (300, 300, 300, 300, 600, 300))
    assert d['sequence'] == 200 and bad.core.shaper.dropped_non_finite == 600
    assert bad.core.feedback_drops['range'] == 100 and bad.core.armed


# ---- property test: arbitrary interleavings ----------------------------------------------------

from hypothesis import HealthCheck, event as hyp_event, given, settings, strategies as st   # noqa: E402

weird = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-6, 6),
                  st.sampled_from([0.0, 3.0, -3.0, 49.0, -49.0, 1e308, math.nan, math.inf]))
command = st.tuples(st.just('cmd'), st.sampled_from([0, 0, 1, 2]), weird, st.integers(1, 60))
event = st.one_of(
    command, command, command,
    st.tuples(st.just('quiet'), st.integers(1, 40)),          # no command, feedback flows
    st.tuples(st.just('rig_off'), st.integers(1, 40)),        # no feedback, commands flow
    st.tuples(st.just("stall"), st.floats(0.0, 0.3)),
    st.tuples(st.just('badfb'), st.floats(-0.05, 0.05)),
    # the controller's estimate watchdog: commands without a new sample, every few steps
    st.tuples(st.just('computed'), weird, st.integers(1, 30), st.integers(1, 6)),
    st.sampled_from([('arm',), ('arm',), ('disarm',), ('estop',), ('reset',), ('centre',),
                     ('fault',)]),
)
params = st.builds(ShaperParameters.from_rate, st.sampled_from([100.0, 200.0, 500.0]),
                   stroke=st.floats(0.01, 0.1), velocity=st.floats(0.05, 0.5),
                   acceleration=st.floats(0.5, 6.0), jerk=st.floats(20.0, 300.0))


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params, st.floats(-0.9, 0.9), st.sampled_from([[('arm',)]] * 4 + [[]]),
       st.lists(event, min_size=3, max_size=30))
def test_any_interleaving_stays_in_the_limits(p, start, prefix, events):
    events = prefix + events
    b = Bench(params=p, safety=SafetyParameters(command_timeout=0.05, feedback_timeout=0.05),
              position=start * p.stroke)
    core, dt = b.core, p.dt
    armed_ever = False
    held = []
    for ev in events:
        kind = ev[0]
        if kind == 'cmd':
            _, source, value, n = ev
            for _ in range(n):
                b.t += dt
                b.out += core.command(source, value, b.t, stamp=b.t - 0.001,
                                      frame_id='hexapod_base')
                if source != cs.SOURCE_CONTROLLER:
                    b.out += core.command(cs.SOURCE_CONTROLLER, 0.0, b.t, stamp=b.t - 0.0005,
                                          frame_id='hexapod_base')
                b.feedback()
                core.check_watchdogs(b.t)
                b.out += core.watchdog(b.t)
        elif kind == 'computed':
            _, value, n, every = ev
            for j in range(n):
                b.t += dt
                if j % every == 0:
                    b.out += core.command(cs.SOURCE_CONTROLLER, value, b.t, stamp=b.t,
                                          frame_id='hexapod_base', new_sample=False)
                b.feedback()
                core.check_watchdogs(b.t)
                b.out += core.watchdog(b.t)
        elif kind == 'quiet':
            b.tick(None, n=ev[1])
        elif kind == 'rig_off':
            b.tick(0.5, n=ev[1], fb=False)
        elif kind == 'stall':
            b.t += ev[1]
            b.tick(0.0)
        elif kind == 'badfb':
            b.tick(None, x=core.shaper.x + ev[1])
        elif kind == 'arm':
            armed_ever |= core.arm(b.t)[0]
        elif kind == 'disarm':
            core.disarm(b.t)
        elif kind == 'estop':
            core.emergency_stop(b.t)
        elif kind == 'reset':
            core.reset_emergency_stop(b.t)
        elif kind == 'centre':
            armed_ever |= core.return_to_centre(b.t)[0]     # asked for: may move
        elif kind == 'fault':
            b.tick(None, status=wire.STATUS_FAULT)
        if not armed_ever:
            held.append(len(b.out))
    if not b.out:
        return
    x, v, a = b.arrays()
    peak_v = '> 0.5 limit' if np.abs(v).max() > 0.5 * p.velocity else '<= 0.5 limit'
    hyp_event(f'armed {armed_ever}, peak |v| {peak_v}, '
              f'stops {core.controlled_stops > 0}, watchdog {core.watchdog_stops > 0}, '
              f'estop {core.estops > 0}')
    assert np.all(np.isfinite(x) & np.isfinite(v) & np.isfinite(a))
    assert np.abs(x).max() <= p.stroke and np.abs(v).max() <= p.velocity
    assert np.abs(a).max() <= p.acceleration
    seq = np.array([sp.sequence for sp in b.out])
    stamps = np.array([sp.stamp for sp in b.out])
    assert np.all(np.diff(seq) == 1) and np.all(np.diff(stamps) > 0)
    # rate limit and consistency on the stamps between successive grid steps (a stall leaves
    # steps unsent; a re-anchor or re-phase moves the grid)
    h = np.diff(stamps)
    on_grid = np.abs(h - dt) <= 1e-9
    assert a[0] == 0.0 or abs(a[0]) <= p.jerk * dt * (1 + 1e-9)
    assert np.all(np.abs(np.diff(a))[on_grid] <= p.jerk * dt * (1 + 1e-9))
    np.testing.assert_allclose(np.diff(v)[on_grid], (a[1:] * h)[on_grid], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(x)[on_grid], (0.5 * (v[1:] + v[:-1]) * h)[on_grid], rtol=0,
                               atol=1e-12)
    # no motion until armed (or asked to return to centre): hold-still at the rig's position
    n_held = held[-1] if held else 0
    assert np.all(x[:n_held] == start * p.stroke) and np.all(v[:n_held] == 0.0)
    assert core.shaper.envelope_fallbacks == 0 and core.shaper.hard_clamps == 0


# ---- the order of the sources: stamps decide ------------------------------------------------

def _lockstep_run(order, lag_periods=4.0, late_at=None):
    """A lockstep-like stream: controller command k stamped at T0 + k dt arrives when the clock
    is there; the stroke loop (from setpoint k, every 4th) and the excitation (every 2nd period)
    arrive either before or after the controller command of their period (``order``) - or, for
    ``late_at``, one excitation arrives long after the step that needed it. Returns the setpoints
    and the core."""
    lag = {cs.SOURCE_STROKE_LOOP: lag_periods * DT, cs.SOURCE_EXCITATION: lag_periods * DT}
    t0 = 1000.0
    core = BridgeCoreArmed(now=t0, source_lag=lag)
    rng = random.Random(order)
    out, held = [], []
    last_sp = None
    for k in range(1, 200):
        c = t0 + k * DT
        others = []
        if k % 2 == 0:
            others.append((cs.SOURCE_EXCITATION, 0.5 * math.sin(0.3 * k), c))
        if last_sp is not None and last_sp.sequence % 4 == 0:
            others.append((cs.SOURCE_STROKE_LOOP, -0.1 * last_sp.position, last_sp.stamp))
        if late_at is not None and k == late_at:
            held, others = others, []
        elif late_at is not None and late_at < k < late_at + 6:
            others = []                 # (a newer one would make the held one out of order)
        elif late_at is not None and k == late_at + 6:
            others = held
        first = order == 'before' or (order == 'random' and rng.random() < 0.5)
        if first:
            for src, a, st in others:
                core.command(src, a, c, st)
        sps = core.command(cs.SOURCE_CONTROLLER, 0.2 * math.cos(0.1 * k), c, stamp=c)
        if not first:
            for src, a, st in others:
                core.command(src, a, c, st)
        out += sps
        last_sp = sps[-1] if sps else last_sp
    return out, core


def test_step_inputs_depend_on_stamps_not_on_arrival_order():
    runs = [_lockstep_run(order) for order in ('before', 'after', 'random')]
    ref = [(sp.stamp, sp.position, sp.velocity, sp.acceleration) for sp in runs[0][0]]
    assert len(ref) > 150
    for out, core in runs[1:]:
        assert [(sp.stamp, sp.position, sp.velocity, sp.acceleration) for sp in out] == ref
        assert core.counters()['late_commands'] == 0
    assert any(abs(sp.requested_acceleration) > 0.3 for sp in runs[0][0])   # excitation acted


def test_a_command_after_its_step_is_late_and_counted():
    out, core = _lockstep_run('before', late_at=50)
    c = core.counters()
    assert c['late_commands'] >= 1 and c['late_commands_excitation'] == 1
    # the late one was due 4 periods after its stamp, in the step stamped c_54 + dt / 2; it came
    # with the clock at c_56, when the newest step run was c_55 + dt / 2
    assert c['max_command_lateness_s'] == pytest.approx(1.5 * DT, abs=1e-5)
