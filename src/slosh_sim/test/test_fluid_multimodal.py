"""Checks of the nonlinear multimodal fluid model against independent references:
SP-106 / Dodge closed forms, Tadjbakhsh & Keller's finite-depth standing-wave frequency,
hydrostatics, conservation of volume and energy, and the paper's pulse identification.

References are computed here from their closed forms, never taken from the model."""
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit, least_squares
from scipy.integrate import simpson
from scipy.signal import lsim
from scipy.special import jnp_zeros

from slosh_model.plant_case import load_case
from slosh_sim.fluid import FluidModelError as BaseFluidModelError, make_fluid_model
from slosh_sim.fluid_multimodal import (FluidModelError, MultimodalCylinder,
                                        MultimodalRectangular2D)

DT = 1e-3
CASES = ('600L', '1100L')


def dodge_lateral(case, count=2):
    """SP-106 / Dodge: omega_n^2 = g xi_n / R tanh(xi_n h / R),
    m_n / m_L = 2 tanh(xi_n h / R) / (xi_n (xi_n^2 - 1) h / R)."""
    R, h, g = case.tank.radius, case.fill_height, case.g
    xi = jnp_zeros(1, count)
    omega = np.sqrt(g * xi / R * np.tanh(xi * h / R))
    mass = case.m_liquid * 2.0 * np.tanh(xi * h / R) / (xi * (xi ** 2 - 1.0) * h / R)
    return omega, mass


def run(model, accel, seconds):
    """Step like the rig does; returns times (step mid-points: force() is the step mean),
    the loads and the (1,1) wall coordinate."""
    n = int(round(seconds / DT))
    loads = np.empty((n, 3))
    wall = np.empty(n)
    for i in range(n):
        model.step(DT, accel(i * DT))
        loads[i] = model.force()
        wall[i] = model.beta[0]
    return (np.arange(n) + 0.5) * DT, loads, wall


def zero_crossing_frequency(signal, dt=DT):
    s = np.sign(signal)
    i = np.where((s[:-1] < 0) & (s[1:] >= 0))[0]
    t = (i + signal[i] / (signal[i] - signal[i + 1])) * dt
    return 2.0 * math.pi * (t.size - 1) / (t[-1] - t[0])


def free_frequency(model, wall_amplitude, seconds):
    model.reset(wall_amplitude * model.lam[0] / model.m1)
    return zero_crossing_frequency(run(model, lambda t: 0.0, seconds)[2])


def fitted_free_frequency(model, wall_amplitude, seconds):
    """Frequency of a least-squares sinusoid (plus offset) through the free (1,1) coordinate."""
    model.reset(wall_amplitude * model.lam[0] / model.m1)
    t, _, wall = run(model, lambda t: 0.0, seconds)
    t = t + 0.5 * DT                                 # beta is sampled at the step ends

    def sine(t, w, c, s, d):
        return c * np.cos(w * t) + s * np.sin(w * t) + d
    return curve_fit(sine, t, wall, p0=[model.omega1, wall_amplitude, 0.0, 0.0])[0][0]


# --- interface ---------------------------------------------------------------------------------

def test_registry_builds_it_and_rest_is_hydrostatic():
    case = load_case('600L')
    model = make_fluid_model('multimodal', case.truth())
    assert isinstance(model, MultimodalCylinder)
    fx, fz, my = model.force()
    assert fx == 0.0 and my == 0.0
    assert fz == pytest.approx(-case.m_liquid * case.g, rel=1e-12)
    model.step(DT, 0.0)
    assert model.force() == pytest.approx((0.0, -case.m_liquid * case.g, 0.0), abs=1e-9)
    truth = model.truth()
    assert (truth.displacement, truth.velocity, truth.amplitude, truth.energy) == (0, 0, 0, 0)


def test_bad_arguments_are_named():
    case = load_case('600L')
    model = MultimodalCylinder(case)
    with pytest.raises(FluidModelError, match='dt'):
        model.step(0.0, 1.0)
    with pytest.raises(BaseFluidModelError, match='acceleration'):
        model.step(DT, float('nan'))
    with pytest.raises(FluidModelError, match='depth'):
        MultimodalCylinder(radius=0.7, depth=-1.0)
    with pytest.raises(FluidModelError, match='integrator'):
        MultimodalCylinder(case, integrator='euler')


def test_reset_sets_the_first_mode_and_truth_follows_it():
    case = load_case('1100L')
    model = MultimodalCylinder(case)
    model.reset(displacement=0.02, velocity=0.0)
    truth = model.truth()
    assert truth.displacement == pytest.approx(0.02, rel=1e-12)
    # small-amplitude energy of the equivalent spring: k1 Delta^2 / 2 with Dodge's k1
    omega, mass = dodge_lateral(case, 1)
    assert truth.energy == pytest.approx(0.5 * mass[0] * omega[0] ** 2 * 0.02 ** 2, rel=2e-3)
    assert truth.amplitude == pytest.approx(math.sqrt(2 * truth.energy / case.k), rel=1e-12)
    # wave angle = atan(wall height / R), wall height of the (1,1) mode = m1 Delta / (rho int x f)
    eta = float(model.wall_elevation(0.0))
    assert truth.wave_angle == pytest.approx(math.atan(eta / case.tank.radius), rel=1e-9)


def test_static_tilt_under_constant_acceleration():
    """Heavily damped, constant a: the surface settles to the plane zeta = -a x / g (to the
    modes kept); hydrostatics of the tilted liquid: Fx = -m a, Fz = -m g,
    My = -m a (R^2 / (4 h) + h / 2) (centre of mass shifted by -a R^2 / (4 g h))."""
    case = load_case('600L')
    R, h, m, g = case.tank.radius, case.fill_height, case.m_liquid, case.g
    model = MultimodalCylinder(case, zeta=0.5)
    a = 0.05
    run(model, lambda t: a, 8.0)
    fx, fz, my = model.force()
    assert fx == pytest.approx(-m * a, rel=1e-4)
    assert fz == pytest.approx(-m * g, rel=1e-5)
    assert my == pytest.approx(-m * a * (R ** 2 / (4 * h) + h / 2), rel=0.01)


def test_planar_default_equals_the_3d_model_under_x_excitation():
    """The sin members (3-D modes) stay at round-off under x forcing: same loads to 1e-9."""
    case = load_case('1100L')
    planar, full = MultimodalCylinder(case), MultimodalCylinder(case, planar=False)
    assert len(planar.modes) == 7 and len(full.modes) == 12
    accel = lambda t: 1.5 if t < 1.5 else 0.0          # noqa: E731
    _, f_planar, _ = run(planar, accel, 2.5)
    _, f_full, _ = run(full, accel, 2.5)
    assert np.max(np.abs(f_full - f_planar)) < 1e-9 * np.max(np.abs(f_planar))
    sin_members = [i for i, md in enumerate(full.modes) if md.kind == 's']
    assert np.max(np.abs(full.beta[sin_members])) < 1e-12


# --- small amplitude: SP-106 / Dodge -------------------------------------------------------------

@pytest.mark.parametrize('name', CASES)
def test_first_mode_frequency_and_mass_from_the_force_response(name):
    """A half-period pulse of 0.01 m/s^2; the free force after it is fitted with two sinusoids
    (frequencies free). An undamped oscillator hit by a pulse a0 of length T keeps a force
    amplitude m1 a0 2 |sin(omega1 T / 2)|: that gives the slosh mass."""
    case = load_case(name)
    omega, mass = dodge_lateral(case)
    model = MultimodalCylinder(case, zeta=0.0)
    a0, tp = 0.01, math.pi / omega[0]
    t, loads, _ = run(model, lambda t: a0 if t < tp else 0.0, tp + 8.0)
    free = t > tp + 0.01
    tt, fx = t[free] - tp, loads[free, 0]
    spectrum = np.abs(np.fft.rfft(fx))
    w_guess = 2 * math.pi * np.fft.rfftfreq(fx.size, DT)[np.argmax(spectrum)]

    def two_modes(t, w1, c1, s1, w2, c2, s2):
        return (c1 * np.cos(w1 * t) + s1 * np.sin(w1 * t) + c2 * np.cos(w2 * t)
                + s2 * np.sin(w2 * t))
    p, _ = curve_fit(two_modes, tt, fx, p0=[w_guess, fx.max(), 0.0, 2 * w_guess, 0.1, 0.0])
    w1, m1 = p[0], math.hypot(p[1], p[2]) / (2 * a0 * abs(math.sin(p[0] * tp / 2)))
    assert w1 == pytest.approx(omega[0], rel=0.02)
    assert m1 == pytest.approx(mass[0], rel=0.05)


def test_follows_the_spring_constant_of_the_simulated_truth():
    """case.truth() has k 8 % below Dodge (same slosh mass): the free oscillation's frequency is
    sqrt(k_truth / m_s), and the static loads keep the true gravity."""
    truth = load_case('600L').truth()
    model = MultimodalCylinder(truth, zeta=0.0)
    assert free_frequency(model, 0.002, 6.0) == pytest.approx(math.sqrt(truth.k / truth.m_s),
                                                               rel=1e-3)
    model.reset()
    model.step(DT, 0.0)
    assert model.force()[1] == pytest.approx(-truth.m_liquid * truth.g, rel=1e-12)


# --- large amplitude -----------------------------------------------------------------------------

@pytest.mark.parametrize('name', CASES)
def test_first_mode_softens_with_amplitude(name):
    """Free planar sloshing: the period grows with the wall amplitude at both fills (both lie
    above the cylinder's critical depth, docs/fluid_cfd.md)."""
    model = MultimodalCylinder(load_case(name), zeta=0.0)
    f = [free_frequency(model, amp, 10.0) for amp in (0.005, 0.07, 0.14)]
    assert f[0] == pytest.approx(model.omega1, rel=1e-4)
    assert f[1] < f[0] * (1 - 5e-4)
    assert f[2] < f[1] * (1 - 2e-3)


@pytest.mark.parametrize('depth_ratio', (0.25, 1.0))
def test_nonlinear_frequency_matches_tadjbakhsh_keller_in_two_dimensions(depth_ratio):
    """The same multimodal machinery with the 2-D basis of a rectangular tank reproduces the
    third-order standing-wave frequency of Tadjbakhsh & Keller (J. Fluid Mech. 8, 1960):
    omega / omega0 = 1 + (k a)^2 (9 T^-4 - 12 T^-2 - 3 - 2 T^2) / 64, T = tanh(k h), which
    changes from hardening to softening at h/L = 0.3368. The integrator's own tiny frequency
    error is removed with a reference run at a negligible amplitude."""
    length = 1.0
    model = MultimodalRectangular2D(length=length, depth=depth_ratio * length, zeta=0.0,
                                    count=4)
    k = math.pi / length
    tanh = math.tanh(k * depth_ratio * length)
    coefficient = (9 / tanh ** 4 - 12 / tanh ** 2 - 3 - 2 * tanh ** 2) / 64
    eps = 0.04
    f0 = fitted_free_frequency(model, 1e-4 / k, 24.0)
    f = fitted_free_frequency(model, eps / k, 24.0)
    assert (f / f0 - 1) / eps ** 2 == pytest.approx(coefficient, abs=0.01)


def test_cylinder_changes_from_hardening_to_softening_near_the_critical_depth():
    """Published trend for the circular cylinder: planar first-mode waves harden in shallow
    liquid and soften above a critical depth h/R ~ 0.5 (docs/fluid_cfd.md)."""
    amp = 0.04 * 0.7
    shifts = {}
    for ratio in (0.4, 0.6):
        model = MultimodalCylinder(radius=0.7, depth=ratio * 0.7, zeta=0.0)
        shifts[ratio] = free_frequency(model, amp, 10.0) / free_frequency(model, 1e-4, 10.0) - 1
    assert shifts[0.4] > 2e-4 and shifts[0.6] < -1e-4


@pytest.mark.parametrize('name', CASES)
def test_second_mode_and_harmonics_show_after_a_strong_pulse(name):
    """1.5 s at 2 m/s^2, then 24 s free: the force spectrum has the (1,2) mode near Dodge's
    second frequency in Fx, and the second harmonic 2 omega1 in Fz (a linear model has none)."""
    case = load_case(name)
    omega, _ = dodge_lateral(case)
    model = MultimodalCylinder(case)
    t, loads, _ = run(model, lambda t: 2.0 if t < 1.5 else 0.0, 25.5)
    free = t > 1.5

    def spectrum(x):
        x = (x - x.mean()) * np.hanning(x.size)
        n = 8 * x.size
        return 2 * math.pi * np.fft.rfftfreq(n, DT), np.abs(np.fft.rfft(x, n))

    def peak(w, s, w0, rel):
        band = (w > w0 * (1 - rel)) & (w < w0 * (1 + rel))
        i = np.argmax(np.where(band, s, 0.0))
        return w[i], s[i]

    w, sx = spectrum(loads[free, 0])
    floor = np.median(sx[(w > 1.2 * omega[0]) & (w < 1.7 * omega[0])])
    w2, s2 = peak(w, sx, omega[1], 0.04)
    assert w2 == pytest.approx(omega[1], rel=0.02)
    assert s2 > 20 * floor
    w, sz = spectrum(loads[free, 1])
    w1, _ = peak(w, sx, omega[0], 0.04)
    wh, sh = peak(w, sz, 2 * w1, 0.04)
    assert wh == pytest.approx(2 * w1, rel=0.01)
    assert sh > 100 * np.median(sz[(w > 1.2 * omega[0]) & (w < 1.7 * omega[0])])


# --- the paper's identification test ------------------------------------------------------------

def design_model_force(params, t, accel):
    """Paper eqs. 1-3 with the tank acceleration prescribed: liquid force on the tank
    -m_r a + k Delta + c Delta', Delta'' = -(k Delta + c Delta') / m_s - a."""
    m_r, k, m_s, c = params
    a_mat = np.array([[0.0, 1.0], [-k / m_s, -c / m_s]])
    system = (a_mat, np.array([[0.0], [-1.0]]), np.array([[k, c]]), np.array([[-m_r]]))
    return lsim(system, accel, t)[1]


def test_paper_identification_pulse_600L():
    """1.5 s of constant acceleration (0.15 g); fit (m_r, k, m_s, c) of the design model to the
    force of the first three cycles, starting from Dodge: it follows within 10 % of the peak
    force there, and the phase drifts apart later (paper, section System Identification)."""
    case = load_case('600L')
    model = MultimodalCylinder(case)
    a0, period = 1.5, case.period
    seconds = 12 * period
    t, loads, _ = run(model, lambda t: a0 if t < 1.5 else 0.0, seconds)
    grid = np.arange(t.size) * DT                   # accel held over [grid_i, grid_i + DT)
    accel = np.where(grid < 1.5, a0, 0.0)
    fx = loads[:, 0]
    first = int(3 * period / DT)
    start = np.array([case.m_liquid - case.m_s, case.k, case.m_s, case.c])
    fit = least_squares(lambda q: design_model_force(q * start, t[:first], accel[:first])
                        - fx[:first], np.ones(4), x_scale=np.ones(4))
    params = fit.x * start
    assert params[0] == pytest.approx(start[0], rel=0.10)      # Dodge within ~10 %, as the
    assert params[1] == pytest.approx(start[1], rel=0.10)      # paper found
    assert params[2] == pytest.approx(start[2], rel=0.10)
    design = design_model_force(params, t, accel)
    peak = np.max(np.abs(fx))
    assert np.max(np.abs(design - fx)[:first]) < 0.10 * peak

    def crossings(x):
        s = np.sign(x)
        i = np.where((s[:-1] < 0) & (s[1:] >= 0))[0]
        return t[i] + DT * (-x[i]) / (x[i + 1] - x[i])
    after = t > 1.6
    z_model, z_design = crossings(fx[after]), crossings(design[after])
    n = min(z_model.size, z_design.size)
    phase = np.abs(z_model[:n] - z_design[:n]) / period * 360.0
    assert phase[-1] > 10.0 and phase[-1] > 3 * phase[0]


# --- conservation ------------------------------------------------------------------------------

def test_volume_is_conserved_on_an_independent_grid():
    """Strong pulse; the elevation integrated on a polar grid unrelated to the model's own
    quadrature (Simpson in r with 201 points, 61 angles) stays zero to 1e-6 of the volume."""
    case = load_case('600L')
    R = case.tank.radius
    model = MultimodalCylinder(case)
    r = np.linspace(0.0, R, 201)
    th = np.linspace(0.0, 2 * np.pi, 61, endpoint=False)
    rr, tt = np.meshgrid(r, th, indexing='ij')
    worst = 0.0
    for i in range(2500):
        model.step(DT, 2.0 if i < 1500 else 0.0)
        if i % 500 == 499:
            zeta = model.elevation(rr, tt)
            volume = simpson(zeta.mean(axis=1) * 2 * np.pi * r, x=r)
            worst = max(worst, abs(volume) / case.volume)
    assert model.max_wall_elevation > 0.1             # a strong wave, not a ripple
    assert worst < 1e-6


def test_energy_conserved_without_forcing_and_damping_for_60_s():
    case = load_case('1100L')
    model = MultimodalCylinder(case, zeta=0.0, planar=False)       # the full 3-D mode set
    model.reset(displacement=0.1 * model.lam[0] / model.m1)      # 0.1 m at the wall
    e0 = model.energy()
    energies = []
    for i in range(60000):
        model.step(DT, 0.0)
        if i % 500 == 0:
            energies.append(model.energy())
    drift = (max(energies) - min(energies)) / e0
    assert drift < 0.01


def test_damping_takes_energy_at_the_first_mode_rate():
    """Linear damping ratio zeta: the energy of a small free oscillation decays as
    exp(-2 zeta omega1 t)."""
    case = load_case('600L')
    model = MultimodalCylinder(case, zeta=0.01)
    model.reset(displacement=0.005)
    e0 = model.energy()
    seconds = 10 * case.period
    run(model, lambda t: 0.0, seconds)
    expected = math.exp(-2 * 0.01 * model.omega1 * seconds)
    assert model.energy() / e0 == pytest.approx(expected, rel=0.02)


def test_x_coupled_amplitude_is_the_m1_family_and_the_rest_fills_quadratically():
    """The modes with lambda = rho int x f dA != 0 are the cos-type m = 1 family (int cos(m
    theta) cos(theta) d theta = 0 for m != 1, int sin(theta) cos(theta) d theta = 0); x motion
    drives only them at first order (the model in 3-D: the y-modes stay out too), the other
    modes fill through the quadratic coupling, so at twice the excitation their share of the
    amplitude doubles. The mode energies add up to the model's energy."""
    case = load_case('600L')
    model = MultimodalCylinder(case, zeta=0.0, planar=False)
    assert model.x_coupled.tolist() == [1.0 if (md.m, md.kind) == (1, 'c') else 0.0
                                        for md in model.modes]
    assert 0 < model.x_coupled.sum() < len(model.modes)
    model.reset(displacement=0.03)              # the (1, 1) mode alone: nothing left out
    truth = model.truth()
    assert truth.amplitude_x_coupled == truth.amplitude
    shares = []
    w1 = model.omega1
    for accel in (0.02, 0.04):
        model.reset()
        run(model, lambda t, a=accel: a * math.sin(w1 * t), 4 * case.period)
        truth = model.truth()
        assert float(np.sum(model.mode_energies())) == pytest.approx(truth.energy, rel=1e-12)
        assert 0 < truth.amplitude_x_coupled < truth.amplitude
        shares.append(math.sqrt(truth.amplitude ** 2 - truth.amplitude_x_coupled ** 2)
                      / truth.amplitude)
    assert 0 < shares[0] < 0.1
    assert shares[1] / shares[0] == pytest.approx(2.0, rel=0.05)


def test_the_vector_batch_counts_the_same_x_coupled_amplitude_as_the_scalar_model():
    """The graph's /sim/truth (scalar model) and verify (vector batch kernel) judge by the same
    amplitude: the two implementations agree step for step in free slosh."""
    from slosh_sim.batch_vector import _MultimodalVec
    case = load_case('600L')
    dt, steps = 1e-3, 3000
    scalar = make_fluid_model('multimodal', case)
    scalar.reset(displacement=0.08, velocity=0.0)
    vec = _MultimodalVec([case], np.array([0.08]), dt, 'x_coupled')
    out = np.zeros((5, steps, 1))
    vec.block(np.zeros((steps, 1)), np.ones(1, dtype=bool), np.arange(1), out)
    ref = []
    for _ in range(steps):
        scalar.step(dt, 0.0)
        ref.append((scalar.truth().amplitude, scalar.truth().amplitude_x_coupled))
    ref = np.array(ref)
    assert out[3, :, 0] == pytest.approx(ref[:, 0], rel=1e-8)
    assert out[4, :, 0] == pytest.approx(ref[:, 1], rel=1e-8)
    assert ref[-1, 1] < ref[-1, 0]
