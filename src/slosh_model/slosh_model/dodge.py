"""Equivalent mechanical models of lateral sloshing after NASA SP-106 / Dodge (2000).

Upright circular cylinder with flat bottom and rectangular tank, liquid depth h, small
amplitudes, translation along x. For each mode n: natural frequency, slosh mass, height of the
slosh mass above the bottom; plus a viscous damping estimate for a smooth wall.

References
- F. T. Dodge, "The New Dynamic Behavior of Liquids in Moving Containers", SwRI, 2000
  (update of NASA SP-106, 1966), ch. 3: omega_n^2 = g xi_n / R tanh(xi_n h / R) and
  m_n / m_L = 2 tanh(xi_n h / R) / (xi_n (xi_n^2 - 1) h / R), xi_n the roots of J1'(xi) = 0.
- Rectangular tank (length L along x): omega_n^2 = g k_n tanh(k_n h), k_n = (2n - 1) pi / L,
  m_n / m_L = 8 tanh(k_n h) / ((2n - 1)^3 pi^3 h / L).
- Slosh-mass heights: convective heights without the bottom-pressure contribution
  (Veletsos & Yang; Eurocode 8-4): H_n = h (1 - tanh(x/2) / x), x = xi_n h / R.
- Damping of a smooth-wall cylinder (Stephens et al. 1962, Mikishev & Dorozhkin, as quoted in
  SP-106 ch. 4): zeta = 0.79 Ga^-1/2 [1 + 0.318 / sinh(1.84 h/R) (1 + (1 - h/R) / cosh(1.84 h/R))],
  Ga = sqrt(g R^3) / nu.
"""
from dataclasses import dataclass
import math

from scipy.special import jnp_zeros

G0 = 9.80665          # m/s^2, standard gravity
NU_WATER = 1.0e-6     # m^2/s, kinematic viscosity of water at 20 C


@dataclass(frozen=True)
class ModeProperties:
    n: int
    omega: float      # rad/s
    mass: float       # kg
    height: float     # m, of the slosh mass above the tank bottom

    @property
    def k(self):
        """Spring constant of the equivalent spring-mass, N/m."""
        return self.mass * self.omega ** 2


def cylinder_roots(count):
    """First roots xi_n of J1'(xi) = 0 (1.8412, 5.3314, 8.5363, ...)."""
    return [float(x) for x in jnp_zeros(1, count)]


def cylinder_fill_height(radius, volume):
    return volume / (math.pi * radius ** 2)


def cylinder_modes(radius, depth, liquid_mass, count=3, g=G0):
    """Lateral slosh modes of an upright cylinder (Dodge 2000, ch. 3)."""
    _check_positive(radius=radius, depth=depth, liquid_mass=liquid_mass, g=g)
    modes = []
    for n, xi in enumerate(cylinder_roots(count), start=1):
        x = xi * depth / radius
        omega = math.sqrt(g * xi / radius * math.tanh(x))
        mass = liquid_mass * 2.0 * math.tanh(x) / (xi * (xi ** 2 - 1.0) * depth / radius)
        height = depth * (1.0 - math.tanh(x / 2.0) / x)
        modes.append(ModeProperties(n, omega, mass, height))
    return modes


def rectangular_modes(length, depth, liquid_mass, count=3, g=G0):
    """Lateral slosh modes of a rectangular tank, excitation along its length (Dodge 2000,
    ch. 3)."""
    _check_positive(length=length, depth=depth, liquid_mass=liquid_mass, g=g)
    modes = []
    for n in range(1, count + 1):
        kn = (2 * n - 1) * math.pi / length
        x = kn * depth
        omega = math.sqrt(g * kn * math.tanh(x))
        mass = liquid_mass * 8.0 * math.tanh(x) / (x * ((2 * n - 1) * math.pi) ** 2)
        height = depth * (1.0 - math.tanh(x / 2.0) / x)
        modes.append(ModeProperties(n, omega, mass, height))
    return modes


def cylinder_damping_ratio(radius, depth, nu=NU_WATER, g=G0):
    """Viscous damping ratio of the first mode for a smooth-wall cylinder (SP-106 ch. 4)."""
    _check_positive(radius=radius, depth=depth, nu=nu, g=g)
    galileo = math.sqrt(g * radius ** 3) / nu
    r = depth / radius
    return 0.79 / math.sqrt(galileo) * (
        1.0 + 0.318 / math.sinh(1.84 * r) * (1.0 + (1.0 - r) / math.cosh(1.84 * r)))


def rectangular_damping_ratio(length, depth, nu=NU_WATER, g=G0):
    """Rough estimate for a rectangular tank: the cylinder correlation at the half length."""
    return cylinder_damping_ratio(length / 2.0, depth, nu, g)


def _check_positive(**values):
    for name, value in values.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f'{name} must be a positive finite number, got {value!r}')
