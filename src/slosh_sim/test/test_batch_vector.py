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
from slosh_sim.batch_vector import ExcitationSource, Schedule, _MultimodalVec, simulate_many
from slosh_sim.fluid import make_fluid_model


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


def both(case, ps, controller, fluid, seeds, loop):
    """The same runs through the scalar batch and the vector batch: ``(scalar, vector)``."""
    vector = simulate_many(case, ps, controller, fluid, seeds, loop)
    scalar = [batch.simulate(case, p, controller, fluid, s, loop) for p, s in zip(ps, seeds)]
    return scalar, vector


def assert_same(scalar, vector):
    for s, v in zip(scalar, vector):
        assert v.engaged == s.engaged
        assert v.engage_time == pytest.approx(s.engage_time, abs=1e-12)
        for name in ('amplitude_at_engage', 'max_stroke', 'peak_accel', 'final_amplitude',
                     'final_position'):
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
    scalar, vector = both(case, ps, cf, fluid, seeds, loop)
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


def same_with_sections(case, cf, fluid, sections, plain=None):
    """``cf`` with its file ``sections`` replaced: the same runs in both simulators; with
    ``plain`` (the sections of the file to compare with) the sections also act on the run."""
    doc = dict(cf.document, **sections)
    loop = batch.LoopConfig(control_s=2.0, initial_amplitude=0.07)
    ps = plants(case, 2)
    scalar, vector = both(case, ps, controller_file.from_document(doc), fluid, [3, 4], loop)
    assert all(r.engaged for r in scalar)
    assert_same(scalar, vector)
    if plain is not None:
        ref = batch.simulate(case, ps[0], controller_file.from_document(dict(doc, **plain)),
                             fluid, 3, loop)
        assert abs(scalar[0].final_amplitude - ref.final_amplitude) > 1e-6   # it acted


def test_vector_equals_scalar_with_amplitude_schedule_and_tracking_start(case, cf):
    """A file with an amplitude schedule (a force reference well below the slosh force, so
    that it acts) and a tracking start with a gain ramp: the same runs in both simulators."""
    same_with_sections(case, cf, 'linear', {
        'schedule': {'kind': 'amplitude', 'force_ref_N': 150.0, 'window_s': case.period / 2},
        'engage': {'state_init': 'track', 'ramp_s': 0.1}})


@pytest.mark.parametrize('split', [False, True])
def test_vector_equals_scalar_with_a_cold_start_and_a_gain_ramp(case, cf, split):
    """A cold start whose gain ramps in (raised cosine over half a period; split: half of it
    a period later): the same runs in both simulators; and the ramp acts."""
    engage = {'state_init': 'zero', 'ramp_s': case.period / 2}
    if split:
        engage['split_s'] = case.period
    same_with_sections(case, cf, 'two_mode', {'engage': engage},
                       plain={'engage': {'state_init': 'zero'}})


def test_worker_threads_give_the_scalar_runs(case, cf):
    """Runs shared by two threads (every second run each, several fluids, an excitation and
    immediate engages at per-run instants, runs that end at different times) equal the scalar
    batch run by run, in the caller's order."""
    ex = load_scenario('standard', case).excitation
    source = ExcitationSource(ex, start=0.2, rate_hz=100.0)
    ps = plants(case, 2) * 2
    fluids = ['linear', 'pendulum', 'pendulum', 'linear']
    arm = source.end + np.array([0.3, 0.5, 0.7, 0.9])
    seeds = [21, 22, 23, 24]
    loop = batch.LoopConfig(control_s=1.0, initial_amplitude=0.0, settle_s=float(arm.max()))
    vector = simulate_many(case, ps, cf, fluids, seeds, loop, workers=2,
                           schedule=Schedule(initial_amplitude=0.0, arm_time=arm,
                                             engage_mode=MODE_IMMEDIATE, excitation=source))
    scalar = [batch.simulate(case, p, cf, f, s,
                             batch.LoopConfig(control_s=1.0, initial_amplitude=0.0,
                                              settle_s=float(a)),
                             excitation=source, engage_mode=MODE_IMMEDIATE)
              for p, f, s, a in zip(ps, fluids, seeds, arm)]
    assert [r.fluid_model for r in vector] == fluids
    assert_same(scalar, vector)
    assert vector[0].speed > 0 and vector[0].cpu_speed > 0 and vector[0].startup_s >= 0
    with pytest.raises(ValueError, match='workers'):
        simulate_many(case, ps, cf, 'linear', seeds, loop, workers=0)


def test_multimodal_sparse_products_equal_the_dense_model(case):
    """The multimodal kernel's coefficient products (symmetric pairs folded, vanishing
    entries left out) give the scalar model's J, A and dynamic term at random states."""
    from slosh_sim.batch_vector import multimodal_coefficients
    from slosh_sim.fluid import make_fluid_model
    m = make_fluid_model('multimodal', case)
    nm = m._nm
    mri, mci, mv, qri, qci, qv, nlin, nt = multimodal_coefficients(m._M, m._Qn, nm)
    rng = np.random.default_rng(3)
    for _ in range(5):
        beta, rr = rng.normal(0.0, 0.02, nm), rng.normal(0.0, 0.05, nm)
        pairs_b = np.array([beta[i] * beta[j] for i in range(nm) for j in range(i, nm)])
        pairs_r = np.array([rr[i] * rr[j] for i in range(nm) for j in range(i, nm)])
        z = np.concatenate((beta, pairs_b, [1.0]))
        lin = np.zeros(nlin)
        np.add.at(lin, mri, mv * z[mci])
        jm, am = m._assemble(beta)
        for got, want in ((lin[:nm * nm], jm), (lin[nm * nm:], am)):
            assert np.allclose(got.reshape(nm, nm), want, rtol=1e-12,
                               atol=1e-12 * abs(want).max())
        t = np.zeros(nt)
        np.add.at(t, qri, qv * pairs_r[qci])
        quad = t[:nm] + beta @ t[nm:].reshape(nm, nm)
        y2 = np.concatenate((np.outer(rr, rr).ravel(), (np.outer(rr, rr).ravel()[:, None]
                                                         * beta[None, :]).ravel()))
        want = y2 @ m._Qn
        assert np.allclose(quad, want, rtol=1e-11, atol=1e-12 * abs(want).max())


def test_small_lu_solves_equal_lapack():
    """The kernels' 7 x 7 elimination (partial pivoting) against scipy's LU, both ways."""
    import scipy.linalg
    from slosh_sim.batch_kernels import lu_factor, lu_solve
    rng = np.random.default_rng(8)
    for _ in range(20):
        a = rng.normal(size=(7, 7))
        a[0, 0] = 1e-6              # the first pivot must come from another row
        b = rng.normal(size=7)
        lu, piv = a.copy(), np.zeros(7, dtype=np.int64)
        lu_factor(lu, piv)
        for trans in (0, 1):
            x = b.copy()
            lu_solve(lu, piv, x, trans)
            want = scipy.linalg.solve(a.T if trans else a, b)
            assert np.allclose(x, want, rtol=1e-10, atol=1e-12)


def test_vector_equals_scalar_with_a_split_engage(case, cf):
    """A tracking start split in two halves (the second half of the gain half a slosh period
    later, over the same ramp): the same runs in both simulators; and it acts."""
    same_with_sections(
        case, cf, 'linear',
        {'engage': {'state_init': 'track', 'ramp_s': 0.1, 'split_s': case.period / 2}},
        plain={'engage': {'state_init': 'track', 'ramp_s': 0.1}})


def test_vector_batch_refuses_a_stroke_schedule_by_name(case, cf):
    doc = dict(cf.document)
    doc['schedule'] = {'kind': 'stroke', 'stroke_m': 0.01, 'omega_rad_s': 0.9 * case.omega0,
                       'window_s': case.period / 2, 'offset_window_s': case.period / 4}
    with pytest.raises(ValueError, match='stroke schedule'):
        simulate_many(case, plants(case, 1), controller_file.from_document(doc), 'linear', [3],
                      batch.LoopConfig(control_s=1.0, initial_amplitude=0.07))


def test_x_coupled_metric_counts_the_modes_with_an_x_moment(case, cf):
    """metric 'x_coupled': in the multimodal fluid the modes it counts are the m = 1 family
    (int x f_mn dA vanishes for m != 1 by symmetry), in the linear fluids every mode; the modes
    left out are filled by the quadratic coupling with the first, so in free slosh before the
    engage their share of the amplitude doubles when the amplitude doubles."""
    ps = [case, case]
    vec = _MultimodalVec(ps, np.zeros(2), 1e-3, 'x_coupled')
    fluid = make_fluid_model('multimodal', case)
    assert vec.part.tolist() == [1.0 if m.m == 1 else 0.0 for m in fluid.modes]
    assert 0 < vec.part.sum() < len(fluid.modes)
    shares = []
    for amp in (0.01, 0.02):
        loop = batch.LoopConfig(control_s=0.5, initial_amplitude=amp, settle_s=6.0)
        r = simulate_many(case, ps[:1], cf, 'multimodal', [0], loop, metric='x_coupled')[0]
        shares.append(r.higher_mode_amplitude_at_engage / r.amplitude_at_engage)
    assert 0 < shares[0] < 0.05
    assert shares[1] / shares[0] == pytest.approx(2.0, rel=0.03)
    loop = batch.LoopConfig(control_s=2.0, initial_amplitude=0.07)
    energy, coupled = (simulate_many(case, plants(case, 2), cf, 'two_mode', [1, 2], loop,
                                     metric=m) for m in ('energy', 'x_coupled'))
    for e, c in zip(energy, coupled):
        assert c.cycles_to_10pct == pytest.approx(e.cycles_to_10pct, abs=1e-12)
        assert c.higher_mode_amplitude_final == 0.0
