"""controller_file: round trip of a known first-order system against its closed form, and that
every kind of bad file is refused with a message naming the problem."""
import copy
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from slosh_controller import controller_file as cfm
from slosh_controller.controller_file import ControllerFileError

TAU = 0.2      # s
GAIN = 3.0e-4  # (m/s^2)/N


def first_order():
    return control.ss(control.tf([GAIN], [TAU, 1.0]))


def doc_first_order(**kw):
    return cfm.make_document('test_first', 'first', '600L', first_order(), **kw)


def step_response(dz, steps):
    x = np.zeros((dz.order, 1))
    y = []
    for _ in range(steps):
        y.append(float((dz.c @ x + dz.d)[0, 0]))
        x = dz.a @ x + dz.b
    return np.array(y)


def test_round_trip_first_order_matches_closed_form(tmp_path):
    path = cfm.save(doc_first_order(design={'note': 'test', 'gm': float('inf')}),
                    tmp_path / 'c.json')
    cf = cfm.load(path, expected_dt=1 / 200.0)
    assert cf.name == 'test_first' and cf.structure == 'first' and cf.case_name == '600L'
    assert cf.order == 1
    assert cf.rates_hz == (200.0, 500.0)
    assert cf.design['gm'] == 'inf'
    for rate in (200.0, 500.0):
        dt = 1.0 / rate
        dz = cf.discrete(dt)
        # Tustin maps the pole s = -1/tau to z = (1 - dt/(2 tau)) / (1 + dt/(2 tau)) exactly
        z_pole = (1 - dt / (2 * TAU)) / (1 + dt / (2 * TAU))
        assert np.linalg.eigvals(dz.a)[0] == pytest.approx(z_pole, rel=1e-12)
        # and keeps the DC gain
        assert dz.dc_gain() == pytest.approx(GAIN, rel=1e-12)
        # step response at the samples vs the analytic GAIN (1 - exp(-t/tau)), loosely: Tustin
        # has a half-sample feed-through, error O(dt/tau) of the final value
        n = int(1.0 / dt)
        t = np.arange(n) * dt
        y = step_response(dz, n)
        y_ref = GAIN * (1 - np.exp(-t / TAU))
        assert np.max(np.abs(y - y_ref)) < 0.02 * GAIN
        assert y[-1] == pytest.approx(y_ref[-1], rel=1e-3)


def test_find_shipped_names_and_paths(tmp_path):
    path = cfm.save(doc_first_order(), tmp_path / 'x.json')
    assert cfm.find(str(path)) == path.resolve()
    with pytest.raises(ControllerFileError, match='no controller file'):
        cfm.find('no_such_controller_xyz')
    for name in cfm.list_controllers():
        assert cfm.find(name).name == f'{name}.json'


def test_static_gain_order_zero(tmp_path):
    doc = cfm.make_document('gain', 'fixed', '600L', control.ss([], [], [], [[2e-4]]))
    cf = cfm.load(cfm.save(doc, tmp_path / 'g.json'), expected_dt=0.002)
    assert cf.order == 0
    assert cf.discrete(0.002).dc_gain() == pytest.approx(2e-4)


def test_make_document_refuses_unstable_and_integrator():
    with pytest.raises(ControllerFileError, match='not stable'):
        cfm.make_document('u', 'first', '600L', control.ss(control.tf([1], [1, -1])))
    with pytest.raises(ControllerFileError, match='not stable'):
        cfm.make_document('i', 'first', '600L', control.ss(control.tf([1], [1, 0])))
    with pytest.raises(ControllerFileError, match='structure'):
        cfm.make_document('s', 'pid', '600L', first_order())
    with pytest.raises(ControllerFileError, match='continuous'):
        cfm.make_document('d', 'first', '600L', control.ss(0.5, 1, 1, 0, 0.01))


def _write(tmp_path, doc, raw=None):
    path = tmp_path / 'bad.json'
    path.write_text(raw if raw is not None else json.dumps(doc))
    return path


@pytest.mark.parametrize('mutate, message', [
    (lambda d: d.update(format='other'), 'format'),
    (lambda d: d.update(schema_version=99), 'schema_version 99'),
    (lambda d: d.pop('schema_version'), 'schema_version'),
    (lambda d: d.update(name=''), 'name'),
    (lambda d: d.update(structure='pid'), 'structure'),
    (lambda d: d['case'].pop('name'), 'case.name'),
    (lambda d: d['output'].update(unit='m'), 'output.unit'),
    (lambda d: d['continuous'].pop('C'), 'matrix C missing'),
    (lambda d: d['continuous'].update(B=[[1.0], [2.0]]), 'B'),
    (lambda d: d['continuous'].update(C=[[1.0, 2.0]]), 'C'),
    (lambda d: d['continuous'].update(D=[[1.0, 2.0]]), 'D'),
    (lambda d: d['continuous'].update(A=[[1e300]]), 'huge'),
    (lambda d: d['continuous'].update(A=[['x']]), 'not a number'),
    (lambda d: d['continuous'].update(order=3), 'order'),
    (lambda d: d.update(discrete=[]), 'discrete'),
    (lambda d: d['discrete'][0].update(dt=-0.005), 'dt'),
    (lambda d: d['discrete'][0].update(rate_hz=300.0), 'rate_hz'),
    (lambda d: d['discrete'][0].update(method='zoh'), 'method'),
    (lambda d: d['discrete'][0].update(A=[[1.5]]), 'not stable'),
    (lambda d: d['discrete'][0].update(A=[[0.5]]), 'does not match the Tustin'),
    (lambda d: d['discrete'][1].update(d['discrete'][0]), 'appears twice'),
    (lambda d: d['discrete'][0].update(A=[[0.9, 0.0], [0.0, 0.9]], B=[[1.0], [1.0]],
                                       C=[[1.0, 1.0]]), 'order 2 differs'),
])
def test_bad_documents_are_refused_with_named_problem(tmp_path, mutate, message):
    doc = copy.deepcopy(doc_first_order())
    mutate(doc)
    with pytest.raises(ControllerFileError, match=message):
        cfm.load(_write(tmp_path, doc))


def test_non_finite_and_malformed_json_refused(tmp_path):
    text = json.dumps(doc_first_order()).replace('"D": [[0.0]]', '"D": [[NaN]]', 1)
    assert 'NaN' in text
    with pytest.raises(ControllerFileError, match='non-finite'):
        cfm.load(_write(tmp_path, None, raw=text))
    with pytest.raises(ControllerFileError, match='not valid JSON'):
        cfm.load(_write(tmp_path, None, raw='{"format": '))
    with pytest.raises(ControllerFileError, match='top level'):
        cfm.load(_write(tmp_path, None, raw='[1, 2]'))
    with pytest.raises(ControllerFileError, match='cannot read'):
        cfm.load(tmp_path / 'missing.json')


def test_sample_time_must_match_node(tmp_path):
    path = cfm.save(doc_first_order(rates=(200.0,)), tmp_path / 'c.json')
    cfm.load(path, expected_dt=0.005)
    with pytest.raises(ControllerFileError, match='sample time does not match the node'):
        cfm.load(path, expected_dt=0.002)
    with pytest.raises(ControllerFileError, match='no discretisation'):
        cfm.load(path).discrete(0.001)


def test_save_refuses_invalid_doc_and_leaves_old_file(tmp_path):
    path = cfm.save(doc_first_order(), tmp_path / 'c.json')
    before = path.read_text()
    bad = copy.deepcopy(doc_first_order())
    bad['discrete'][0]['A'] = [[2.0]]
    with pytest.raises(ControllerFileError):
        cfm.save(bad, path)
    assert path.read_text() == before
    assert math.isfinite(cfm.load(path).discrete(0.005).dc_gain())


def test_peak_gain_of_first_order_lowpass_and_resonance():
    """x+ = p x + (1 - p) u, y = x, G(z) = (1 - p) / (z - p): for 0 < p < 1 the peak is the unit
    DC gain; for p < 0 it is at Nyquist, |G(-1)| = (1 - p) / (1 + p)."""
    for p, peak in ((0.9, 1.0), (-0.5, 1.5 / 0.5)):
        dz = cfm.Discretisation(dt=0.005, rate_hz=200.0, a=np.array([[p]]),
                                b=np.array([[1.0 - p]]), c=np.array([[1.0]]), d=np.array([[0.0]]))
        assert dz.peak_gain() == pytest.approx(peak, rel=1e-9)
    # a lightly damped resonance: the peak is 1 / (2 zeta) of the DC gain (continuous closed
    # form), Tustin keeps the peak's height (it only warps the frequency axis)
    zeta, w0 = 0.05, 20.0
    sys_c = control.tf([w0 ** 2], [1, 2 * zeta * w0, w0 ** 2])
    ss = control.ss(sys_c)
    dz = cfm.tustin(ss.A, ss.B, ss.C, ss.D, 0.005)
    assert dz.peak_gain(points=4000) == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta ** 2)),
                                                      rel=2e-3)


@pytest.mark.parametrize('record, warns', [
    ({'closed_loop_slowest_decay_1_s': -0.09, 'open_loop_decay_1_s': 0.0048}, True),
    ({'closed_loop_slowest_decay_1_s': 0.004, 'open_loop_decay_1_s': 0.0048}, False),
    ({'closed_loop_slowest_decay_1_s': 'fast'}, False),
    (None, False),
])
def test_higher_mode_warning_follows_the_design_check(record, warns):
    design = {} if record is None else {'higher_modes': record}
    cf = cfm.from_document(doc_first_order(design=design))
    text = cf.higher_mode_warning()
    assert (text is not None) == warns
    if warns:
        assert '0.09 1/s' in text and 'test_first' in text


def test_shipped_fixed_controllers_keep_the_higher_modes_decaying():
    # the shipped files' own records; the check itself is tested in test_design_analysis
    for name in ('fixed_600L', 'fixed_1100L'):
        assert cfm.load(cfm.find(name)).higher_mode_warning() is None
    # and the re-designed mu candidates' (controllers/candidates/, docs/design.md)
    folder = Path(cfm.__file__).resolve().parent / 'controllers' / 'candidates'
    for name in ('mu_600L', 'mu_1100L'):
        assert cfm.load(folder / f'{name}.json').higher_mode_warning() is None


def test_schedule_and_engage_sections_round_trip_and_are_checked(tmp_path):
    doc = doc_first_order(schedule={'force_ref_N': 250.0, 'window_s': 0.7},
                          engage={'state_init': 'track', 'ramp_s': 0.1})
    path = tmp_path / 'c.json'
    cfm.save(doc, path)
    cf = cfm.load(path)
    assert cf.schedule == {'kind': 'amplitude', 'force_ref_N': 250.0, 'window_s': 0.7}
    assert cf.engage == {'state_init': 'track', 'ramp_s': 0.1}
    assert cfm.load(cfm.find('first_600L')).schedule is None
    stroke = {'kind': 'stroke', 'stroke_m': 0.03, 'omega_rad_s': 4.6, 'window_s': 0.7,
              'offset_window_s': 1.4}
    cfm.save(doc_first_order(schedule=stroke), path)
    assert cfm.load(path).schedule == stroke
    for key, bad, message in (('schedule', {'kind': 'amplitude', 'force_ref_N': -1.0,
                                            'window_s': 0.7}, 'force_ref_N'),
                              ('schedule', {'kind': 'force'}, 'kind'),
                              ('schedule', {'kind': 'stroke', 'stroke_m': 0.03,
                                            'omega_rad_s': 4.6, 'window_s': 0.7},
                                            'offset_window_s'),
                              ('schedule', {'kind': 'stroke', 'stroke_m': 0.0, 'omega_rad_s': 4.6,
                                            'window_s': 0.7, 'offset_window_s': 1.4},
                                            'stroke_m'),
                              ('engage', {'state_init': 'track', 'ramp_s': 0.0}, 'ramp_s'),
                              ('engage', {'state_init': 'warm'}, 'state_init')):
        d = copy.deepcopy(doc)
        d[key] = bad
        with pytest.raises(ControllerFileError, match=message):
            cfm.from_document(d)


def test_the_candidate_mu_and_fixed_controllers_have_no_dc_gain():
    """A washout zero in series: a force offset must not move the platform (the re-designed
    candidates, controllers/candidates/, not shipped yet: docs/design.md)."""
    folder = Path(cfm.__file__).resolve().parent / 'controllers' / 'candidates'
    for name in ('fixed_600L', 'fixed_1100L', 'mu_600L', 'mu_1100L'):
        cf = cfm.load(folder / f'{name}.json')
        dc = cf.d - cf.c @ np.linalg.solve(cf.a, cf.b)
        peak = cf.discrete(0.005).peak_gain()
        assert abs(float(dc[0, 0])) < 1e-9 * peak


def test_cold_start_realisation_is_balanced_and_keeps_the_transfer_function():
    """Balanced (Moore): the controllability and observability Gramians, from their Lyapunov
    equations, are equal and diagonal; the frequency response is the series form's."""
    from scipy.linalg import solve_continuous_lyapunov
    w0 = 4.3
    series = control.ss(control.tf([1, 0], [1, 0.1 * w0])) ** 2 * control.ss(
        control.tf([2e-4, 0], [0.05, 1])) * control.ss(control.tf([1, 3, 20], [1, 4, 30]))
    bal = cfm.cold_start_realisation(series)
    assert bal.nstates == series.nstates
    wc = solve_continuous_lyapunov(bal.A, -bal.B @ bal.B.T)
    wo = solve_continuous_lyapunov(bal.A.T, -bal.C.T @ bal.C)
    scale = np.max(np.abs(wc))
    assert np.allclose(wc, wo, atol=1e-8 * scale)
    assert np.allclose(wc, np.diag(np.diag(wc)), atol=1e-8 * scale)
    w = np.logspace(-2, 3, 50)
    assert np.allclose(bal(1j * w), series(1j * w), rtol=1e-7, atol=0)
