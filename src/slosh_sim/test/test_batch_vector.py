"""The vectorised batch simulator against the scalar one (``batch.simulate``, one run at a time
through the real cores): the same plants, seeds and schedule give the same runs to 1e-9."""
import math

import numpy as np
import pytest

from slosh_controller import controller_file
from slosh_controller.engage_logic import MODE_IMMEDIATE
from slosh_model.plant_case import load_case
from slosh_model.scenario import load_scenario
from slosh_sim import batch
from slosh_sim.batch_vector import ExcitationSource, Schedule, simulate_many


@pytest.fixture(scope='module')
def case():
    return load_case('600L')


@pytest.fixture(scope='module')
def cf():
    return controller_file.load(controller_file.find('mu_600L'), expected_dt=0.005)


def plants(case, n, seed=2):
    """Box corners first (k, m_r, delay at their ends), then random plants."""
    unc = case.uncertainty
    lo, hi = unc['delay']
    out = [case.scaled(k=1 + unc['k'], m_r=1 - unc['m_r'], drive_delay_s=hi),
           case.scaled(k=1 - unc['k'], m_r=1 + unc['m_r'], drive_delay_s=lo)]
    out += [p for _, p in batch.random_plants(case, n, np.random.default_rng(seed))]
    return out[:n]


def assert_same(scalar, vector):
    for s, v in zip(scalar, vector):
        assert v.engaged == s.engaged
        assert v.engage_time == pytest.approx(s.engage_time, abs=1e-12)
        for name in ('amplitude_at_engage', 'max_stroke', 'peak_accel', 'final_amplitude'):
            assert getattr(v, name) == pytest.approx(getattr(s, name), rel=1e-9, abs=1e-12), name
        assert v.cycles_to_10pct == pytest.approx(s.cycles_to_10pct, abs=1e-9)
        assert v.limit_violations == s.limit_violations
        assert v.shaper_limit_counts == s.shaper_limit_counts


@pytest.mark.parametrize('fluid, n, control_s', [('linear', 3, 3.0), ('pendulum', 2, 2.0),
                                                 ('two_mode', 2, 2.0), ('multimodal', 2, 1.0)])
def test_vector_equals_scalar_batch(case, cf, fluid, n, control_s):
    loop = batch.LoopConfig(control_s=control_s, initial_amplitude=0.07)
    ps = plants(case, n)
    seeds = [11 + i for i in range(n)]
    vector = simulate_many(case, ps, cf, fluid, seeds, loop)
    scalar = [batch.simulate(case, p, cf, fluid, s, loop) for p, s in zip(ps, seeds)]
    assert all(r.engaged for r in scalar)
    assert_same(scalar, vector)
    assert vector[0].speed > 0


def test_vector_equals_scalar_with_excitation_and_immediate_engage(case, cf):
    """The graph-like schedule: the sequencer's 100 Hz tapered sine through the bridge, then an
    immediate engage at a different instant in each run; arm instants differ per run."""
    ex = load_scenario('standard', case).excitation
    source = ExcitationSource(ex, start=0.2, rate_hz=100.0)
    arm = source.end + np.array([0.3, 0.75])
    loop = batch.LoopConfig(control_s=2.0, initial_amplitude=0.0, settle_s=float(arm.max()))
    ps = plants(case, 2)
    vector = simulate_many(case, ps, cf, 'linear', [5, 6], loop,
                           schedule=Schedule(initial_amplitude=0.0, arm_time=arm,
                                             engage_mode=MODE_IMMEDIATE, excitation=source))
    scalar = []
    for p, s, a in zip(ps, [5, 6], arm):
        lp = batch.LoopConfig(control_s=2.0, initial_amplitude=0.0, settle_s=float(a))
        scalar.append(batch.simulate(case, p, cf, 'linear', s, lp, excitation=source,
                                     engage_mode=MODE_IMMEDIATE))
    assert_same(scalar, vector)
    for r, a in zip(vector, arm):       # immediate: at the first control period after arming
        assert a <= r.engage_time < a + 0.005 + 1e-9
        assert r.amplitude_at_engage > 0.03     # the excitation built the slosh


def test_excitation_source_holds_the_sequencer_ticks(case):
    ex = load_scenario('standard', case).excitation
    src = ExcitationSource(ex, start=1.0, rate_hz=100.0)
    assert src(0.999) is None
    assert src(1.0) == (ex.acceleration(0.0), 1.0)
    value, tick = src(1.2345)
    assert tick == pytest.approx(1.23) and value == ex.acceleration(0.23)
    assert src(src.end + 0.001)[0] == 0.0
    assert src.end == pytest.approx(1.0 + math.ceil(ex.duration * 100) / 100)


def test_runs_of_several_fluids_in_one_call_equal_their_own_calls(case, cf):
    loop = batch.LoopConfig(control_s=1.0, initial_amplitude=0.07)
    ps = plants(case, 2)
    mixed = simulate_many(case, ps + ps, cf, ['linear', 'linear', 'pendulum', 'pendulum'],
                          [1, 2, 1, 2], loop)
    alone = (simulate_many(case, ps, cf, 'linear', [1, 2], loop)
             + simulate_many(case, ps, cf, 'pendulum', [1, 2], loop))
    assert [r.fluid_model for r in mixed] == ['linear', 'linear', 'pendulum', 'pendulum']
    assert_same(alone, mixed)


def test_vector_envelope_check_equals_the_bridge_shaper():
    """The stroke-safe envelope check over arrays of states (the braking law evaluated a chunk
    of steps at once) gives the bridge's own ``CommandShaper.violation`` on every state: random
    states over the limits, small ones near rest, both margins."""
    from hexapod_driver.bridge_params import LIMITS
    from hexapod_driver.command_shaper import CommandShaper, ShaperParameters
    from slosh_sim.batch_vector import _ShaperVec
    p = ShaperParameters.from_rate(200.0, **LIMITS)
    ref, vec = CommandShaper(p), _ShaperVec(p, 1)
    rng = np.random.default_rng(4)
    n = 3000
    x = rng.uniform(-p.stroke, p.stroke, n)
    v = rng.uniform(-p.velocity, p.velocity, n)
    a = rng.uniform(-p.acceleration, p.acceleration, n)
    x[:800] *= 0.3
    v[:800] *= 0.1
    a[:800] *= 0.2
    v[800:1000] = rng.uniform(-1e-9, 1e-9, 200)
    for margin in (1e-9, 0.5e-9):
        got = vec.violation(x, v, a, margin=margin)
        want = [ref.violation(float(xi), float(vi), float(ai), margin=margin)
                for xi, vi, ai in zip(x, v, a)]
        assert got.tolist() == want
    assert 0 < np.count_nonzero(got) < n          # both outcomes occur


def test_vector_equals_scalar_with_amplitude_schedule_and_tracking_start(case, cf):
    """A file with an amplitude schedule (a force reference well below the slosh force, so
    that it acts) and a tracking start with a gain ramp: the same runs in both simulators."""
    doc = dict(cf.document)
    doc['schedule'] = {'kind': 'amplitude', 'force_ref_N': 150.0, 'window_s': case.period / 2}
    doc['engage'] = {'state_init': 'track', 'ramp_s': 0.1}
    sched = controller_file.from_document(doc)
    loop = batch.LoopConfig(control_s=2.0, initial_amplitude=0.07)
    ps = plants(case, 2)
    vector = simulate_many(case, ps, sched, 'linear', [3, 4], loop)
    scalar = [batch.simulate(case, p, sched, 'linear', s, loop) for p, s in zip(ps, [3, 4])]
    assert all(r.engaged for r in scalar)
    assert_same(scalar, vector)


def test_vector_equals_scalar_with_stroke_schedule_and_split_engage(case, cf):
    """A stroke schedule (tight enough to act, the platform's position and acceleration fed
    back) and a tracking start split in two halves: the same runs in both simulators."""
    doc = dict(cf.document)
    doc['schedule'] = {'kind': 'stroke', 'stroke_m': 0.01, 'omega_rad_s': 0.9 * case.omega0,
                       'window_s': case.period / 2, 'offset_window_s': case.period / 4}
    doc['engage'] = {'state_init': 'track', 'ramp_s': 0.1, 'split_s': case.period / 2}
    sched = controller_file.from_document(doc)
    loop = batch.LoopConfig(control_s=2.0, initial_amplitude=0.07)
    ps = plants(case, 2)
    vector = simulate_many(case, ps, sched, 'linear', [3, 4], loop)
    scalar = [batch.simulate(case, p, sched, 'linear', s, loop) for p, s in zip(ps, [3, 4])]
    assert all(r.engaged for r in scalar)
    assert_same(scalar, vector)
    plain = batch.simulate(case, ps[0], cf, 'linear', 3, loop)
    assert abs(scalar[0].final_amplitude - plain.final_amplitude) > 1e-3   # it acted
