"""first_design: the loop model against the closed form of an ideal derivative feedback, the
shipped first controllers on the linear loop (decay, stroke, robustness), the stroke loop not
undoing the damping, and the CLI writing a valid controller file."""
import dataclasses
import math

import numpy as np
import pytest

from slosh_controller import controller_file as cf
from slosh_design import first_design as fd
from slosh_model.plant_case import Rig, load_case


def test_loop_model_matches_closed_form_of_ideal_derivative_feedback():
    """Ideal chain (no delay, very fast drive), exact m_r, no stroke loop, K ~ Kd s: the slosh
    pair must be the roots of (1 + Kd c) s^2 + (c/m_s + Kd k) s + w0^2 (a_h = Kd d/dt F,
    F = k Delta + c Delta', Delta'' + c/m_s Delta' + w0^2 Delta = -a_h)."""
    case = load_case('600L')
    ideal = dataclasses.replace(case, rig=Rig(1.0e4, 0.0, 1.0e4))
    spec = fd.DesignSpec(stroke_ratio=1e7)
    ol = fd.open_loop(ideal, ideal, spec, loop_delay=0.0)
    zeta_n = 0.2
    k_ss = fd.controller_ss(ideal, zeta_n, 3.0e3, 3.0e3)   # poles far above the slosh mode
    acl, _, _ = fd.close_loop(ol, k_ss)
    eig = np.linalg.eigvals(acl)
    kd = 2 * zeta_n * case.omega0 / case.k
    ref = np.roots([1 + kd * case.c, case.c / case.m_s + kd * case.k, case.omega0 ** 2])
    for r in ref:
        assert np.min(np.abs(eig - r)) < 2e-3 * abs(r)
    # the closed-loop damping ratio is zeta_n (+ the tiny open-loop damping)
    z = -ref[0].real / abs(ref[0])
    assert z == pytest.approx(zeta_n + case.zeta, rel=0.01)


@pytest.fixture(scope='module')
def loaded():
    out = {}
    for name in ('600L', '1100L'):
        case = load_case(name)
        c = cf.load(cf.find(f'first_{name}'), expected_dt=1 / 200.0)
        cf.load(cf.find(f'first_{name}'), expected_dt=1 / 500.0)
        out[name] = (case, c, fd.Evaluator(case))
    return out


@pytest.mark.parametrize('name', ['600L', '1100L'])
def test_shipped_file_is_the_documented_structure(loaded, name):
    case, c, _ = loaded[name]
    assert c.structure == 'first' and c.case_name == name and c.order == 2
    p = c.design['params']
    k = fd.controller_tf(case, p['zeta_n'], p['w1_rad_s'], p['w2_rad_s'])
    for w in (0.5, case.omega0, 20.0, 100.0):
        g_file = complex(c.sys_c()(1j * w))
        assert g_file == pytest.approx(complex(k(1j * w)), rel=1e-9)
    # derivative at low frequency: K(jw) ~ Kd jw, Kd = 2 zeta_n omega0 / k
    kd = 2 * p['zeta_n'] * case.omega0 / case.k
    assert complex(c.sys_c()(1j * 1e-3)) == pytest.approx(1j * 1e-3 * kd, rel=1e-3)


def test_first_600L_meets_the_design_targets(loaded):
    case, c, ev = loaded['600L']
    nom, corners = ev.evaluate(c.sys_c())
    # 0.06 m slosh at engage: 10 % within 2.5 open-loop periods with <= 0.03 m stroke
    assert nom.stable and nom.cycles_to_10pct <= 2.5 and nom.max_stroke <= 0.03
    # robust: +-20 % k, +-15 % m_r, delay 5..40 ms, and the simulated truth
    assert all(m.stable for m in corners.values())
    assert max(m.cycles_to_10pct for m in corners.values()) <= 2.5
    assert max(m.max_stroke for m in corners.values()) <= 0.035
    assert max(m.peak_accel for m in corners.values()) < 3.0       # bridge acceleration limit
    # physics check: the stroke is of the order 2 zeta_cl A0 (zeta_cl from the decay)
    zeta_cl = math.log(10) / (2 * math.pi * nom.cycles_to_10pct)
    assert 0.5 < nom.max_stroke / (2 * zeta_cl * 0.06) < 2.5


def test_first_1100L_is_robustly_stable_and_damps(loaded):
    case, c, ev = loaded['1100L']
    nom, corners = ev.evaluate(c.sys_c())
    assert nom.cycles_to_10pct <= 2.5 and nom.max_stroke <= 0.03
    assert all(m.stable for m in corners.values())
    assert corners['truth'].cycles_to_10pct <= 3.0
    assert max(m.cycles_to_10pct for m in corners.values()) <= 3.5


def _coast_response(case, k_ss, ratio, v0=0.02):
    """Hexapod (setpoint and plant, slosh at rest relative to the tank) coasting at v0."""
    spec = fd.DesignSpec(stroke_ratio=ratio)
    ol = fd.open_loop(case, case, spec)
    acl, ccl, _ = fd.close_loop(ol, k_ss)
    x = np.zeros(acl.shape[0])
    for label in ('setpoint_x[1]', 'plant_x_h_dot', 'plant_x_s_dot'):
        x[fd.state_index(ol, label)] = v0
    from scipy.linalg import expm
    phi = expm(acl * 20.0)
    return (ccl @ (phi @ x))[3]       # x_h after 20 s


def test_stroke_loop_does_not_undo_the_damping_and_removes_drift(loaded):
    case, c, _ = loaded['600L']
    k_ss = c.sys_c()
    with_loop = fd.engage_response(fd.open_loop(case, case, fd.DesignSpec()), k_ss, case)[0]
    spec_open = fd.DesignSpec(stroke_ratio=1e7)
    without = fd.engage_response(fd.open_loop(case, case, spec_open), k_ss, case, spec_open,
                                 simulate_unstable=True)[0]
    assert with_loop.cycles_to_10pct <= 1.05 * without.cycles_to_10pct
    assert with_loop.cycles_to_10pct <= 2.5
    # a coasting hexapod: back to the centre with the loop, 0.4 m away without it
    assert abs(_coast_response(case, k_ss, fd.DEFAULT_RATIO)) < 0.005
    assert _coast_response(case, k_ss, 1e7) == pytest.approx(0.4, rel=0.02)


def test_cli_writes_a_valid_file(tmp_path):
    out = tmp_path / 'first.json'
    assert fd.main(['--case', '600L', '-o', str(out), '--maxiter', '1']) == 0
    c = cf.load(out, expected_dt=0.005)
    assert c.structure == 'first' and c.name == 'first_600L'
    assert c.design['params']['zeta_n'] > 0 and 'worst_case' in c.design


SHIPPED = ('mu_600L', 'mu_1100L', 'fixed_600L', 'fixed_1100L', 'first_600L', 'first_1100L')


@pytest.mark.parametrize('name', SHIPPED)
def test_every_shipped_file_carries_the_higher_mode_record_and_warns_by_it(name):
    """The same record in every file (the node's load warning reads it): the slowest decay of
    the modes n >= 2, the open-loop decay, whether the design constrained them (and the modes,
    where listed)."""
    from slosh_controller import controller_file
    cf = controller_file.load(controller_file.find(name))
    hm = cf.design['higher_modes']
    assert {'open_loop_decay_1_s', 'closed_loop_slowest_decay_1_s', 'constrained'} <= set(hm)
    # open-loop decay of the modes: zeta_n omega_n of the case's own modes n >= 2 (Dodge)
    from slosh_model.plant_case import load_case
    case = load_case(cf.case_name)
    assert hm['open_loop_decay_1_s'] == pytest.approx(
        min(m.zeta * m.omega for m in case.modes[1:]), rel=1e-9)
    if 'modes' in hm:
        assert [m['n'] for m in hm['modes']] == [m.n for m in case.modes[1:]]
    assert (cf.higher_mode_warning() is not None) == (hm['closed_loop_slowest_decay_1_s'] < 0)


def test_first_design_record_is_the_analysis_of_its_controller():
    """The first_600L record against the higher-mode poles of its loop, recomputed at the
    record's worst point directly (poles of the loop with the modes n >= 2, in their band)."""
    import control as ct
    import numpy as np
    from slosh_controller import controller_file
    from slosh_design.lft_model import build_design_model
    from slosh_model.plant_case import load_case
    cf = controller_file.load(controller_file.find('first_600L'))
    hm = cf.design['higher_modes']
    dm = build_design_model(load_case('600L'), higher_modes=True)
    G = dm.physical.sample(hm['at'])
    guy = G[G.output_labels.index('y'), G.input_labels.index('u')]
    p = ct.poles(ct.feedback(guy, cf.sys_c(), sign=+1))
    lo, hi = hm['band_rad_s']
    sel = p[(np.abs(p) >= lo) & (np.abs(p) <= hi)]
    assert -np.max(sel.real) == pytest.approx(hm['closed_loop_slowest_decay_1_s'], rel=1e-6)
    assert hm['closed_loop_slowest_decay_1_s'] < 0      # first_600L lets a mode grow there
