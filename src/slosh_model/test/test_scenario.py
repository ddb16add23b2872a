"""Scenarios and run metrics against closed forms."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slosh_model.scenario import (Excitation, ScenarioError, cycles_to_fraction, load_scenario,
                                  period_from_crossings, settling_time)
from slosh_model.plant_case import load_case


def test_period_from_zero_crossings_of_a_sine():
    t = np.arange(0, 20, 0.005)
    assert period_from_crossings(t, np.sin(4.46 * t + 0.3)) == pytest.approx(2 * math.pi / 4.46, rel=1e-4)


def test_settling_of_an_exponential_decay():
    # a(t) = exp(-zeta w t) stays below 10 % after ln(10) / (zeta w)
    zeta, w = 0.15, 4.46
    t = np.arange(0, 30, 0.001)
    a = np.exp(-zeta * w * t)
    dt, a0 = settling_time(t, a, 0.0)
    assert a0 == pytest.approx(1.0)
    assert dt == pytest.approx(math.log(10) / (zeta * w), abs=2e-3)
    period = 2 * math.pi / w
    assert cycles_to_fraction(t, a, 0.0, period) == pytest.approx(math.log(10) / (2 * math.pi * zeta), rel=1e-3)


def test_never_settling_is_nan():
    t = np.linspace(0, 10, 100)
    assert math.isnan(settling_time(t, np.ones_like(t), 1.0)[0])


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
