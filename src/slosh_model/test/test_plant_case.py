"""Plant cases: Dodge-derived parameters, the design model's physics, file validation."""
import math

import numpy as np
import pytest

from slosh_model.plant_case import CaseError, case_from_dict, list_cases, load_case


def test_shipped_cases():
    assert {'600L', '1100L'} <= set(list_cases())


@pytest.mark.parametrize('name,volume', [('600L', 0.6), ('1100L', 1.1)])
def test_case_follows_sp106_closed_forms(name, volume):
    case = load_case(name)
    r = case.tank.radius
    h = volume / (math.pi * r ** 2)
    x = 1.8412 * h / r
    assert case.fill_height == pytest.approx(h)
    assert case.omega0 == pytest.approx(math.sqrt(case.g * 1.8412 / r * math.tanh(x)), rel=1e-4)
    m_l = 998.0 * volume
    assert case.m_s == pytest.approx(m_l * 2 * math.tanh(x) / (1.8412 * (1.8412 ** 2 - 1) * h / r),
                                     rel=1e-4)
    # the liquid is either sloshing (mode 1) or rigid in the single-mode design model
    assert case.m_r + case.m_s == pytest.approx(case.m_structure + m_l)


def test_600l_is_near_the_papers_slosh_frequency():
    # paper: first sloshing mode omega_o = 4.4 rad/s for its 600 l case
    assert load_case('600L').omega0 == pytest.approx(4.4, rel=0.03)


def test_design_model_is_newtons_law():
    case = load_case('600L')
    a, b, c, d = case.design_matrices()
    # no external force: total momentum m_s x_s' + m_r x_h' is conserved -> row combination zero
    ms, mr = case.m_s, case.m_r
    assert np.allclose(ms * a[2] + mr * a[3], 0.0, atol=1e-9)
    # eigenvalues: a rigid-body pair at 0 and the slosh pair at omega^2 = k (1/m_s + 1/m_r)
    w = np.sort(np.abs(np.linalg.eigvals(a).imag))
    assert w[-1] == pytest.approx(math.sqrt(case.k * (1 / ms + 1 / mr)), rel=1e-3)
    # x_h'' output equals the x_h' state derivative row
    assert np.allclose(c[5], a[3]) and d[5, 1] == pytest.approx(1 / mr)


def test_scaled_and_truth_cases():
    case = load_case('600L')
    s = case.scaled(k=1.1, m_r=0.9)
    assert s.k == pytest.approx(1.1 * case.k) and s.m_r == pytest.approx(0.9 * case.m_r)
    t = case.truth()
    assert t.k == pytest.approx(case.k * (1 + case.truth_deviation['k']))
    assert t.rig.drive_delay_s == pytest.approx(case.rig.drive_delay_s +
                                                case.truth_deviation['drive_delay_s'])


def test_a_plant_spec_names_relative_k_m_r_zeta_and_an_absolute_delay():
    case = load_case('600L')
    p = case.perturbed('k=1.15, m_r=0.9,delay=0.03')
    assert p.k == pytest.approx(1.15 * case.k) and p.m_r == pytest.approx(0.9 * case.m_r)
    assert p.rig.drive_delay_s == 0.03
    assert p.modes[0].zeta == pytest.approx(case.modes[0].zeta)     # nominal, not the truth's
    assert case.perturbed('zeta=1.5').modes[0].zeta == pytest.approx(1.5 * case.modes[0].zeta)
    assert case.perturbed('').k == pytest.approx(case.k)
    for bad, says in (('k=1.1,c=2', "got 'c=2'"), ('k=x', 'not a number'),
                      ('delay=-0.01', 'positive'), ('k', 'expected')):
        with pytest.raises(CaseError, match=says):
            case.perturbed(bad)


def test_bad_case_names_the_problem(tmp_path):
    with pytest.raises(CaseError, match='known cases'):
        load_case('700L')
    base = dict(name='x', tank=dict(kind='cylinder', radius=0.7, height=0.5),
                liquid=dict(volume=1.0, density=998.0, kinematic_viscosity=1e-6),
                m_structure=100.0, rig=dict(drive_bandwidth_hz=10, drive_delay_s=0.01,
                                            sensor_bandwidth_hz=50))
    with pytest.raises(CaseError, match='above its height'):
        case_from_dict(base)
    base['tank']['height'] = 2.0
    base['m_structure'] = float('nan')
    with pytest.raises(CaseError, match='m_structure'):
        case_from_dict(base)
    del base['rig']
    with pytest.raises(CaseError, match="missing field 'rig'"):
        case_from_dict(base)
