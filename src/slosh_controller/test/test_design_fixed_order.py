"""Fixed-structure tuning pieces: exact H-infinity norm against a closed form, the structure's
realisation against its transfer function, the fast closed-loop matrix against python-control,
and the gridded requirement against the exact one."""
import control as ct
import numpy as np
import pytest

from slosh_controller.design import fixed_order as fo
from slosh_controller.design import worstcase as wc
from slosh_controller.design.lft_model import build_design_model
from slosh_controller.plant_case import load_case


@pytest.mark.parametrize('zeta', [0.05, 0.2, 0.5])
def test_hinf_norm_of_second_order_system(zeta):
    w = 3.0
    g = ct.tf([w * w], [1.0, 2 * zeta * w, w * w])
    assert wc.hinf_norm(g) == pytest.approx(1.0 / (2 * zeta * np.sqrt(1 - zeta ** 2)), rel=1e-6)


def test_structure_realisation():
    p = np.array([-1.3e-3, 2.5, 0.4, 9.0, 30.0, 55.0])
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
    exact = wc.exact_requirement(sp, K)
    assert grid <= exact * (1 + 1e-9)
    # a fine grid closes in on the exact norm (peaks are sharp: the design grid is coarse)
    fine = np.concatenate([[0.0], np.logspace(np.log10(om[0]), np.log10(om[-1]), 6000)])
    spf = wc.sample_plant(dm, sp.values, fine)
    assert wc.requirement(spf, fo.structure_response(p, fine)) == pytest.approx(exact, rel=0.01)
