"""The paper's LFT of a plant case against closed-form transfer functions built independently
with python-control, and the weights against their definitions."""
import control as ct
import numpy as np
import pytest

from slosh_design.lft_model import build_design_model
from slosh_design.weights import Weights
from slosh_model.plant_case import load_case
from slosh_controller.stroke_loop import DEFAULT_RATIO, DEFAULT_ZETA

W = np.array([0.05, 0.5, 2.0, 4.0, 4.5, 6.0, 20.0, 100.0, 600.0])
s = ct.tf('s')


def resp(sys):
    return np.asarray(ct.ss(sys)(1j * W)).ravel()


def lp(hz):
    w = 2 * np.pi * hz
    return w / (s + w)


def pade(T):
    return ct.tf(*ct.pade(T, 2))


def reference_u_to_y(case, k=None, m_r=None, T=None):
    """y / u with complex blocks at 0: stroke-loop high-pass, drive low-pass, Pade delay, slosh
    force minus the rigid-mass residual, sensor low-pass; the estimator's nominal model."""
    k = case.k if k is None else k
    m_r = case.m_r if m_r is None else m_r
    T = case.rig.drive_delay_s if T is None else T
    ws = case.omega0 / DEFAULT_RATIO
    hp = s ** 2 / (s ** 2 + 2 * DEFAULT_ZETA * ws * s + ws ** 2)
    c, m_s = case.c, case.m_s
    f_slosh_per_a = -m_s * (c * s + k) / (m_s * s ** 2 + c * s + k)
    drive = hp * lp(case.rig.drive_bandwidth_hz)
    a_h = drive * pade(T)
    a_model = drive * pade(case.rig.drive_delay_s)
    return lp(case.rig.sensor_bandwidth_hz) * (f_slosh_per_a * a_h - m_r * a_h +
                                                 case.m_r * a_model)


@pytest.mark.parametrize('name', ['600L', '1100L'])
def test_nominal_lft_is_the_nominal_plant(name):
    case = load_case(name)
    dm = build_design_model(case)
    nom = dm.physical.nominal()
    y, u = nom.output_labels.index('y'), nom.input_labels.index('u')
    ref = reference_u_to_y(case)
    assert resp(nom[y, u]) == pytest.approx(resp(ref), rel=1e-7, abs=1e-9)
    # nominal: the rigid residual vanishes, y = LP_s F_slosh
    i = nom.output_labels.index('F_slosh')
    assert resp(nom[y, u]) == pytest.approx(resp(lp(case.rig.sensor_bandwidth_hz) * nom[i, u]),
                                            rel=1e-7, abs=1e-9)


def test_lft_sample_is_the_perturbed_plant():
    case = load_case('600L')
    dm = build_design_model(case)
    vals = dict(k=case.k * 0.85, m_r=case.m_r * 1.1, delay=0.033)
    G = dm.physical.sample(vals)
    y, u = G.output_labels.index('y'), G.input_labels.index('u')
    ref = reference_u_to_y(case, k=vals['k'], m_r=vals['m_r'], T=vals['delay'])
    assert resp(G[y, u]) == pytest.approx(resp(ref), rel=1e-7, abs=1e-9)


def test_disturbance_path_open_loop_peak():
    # F_d -> Delta' of a damped oscillator: peak 1 / c at the natural frequency
    case = load_case('600L')
    dm = build_design_model(case)
    G = dm.physical.nominal()
    i, j = G.output_labels.index('Delta_dot'), G.input_labels.index('F_d')
    g = ct.ss(G[i, j])
    assert abs(g(1j * case.omega0)) == pytest.approx(1.0 / case.c, rel=1e-6)


def test_structure_of_the_paper():
    dm = build_design_model(load_case('600L'))
    st = dm.structure_rp
    assert st.labels == ('actuator', 'delay', 'k', 'm_r', 'sensor', 'performance')
    # Delta_2, Delta_4 complex; Delta_1, Delta_3 real; Delta_5 (delay) a repeated real (Pade 2)
    assert st.itype == (2, 1, 1, 1, 2, 2)
    assert st.nblock == (1, 2, 1, 1, 1, 2)


def test_weights_relative_to_omega0():
    wt = Weights()
    for name in ('600L', '1100L'):
        case = load_case(name)
        w0, m_s = case.omega0, case.m_s
        Wd = wt.W_d(m_s, w0)
        assert abs(Wd(1j * w0)) == pytest.approx(2 * wt.zeta_target * m_s * w0, rel=1e-9)
        # corner at omega_d: -3 dB relative to DC
        assert abs(Wd(1j * wt.omega_d(w0))) == pytest.approx(abs(Wd(0)) / np.sqrt(2), rel=1e-9)
        Wc = wt.W_c(m_s, w0)
        assert wt.omega_c(w0) == pytest.approx(w0 * (wt.disturbance_corner + wt.rolloff_distance))
        assert abs(Wc(0)) == pytest.approx(m_s / wt.effort_margin * wt.stroke_gain, rel=1e-9)
        assert abs(Wc(1j * 1e6 * w0)) == pytest.approx(m_s / wt.effort_margin * wt.rolloff_ratio,
                                                       rel=1e-3)


def test_higher_modes_add_their_mass_above_and_nothing_below_their_frequency():
    """Mode n (a mass m_n on a spring, counted rigid in m_r) adds to the estimate
    LP_sensor m_n s^2 / (s^2 + 2 zeta_n w_n s + w_n^2) times a_h: nothing where the mass moves
    with the tank, +m_n a_h far above w_n, and the closed form in between."""
    case = load_case('600L')
    one = build_design_model(case).plant_sample()
    many = build_design_model(case, higher_modes=True).plant_sample()

    def tf(G, out):
        return G[G.output_labels.index(out), G.input_labels.index('u')]
    a_h = resp(tf(one, 'a_h'))
    extra = resp(tf(many, 'y')) - resp(tf(one, 'y'))
    ref = 0 * s
    for m in case.modes[1:]:
        ref = ref + m.mass * s ** 2 / (s ** 2 + 2 * m.zeta * m.omega * s + m.omega ** 2)
    expected = resp(ref * lp(case.rig.sensor_bandwidth_hz)) * a_h
    # (the difference of two estimates that are large at the first mode: 1e-4, not 1e-9)
    np.testing.assert_allclose(extra, expected, rtol=1e-4, atol=1e-9 * np.max(np.abs(a_h)))
    hm_mass = sum(m.mass for m in case.modes[1:])
    low = W < 0.05 * case.modes[1].omega
    assert np.all(np.abs(extra[low]) < 0.01 * hm_mass * np.abs(a_h[low]))
    high = W > 20 * case.modes[-1].omega           # behind the sensor low-pass
    assert high.any()
    seen = np.abs(extra[high] / (a_h[high] * resp(lp(case.rig.sensor_bandwidth_hz))[high]))
    np.testing.assert_allclose(seen, hm_mass, rtol=0.01)
    # same plant otherwise: the first mode and the rigid mass are untouched
    assert np.allclose(resp(tf(many, 'a_h')), a_h)
