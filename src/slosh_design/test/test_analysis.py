"""Analysis of a controller on the uncertain loop against closed forms: the free decay of a
damped oscillator, percentiles, mu bounds in order."""
import control as ct
import numpy as np
import pytest

from slosh_controller import controller_file
from slosh_design import analysis
from slosh_design.lft_model import build_design_model
from slosh_model.plant_case import load_case

ZERO = ct.ss([], [], [], [[0.0]])


@pytest.fixture(scope='module')
def dm():
    return build_design_model(load_case('600L'))


@pytest.fixture(scope='module')
def first():
    return controller_file.load(controller_file.find('first_600L')).sys_c()


def test_free_decay_takes_ln10_over_2pi_zeta_periods():
    # K = 0: the slosh mode decays freely, amplitude ~ A0 exp(-zeta omega0 t) (within a
    # ripple of about zeta), so it stays below 10 % after ln(10) / (2 pi zeta) periods
    case = load_case('600L').scaled(zeta=100.0)
    dmz = build_design_model(case)
    t, sig, m = analysis.engage_response(dmz, ZERO, amplitude=0.05, periods=8.0)
    expected = np.log(10.0) / (2 * np.pi * case.zeta)
    assert m.cycles_to_10pct == pytest.approx(expected, abs=0.2)
    assert m.stroke == 0.0 and m.peak_acceleration == 0.0
    assert sig['amplitude'][0] == pytest.approx(1.0)


def test_undamped_to_the_end_is_infinite_cycles(dm):
    t, sig, m = analysis.engage_response(dm, ZERO, periods=3.0)
    assert m.cycles_to_10pct == float('inf')


def test_first_controller_damps_and_moves_the_hexapod(dm, first):
    t, sig, m = analysis.engage_response(dm, first, amplitude=0.06)
    assert m.stable
    assert 1.0 < m.cycles_to_10pct < 2.5
    assert 0.01 < m.stroke < 0.045
    assert abs(sig['x_h'][-1]) < 0.2 * m.stroke        # the stroke loop brings it back


def test_open_loop_disturbance_response_is_the_same_for_any_controller(dm, first):
    om = np.array([0.5, 1.0, 1.05]) * dm.omega0
    op, cl = analysis.disturbance_responses(dm, ZERO, [{}], om)
    np.testing.assert_allclose(op, cl, rtol=1e-12)
    op2, cl2 = analysis.disturbance_responses(dm, first, [{}], om)
    np.testing.assert_allclose(op2, op, rtol=1e-12)
    assert cl2[0, 1] < 0.2 * op2[0, 1]                   # damped at the resonance
    assert np.all(analysis.noise_to_command(dm, ZERO, om) == 0)


def test_run_statistics_are_numpy_percentiles():
    rng = np.random.default_rng(0)
    c, s = rng.uniform(1, 3, 37), rng.uniform(0.01, 0.04, 37)
    st = analysis.run_statistics(c, s)
    assert st['cycles_p95'] == pytest.approx(np.percentile(c, 95))
    assert st['stroke_p50'] == pytest.approx(np.median(s))
    assert st['cycles_max'] == c.max() and st['runs'] == 37
    inf = analysis.run_statistics([1.0, np.inf, np.inf], [0.0, 0.0, 0.0])
    assert inf['cycles_max'] == np.inf and inf['cycles_p95'] == np.inf
    assert analysis.run_statistics([1.0, 2.0, np.inf], [0.0] * 3)['cycles_p50'] == 2.0
    with pytest.raises(ValueError, match='as many cycles as strokes'):
        analysis.run_statistics([1.0], [])


def test_robustness_bounds_in_order(dm, first):
    rb = analysis.robustness(dm, first, dm.omega_grid(30, 8), lower_at=2)
    s = rb.summary()
    assert 0 < s['mu_rs_lower'] <= s['mu_rs_peak'] * (1 + 1e-7)
    assert 0 < s['mu_rp_lower'] <= s['mu_rp_peak'] * (1 + 1e-7)
    assert s['mu_rs_peak'] <= s['mu_rp_peak'] * (1 + 1e-7)     # RP contains RS
    assert s['stability_margin'] == pytest.approx(1 / s['mu_rs_peak'])
    # nominal performance is a 2x2 full block alone: mu RP bounds it from above
    assert s['nominal_performance_peak'] <= s['mu_rp_peak'] * (1 + 1e-7)


def test_robustness_refuses_a_destabilising_controller(dm):
    with pytest.raises(ValueError, match='does not stabilise the nominal design loop'):
        analysis.robustness(dm, ct.ss([], [], [], [[0.5]]))


def test_higher_modes_without_control_decay_at_their_open_loop_rate():
    # K = 0: mode n's poles are -zeta_n w_n +- j w_n sqrt(1 - zeta_n^2) whatever k does to
    # w_n (the damper c_n = 2 zeta_n w_n m_n is fixed): the slowest is min zeta_n w_n
    case = load_case('600L')
    hm = analysis.higher_mode_decay(case, ZERO, k_points=3)
    expected = min(m.zeta * m.omega for m in case.modes[1:])
    assert hm['open_loop_decay_1_s'] == pytest.approx(expected)
    assert hm['closed_loop_slowest_decay_1_s'] == pytest.approx(expected, rel=1e-6)


def test_a_controller_that_destabilises_the_second_mode_is_reported(first):
    # a pure gain u = g y with the phase that pumps mode 2: near w_2 the estimate is
    # ~ (j m_2 w_2 / 2) / (s - j w_2) a_h, so positive real g moves the pole by ~ g m_2 w_2 / 2
    # times the loop's phase lag of a few tens of degrees: to the right for g > 0 large enough
    case = load_case('600L')
    g = 4.0 * min(m.zeta * m.omega for m in case.modes[1:]) / (case.modes[1].mass
                                                                 * case.modes[1].omega / 2)
    hm = analysis.higher_mode_decay(case, ct.ss([], [], [], [[g]]), k_points=3)
    assert hm['closed_loop_slowest_decay_1_s'] < 0


@pytest.mark.parametrize('zeta', [0.15, 0.25, 0.35])
def test_higher_mode_floor_equals_the_integrated_dodge_modes(zeta):
    """The closed form against the Dodge modes integrated in time (scipy's RK45): the first
    mode released from 65 mm with the platform as its ideal viscous damper, a = 2 zeta w1 x1',
    the modes n >= 2 at rest and undamped; their energy-equivalent amplitude after 12 s."""
    from scipy.integrate import solve_ivp
    case = load_case('600L')
    m = [md.mass for md in case.modes]
    w = [md.omega for md in case.modes]
    c = 2 * zeta * w[0]

    def rhs(t, y):
        a = c * y[1]
        out = [y[1], -w[0] ** 2 * y[0] - a]
        for i in range(1, len(w)):
            out += [y[2 * i + 1], -w[i] ** 2 * y[2 * i] - a]
        return out
    x0 = 0.065
    sol = solve_ivp(rhs, (0.0, 12.0), [x0, 0.0] + [0.0] * (2 * len(w) - 2), rtol=1e-10,
                    atol=1e-13)
    k1 = m[0] * w[0] ** 2
    floor = analysis.higher_mode_floor(case, zeta)
    assert len(floor) == len(w) - 1
    for i, (omega, frac) in enumerate(floor, start=1):
        x, v = sol.y[2 * i, -1], sol.y[2 * i + 1, -1]
        amp = np.sqrt(m[i] * (v ** 2 + w[i] ** 2 * x ** 2) / k1) / x0
        assert omega == w[i]
        assert frac == pytest.approx(amp, rel=2e-3)
    with pytest.raises(ValueError, match='zeta'):
        analysis.higher_mode_floor(case, 0.0)
