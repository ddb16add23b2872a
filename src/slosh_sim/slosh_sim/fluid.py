"""Fluid models of the rig simulator: the liquid in the tank under the tank's x acceleration.

Every model follows the interface of ``docs/architecture.md`` ("Fluid model interface")::

    model = make_fluid_model(name, case)      # name in FLUID_MODELS
    model.reset(displacement=0.0, velocity=0.0)   # first-mode initial condition (m, m/s)
    model.step(dt, tank_acceleration)         # advance dt with the tank's x acceleration held
    model.force()                             # (Fx, Fz, My) the whole liquid exerts on the tank
    model.truth()                             # FluidTruth

Models here (equivalent mechanical models after Dodge / NASA SP-106, parameters from the case):

- ``linear``: the paper's design model, eqs. 1-3, first mode: slosh mass ``m_1`` on a spring
  ``k_1`` and damper ``c_1`` at height ``H_1``; the rest of the liquid ``m_0 = m_L - m_1`` moves
  with the tank. Exact discretisation of the linear ODE for an acceleration held over ``dt``
  (``scipy.linalg.expm`` once per distinct ``dt``).
- ``pendulum``: the nonlinear pendulum of length ``L = g / omega_1^2`` with mass ``m_1`` whose
  pivot is fixed to the tank at ``H_1 + L`` (so the mass hangs at ``H_1`` at rest); equals
  ``linear`` at small amplitude, softens at large amplitude. Fixed-step RK4 (see ``_rk4``).
- ``two_mode``: the first two Dodge modes, linear, exact discretisation.

Forces and moments of the point-mass models come from one formula: each point mass ``m_i`` at
``r_i`` (relative to the tank bottom centre, x along the control axis, z up) with inertial
acceleration ``a_i`` pushes on the tank with ``F_i = m_i (g_vec - a_i)`` and, about the bottom
centre, ``M_i = r_i x F_i`` (``My = z Fx - x Fz``). This holds for the rail-guided spring mass and
for the hinged pendulum (the rod and hinge torque carry no moment about the mass point beyond what
``r_i x F_i`` accounts for). The rigid part ``m_0`` sits at the height ``H_0`` that puts the
liquid's centre of mass at rest at half the fill height. So for ``linear``
``Fx = -m_0 a + k Delta + c Delta'``, ``Fz = -m_L g``,
``My = -m_0 H_0 a + H_1 (k Delta + c Delta') + m_1 g Delta``.

Slosh energy is taken in the tank frame: kinetic energy of the motion relative to the tank plus
potential energy (spring or pendulum height), zero at rest; ``amplitude = sqrt(2 E / case.k)``.

Wave angle (first mode): for a linear mode, the lateral momentum of the liquid relative to the
tank is ``m_n Delta_n'`` in the mechanical model and ``rho d/dt int x eta_n dA`` for the real
surface (only the surface moves volume laterally), so ``m_n Delta_n = rho int x eta_n dA`` (Dodge's
masses are built to reproduce the lateral force, i.e. exactly this momentum). With the mode
shapes ``eta = A J1(xi_n r/R) cos(phi)`` (cylinder) and ``eta = A sin(k_n x)`` (rectangular,
``k_n = (2n-1) pi / L``) this gives the wall wave height

    cylinder:     eta_wall = m_n xi_n J1(xi_n) / (rho pi R^3 J2(xi_n)) * Delta_n
    rectangular:  eta_wall = m_n k_n^2 / (2 rho W) * Delta_n          (|eta| at x = +-L/2)

(using ``int_0^x u^2 J1(u) du = x^2 J2(x)``). The radial slope of the mode at the wall itself is
zero (``J1'(xi_n) = 0``; ``cos(k_n L/2) = 0``), so the wave angle is the mean slope from the
centre to the wall crest, ``atan(eta_wall / R)`` (``R`` or ``L/2``). For the pendulum it is
evaluated with the slosh mass's horizontal displacement ``L sin(theta)``, so all models agree at
small amplitude (the pendulum angle itself, the quasi-static tilt of a plane surface, is about
1/0.84 of the first-mode wave angle for the cylinder; it is available as ``pendulum_angle``).

Other fluid models (e.g. the nonlinear multimodal model, ``fluid_multimodal``) register lazily in
``FLUID_MODELS`` as ``'module:function'``; the function is called as ``function(case)`` and
returns an object with the interface above.
"""
from dataclasses import dataclass
import importlib
import importlib.util
import math

import numpy as np
from scipy.linalg import expm
from scipy.special import jv

from slosh_model import dodge


@dataclass(slots=True)
class FluidTruth:           # a snapshot (not frozen: built at 1 kHz, a frozen one builds slower)
    displacement: float     # m, first-mode slosh mass relative to the tank (Delta)
    velocity: float         # m/s, d/dt Delta
    amplitude: float        # m, energy-equivalent first-mode amplitude sqrt(2 E / k1)
    wave_angle: float       # rad, first-mode mean free-surface slope centre -> wall
    energy: float           # J, slosh energy in the tank frame (kinetic relative + potential)
    # m, the same of the modes with a horizontal force alone (the ones the platform's x motion
    # drives and the load cells see); = amplitude for a model that has no other modes
    amplitude_x_coupled: float


class FluidModelError(ValueError):
    """Unknown fluid model or a bad argument to one (the message names the problem)."""


# --- geometry helpers -----------------------------------------------------------------------

def tank_half_width(case):
    """Distance from the tank axis to the wall along x: R (cylinder) or L/2 (rectangular)."""
    tank = case.tank
    return tank.radius if tank.kind == 'cylinder' else tank.length / 2.0


def wall_wave_height_per_displacement(case, mode_index=0):
    """eta_wall / Delta_n for mode n = mode_index + 1 (momentum equivalence, module docstring)."""
    mode = case.modes[mode_index]
    n = mode_index + 1
    tank = case.tank
    if tank.kind == 'cylinder':
        xi = dodge.cylinder_roots(n)[-1]
        return mode.mass * xi * jv(1, xi) / (case.rho * math.pi * tank.radius ** 3 * jv(2, xi))
    kn = (2 * n - 1) * math.pi / tank.length
    return mode.mass * kn ** 2 / (2.0 * case.rho * tank.width)


def rigid_liquid_height(case, slosh_modes):
    """Height H_0 of the rigidly moving liquid m_0 = m_L - sum m_n that puts the liquid's
    centre of mass at rest at fill_height / 2."""
    m0 = case.m_liquid - sum(md.mass for md in slosh_modes)
    if m0 <= 0:
        raise FluidModelError(f'case {case.name}: slosh masses exceed the liquid mass')
    return (case.m_liquid * case.fill_height / 2.0
            - sum(md.mass * md.height for md in slosh_modes)) / m0


def _finite(name, value):
    value = float(value)
    if not math.isfinite(value):
        raise FluidModelError(f'{name} must be finite, got {value!r}')
    return value


def _check_dt(dt):
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise FluidModelError(f'dt must be positive and finite, got {dt!r}')
    return dt


# --- linear modes (linear, two_mode) --------------------------------------------------------

class LinearModes:
    """The first ``n_modes`` Dodge modes as independent linear spring-mass-dampers.

    State per mode: Delta_n (m), Delta_n' (m/s); ``m_n Delta_n'' = -k_n Delta_n - c_n Delta_n'
    - m_n a`` (eq. 1 of the paper written relative to the tank, with a = x_h''). Each mode is
    advanced with its exact zero-order-hold discretisation (``expm`` of the augmented 3x3 matrix,
    once per distinct dt), in plain floats (it runs at 1 kHz in the rig's loop)."""

    def __init__(self, case, n_modes=1, name='linear'):
        if not 1 <= n_modes <= len(case.modes):
            raise FluidModelError(f'{name}: case {case.name} has {len(case.modes)} modes, '
                                  f'asked for {n_modes}')
        self.name = name
        self.case = case
        self.modes = tuple(case.modes[:n_modes])
        self.n = n_modes
        self.g = case.g
        self.m_liquid = case.m_liquid
        self.m_rigid = case.m_liquid - sum(md.mass for md in self.modes)
        self.h_rigid = rigid_liquid_height(case, self.modes)
        self._params = tuple((md.mass, md.k, md.c, md.height) for md in self.modes)
        self._eta_per_delta = wall_wave_height_per_displacement(case, 0)
        self._half_width = tank_half_width(case)
        self._discrete = {}
        self.state = [0.0] * (2 * self.n)
        self.acceleration = 0.0

    def _discretisation(self, dt):
        key = round(dt, 15)
        found = self._discrete.get(key)
        if found is None:
            found = []
            for md in self.modes:
                aug = np.array([[0.0, 1.0, 0.0],
                                [-md.k / md.mass, -md.c / md.mass, -1.0],
                                [0.0, 0.0, 0.0]]) * dt
                phi = expm(aug)
                found.append(tuple(float(v) for v in phi[:2, :].ravel()))
            found = tuple(found)
            if len(self._discrete) > 16:
                self._discrete.clear()
            self._discrete[key] = found
        return found

    def reset(self, displacement=0.0, velocity=0.0):
        self.state = [0.0] * (2 * self.n)
        self.state[0] = _finite('displacement', displacement)
        self.state[1] = _finite('velocity', velocity)
        self.acceleration = 0.0

    def step(self, dt, tank_acceleration):
        dt = _check_dt(dt)
        acc = _finite('tank_acceleration', tank_acceleration)
        state = self.state
        for i, (a00, a01, b0, a10, a11, b1) in enumerate(self._discretisation(dt)):
            d, v = state[2 * i], state[2 * i + 1]
            state[2 * i] = a00 * d + a01 * v + b0 * acc
            state[2 * i + 1] = a10 * d + a11 * v + b1 * acc
        self.acceleration = acc

    @property
    def displacements(self):
        return np.array(self.state[0::2])

    @property
    def velocities(self):
        return np.array(self.state[1::2])

    def slosh_momentum(self):
        """Momentum of the liquid relative to the tank, kg m/s."""
        return sum(p[0] * self.state[2 * i + 1] for i, p in enumerate(self._params))

    def force(self):
        a = self.acceleration
        g = self.g
        fx = -self.m_rigid * a
        my = -self.m_rigid * self.h_rigid * a
        state = self.state
        for i, (mass, k, c, height) in enumerate(self._params):
            d, v = state[2 * i], state[2 * i + 1]
            spring = k * d + c * v                        # force of the slosh mass on the tank
            fx += spring
            my += height * spring + g * mass * d
        return (fx, -self.m_liquid * g, my)

    def energy(self):
        state = self.state
        return sum(0.5 * mass * state[2 * i + 1] ** 2 + 0.5 * k * state[2 * i] ** 2
                   for i, (mass, k, _, _) in enumerate(self._params))

    def truth(self):
        energy = self.energy()
        d1, v1 = self.state[0], self.state[1]
        amplitude = math.sqrt(2.0 * energy / self.case.k)
        return FluidTruth(
            displacement=d1, velocity=v1, amplitude=amplitude,
            wave_angle=math.atan(self._eta_per_delta * d1 / self._half_width),
            energy=energy, amplitude_x_coupled=amplitude)   # Dodge's modes: all (1, n)


# --- nonlinear pendulum -----------------------------------------------------------------------

class Pendulum:
    """Nonlinear pendulum (first mode): mass m_1, length L = g / omega_1^2, pivot on the tank at
    height H_1 + L; angle theta from the vertical, positive with the mass towards +x.

    ``theta'' = -(g/L) sin(theta) - (a/L) cos(theta) - (c_1/m_1) theta'`` (hinge damping
    ``c_1 L^2``, which is the linear model's ``c_1`` at small amplitude)."""

    def __init__(self, case, substeps=1, name='pendulum'):
        self.name = name
        self.case = case
        mode = case.modes[0]
        self.mode = mode
        self.g = case.g
        self.m = mode.mass
        self.length = case.g / mode.omega ** 2
        self.height = mode.height
        self.damping = mode.c / mode.mass             # 1/s
        self.m_liquid = case.m_liquid
        self.m_rigid = case.m_liquid - mode.mass
        self.h_rigid = rigid_liquid_height(case, (mode,))
        self.substeps = int(substeps)
        self._eta_per_delta = wall_wave_height_per_displacement(case, 0)
        self._half_width = tank_half_width(case)
        self.theta = 0.0
        self.omega = 0.0
        self.acceleration = 0.0

    def reset(self, displacement=0.0, velocity=0.0):
        displacement = _finite('displacement', displacement)
        velocity = _finite('velocity', velocity)
        if abs(displacement) >= self.length:
            raise FluidModelError(f'pendulum: displacement {displacement} m is beyond the '
                                  f'pendulum length {self.length:.4f} m')
        self.theta = math.asin(displacement / self.length)
        self.omega = velocity / (self.length * math.cos(self.theta))
        self.acceleration = 0.0

    def _theta_ddot(self, theta, omega, acc):
        return (-(self.g * math.sin(theta) + acc * math.cos(theta)) / self.length
                - self.damping * omega)

    def step(self, dt, tank_acceleration):
        dt = _check_dt(dt)
        acc = _finite('tank_acceleration', tank_acceleration)
        h = dt / self.substeps
        theta, omega = self.theta, self.omega
        for _ in range(self.substeps):
            theta, omega = _rk4(self._theta_ddot, theta, omega, acc, h)
        self.theta, self.omega = theta, omega
        self.acceleration = acc

    @property
    def pendulum_angle(self):
        return self.theta

    def force(self):
        th, om, a = self.theta, self.omega, self.acceleration
        s, c = math.sin(th), math.cos(th)
        al = self._theta_ddot(th, om, a)
        ln = self.length
        x = ln * s
        z = self.height + ln * (1.0 - c)
        ax = a + ln * (al * c - om * om * s)          # inertial acceleration of the mass
        az = ln * (al * s + om * om * c)
        fx_s = -self.m * ax
        fz_s = -self.m * (self.g + az)
        fx = -self.m_rigid * a + fx_s
        fz = -self.m_rigid * self.g + fz_s
        my = -self.m_rigid * self.h_rigid * a + (z * fx_s - x * fz_s)
        return (fx, fz, my)

    def slosh_momentum(self):
        return self.m * self.length * math.cos(self.theta) * self.omega

    def energy(self):
        ln = self.length
        return (0.5 * self.m * (ln * self.omega) ** 2
                + self.m * self.g * ln * (1.0 - math.cos(self.theta)))

    def truth(self):
        energy = self.energy()
        d = self.length * math.sin(self.theta)
        amplitude = math.sqrt(2.0 * energy / self.case.k)
        return FluidTruth(
            displacement=d, velocity=self.length * math.cos(self.theta) * self.omega,
            amplitude=amplitude,
            wave_angle=math.atan(self._eta_per_delta * d / self._half_width),
            energy=energy, amplitude_x_coupled=amplitude)


def _rk4(theta_ddot, theta, omega, acc, h):
    """One classical Runge-Kutta step of theta'' = f(theta, theta', acc). Written out because it
    runs once per 1 ms step inside the real-time loop, where scipy's solve_ivp costs about as
    much as the step's whole budget and has no fixed-step method."""
    k1t, k1w = omega, theta_ddot(theta, omega, acc)
    k2t, k2w = omega + 0.5 * h * k1w, theta_ddot(theta + 0.5 * h * k1t, omega + 0.5 * h * k1w, acc)
    k3t, k3w = omega + 0.5 * h * k2w, theta_ddot(theta + 0.5 * h * k2t, omega + 0.5 * h * k2w, acc)
    k4t, k4w = omega + h * k3w, theta_ddot(theta + h * k3t, omega + h * k3w, acc)
    return (theta + h / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t),
            omega + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w))


# --- registry -------------------------------------------------------------------------------

def _linear(case):
    return LinearModes(case, 1, 'linear')


def _two_mode(case):
    return LinearModes(case, 2, 'two_mode')


def _pendulum(case):
    return Pendulum(case, 1, 'pendulum')


# name -> factory(case), or 'module:function' imported on first use (models of other authors)
FLUID_MODELS = {
    'linear': _linear,
    'pendulum': _pendulum,
    'two_mode': _two_mode,
    'multimodal': 'slosh_sim.fluid_multimodal:make_multimodal',   # nonlinear multimodal
}
# optional: interFoam in lockstep, needs ./bench setup --cfd (else a FluidModelError naming it)
FLUID_MODELS['openfoam'] = 'slosh_sim.fluid_openfoam:make_openfoam'


def available_fluid_models():
    """Names in FLUID_MODELS whose implementation is importable here."""
    names = []
    for name, spec in FLUID_MODELS.items():
        if callable(spec) or importlib.util.find_spec(spec.split(':')[0]) is not None:
            names.append(name)
    return names


def make_fluid_model(name, case):
    """A fresh fluid model ``name`` (a key of FLUID_MODELS) for the plant case ``case``."""
    spec = FLUID_MODELS.get(name)
    if spec is None:
        raise FluidModelError(f'unknown fluid model {name!r}; known: {", ".join(FLUID_MODELS)}')
    if not callable(spec):
        module_name, func_name = spec.split(':')
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            raise FluidModelError(f'fluid model {name!r} needs module {module_name}, which is not '
                                  f'available ({err}); available: '
                                  f'{", ".join(available_fluid_models())}') from None
        spec = getattr(module, func_name, None)
        if spec is None:
            raise FluidModelError(f'fluid model {name!r}: {module_name} has no {func_name}()')
    return spec(case)
