"""Identification from an acceleration pulse (paper, section "System identification"), against
independent references:

- the closed form of the design model's response (eqs. 1-3) to a constant acceleration pulse:
  the superposed step responses of ``Delta'' + 2 zeta w Delta' + w^2 Delta = -a`` sampled at
  200 Hz, Gaussian noise added: the fit must recover the parameters it was made from within
  stated tolerances and within a few of its own standard deviations, and those standard
  deviations must match the scatter of the estimates over noise realisations;
- the rig simulator's linear fluid model (slosh_sim, exact ZOH stepping of the Dodge modes);
- loaders: CSV, an MCAP recording written with the bench's message definitions, a run
  directory; the command line writes a case file that ``load_case`` reads back.
"""
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from slosh_design import cli, identify
from slosh_model.plant_case import load_case

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'slosh_sim'))

# 600 l-like parameters (Dodge: m_r 471.5 kg, k 7513 N/m, m_s 377.3 kg) with a damping ratio of
# 1 % so that c is visible in a 10 s record
TRUE = dict(m_r=471.5, k=7513.0, m_s=377.3)
TRUE['c'] = 2 * 0.01 * math.sqrt(TRUE['k'] * TRUE['m_s'])
OFFSET = 12.0          # N, an imperfect tare
DT = 0.005             # s, the control rate's sample time
A0 = 0.5               # m/s^2
T_ON, T_OFF = 0.5 + DT / 2, 2.0 + DT / 2     # the 1.5 s pulse, its edges between two samples
NOISE = 1.0            # N rms


def closed_form_pulse(t, m_r, k, m_s, c, a0=A0, t_on=T_ON, t_off=T_OFF, offset=0.0):
    """Measured force ``F_s = m_r a - (k Delta + c Delta') + offset`` for ``a = a0`` on
    ``[t_on, t_off)``: superposition of two step responses of the damped oscillator."""
    w = math.sqrt(k / m_s)
    z = c / (2 * math.sqrt(k * m_s))
    wd = w * math.sqrt(1 - z * z)

    def step(tau):            # response to a = a0 H(tau): Delta, Delta'
        tau = np.maximum(tau, 0.0)
        e = np.exp(-z * w * tau)
        x = 1 - e * (np.cos(wd * tau) + z / math.sqrt(1 - z * z) * np.sin(wd * tau))
        xd = w / math.sqrt(1 - z * z) * e * np.sin(wd * tau)
        return -a0 / w ** 2 * x, -a0 / w ** 2 * xd

    d1, v1 = step(t - t_on)
    d2, v2 = step(t - t_off)
    a = np.where((t >= t_on) & (t < t_off), a0, 0.0)
    return a, m_r * a - (k * (d1 - d2) + c * (v1 - v2)) + offset


def noisy_record(seed, T=10.0, params=TRUE, noise=NOISE):
    t = np.arange(0.0, T, DT)
    a, f = closed_form_pulse(t, **params, offset=OFFSET)
    return t, a, f + np.random.default_rng(seed).normal(0.0, noise, len(t))


@pytest.fixture(scope='module')
def fit_cf():
    t, a, f = noisy_record(0)
    return identify.identify_pulse(t, a, f, source='closed form')


def test_closed_form_parameters_recovered(fit_cf):
    fit = fit_cf
    tol = {'m_r': 2e-3, 'k': 2e-3, 'm_s': 2e-3, 'c': 0.03}
    for name, rel in tol.items():
        true = TRUE[name]
        assert fit.value(name) == pytest.approx(true, rel=rel), name
        # the error is of the size of the reported standard deviation
        std = fit.std[fit.names.index(name)]
        assert 0 < std < rel * true
        assert abs(fit.value(name) - true) < 4 * std, name
    assert fit.value('offset') == pytest.approx(OFFSET, abs=0.5)
    assert fit.omega0 == pytest.approx(math.sqrt(TRUE['k'] / TRUE['m_s']), rel=3e-4)
    assert fit.zeta == pytest.approx(0.01, rel=0.03)
    # nothing but the noise is left over
    assert fit.residual_rms == pytest.approx(NOISE, rel=0.05)
    assert fit.samples == int(round(10.0 / DT))


def test_first_estimates_from_jump_peak_frequency_decay(fit_cf):
    init = fit_cf.initial
    assert init['m_r'] == pytest.approx(TRUE['m_r'], rel=0.01)     # the jump
    assert init['m_s'] == pytest.approx(TRUE['m_s'], rel=0.03)     # the first peak
    assert init['k'] == pytest.approx(TRUE['k'], rel=0.03)         # k = m_s w^2
    assert init['c'] == pytest.approx(TRUE['c'], rel=0.3)          # log decrement


def test_reported_std_matches_scatter_over_noise():
    fits = [identify.identify_pulse(*noisy_record(seed, T=6.0)) for seed in range(1, 11)]
    for name in ('m_r', 'k', 'm_s'):
        i = fits[0].names.index(name)
        values = np.array([f.values[i] for f in fits])
        reported = np.mean([f.std[i] for f in fits])
        scatter = np.std(values, ddof=1)
        # 10 realisations: the sample std is within a factor 2 of the true one (chi^2, 9 dof)
        assert 0.5 < scatter / reported < 2.0, (name, scatter, reported)
        assert abs(values.mean() - TRUE[name]) < 3 * reported, name


def test_undamped_dodge_case_from_the_linear_fluid_model():
    """The rig simulator's own linear model of the 600 l case (Dodge, zeta ~ 8e-4), force as
    the platform feels it: m_r, k, m_s within 0.2 %, c (4 % decay over the record) within 10 %."""
    fluid = pytest.importorskip('slosh_sim.fluid')
    case = load_case('600L')
    model = fluid.make_fluid_model('linear', case)
    model.reset()
    dt = 0.002
    t = np.arange(0.0, 12.0, dt)
    a = np.where((t >= 0.5) & (t < 2.0), 0.3, 0.0)
    f = np.empty_like(t)
    for i, ai in enumerate(a):
        model.step(dt, ai)
        f[i] = case.m_structure * ai - model.force()[0]
    f += np.random.default_rng(0).normal(0.0, 0.5, len(t))
    fit = identify.identify_pulse(t + dt, a, f)     # force sampled at the step's end
    for name in ('m_r', 'k', 'm_s'):
        assert fit.value(name) == pytest.approx(getattr(case, name), rel=2e-3), name
    assert fit.value('c') == pytest.approx(case.c, rel=0.1)
    assert fit.residual_rms == pytest.approx(0.5, rel=0.1)


def test_jittered_stamps_and_a_start_up_gap():
    """A recording's sample times jitter (here +-10 % of the step) and its first samples may
    come before a gap: the closed form sampled at those times is fitted as well as a clean one,
    from the longest stretch without a gap."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 9.0, DT) + rng.uniform(-0.1, 0.1, int(round(9.0 / DT))) * DT
    t = np.concatenate([np.arange(-2.0, -1.9, DT), t])     # 20 samples, then a 1.9 s gap
    a, f = closed_form_pulse(t, **TRUE, offset=OFFSET)
    f = f + rng.normal(0.0, NOISE, len(t))
    fit = identify.identify_pulse(t, a, f, source='jittered')
    for name in ('m_r', 'k', 'm_s'):
        assert fit.value(name) == pytest.approx(TRUE[name], rel=3e-3), name
    assert 'gap' in fit.source and 'resampled' in fit.source
    assert fit.samples == pytest.approx(9.0 / DT, abs=2)


# --- loaders and the command line ------------------------------------------------------------
def _write_csv(path, t, a, f, header='time,acceleration,force'):
    np.savetxt(path, np.column_stack([t, a, f]), delimiter=',', header=header, comments='')


def test_csv_run_directory_and_case_file(tmp_path):
    t, a, f = noisy_record(3)
    run = tmp_path / 'run'
    run.mkdir()
    _write_csv(run / 'pulse.csv', t, a, f)
    out = tmp_path / 'identified.yaml'
    assert cli.main(['identify', str(run), '--case', '600L', '-o', str(out)]) == 0
    import yaml
    doc = yaml.safe_load(out.read_text())
    par = doc['identified']['parameters']
    for name in ('m_r', 'k', 'm_s'):
        assert par[name]['value'] == pytest.approx(TRUE[name], rel=3e-3)
        assert par[name]['std'] > 0
    assert doc['identified']['residual_rms_N'] == pytest.approx(NOISE, rel=0.05)
    # a case file: load_case reads it, with the structural mass that gives the identified m_r
    case = load_case(out)
    assert case.name == '600L_identified'
    assert case.m_r == pytest.approx(par['m_r']['value'], rel=1e-9)
    # TRUE is the 600 l case's Dodge set: its tank structure is 250 kg
    assert case.m_structure == pytest.approx(250.0, rel=0.01)


def test_mcap_recording(tmp_path):
    """A recording like the bench's (ros2msg schemas, CDR): force x of /force_sensor/wrench and
    acceleration of /hexapod/feedback, stamped in their headers."""
    writer_mod = pytest.importorskip('mcap_ros2.writer')
    from slosh_common.msgdefs import definition
    from slosh_common import topics
    try:
        defs = {tp.type: definition(tp.type) for tp in (topics.WRENCH, topics.HEXAPOD_FEEDBACK)}
    except FileNotFoundError as err:
        pytest.skip(f'message definitions not installed: {err}')
    t, a, f = noisy_record(5)
    t0 = 1.7e9
    path = tmp_path / 'recording.mcap'
    with open(path, 'wb') as fh:
        w = writer_mod.Writer(fh)
        sch = {k: w.register_msgdef(k, v) for k, v in defs.items()}
        for i, (ti, ai, fi) in enumerate(zip(t, a, f)):
            st = t0 + ti
            hdr = {'stamp': {'sec': int(st), 'nanosec': int(round((st % 1) * 1e9))},
                   'frame_id': 'hexapod_base'}
            ns = int(st * 1e9)
            w.write_message(topics.WRENCH.name, sch[topics.WRENCH.type],
                            {'header': hdr, 'wrench': {'force': {'x': fi, 'y': 0.0, 'z': 0.0},
                                                       'torque': {'x': 0.0, 'y': 0.0, 'z': 0.0}}},
                            log_time=ns, publish_time=ns)
            w.write_message(topics.HEXAPOD_FEEDBACK.name, sch[topics.HEXAPOD_FEEDBACK.type],
                            {'header': hdr, 'sequence': i, 'setpoint_sequence': i,
                             'position': 0.0, 'velocity': 0.0, 'acceleration': ai, 'status': 0},
                            log_time=ns, publish_time=ns)
        w.finish()
    rec = identify.load_record(tmp_path)          # the run directory
    assert len(rec.t) == len(t)
    assert rec.t[-1] == pytest.approx(t[-1], abs=1e-6)
    fit = identify.identify_pulse(rec.t, rec.acceleration, rec.force, source=rec.source)
    for name in ('m_r', 'k', 'm_s'):
        assert fit.value(name) == pytest.approx(TRUE[name], rel=3e-3), name
    # the run's metrics.json names the case when --case is not given
    (tmp_path / 'metrics.json').write_text(json.dumps({'case': '600L'}))
    assert cli.main(['identify', str(path)]) == 0
    assert load_case(tmp_path / 'identified_case.yaml').name == '600L_identified'


# --- bad input ---------------------------------------------------------------------------------
def test_bad_records_are_refused(tmp_path):
    with pytest.raises(ValueError, match='equally long'):
        identify.identify_pulse([0, 1, 2], [0, 1], [0, 1, 2])
    t = np.linspace(0, 5, 500)
    with pytest.raises(ValueError, match='zero'):
        identify.identify_pulse(t, np.zeros_like(t), np.zeros_like(t))
    a = np.zeros_like(t)
    a[100] = np.nan
    with pytest.raises(ValueError, match='not finite'):
        identify.identify_pulse(t, a, np.zeros_like(t))
    with pytest.raises(ValueError, match='increase'):
        identify.identify_pulse(t[::-1], np.ones_like(t), np.zeros_like(t))
    # a pulse that lasts to the end of the record: no free oscillation to see
    tt, aa, ff = noisy_record(0, T=2.1)
    with pytest.raises(ValueError, match='free oscillation'):
        identify.identify_pulse(tt, aa, ff)
    # the force is not a pulse response: the fit is refused, not written
    tt, aa, _ = noisy_record(0)
    noise = np.random.default_rng(1).normal(0.0, 100.0, len(tt))
    with pytest.raises(ValueError, match='pulse|does not fit'):
        identify.identify_pulse(tt, aa, noise + 470.0 * aa)
    bad = tmp_path / 'bad.csv'
    _write_csv(bad, t, a, a, header='time,accel_x,force')
    with pytest.raises(ValueError, match='no acceleration column'):
        identify.load_record(bad)
    with pytest.raises(FileNotFoundError, match='no .mcap or .csv'):
        identify.load_record(tmp_path / 'empty' if (tmp_path / 'empty').mkdir() is None else '')
    with pytest.raises(FileNotFoundError, match='no such file'):
        identify.load_record(tmp_path / 'missing.csv')


def test_cli_needs_a_base_case(tmp_path, capsys):
    t, a, f = noisy_record(4)
    _write_csv(tmp_path / 'p.csv', t, a, f)
    assert cli.main(['identify', str(tmp_path / 'p.csv')]) == 2
    assert '--case' in capsys.readouterr().err
