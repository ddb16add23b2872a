"""estimator: a purely rigid acceleration gives a slosh estimate near zero. Independent
reference: for a rigid body F_s = m_r a, with a the commanded (held) acceleration through a
pure delay and a first-order low-pass, written as a superposition of delayed step responses."""
import math

import numpy as np
import pytest

from slosh_controller.estimator import ActuationModel, EstimatorError, SloshEstimator
from slosh_model.plant_case import load_case


def true_acceleration(t, switch_times, levels, bandwidth_hz, delay, sensor_hz=0.0):
    """Command `levels[j]` held from switch_times[j]; through delay and 1/(s/wd+1)
    [and 1/(s/ws+1)]: sum of delayed step responses (closed form)."""
    wd = 2 * math.pi * bandwidth_hz
    ws = 2 * math.pi * sensor_hz
    jumps = np.diff(np.concatenate([[0.0], levels]))
    a = np.zeros_like(t)
    for t0, dj in zip(switch_times, jumps):
        tau = t - t0 - delay
        on = tau > 0
        tau = np.where(on, tau, 0.0)
        if sensor_hz > 0:
            step = 1 - (ws * np.exp(-wd * tau) - wd * np.exp(-ws * tau)) / (ws - wd)
        else:
            step = 1 - np.exp(-wd * tau)
        a += dj * np.where(on, step, 0.0)
    return a


def profile(n, dt, seed=1):
    """Any profile: steps, a sine near the slosh frequency, random levels, all held per sample."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    a = 0.6 * np.sin(4.46 * k * dt)
    a[50:120] += 1.5
    a[300:] += rng.normal(0, 0.5, n - 300)
    return a


@pytest.mark.parametrize('rate, sensor_hz',
                         [(200.0, 0.0), (500.0, 0.0), (200.0, 50.0), (333.0, 0.0)])
def test_rigid_acceleration_gives_zero_slosh(rate, sensor_hz):
    case = load_case('600L')
    dt = 1.0 / rate
    est = SloshEstimator.from_case(case, dt, sensor_bandwidth_hz=sensor_hz)
    n = int(3.0 / dt)
    cmd = profile(n, dt)
    # command k is applied over (t_{k-1}, t_k]: it switches at t_{k-1}
    switch = (np.arange(n) - 1) * dt
    t = np.arange(n) * dt
    a_true = true_acceleration(t, switch, cmd, case.rig.drive_bandwidth_hz, case.rig.drive_delay_s,
                               sensor_hz)
    f_s = case.m_r * a_true                      # rigid body: the platform force is m_r a
    out = [est.step(f, a) for f, a in zip(f_s, cmd)]
    slosh = np.array([o.slosh_force for o in out])
    rigid_scale = case.m_r * np.max(np.abs(a_true))
    assert rigid_scale > 500.0
    assert np.max(np.abs(slosh)) < 1e-9 * rigid_scale
    assert all(o.valid for o in out)
    assert np.allclose([o.modelled_acceleration for o in out], a_true, atol=1e-12)


def test_slosh_force_recovered_with_sign_convention():
    case = load_case('600L')
    dt = 0.005
    est = SloshEstimator.from_case(case, dt)
    n = 600
    cmd = profile(n, dt, seed=2)
    t = np.arange(n) * dt
    a_true = true_acceleration(t, (np.arange(n) - 1) * dt, cmd, case.rig.drive_bandwidth_hz,
                               case.rig.drive_delay_s)
    f_slosh = 350.0 * np.cos(case.omega0 * t)
    f_s = case.m_r * a_true - f_slosh            # eq. 3: F_s = m_r xh'' - (k Delta + c Delta')
    slosh = np.array([est.step(f, a).slosh_force for f, a in zip(f_s, cmd)])
    assert np.allclose(slosh, f_slosh, atol=1e-8)


def test_constant_delay_of_whole_samples_is_a_shift():
    model = ActuationModel(0.005, 1e6, 0.015)       # very fast low-pass: a pure 3-sample delay
    out = [model.step(u) for u in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]]
    assert out[3:] == pytest.approx([1.0, 2.0, 3.0], abs=1e-6)
    assert model.delay_samples == 3 and model.delay_fraction == 0.0


def test_bad_input_flags_invalid_and_stays_finite():
    est = SloshEstimator(470.0, 0.005, 10.0, 0.015)
    e = est.step(float('nan'), 0.5)
    assert not e.valid and all(math.isfinite(v) for v in e[:4])
    e = est.step(10.0, float('inf'))
    assert not e.valid and math.isfinite(e.slosh_force)
    assert est.step(10.0, 0.5, valid=False).valid is False
    assert est.step(10.0, 0.5).valid
    with pytest.raises(EstimatorError):
        SloshEstimator(-1.0, 0.005, 10.0, 0.015)
    with pytest.raises(EstimatorError):
        ActuationModel(0.005, 10.0, -0.01)


def test_lost_samples_step_the_model_in_time():
    """Two periods elapsed in one call == two calls with the held command."""
    a = SloshEstimator(470.0, 0.005, 10.0, 0.0125)
    b = SloshEstimator(470.0, 0.005, 10.0, 0.0125)
    for u in (0.3, 0.8, -0.2):
        a.step(0.0, u)
        a.step(0.0, u)
        ea = a.step(0.0, u)
        b.step(0.0, u, steps=2)
        eb = b.step(0.0, u)
        assert ea.modelled_acceleration == pytest.approx(eb.modelled_acceleration, abs=1e-14)


# --- input checks -------------------------------------------------------------------------------

DT_CHECKS = 0.005
GOOD = (100.0, 0.0, -9000.0, 0.0, 1.0, 0.0)


def fresh_checks(**kw):
    from slosh_controller.estimator import InputChecks
    checks = InputChecks(DT_CHECKS, **kw)
    checks.setpoint(0.0, 'hexapod_base', 0.0)
    return checks


def wrench(k, base=GOOD):
    """A live sensor: the noise changes the block average every sample."""
    return (base[0] + 1e-3 * k,) + tuple(base[1:])


def test_checks_pass_a_good_wrench():
    c = fresh_checks()
    v = c.wrench(0.0, 'load_cell_frame', GOOD, 0.001)
    assert v.reasons == [] and v.steps == 1 and v.finite


def test_checks_drop_duplicate_and_older_stamps():
    c = fresh_checks()
    c.wrench(1.0, 'load_cell_frame', GOOD, 1.0)
    assert c.wrench(1.0, 'load_cell_frame', GOOD, 1.0) is None
    assert c.wrench(0.9, 'load_cell_frame', GOOD, 1.0) is None
    assert c.counts['out_of_order'] == 2


def test_checks_count_the_periods_of_a_gap_and_flag_a_long_one():
    from slosh_controller.estimator import MAX_GAP_STEPS
    c = fresh_checks(max_age=0.0)
    c.setpoint(0.0, 'hexapod_base', 10.0)
    c.wrench(0.0, 'load_cell_frame', wrench(0), 0.0)
    assert c.wrench(3 * DT_CHECKS, 'load_cell_frame', wrench(1), 0.0).steps == 3
    v = c.wrench(3 * DT_CHECKS + 0.2, 'load_cell_frame', wrench(2), 0.0)   # 40 periods
    assert v.steps == MAX_GAP_STEPS and v.reasons == ['gap of 0.200 s in the wrench stream']
    assert c.counts['gaps'] == 1


def test_checks_wrong_frame():
    c = fresh_checks()
    v = c.wrench(0.0, 'map', GOOD, 0.0)
    assert v.reasons == ["wrench frame 'map', expected 'load_cell_frame'"]
    assert fresh_checks(wrench_frame='').wrench(0.0, 'map', GOOD, 0.0).reasons == []


@pytest.mark.parametrize('index', range(6))
def test_checks_any_non_finite_component(index):
    bad = list(GOOD)
    bad[index] = math.nan
    v = fresh_checks().wrench(0.0, 'load_cell_frame', bad, 0.0)
    assert v.reasons == ['non-finite force'] and not v.finite


def test_checks_force_range():
    c = fresh_checks(force_limit=2.0e4)
    assert c.wrench(0.0, 'load_cell_frame', (2.0e4,) + GOOD[1:], 0.0).reasons == []
    v = c.wrench(0.005, 'load_cell_frame', (-2.5e4,) + GOOD[1:], 0.005)
    assert v.reasons == ['|Fx| = 25000 N above 20000 N'] and c.counts['out_of_range'] == 1


def test_checks_age_stale_and_future():
    c = fresh_checks(max_age=0.2, setpoint_timeout=10.0)
    assert c.wrench(1.0, 'load_cell_frame', wrench(0), 1.2).reasons == []       # at the limit
    v = c.wrench(1.005, 'load_cell_frame', wrench(1), 1.305)
    assert v.reasons == ['stale wrench: 0.300 s old (max_age_s 0.2)']
    v = c.wrench(1.01, 'load_cell_frame', wrench(2), 0.7)
    assert v.reasons == ['wrench stamped 0.310 s in the future']
    assert c.last_stamp == 1.005          # a future stamp is not taken as the newest
    assert (c.counts['stale'], c.counts['future']) == (1, 1)
    assert fresh_checks(max_age=0.0).wrench(0.0, 'load_cell_frame', GOOD, 100.0).reasons == [
        'no fresh setpoint']              # 0 = no age check (the setpoint is old, though)


def test_checks_frozen_sensor_after_frozen_samples_identical_wrenches():
    """The n-th repetition (n = frozen_samples) of one wrench is the first flagged: n + 1
    identical wrenches in a row."""
    n = 10
    c = fresh_checks(frozen_samples=n)
    flagged = []
    for k in range(15):
        v = c.wrench(k * DT_CHECKS, 'load_cell_frame', GOOD, k * DT_CHECKS)
        flagged.append(bool(v.reasons))
    assert flagged == [False] * n + [True] * 5
    assert c.frozen and c.counts['frozen'] == 5
    assert c.wrench(15 * DT_CHECKS, 'load_cell_frame', GOOD, 15 * DT_CHECKS).reasons == [
        'frozen force sensor (16 identical wrenches)']
    v = c.wrench(16 * DT_CHECKS, 'load_cell_frame', wrench(1), 16 * DT_CHECKS)
    assert v.reasons == [] and not c.frozen            # a live sample again
    off = fresh_checks(frozen_samples=0, setpoint_timeout=10.0)
    assert all(not off.wrench(k * DT_CHECKS, 'load_cell_frame', GOOD, k * DT_CHECKS).reasons
               for k in range(50))


def test_checks_setpoint_fresh_frame_and_finite():
    from slosh_controller.estimator import InputChecks
    c = InputChecks(DT_CHECKS, setpoint_timeout=0.1)
    assert c.wrench(0.0, 'load_cell_frame', GOOD, 0.0).reasons == ['no fresh setpoint']
    assert not c.setpoint(math.nan, 'hexapod_base', 0.0)
    assert not c.setpoint(1.0, 'map', 0.0)
    assert c.setpoint(1.5, 'hexapod_base', 0.0) and c.acceleration == 1.5
    assert c.wrench(0.1, 'load_cell_frame', wrench(1), 0.1).reasons == []
    assert c.wrench(0.2, 'load_cell_frame', wrench(2), 0.2).reasons == ['no fresh setpoint']
    assert c.counts['bad_setpoints'] == 2 and c.counts['no_setpoint'] == 2


def test_checks_implausible_estimate():
    c = fresh_checks(slosh_limit=1000.0)
    assert c.implausible(-1000.0) == ''
    assert c.implausible(1500.0).startswith('|slosh force| 1500 N above 1000 N')
    assert c.counts['implausible'] == 1


def test_estimator_table_runtime_parameters():
    from slosh_controller.estimator import PARAMETERS, RUNTIME
    assert sorted(RUNTIME) == ['force_limit', 'frozen_samples', 'max_age_s', 'setpoint_timeout_s']
    assert {p.name for p in PARAMETERS} >= {'control_rate_hz', 'case', 'm_r', 'delay_s'}


# --- AnswerOrder: the causal order of setpoints and wrenches in lockstep ---------------------
DT = 0.005


def lockstep_arrivals(n, swapped):
    """The lockstep's causal chain: wrench k (stamp k dt), then the setpoint answering it
    (source_sample_time k dt), then wrench k + 1. For the indices in ``swapped`` the transport
    delivers wrench k + 1 before the answer to k."""
    events = [('w', 0)]
    for k in range(n - 1):
        if k in swapped:
            events += [('w', k + 1), ('s', k)]
        else:
            events += [('s', k), ('w', k + 1)]
    return events


def replay(order, events):
    """What the estimator processes, in order: ('s', k) as it arrives (setpoints are never held),
    ('w', k) as AnswerOrder lets it through."""
    done = []
    for kind, k in events:
        if kind == 's':
            done.append(('s', k))
            released = order.setpoint(k * DT)
            if released is not None:
                done.append(('w', released))
        else:
            done += [('w', item) for item in order.wrench(k, k * DT)]
    return done


def test_answer_order_restores_the_causal_order_when_the_transport_swaps_it():
    from slosh_controller.estimator import AnswerOrder
    causal = lockstep_arrivals(40, swapped=set())
    order = AnswerOrder(DT)
    assert replay(order, lockstep_arrivals(40, swapped={3, 4, 17, 38})) == causal
    assert order.counts == dict(held=4, released_by_setpoint=4, released_by_wrench=0)


def test_answer_order_holds_nothing_while_the_chain_does_not_answer():
    """A starting graph (no setpoints yet, or setpoints answering an old wrench): every wrench
    goes through as it arrives."""
    from slosh_controller.estimator import AnswerOrder
    order = AnswerOrder(DT)
    events = [('w', k) for k in range(10)] + [('s', 2)] + [('w', k) for k in range(10, 14)]
    assert replay(order, events) == events
    assert order.counts['held'] == 0


def test_answer_order_releases_a_wrench_whose_answer_never_comes_at_the_next_wrench():
    """The chain answers up to wrench 4, then stops (the rig ran on without it): wrench 6 is
    held for the answer to 5, and wrench 7 releases it before itself; nothing is lost and the
    arrival order of the wrenches is kept."""
    from slosh_controller.estimator import AnswerOrder
    order = AnswerOrder(DT)
    events = lockstep_arrivals(6, swapped=set()) + [('w', 6), ('w', 7), ('w', 8)]
    done = replay(order, events)
    assert [e for e in done if e[0] == 'w'] == [('w', k) for k in range(9)]
    assert order.counts['released_by_wrench'] == 1
    assert order.held is None          # 8 is not held: the chain no longer answers


def test_answer_order_passes_duplicates_and_bad_stamps_through():
    from slosh_controller.estimator import AnswerOrder
    order = AnswerOrder(DT)
    assert order.wrench('a', 1.0) == ['a']
    assert order.wrench('dup', 1.0) == ['dup']
    assert order.wrench('nan', math.nan) == ['nan']
    assert order.setpoint(math.nan) is None
    with pytest.raises(EstimatorError, match='dt'):
        AnswerOrder(0.0)
