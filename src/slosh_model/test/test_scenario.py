"""Scenarios against closed forms."""
import math

import pytest
from scipy.integrate import solve_ivp

from slosh_model.scenario import Excitation, ScenarioError, load_scenario
from slosh_model.plant_case import load_case


@pytest.mark.parametrize('ex', [Excitation('sine', 5 * 2 * math.pi / 4.46, 0.005, 4.46),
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
    assert amplitude == pytest.approx(0.063, rel=0.05)
    assert 2 * ex.amplitude < 0.04          # the excitation itself stays well inside the stroke


def test_unknown_scenario_names_the_known_ones():
    with pytest.raises(ScenarioError, match='standard'):
        load_scenario('nope', load_case('600L'))
