"""Identification from an acceleration pulse, on data from the rig simulator's linear fluid
model (slosh_sim, an independent implementation: exact ZOH stepping of the Dodge modes) with
load-cell-like noise: the fit must return the case's parameters within a few standard
deviations."""
import sys
from pathlib import Path

import numpy as np
import pytest

from slosh_controller.design import identify
from slosh_controller.plant_case import load_case

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'slosh_sim'))
fluid = pytest.importorskip('slosh_sim.fluid')


def pulse_record(case, noise=0.5, seed=0, a0=0.3, t_on=0.5, t_off=2.0, T=12.0, dt=0.002):
    model = fluid.make_fluid_model('linear', case)
    model.reset()
    t = np.arange(0.0, T, dt)
    a = np.where((t >= t_on) & (t < t_off), a0, 0.0)
    f = np.empty_like(t)
    for i, ai in enumerate(a):
        model.step(dt, ai)
        # platform on tank: structure's inertia minus what the liquid pushes on the tank
        f[i] = case.m_structure * ai - model.force()[0]
    rng = np.random.default_rng(seed)
    return t + dt, a, f + rng.normal(0.0, noise, len(t))   # force sampled at the step's end


@pytest.fixture(scope='module')
def fit600():
    case = load_case('600L')
    t, a, f = pulse_record(case)
    return case, identify.identify_pulse(t, a, f, source='linear fluid model')


def test_parameters_recovered(fit600):
    case, fit = fit600
    truth = {'m_r': case.m_r, 'k': case.k, 'm_s': case.m_s}
    for name, value in truth.items():
        assert fit.value(name) == pytest.approx(value, rel=2e-3), name
        # the reported uncertainty is a standard deviation of the right size
        assert abs(fit.value(name) - value) < 5 * fit.std[fit.names.index(name)] + 1e-4 * value
    # c is tiny (zeta ~ 8e-4) and only seen through 4 % decay over the record
    assert fit.value('c') == pytest.approx(case.c, rel=0.1)
    assert fit.omega0 == pytest.approx(case.omega0, rel=1e-3)
    assert fit.residual_rms == pytest.approx(0.5, rel=0.1)      # the noise, nothing left


def test_first_estimates_from_jump_peak_frequency_decay(fit600):
    case, fit = fit600
    assert fit.initial['m_r'] == pytest.approx(case.m_r, rel=0.02)
    assert fit.initial['m_s'] == pytest.approx(case.m_s, rel=0.02)
    assert fit.initial['k'] == pytest.approx(case.k, rel=0.02)
    assert fit.initial['c'] == pytest.approx(case.c, rel=0.3)


def test_csv_loader_and_case_file(tmp_path, fit600):
    case, _ = fit600
    t, a, f = pulse_record(case, seed=3)
    p = tmp_path / 'pulse.csv'
    np.savetxt(p, np.column_stack([t, a, f]), delimiter=',', header='time,acceleration,force',
               comments='')
    rec = identify.load_record(tmp_path)
    assert len(rec.t) == len(t)
    fit = identify.identify_pulse(rec.t, rec.acceleration, rec.force, source=str(p))
    out = identify.write_case(fit, tmp_path / 'case.yaml', base=case)
    import yaml
    doc = yaml.safe_load(out.read_text())
    assert doc['identified']['parameters']['k']['value'] == pytest.approx(case.k, rel=2e-3)
    # the structural mass that reproduces the identified rigid mass with the case's liquid
    assert doc['m_structure'] == pytest.approx(case.m_structure, rel=0.01)


def test_bad_records_are_refused():
    with pytest.raises(ValueError, match='equally long'):
        identify.identify_pulse([0, 1, 2], [0, 1], [0, 1, 2])
    t = np.linspace(0, 5, 500)
    with pytest.raises(ValueError, match='zero'):
        identify.identify_pulse(t, np.zeros_like(t), np.zeros_like(t))
