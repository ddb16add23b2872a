"""Dodge / SP-106 equivalent mechanical model against published numbers and limits."""
import math

import pytest

from slosh_model import dodge


def test_bessel_roots_match_the_published_table():
    # SP-106 / Abramowitz & Stegun table 9.5: zeros of J1'
    assert dodge.cylinder_roots(3) == pytest.approx([1.8412, 5.3314, 8.5363], abs=1e-4)


def test_first_mode_frequency_and_mass_for_h_equal_r():
    # h/R = 1, R = 1 m: omega^2 = g 1.8412 tanh(1.8412);
    # m1/mL = 2 tanh(1.8412) / (1.8412 (1.8412^2 - 1))
    modes = dodge.cylinder_modes(radius=1.0, depth=1.0, liquid_mass=1000.0, g=9.81)
    assert modes[0].omega == pytest.approx(math.sqrt(9.81 * 1.8412 * 0.95097), rel=1e-4)
    assert modes[0].mass / 1000.0 == pytest.approx(0.4320, abs=5e-4)   # SP-106 fig. 6.x: ~0.43


def test_deep_tank_limit():
    # deep liquid: omega^2 -> g xi / R, and m1 * h / (mL R) -> 2 / (xi (xi^2 - 1)) = 0.4547
    modes = dodge.cylinder_modes(radius=0.5, depth=5.0, liquid_mass=1.0, g=9.81)
    assert modes[0].omega ** 2 == pytest.approx(9.81 * 1.8412 / 0.5, rel=1e-4)
    assert modes[0].mass * 5.0 / 0.5 == pytest.approx(0.4547, abs=2e-4)
    # the slosh mass sits one xi-th of a radius below the surface (Housner)
    assert modes[0].height == pytest.approx(5.0 - 0.5 / 1.8412, rel=1e-3)


def test_shallow_tank_all_liquid_sloshes():
    # h/R -> 0: sum over modes of m_n -> m_L (sum 8/(xi_n^2 (xi_n^2-1)) ... converges to 1)
    modes = dodge.cylinder_modes(radius=1.0, depth=1e-3, liquid_mass=1.0, count=30)
    assert sum(m.mass for m in modes) == pytest.approx(1.0, abs=0.01)
    assert modes[0].mass == pytest.approx(2 / (1.8412 ** 2 - 1), rel=1e-3)


def test_rectangular_tank_shallow_and_deep_limits():
    # shallow: first mode mass 8/pi^2 of the liquid, omega = pi sqrt(g h) / L (long-wave speed)
    modes = dodge.rectangular_modes(length=2.0, depth=1e-3, liquid_mass=1.0, g=9.81)
    assert modes[0].mass == pytest.approx(8 / math.pi ** 2, rel=1e-4)
    assert modes[0].omega == pytest.approx(math.pi * math.sqrt(9.81 * 1e-3) / 2.0, rel=1e-4)


def test_damping_correlation_magnitude_for_water():
    # SP-106 ch. 4: water in a ~1 m tank is damped ~0.1 %; zeta scales with Ga^-1/2 ~ R^-3/4
    z1 = dodge.cylinder_damping_ratio(0.7, 2.0)
    z2 = dodge.cylinder_damping_ratio(1.4, 4.0)
    assert 3e-4 < z1 < 2e-3
    assert z1 / z2 == pytest.approx(2 ** 0.75, rel=0.02)   # deep: the depth term vanishes


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), float('inf')])
def test_bad_geometry_is_refused_with_its_name(bad):
    with pytest.raises(ValueError, match='radius'):
        dodge.cylinder_modes(radius=bad, depth=1.0, liquid_mass=1.0)
