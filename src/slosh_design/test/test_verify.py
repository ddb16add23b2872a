"""Verification over the box: the plant set, the slosh-pole damping against closed forms, and
one small verify run through the command line."""
import math

import control as ct
import pytest

from slosh_model.plant_case import load_case
from slosh_design import cli
from slosh_design.verify import box_plants, check_arguments, parse_plant, slosh_pole


@pytest.fixture(scope='module')
def case():
    return load_case('600L')


def test_box_plants_are_the_corners_nominal_and_random_inside(case):
    ps = box_plants(case, n_random=20, seed=3)
    corners = [p for p in ps if p.kind == 'corner']
    assert len(corners) == 8 and len({(p.k, p.m_r, p.delay) for p in corners}) == 8
    assert sorted({round(p.k, 12) for p in corners}) == pytest.approx([0.8, 1.2])
    assert sorted({round(p.m_r, 12) for p in corners}) == pytest.approx([0.85, 1.15])
    assert sorted({round(p.delay, 12) for p in corners}) == pytest.approx([0.005, 0.04])
    rnd = [p for p in ps if p.kind == 'random']
    assert len(rnd) == 20
    assert all(0.8 <= p.k <= 1.2 and 0.85 <= p.m_r <= 1.15 and 0.005 <= p.delay <= 0.04
               for p in rnd)
    assert [p.label for p in box_plants(case, 20, 3)] == [p.label for p in ps]   # seeded
    plant = ps[0].case(case)
    assert plant.k == pytest.approx(ps[0].k * case.k) and plant.rig.drive_delay_s == ps[0].delay


def test_parse_plant(case):
    p = parse_plant('k=1.15,m_r=0.9,delay=0.03', case)
    assert (p.k, p.m_r, p.delay) == (1.15, 0.9, 0.03)
    assert parse_plant('k=1.1', case).delay == case.rig.drive_delay_s
    with pytest.raises(ValueError, match='expected'):
        parse_plant('c=3', case)
    damped = parse_plant('zeta=1.5', case)
    assert damped.case(case).modes[0].zeta == pytest.approx(1.5 * case.modes[0].zeta)


@pytest.mark.parametrize('zeta', [0.05, 0.3, 0.7])
def test_slosh_pole_damping_of_velocity_feedback_closed_form(zeta):
    """y = s/(s^2 + w^2) u (velocity of an undamped oscillator), u = -2 zeta w y (and a fast
    controller pole): the closed loop is s^2 + 2 zeta w s + w^2 (the fast pole changes it by
    O(w / p)), so the slosh pole has damping zeta."""
    w = 4.46
    guy = ct.ss(ct.tf([1.0, 0.0], [1.0, 0.0, w * w]))
    pf = 2000.0
    K = ct.ss(ct.tf([-2 * zeta * w * pf], [1.0, pf]))
    p = slosh_pole(guy, K, w)
    assert -p.real / abs(p) == pytest.approx(zeta, rel=0.02)
    assert abs(p) == pytest.approx(w, rel=0.02)
    assert slosh_pole(guy, ct.ss(ct.tf([2 * zeta * w * pf], [1.0, pf])), w) is None  # unstable


def test_verify_command_on_one_plant(capsys, tmp_path):
    """The graph-like schedule on one plant, linear fluid: the RESULT line, a settled run
    within the bridge's stroke, the figure."""
    code = cli.main(['verify', 'mu_600L', '--plant', 'k=1.0,m_r=1.0,delay=0.015', '--fluids',
                     'linear', '--scenario', 'standard', '--phases', '2', '--control-s', '4',
                     '--no-linear', '--figures', str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    line = next(x for x in out.splitlines() if x.startswith('RESULT '))
    fields = dict(item.split('=', 1) for item in line.split()[1:] if '=' in item)
    assert fields['controller'] == 'mu_600L' and fields['runs'] == '2'
    cycles = float(fields['cycles_max'])
    assert 0.5 < cycles < 5.0
    assert 0.004 < float(fields['stroke_max_m']) < 0.046
    assert 0.0 <= float(fields['return_max_m']) < float(fields['stroke_max_m'])
    assert fields['worst'].startswith('k=1.000,m_r=1.000,delay=0.015,fluid=linear')
    assert math.isnan(float(fields['zeta_min']))
    assert (tmp_path / 'mu_600L_verify.png').is_file()
    assert 'batch speed' in out


@pytest.mark.parametrize('args, message', [
    (['no_such_controller'], 'no controller file'),
    (['mu_600L', '--plant', 'k=abc'], 'not a number'),
    (['mu_600L', '--plant', 'k=1.1,stiffness=2'], 'expected k=.., m_r=.., zeta=.., delay=..'),
    (['mu_600L', '--plant', 'm_r=-1'], 'm_r must be positive'),
    (['mu_600L', '--fluids', 'water'], "unknown fluid models ['water']"),
    (['mu_600L', '--scenario', 'huge'], 'huge'),
    (['mu_600L', '--phases', '0'], 'phases must be an integer >= 1'),
    (['mu_600L', '--control-s', '-1'], 'control time must be a finite time > 0 s'),
    (['mu_600L', '--free-motion', 'nan'], 'free motion must be a finite time >= 0 s'),
    (['mu_600L', '--case', '999L'], '999L'),
])
def test_verify_refuses_bad_input_with_a_clear_error(capsys, tmp_path, args, message):
    """Bad input ends with exit code 2 and one line naming the problem, before any run."""
    code = cli.main(['verify'] + args + ['--no-linear', '--figures', str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and 'Traceback' not in err
    assert not list(tmp_path.iterdir())


def test_check_arguments_names_the_problem(case):
    plants = box_plants(case, 0)
    check_arguments(plants, ('linear',), ('standard',), 2, 1.0, 8.0)
    with pytest.raises(ValueError, match='no plant'):
        check_arguments([], ('linear',), ('standard',), 2, 1.0, 8.0)
    with pytest.raises(ValueError, match='phases'):
        check_arguments(plants, ('linear',), ('standard',), 1.5, 1.0, 8.0)
