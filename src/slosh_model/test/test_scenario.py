"""Scenarios against closed forms."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slosh_model.scenario import Excitation, ScenarioError, load_scenario
from slosh_model.plant_case import load_case


@pytest.mark.parametrize('ex', [Excitation('sine', 5 * 2 * math.pi / 4.46, 0.005, 4.46),
                                Excitation('sine', 5 * 2 * math.pi / 4.46, 0.005, 4.46,
                                           2 * math.pi / 4.46),
                                Excitation('step', 0.5, 0.03)])
def test_excitation_profiles_integrate_to_their_positions(ex):
    sol = solve_ivp(lambda t, y: [y[1], ex.acceleration(t)], (0, ex.duration), [0.0, 0.0],
                    max_step=1e-3, rtol=1e-9, atol=1e-12)
    assert sol.y[0, -1] == pytest.approx(ex.position(ex.duration), abs=1e-6)
    assert sol.y[1, -1] == pytest.approx(0.0, abs=1e-5)   # ends at rest


def test_sine_scenario_reaches_the_target_slosh_amplitude_at_resonance():
    case = load_case('600L')
    sc = load_scenario('standard', case)
    ex = sc.excitation
    w = case.omega0
    # slosh in the tank frame: Delta'' + w^2 Delta = -a_h (undamped); resonant growth pi X per cycle
    sol = solve_ivp(lambda t, y: [y[1], -w ** 2 * y[0] - ex.acceleration(t)], (0, ex.duration),
                    [0.0, 0.0], max_step=1e-3, rtol=1e-9, atol=1e-12)
    amplitude = math.hypot(sol.y[0, -1], sol.y[1, -1] / w)
    assert amplitude == pytest.approx(0.066, rel=1e-4)
    assert 2 * ex.amplitude < 0.04          # the excitation itself stays well inside the stroke


@pytest.mark.parametrize('name,target', [('600L', 0.12), ('1100L', 0.15)])
def test_the_large_scenario_builds_its_per_case_target(name, target):
    case = load_case(name)
    ex = load_scenario('large', case).excitation
    w = case.omega0
    sol = solve_ivp(lambda t, y: [y[1], -w ** 2 * y[0] - ex.acceleration(t)], (0, ex.duration),
                    [0.0, 0.0], max_step=1e-3, rtol=1e-9, atol=1e-12)
    assert math.hypot(sol.y[0, -1], sol.y[1, -1] / w) == pytest.approx(target, rel=1e-4)


def test_a_per_case_target_without_the_case_names_it(tmp_path):
    path = tmp_path / 'odd.yaml'
    path.write_text('name: odd\nexcitation: {kind: sine, cycles: 3, target_slosh_amplitude: '
                    '{600L: 0.1}}\nfree_motion: 1\ncontrol: 1\n')
    with pytest.raises(ScenarioError, match="no value for case '1100L'"):
        load_scenario(str(path), load_case('1100L'))


@pytest.mark.parametrize('name', ['600L', '1100L'])
def test_standard_excitation_is_continuous_and_ends_at_rest_at_the_start(name):
    """Integrated independently of the profile's own position: the ODE x'' = a(t), and the
    sequencer's 100 Hz samples held by the bridge (exact integration of a held acceleration)."""
    ex = load_scenario('standard', load_case(name)).excitation
    T = ex.duration
    assert ex.acceleration(0.0) == 0.0
    assert abs(ex.acceleration(T - 1e-9)) < 1e-8
    # continuity: on a 0.1 ms grid no step larger than a smooth profile's |a'| h allows
    t = np.arange(0.0, T, 1e-4)
    a = np.array([ex.acceleration(x) for x in t])
    jerk_bound = ex.amplitude * (ex.omega + 2 * math.pi / ex.taper) ** 3 * 2
    assert np.max(np.abs(np.diff(a))) < jerk_bound * 1e-4
    sol = solve_ivp(lambda t, y: [y[1], ex.acceleration(t)], (0, T), [0.0, 0.0],
                    max_step=1e-3, rtol=1e-10, atol=1e-13)
    assert abs(sol.y[1, -1]) < 1e-7                 # m/s
    assert abs(sol.y[0, -1]) < 1e-6                 # m
    h = 0.01
    x = v = 0.0
    for k in range(int(math.ceil(T / h)) + 1):
        acc = ex.acceleration(k * h)
        x, v = x + v * h + 0.5 * acc * h * h, v + acc * h
    assert abs(v) < 1e-4 and abs(x) < 1e-3


@pytest.mark.parametrize('name, target', [('600L', 0.12), ('1100L', 0.15)])
def test_tapered_sine_builds_the_target_slosh_in_the_linear_fluid(name, target, tmp_path):
    """Against the forced undamped oscillator (closed form of the growth at resonance for the
    flat part, ODE for the whole profile): scenario files that ask for a large amplitude."""
    case = load_case(name)
    path = tmp_path / 'large.yaml'
    path.write_text('name: large\nexcitation: {kind: sine, cycles: 6, taper_cycles: 1, '
                    f'target_slosh_amplitude: {target}}}\nfree_motion: 1.0\ncontrol: 5.0\n')
    ex = load_scenario(path, case).excitation
    w = case.omega0
    sol = solve_ivp(lambda t, y: [y[1], -w ** 2 * y[0] - ex.acceleration(t)], (0, ex.duration),
                    [0.0, 0.0], max_step=1e-3, rtol=1e-10, atol=1e-13)
    assert math.hypot(sol.y[0, -1], sol.y[1, -1] / w) == pytest.approx(target, rel=1e-4)
    # the flat part grows the slosh by pi X per cycle, each ramp by about half that: 5 cycles'
    # worth out of 6 (within the ramps' small non-resonant part)
    assert ex.amplitude == pytest.approx(target / (5 * math.pi), rel=0.03)


def test_sine_excitation_refuses_a_broken_taper():
    with pytest.raises(ScenarioError, match='half cycles'):
        Excitation('sine', 2 * math.pi, 0.01, 1.0, 1.0)


def test_unknown_scenario_names_the_known_ones():
    with pytest.raises(ScenarioError, match='standard'):
        load_scenario('nope', load_case('600L'))
