"""Fixed-structure tuning (fixed_order.py) and the worst-case machinery (worstcase.py):

- exact H-infinity norms against closed forms (first-order low-pass: the DC gain; second-order
  resonance: 1 / (2 zeta sqrt(1 - zeta^2)) at omega sqrt(1 - 2 zeta^2); a diagonal MIMO system;
  an unstable one: infinite);
- the structure's realisation against its transfer function, python-control's impulse response
  and its closed-form values at DC and at wn;
- the fast closed-loop matrix against python-control's LFT, the gridded requirement against the
  exact one;
- the higher slosh modes in the loop: the rig simulator's two-mode fluid (exact ZOH stepping)
  against the estimate's transfer function the tuner uses, and the tuner's loop against the
  parallel connection of python-control;
- a small tuning problem: the controller's poles in the asked region, the loop stable on the
  corners of the uncertainty box (python-control's feedback, not the tuner's own matrix), the
  higher modes decaying there, and the reported worst case not exceeded by a brute-force grid of
  the box with exact norms.
"""
import sys
from pathlib import Path
import itertools

import control as ct
import numpy as np
import pytest

from slosh_design import fixed_order as fo
from slosh_design import worstcase as wc
from slosh_design.lft_model import build_design_model
from slosh_model.plant_case import load_case


# --- exact norms against closed forms ------------------------------------------------------------
@pytest.mark.parametrize('gain, w', [(1.0, 2.0), (3.5, 40.0), (0.02, 0.1)])
def test_hinf_norm_of_first_order_low_pass_is_its_dc_gain(gain, w):
    norm, peak = wc.hinf_norm(ct.tf([gain * w], [1.0, w]), return_frequency=True)
    assert norm == pytest.approx(gain, rel=1e-8)
    assert peak == pytest.approx(0.0, abs=1e-6 * w)


@pytest.mark.parametrize('zeta', [0.05, 0.2, 0.5])
def test_hinf_norm_of_second_order_resonance(zeta):
    w = 3.0
    g = ct.tf([w * w], [1.0, 2 * zeta * w, w * w])
    norm, peak = wc.hinf_norm(g, return_frequency=True)
    assert norm == pytest.approx(1.0 / (2 * zeta * np.sqrt(1 - zeta ** 2)), rel=1e-6)
    assert peak == pytest.approx(w * np.sqrt(1 - 2 * zeta ** 2), rel=1e-3)


def test_hinf_norm_mimo_and_unstable():
    diag = ct.ss(np.diag([-1.0, -2.0]), np.eye(2), np.eye(2), np.zeros((2, 2)))
    diag = ct.ss(diag.A, diag.B, np.diag([1.0, 3.0]), diag.D)    # 1/(s+1), 3/(s+2)
    assert wc.hinf_norm(diag) == pytest.approx(1.5, rel=1e-8)
    assert wc.hinf_norm(ct.tf([1.0], [1.0, -0.5])) == np.inf


# --- the structure -----------------------------------------------------------------------------
P_TEST = np.array([-1.3e-3, 2.5, 0.4, 9.0, 30.0, 55.0])


def test_structure_realisation():
    p = P_TEST
    V, z1, z2, wn, w1, w2 = p
    s = ct.tf('s')
    ref = V * (s ** 2 + 2 * z1 * wn * s + wn ** 2) / (s ** 2 + 2 * z2 * wn * s + wn ** 2) \
        * w1 / (s + w1) * w2 / (s + w2)
    w = np.logspace(-1, 3, 40)
    expected = np.asarray(ref(1j * w)).ravel()
    assert np.asarray(fo.structure_ss(p)(1j * w)).ravel() == pytest.approx(expected, rel=1e-9)
    assert fo.structure_response(p, w) == pytest.approx(expected, rel=1e-9)
    assert np.asarray(fo.structure_tf(*p)(1j * w)).ravel() == pytest.approx(expected, rel=1e-9)
    t = np.linspace(0.0, 2.0, 401)
    h = np.asarray(ct.impulse_response(ref, t).outputs).ravel()
    assert fo.structure_impulse(p, t) == pytest.approx(h, abs=1e-9 * np.max(np.abs(h)))


def test_structure_closed_form_values():
    V, z1, z2, wn, w1, w2 = P_TEST
    K = fo.structure_ss(P_TEST)
    assert ct.dcgain(K) == pytest.approx(V, rel=1e-9)              # every factor is 1 at DC
    # at s = j wn the second-order section is z1 / z2
    lp = w1 / (1j * wn + w1) * w2 / (1j * wn + w2)
    assert fo.structure_response(P_TEST, np.array([wn]))[0] == pytest.approx(V * z1 / z2 * lp)
    poles = np.sort_complex(ct.poles(K))
    expected = np.sort_complex(np.concatenate([np.roots([1, 2 * z2 * wn, wn ** 2]), [-w1, -w2]]))
    assert poles == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize('p, what', [([1e-3, 1, 0.5, 2, 3], '6 parameters'),
                                     ([1e-3, 1, 0.5, np.nan, 3, 4], 'wn'),
                                     ([1e-3, 1, -0.5, 2, 3, 4], 'z2 must be positive'),
                                     ([1e-3, 1, 0.5, 2, 0.0, 4], 'w1 must be positive')])
def test_bad_structure_parameters_are_refused(p, what):
    with pytest.raises(ValueError, match=what):
        fo.structure_ss(p)


def test_bad_design_input_is_refused():
    case = load_case('600L')
    with pytest.raises(ValueError, match='SISO'):
        fo.design_fixed(case, reference=ct.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2))),
                        progress=None)
    with pytest.raises(ValueError, match='unstable'):
        fo.design_fixed(case, reference=ct.tf([1.0], [1.0, -1.0]), progress=None)
    with pytest.raises(ValueError, match='initial_set'):
        fo.design_fixed(case, initial_set='all', progress=None)


def test_bad_goals_are_refused():
    with pytest.raises(ValueError, match='crossover_band'):
        fo.Goals(crossover_band=0.5)
    with pytest.raises(ValueError, match='zeta_cl'):
        fo.Goals(zeta_cl=-0.1)


# --- the loop on a sampled plant -----------------------------------------------------------------
@pytest.fixture(scope='module')
def sampled():
    case = load_case('600L')
    dm = build_design_model(case)
    om = dm.omega_grid(200, 60)
    vals = dict(k=case.k * 1.1, m_r=case.m_r * 0.9, delay=0.03)
    return dm, om, wc.sample_plant(dm, vals, om)


def test_closed_loop_matrix_matches_lft(sampled):
    dm, om, sp = sampled
    K = fo.structure_ss([8e-4, 3.0, 0.5, 9.0, 25.0, 40.0])
    ours = np.sort_complex(np.linalg.eigvals(wc.closed_loop_matrix(sp.P, K)))
    ref = np.sort_complex(np.linalg.eigvals(sp.P.lft(K, nu=1, ny=1).A))
    assert ours == pytest.approx(ref, rel=1e-8, abs=1e-8)


def test_gridded_requirement_below_and_close_to_exact(sampled):
    dm, om, sp = sampled
    p = [-8e-4, 0.5, 3.0, 9.0, 25.0, 40.0]        # a stabilising one
    K = fo.structure_ss(p)
    assert wc.closed_loop_stable(sp, K) < 0
    grid = wc.requirement(sp, fo.structure_response(p, om))
    exact, w_peak = wc.exact_requirement(sp, K, return_frequency=True)
    assert grid <= exact * (1 + 1e-9)
    # a fine grid closes in on the exact norm (peaks are sharp: the design grid is coarse)
    fine = np.concatenate([[0.0], np.logspace(np.log10(om[0]), np.log10(om[-1]), 6000)])
    spf = wc.sample_plant(dm, sp.values, fine)
    assert wc.requirement(spf, fo.structure_response(p, fine)) == pytest.approx(exact, rel=0.01)
    # and the grid point at the exact peak frequency gives the exact value
    spp = wc.sample_plant(dm, sp.values, np.array([w_peak]))
    assert wc.requirement(spp, fo.structure_response(p, [w_peak])) == pytest.approx(exact,
                                                                                   rel=1e-6)
    with pytest.raises(ValueError, match='points'):
        wc.requirement(sp, fo.structure_response(p, om[:-1]))


def test_stroke_of_the_engage_response_against_a_time_simulation():
    """The tuner's stroke goal (doubling of expm(A h)) against python-control's initial response
    of the interconnected loop (analysis.engage_response), for two shapes."""
    from slosh_design import analysis
    case = load_case('600L')
    dm = build_design_model(case)
    soft = fo._Soft(dm, None, fo.Goals(), dm.omega_grid(40, 10))
    for p in ([-3e-6, 1000.0, 2.6, 1.8, 9.0, 9.0], [-3.2e-4, -1.48, 0.25, 8.6, 23.5, 25.2]):
        m = analysis.engage_response(dm, fo.structure_ss(p), None, amplitude=1.0, periods=6.0)[2]
        assert soft.stroke_ratio(np.array(p)) == pytest.approx(m.stroke, rel=5e-3)


def test_a_growing_engage_response_gives_a_finite_stroke_penalty_that_still_ranks():
    # positive rate feedback: the engage response grows to 1e106 .. 1e240 (an optimiser's trial
    # step); squared, the stroke penalty overflowed and ended the tuning
    case = load_case('600L')
    dm = build_design_model(case)
    soft = fo._Soft(dm, None, fo.Goals(), dm.omega_grid(40, 10))
    pens = []
    for V in (0.3, 3.0, 30.0):
        p = np.array([V, 1000.0, 2.6, 1.8, 9.0, 9.0])
        assert soft.stroke_ratio(p) > 1e100
        pens.append(soft.penalties(p, fo.structure_response(p, soft.omega))['stroke'])
    assert all(np.isfinite(pens)) and pens[0] < pens[1] < pens[2]


# --- the higher slosh modes ---------------------------------------------------------------------
def _mode_tf(m, kf=1.0):
    w = m.omega * np.sqrt(kf)
    return ct.tf([m.mass, 0.0, 0.0], [1.0, 2 * m.zeta * w, w * w])


def test_second_mode_in_the_estimate_matches_the_two_mode_fluid():
    """y = m_r a - F_s with the case's m_r (which counts mode 2 as rigid) on the simulator's
    two-mode fluid: the first mode's slosh force plus m_2 s^2 / (s^2 + 2 zeta_2 w_2 s + w_2^2) a."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'slosh_sim'))
    fluid = pytest.importorskip('slosh_sim.fluid')
    case = load_case('600L')
    model = fluid.make_fluid_model('two_mode', case)
    model.reset()
    dt = 0.001
    t = np.arange(0.0, 6.0, dt)
    a = 0.3 * np.sin(2 * np.pi * (0.2 + 0.4 * t) * t)        # chirp through both modes
    y = np.empty_like(t)
    for i, ai in enumerate(a):
        model.step(dt, ai)
        # estimate with a perfect sensor: m_r a - F_s, F_s = m_structure a - F_liquid
        y[i] = case.m_r * ai - (case.m_structure * ai - model.force()[0])
    m1 = case.modes[0]
    T = ct.tf([-m1.mass * m1.c, -m1.mass * m1.k], [m1.mass, m1.c, m1.k]) + _mode_tf(case.modes[1])
    Td = ct.c2d(ct.ss(T), dt, 'zoh')
    x = np.asarray(ct.forced_response(Td, np.arange(len(t)) * dt, a,
                                      return_x=True).states)
    # the fluid's force after the step held at a[i]: the state one sample on, feedthrough a[i]
    expected = (Td.C @ x[:, 1:]).ravel() + Td.D[0, 0] * a[:-1]
    assert y[:-1] == pytest.approx(expected, abs=1e-6 * np.max(np.abs(expected)))
    assert np.max(np.abs(np.asarray(ct.forced_response(
        ct.c2d(ct.ss(_mode_tf(case.modes[1])), dt, 'zoh'), t, a).outputs))) > 5.0   # visible


def test_higher_modes_loop_against_the_parallel_connection():
    case = load_case('600L')
    dm = build_design_model(case)
    vals = dict(k=case.k * 1.15, m_r=case.m_r * 0.9, delay=0.02)
    L = fo.higher_modes_loop(dm, vals)
    G = dm.plant_sample(vals)
    iu = G.input_labels.index('u')
    Guy = G[G.output_labels.index('y'), iu]
    Gua = G[G.output_labels.index('a_h'), iu]
    ws = 2 * np.pi * case.rig.sensor_bandwidth_hz
    H = sum(_mode_tf(m, 1.15) for m in case.modes[1:]) * ct.tf([ws], [1.0, ws])
    w = np.concatenate([np.logspace(-1, 2, 50), [m.omega * np.sqrt(1.15) for m in case.modes]])
    ref = np.asarray(Guy(1j * w)).ravel() + np.asarray(H(1j * w)).ravel() * \
        np.asarray(Gua(1j * w)).ravel()
    assert np.asarray(L(1j * w)).ravel() == pytest.approx(ref, rel=1e-6)
    # one copy of the plant: its states plus 2 per higher mode and the sensor low-pass
    assert L.nstates == G.nstates + 2 * (len(case.modes) - 1) + 1


# --- a small tuning problem --------------------------------------------------------------------
@pytest.fixture(scope='module')
def tuned():
    case = load_case('600L')
    goals = fo.Goals(max_rounds=4)
    d = fo.design_fixed(case, reference=None, goals=goals, starts=1, grid=(40, 20),
                        worst_starts=2, mu_check=False, progress=None, initial_set='nominal')
    return case, goals, d


def test_tuned_controller_poles_in_region(tuned):
    case, goals, d = tuned
    poles = ct.poles(d.K)
    w0 = case.omega0
    assert np.all(poles.real <= -goals.min_decay * w0 * (1 - 1e-6))
    assert np.all(np.abs(poles) <= goals.max_modulus * w0 * (1 + 1e-6))
    cplx = poles[np.abs(poles.imag) > 1e-9]
    assert np.all(-cplx.real / np.abs(cplx) >= goals.min_damping * (1 - 1e-6))


def test_tuned_controller_keeps_the_higher_modes_decaying(tuned):
    """On the corners, through python-control's parallel connection (the duplicated plant
    states it brings are the stable open-loop poles, slower than none of the asked rate)."""
    case, goals, d = tuned
    dm = build_design_model(case)
    blocks = [dm.blocks[n] for n in wc.real_block_names(dm)]
    ws = 2 * np.pi * case.rig.sensor_bandwidth_hz
    rate = goals.higher_mode_decay * min(m.zeta * m.omega for m in case.modes[1:])
    for deltas in itertools.product((-1.0, 1.0), repeat=len(blocks)):
        vals = {b.name: b.value(x) for b, x in zip(blocks, deltas)}
        G = dm.plant_sample(vals)
        iu = G.input_labels.index('u')
        kf = vals['k'] / case.k
        H = ct.ss(sum(_mode_tf(m, kf) for m in case.modes[1:]) * ct.tf([ws], [1.0, ws]))
        L = ct.parallel(G[G.output_labels.index('y'), iu],
                        ct.series(G[G.output_labels.index('a_h'), iu], H))
        poles = ct.poles(ct.feedback(L, d.K, sign=+1))
        assert np.max(poles.real) <= -rate * (1 - 1e-3), vals


def test_tuned_worst_case_holds_on_a_grid_of_the_box(tuned):
    """Brute force: exact norms (ab13dd) on 3 x 3 x 3 points of (delay, k, m_r) and stability
    by python-control's feedback; none may exceed the reported worst case by more than the
    tuner's significance (its stopping tolerance)."""
    case, goals, d = tuned
    dm = build_design_model(case)
    names = wc.real_block_names(dm)
    blocks = [dm.blocks[n] for n in names]
    worst = 0.0
    for deltas in itertools.product((-1.0, 0.0, 1.0), repeat=len(blocks)):
        vals = {b.name: b.value(x) for b, x in zip(blocks, deltas)}
        G = dm.plant_sample(vals)
        Guy = G[G.output_labels.index('y'), G.input_labels.index('u')]
        cl = ct.feedback(Guy, d.K, sign=+1)          # u = K y, the estimate's sign
        assert np.all(ct.poles(cl).real < 0), vals
        sp = wc.sample_plant(dm, vals, np.array([1.0]))
        worst = max(worst, wc.exact_requirement(sp, d.K))
    assert worst <= d.worst_case * (1 + goals.significant)
    # the tuner's set value is what it minimised: the worst point is not far above it
    assert d.worst_case <= max(d.set_norms) * (1 + goals.significant) + 1e-9
    assert d.rounds[-1]['worst_found'] <= d.rounds[-1]['set_requirement'] * (1 + goals.significant)
    assert d.converged


def test_higher_modes_loop_agrees_with_the_lft_that_holds_the_modes():
    """Two constructions of the same loop: the tuner adds the modes' share to the first-mode
    loop, the LFT has them as masses on springs. At the nominal k they must be the same system
    (off it they differ on purpose by the damping convention: the tuner keeps zeta_n, the LFT
    keeps the damper c_n)."""
    case = load_case('600L')
    vals = dict(k=case.k, m_r=case.m_r * 1.12, delay=0.03)
    L = fo.higher_modes_loop(build_design_model(case), vals)
    G = build_design_model(case, higher_modes=True).plant_sample(vals)
    Guy = G[G.output_labels.index('y'), G.input_labels.index('u')]
    w = np.concatenate([np.logspace(-1, 2.5, 60), [m.omega for m in case.modes],
                        [m.omega * 1.001 for m in case.modes[1:]]])
    assert np.asarray(Guy(1j * w)).ravel() == pytest.approx(np.asarray(L(1j * w)).ravel(),
                                                            rel=1e-6)
