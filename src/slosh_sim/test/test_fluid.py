"""Fluid models against closed forms and conservation laws (independent of the model code)."""
from dataclasses import replace
import math

import numpy as np
import pytest
from scipy import integrate
from scipy.special import ellipk, jv

from slosh_model.plant_case import load_case
from slosh_sim.fluid import (FLUID_MODELS, FluidModelError, available_fluid_models,
                             make_fluid_model, wall_wave_height_per_displacement)

G = 9.80665
XI1 = 1.841183781      # first root of J1'(x) = 0 (Abramson SP-106 table; Dodge 2000 tab. 3.1)
XI2 = 5.331442774
DT = 1e-3


def undamped(case):
    return replace(case, modes=tuple(replace(m, zeta=0.0) for m in case.modes))


@pytest.fixture(scope='module')
def case():
    return load_case('600L')


def run(model, seconds, acceleration=0.0, dt=DT):
    """Free or constant-acceleration response: arrays t, Delta, Fx."""
    n = int(round(seconds / dt))
    t = np.arange(1, n + 1) * dt
    d = np.empty(n)
    fx = np.empty(n)
    accel = acceleration if callable(acceleration) else (lambda _t: acceleration)
    for i in range(n):
        model.step(dt, accel(t[i] - dt))
        d[i] = model.truth().displacement
        fx[i] = model.force()[0]
    return t, d, fx


def upward_zero_crossings(t, y):
    idx = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    return t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])


# --- linear model -------------------------------------------------------------------------------

def test_linear_free_oscillation_matches_closed_form(case):
    """Damped free oscillation x(t) = x0 e^{-z w t} (cos wd t + z/sqrt(1-z^2) sin wd t), with the
    SP-106 frequency w^2 = g xi1/R tanh(xi1 h/R) computed here from the table root."""
    r = case.tank.radius
    h = case.volume / (math.pi * r ** 2)
    w = math.sqrt(G * XI1 / r * math.tanh(XI1 * h / r))
    z = case.zeta
    wd = w * math.sqrt(1 - z ** 2)
    x0 = 0.05
    model = make_fluid_model('linear', case)
    model.reset(displacement=x0)
    t, d, _ = run(model, 20.0)
    expected = x0 * np.exp(-z * w * t) * (np.cos(wd * t)
                                          + z / math.sqrt(1 - z ** 2) * np.sin(wd * t))
    assert np.max(np.abs(d - expected)) < 1e-6 * x0
    crossings = upward_zero_crossings(t, d)
    period = np.mean(np.diff(crossings))
    assert period == pytest.approx(2 * math.pi / wd, rel=1e-5)
    assert period == pytest.approx(1.408, abs=0.002)        # 600 l in R = 0.7 m
    # amplitude after ~14 periods: exponential envelope
    assert model.truth().amplitude == pytest.approx(x0 * math.exp(-z * w * 20.0), rel=2e-3)


def test_linear_energy_conserved_undamped(case):
    model = make_fluid_model('linear', undamped(case))
    model.reset(displacement=0.05, velocity=0.1)
    e0 = 0.5 * case.k * 0.05 ** 2 + 0.5 * case.m_s * 0.1 ** 2
    assert model.truth().energy == pytest.approx(e0, rel=1e-12)
    run(model, 60.0)
    assert abs(model.truth().energy / e0 - 1) < 1e-6
    assert model.truth().amplitude == pytest.approx(math.sqrt(2 * e0 / case.k), rel=1e-6)


def test_force_at_rest_is_the_weight(case):
    for name in ('linear', 'pendulum', 'two_mode'):
        model = make_fluid_model(name, case)
        model.reset()
        model.step(DT, 0.0)
        fx, fz, my = model.force()
        assert fx == 0.0 and my == pytest.approx(0.0, abs=1e-9)
        assert fz == pytest.approx(-case.m_liquid * G, rel=1e-12)


def test_rigid_acceleration_of_liquid_at_rest(case):
    """A step acceleration a of the tank, liquid at rest: at t = 0+ only the non-sloshing liquid
    is pushed, Fx = -(m_L - m_1) a; averaged over whole periods the liquid follows as a whole,
    mean Fx = -m_L a (undamped)."""
    a = 0.5
    for name in ('linear', 'pendulum'):
        model = make_fluid_model(name, undamped(case))
        model.reset()
        model.step(1e-6, a)
        assert model.force()[0] == pytest.approx(-(case.m_liquid - case.m_s) * a, rel=1e-4)
        model.reset()
        periods = 10
        t, _, fx = run(model, periods * case.period, a, dt=case.period / 2000)
        mean = integrate.trapezoid(np.concatenate(([-(case.m_liquid - case.m_s) * a], fx)),
                                   np.concatenate(([0.0], t))) / t[-1]
        assert mean == pytest.approx(-case.m_liquid * a, rel=2e-3 if name == 'pendulum' else 1e-5)


@pytest.mark.parametrize('name', ['linear', 'pendulum', 'two_mode'])
def test_impulse_equals_momentum_change(case, name):
    """Newton for the liquid: the impulse of the force the liquid exerts on the tank is minus the
    change of the liquid's momentum, m_L v_tank + (momentum relative to the tank)."""
    model = make_fluid_model(name, case)
    model.reset(displacement=0.02)
    dt = 2e-4
    duration = 3.0

    def accel(t):      # smooth, zero at both ends
        return math.sin(math.pi * t / duration) ** 2 * (1.5 * math.sin(2 * math.pi * 0.8 * t) + 0.7)

    p0 = model.slosh_momentum()
    v_tank = 0.0
    impulse = 0.0
    for i in range(int(round(duration / dt))):
        a = accel((i + 0.5) * dt)
        # midpoint rule inside the step (the force jumps with a between steps)
        model.step(dt / 2, a)
        impulse += model.force()[0] * dt
        model.step(dt / 2, a)
        v_tank += a * dt
    momentum_change = case.m_liquid * v_tank + model.slosh_momentum() - p0
    assert abs(momentum_change) > 100.0          # a real exchange of momentum was tested
    assert impulse == pytest.approx(-momentum_change, rel=2e-5)


def test_two_mode_step_response_closed_form(case):
    """Undamped step acceleration a: Fx(t) = -m_0 a - sum_n m_n a (1 - cos w_n t), m_0 the
    non-sloshing liquid of the two-mode model (linear superposition of two oscillators)."""
    c = undamped(case)
    model = make_fluid_model('two_mode', c)
    model.reset()
    a = 0.3
    t, _, fx = run(model, 5.0, a)
    m1, m2 = c.modes[0].mass, c.modes[1].mass
    w1, w2 = c.modes[0].omega, c.modes[1].omega
    m0 = c.m_liquid - m1 - m2
    expected = -m0 * a - m1 * a * (1 - np.cos(w1 * t)) - m2 * a * (1 - np.cos(w2 * t))
    assert np.max(np.abs(fx - expected)) < 1e-8 * c.m_liquid * a
    # second mode at the SP-106 frequency: w2^2 = g xi2/R tanh(xi2 h/R)
    r = c.tank.radius
    assert w2 == pytest.approx(math.sqrt(G * XI2 / r * math.tanh(XI2 * c.fill_height / r)),
                               rel=1e-6)


# --- pendulum -----------------------------------------------------------------------------------

def test_pendulum_equals_linear_at_small_amplitude(case):
    lin = make_fluid_model('linear', case)
    pen = make_fluid_model('pendulum', case)
    x0 = 1e-4
    lin.reset(displacement=x0)
    pen.reset(displacement=x0)
    accel = lambda t: 0.002 * math.sin(4.0 * t)     # noqa: E731
    _, dl, fl = run(lin, 5.0, accel)
    _, dp, fp = run(pen, 5.0, accel)
    scale = np.max(np.abs(dl))
    assert np.max(np.abs(dl - dp)) < 1e-3 * scale
    assert np.max(np.abs(fl - fp)) < 1e-3 * np.max(np.abs(fl))
    assert pen.truth().wave_angle == pytest.approx(lin.truth().wave_angle, rel=2e-3)
    assert pen.truth().energy == pytest.approx(lin.truth().energy, rel=2e-3)


def test_pendulum_energy_conserved_undamped(case):
    pen = make_fluid_model('pendulum', undamped(case))
    theta0 = 0.4
    length = G / case.omega0 ** 2
    pen.reset(displacement=length * math.sin(theta0))
    e0 = case.m_s * G * length * (1 - math.cos(theta0))
    assert pen.truth().energy == pytest.approx(e0, rel=1e-12)
    run(pen, 60.0)
    assert abs(pen.truth().energy / e0 - 1) < 1e-6


@pytest.mark.parametrize('theta0', [0.2, 0.5, 0.9])
def test_pendulum_softening(case, theta0):
    """Period grows with amplitude: T = 4 sqrt(L/g) K(sin(theta0/2)) = T0 (1 + theta0^2/16 +
    11 theta0^4/3072 + ...)."""
    pen = make_fluid_model('pendulum', undamped(case))
    length = G / case.omega0 ** 2
    pen.reset(displacement=length * math.sin(theta0))
    t, d, _ = run(pen, 8 * case.period)
    period = np.mean(np.diff(upward_zero_crossings(t, d)))
    t0 = 2 * math.pi * math.sqrt(length / G)
    exact = 4 * math.sqrt(length / G) * ellipk(math.sin(theta0 / 2) ** 2)
    series = t0 * (1 + theta0 ** 2 / 16 + 11 * theta0 ** 4 / 3072)
    assert period == pytest.approx(exact, rel=1e-5)
    assert period == pytest.approx(series, rel=3e-4 * (theta0 / 0.5) ** 6 + 1e-5)
    assert period > t0 * (1 + theta0 ** 2 / 16 * 0.99)


# --- wave angle ---------------------------------------------------------------------------------

def test_wall_wave_height_from_momentum_quadrature(case):
    """m_1 Delta = rho int x eta dA with eta = A J1(xi1 r/R) cos(phi): evaluate the integral by
    quadrature and compare with the closed-form ratio eta_wall / Delta."""
    r = case.tank.radius
    radial, _ = integrate.quad(lambda s: s ** 2 * jv(1, XI1 * s / r), 0.0, r)
    moment_per_a = case.rho * math.pi * radial           # int x eta dA / A (cos^2 over phi -> pi)
    eta_wall_per_delta = case.m_s / moment_per_a * jv(1, XI1)
    assert wall_wave_height_per_displacement(case) == pytest.approx(eta_wall_per_delta, rel=1e-9)
    model = make_fluid_model('linear', case)
    model.reset(displacement=0.05)
    assert model.truth().wave_angle == pytest.approx(math.atan(eta_wall_per_delta * 0.05 / r),
                                                     rel=1e-9)
    # order of magnitude: 5 cm of slosh-mass displacement is a ~6 cm wall wave in the 600 l case
    assert 0.05 < eta_wall_per_delta * 0.05 < 0.07


def test_rectangular_wave_height():
    """Rectangular tank: eta = A sin(pi x / L), m_1 Delta = rho W int x eta dx."""
    import yaml
    from slosh_model.plant_case import case_from_dict
    data = yaml.safe_load(open(load_case('600L').source))
    data['tank'] = {'kind': 'rectangular', 'length': 1.2, 'width': 0.8, 'height': 1.2}
    rect = case_from_dict(data)
    ln, w = 1.2, 0.8
    moment, _ = integrate.quad(lambda x: x * math.sin(math.pi * x / ln), -ln / 2, ln / 2)
    expected = rect.m_s / (rect.rho * w * moment)
    assert wall_wave_height_per_displacement(rect) == pytest.approx(expected, rel=1e-9)


# --- registry -----------------------------------------------------------------------------------

def test_registry(case):
    assert {'linear', 'pendulum', 'two_mode'} <= set(available_fluid_models())
    assert set(available_fluid_models()) <= set(FLUID_MODELS)
    with pytest.raises(FluidModelError, match='unknown fluid model'):
        make_fluid_model('nope', case)
    model = make_fluid_model('linear', case)
    with pytest.raises(FluidModelError, match='finite'):
        model.step(DT, float('nan'))
    with pytest.raises(FluidModelError, match='dt'):
        model.step(0.0, 1.0)


@pytest.mark.parametrize('name', ['linear', 'pendulum'])
def test_quasi_static_tilt_moment(case, name):
    """Held acceleration a, slosh mass at its steady offset: the liquid moves as a whole
    (Fx = -m_L a) and its free surface is the plane of slope a/g, whose moment about the bottom
    centre is My = -m_L a (h/2 + R^2 / (4 h)) (centre of mass at h/2, shifted by
    -(a/g) R^2/(4 h) for a cylinder). The first mode carries ~99 % of the shift term."""
    a = 0.8
    model = make_fluid_model(name, case)
    length = G / case.omega0 ** 2
    offset = -a / case.omega0 ** 2 if name == 'linear' else length * math.sin(-math.atan(a / G))
    model.reset(displacement=offset)
    model.step(DT, a)
    fx, fz, my = model.force()
    assert fx == pytest.approx(-case.m_liquid * a, rel=1e-6)
    if name == 'linear':
        assert fz == pytest.approx(-case.m_liquid * G, rel=1e-12)
    else:   # the pendulum hangs along the apparent gravity: |F| = m_s sqrt(g^2 + a^2)
        rigid = case.m_liquid - case.m_s
        assert math.hypot(fx + rigid * a, fz + rigid * G) \
            == pytest.approx(case.m_s * math.hypot(G, a), rel=1e-6)
    h, r = case.fill_height, case.tank.radius
    assert my == pytest.approx(-case.m_liquid * a * (h / 2 + r ** 2 / (4 * h)), rel=0.02)


@pytest.mark.parametrize('name', ['linear', 'pendulum', 'two_mode'])
def test_every_mode_of_the_mechanical_models_has_a_horizontal_force(case, name):
    """Dodge's modes and the pendulum are all (1, n) lateral modes: the x-coupled amplitude of
    their truth is the energy amplitude sqrt(2 E / k1), through a driven run."""
    model = make_fluid_model(name, case)
    run(model, 3.0, acceleration=lambda t: 0.3 * math.sin(case.omega0 * t))
    truth = model.truth()
    assert truth.amplitude > 0.01
    assert truth.amplitude_x_coupled == truth.amplitude
    assert truth.amplitude == pytest.approx(math.sqrt(2 * truth.energy / case.k), rel=1e-12)
