"""Plant cases: a tank, a fill volume and the rig, turned into the paper's design-model parameters.

A case file (YAML, ``cases/<name>.yaml``) states only what one can measure or look up: tank
geometry, water volume, the structural mass above the load cells, the rig's nominal actuation
chain, uncertainty ranges and how far the simulated truth is from nominal. Slosh masses,
frequencies, spring constants and damping follow from Dodge's formulas (``dodge``).
"""
from dataclasses import dataclass, field, replace
import math
from pathlib import Path

import numpy as np
import yaml

from slosh_model import dodge

CASE_DIR = Path(__file__).resolve().parent / 'cases'


class CaseError(ValueError):
    """A case file is missing, malformed or physically meaningless."""


@dataclass(frozen=True)
class Tank:
    kind: str                 # 'cylinder' or 'rectangular'
    height: float             # m, inner height
    radius: float = 0.0       # m, cylinder
    length: float = 0.0       # m, rectangular, along x (the control axis)
    width: float = 0.0        # m, rectangular

    @property
    def base_area(self):
        if self.kind == 'cylinder':
            return math.pi * self.radius ** 2
        return self.length * self.width


@dataclass(frozen=True)
class SloshMode:
    n: int
    omega: float              # rad/s
    mass: float               # kg
    zeta: float               # damping ratio
    height: float             # m, slosh mass above the tank bottom

    @property
    def k(self):
        return self.mass * self.omega ** 2

    @property
    def c(self):
        return 2.0 * self.zeta * math.sqrt(self.k * self.mass)


@dataclass(frozen=True)
class Rig:
    drive_bandwidth_hz: float    # first-order low-pass of the hexapod drive
    drive_delay_s: float         # pure delay of the drive chain
    sensor_bandwidth_hz: float   # first-order low-pass of the force measurement


@dataclass(frozen=True)
class PlantCase:
    name: str
    description: str
    tank: Tank
    volume: float             # m^3 of water
    rho: float                # kg/m^3
    g: float                  # m/s^2
    m_structure: float        # kg above the load cells without water
    modes: tuple              # SloshMode, n = 1, 2, 3
    rig: Rig
    uncertainty: dict = field(default_factory=dict)
    truth_deviation: dict = field(default_factory=dict)
    m_r_factor: float = 1.0   # applied by scaled(m_r=...)
    source: str = ''

    # --- derived quantities -------------------------------------------------------------------
    @property
    def fill_height(self):
        return self.volume / self.tank.base_area

    @property
    def m_liquid(self):
        return self.rho * self.volume

    @property
    def mode1(self):
        return self.modes[0]

    @property
    def m_s(self):
        return self.mode1.mass

    @property
    def k(self):
        return self.mode1.k

    @property
    def c(self):
        return self.mode1.c

    @property
    def omega0(self):
        return self.mode1.omega

    @property
    def zeta(self):
        return self.mode1.zeta

    @property
    def period(self):
        return 2.0 * math.pi / self.omega0

    @property
    def m_r(self):
        """Rigidly moving mass of the single-mode design model (paper: m_hex + m_rigid_prop)."""
        return (self.m_structure + self.m_liquid - self.m_s) * self.m_r_factor

    # --- variants -----------------------------------------------------------------------------
    def scaled(self, k=1.0, m_s=1.0, m_r=1.0, zeta=1.0, drive_delay_s=None):
        """A perturbed copy: relative factors on k, m_s, m_r, zeta (all modes); absolute delay."""
        for name, value in (('k', k), ('m_s', m_s), ('m_r', m_r), ('zeta', zeta)):
            if not (math.isfinite(value) and value > 0):
                raise CaseError(f'scale factor {name} must be positive and finite, got {value!r}')
        modes = tuple(replace(md, mass=md.mass * m_s, omega=md.omega * math.sqrt(k / m_s),
                              zeta=md.zeta * zeta) for md in self.modes)
        # keep m_r as asked: m_r depends on m_s through the liquid balance
        base = replace(self, modes=modes, m_r_factor=1.0)
        factor = self.m_r * m_r / base.m_r
        rig = self.rig if drive_delay_s is None else replace(self.rig, drive_delay_s=drive_delay_s)
        return replace(base, m_r_factor=factor, rig=rig)

    def truth(self):
        """The plant the rig simulator simulates: nominal with the stated deviation."""
        dev = self.truth_deviation
        return self.scaled(k=1.0 + dev.get('k', 0.0), m_r=1.0 + dev.get('m_r', 0.0),
                           zeta=1.0 + dev.get('zeta', 0.0),
                           drive_delay_s=self.rig.drive_delay_s + dev.get('drive_delay_s', 0.0))

    def plant_spec(self, spec):
        """The values a spec such as ``k=1.15,m_r=0.9,delay=0.03`` names, as
        ``{k, m_r, zeta, delay}``: k, m_r and zeta relative to this case's nominal values, the
        drive delay absolute (s); what it does not name is nominal (zeta too: the case's
        ``truth_deviation`` is not applied). The one parser of the simulated rig's
        ``truth_plant``, ``./bench demo --plant`` and ``./bench design verify --plant``."""
        values = dict(k=1.0, m_r=1.0, zeta=1.0, delay=self.rig.drive_delay_s)
        for item in filter(None, (part.strip() for part in str(spec).split(','))):
            name, sep, text = item.partition('=')
            name = name.strip()
            if not sep or name not in values:
                raise CaseError(f'plant {spec!r}: expected k=.., m_r=.., zeta=.., delay=.. '
                                f'(got {item!r})')
            try:
                values[name] = float(text)
            except ValueError:
                raise CaseError(f'plant {spec!r}: {text.strip()!r} is not a number') from None
            if not (math.isfinite(values[name]) and values[name] > 0):
                raise CaseError(f'plant {spec!r}: {name} must be positive and finite')
        return values

    def perturbed(self, spec):
        """The plant ``spec`` names (``plant_spec``)."""
        v = self.plant_spec(spec)
        return self.scaled(k=v['k'], m_r=v['m_r'], zeta=v['zeta'], drive_delay_s=v['delay'])

    # --- the paper's design model ---------------------------------------------------------------
    def design_matrices(self):
        """A, B, C, D of the paper (state [x_s, x_h, x_s', x_h'], inputs [F_d, F_h],
        outputs [F_sp, Delta, Delta', x_h, x_h', x_h'']). D[5, 1] = 1 / m_r: x_h'' responds to
        F_h through 1/m_r (the paper prints 1, which holds for unit mass)."""
        k, c, ms, mr = self.k, self.c, self.m_s, self.m_r
        a = np.array([[0, 0, 1, 0],
                      [0, 0, 0, 1],
                      [-k / ms, k / ms, -c / ms, c / ms],
                      [k / mr, -k / mr, c / mr, -c / mr]], dtype=float)
        b = np.array([[0, 0], [0, 0], [1 / ms, 0], [0, 1 / mr]], dtype=float)
        cm = np.array([[k, -k, c, -c],
                       [1, -1, 0, 0],
                       [0, 0, 1, -1],
                       [0, 1, 0, 0],
                       [0, 0, 0, 1],
                       [k / mr, -k / mr, c / mr, -c / mr]], dtype=float)
        d = np.zeros((6, 2))
        d[5, 1] = 1 / mr
        return a, b, cm, d

    def design_model(self):
        import control
        a, b, c, d = self.design_matrices()
        return control.ss(a, b, c, d, inputs=['F_d', 'F_h'],
                          outputs=['F_sp', 'Delta', 'Delta_dot', 'x_h', 'x_h_dot', 'x_h_ddot'],
                          states=['x_s', 'x_h', 'x_s_dot', 'x_h_dot'])

    def summary(self):
        return {
            'name': self.name, 'volume_m3': self.volume, 'fill_height_m': self.fill_height,
            'm_liquid_kg': self.m_liquid, 'm_s_kg': self.m_s, 'm_r_kg': self.m_r,
            'k_N_per_m': self.k,
            'c_N_s_per_m': self.c, 'omega0_rad_s': self.omega0, 'period_s': self.period,
            'zeta': self.zeta,
        }


def list_cases():
    return sorted(p.stem for p in CASE_DIR.glob('*.yaml'))


def load_case(name_or_path):
    """A case by name (``'600L'``) or by path to a YAML file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CASE_DIR / f'{name_or_path}.yaml'
    if not path.is_file():
        raise CaseError(f'no case file {path} (known cases: {", ".join(list_cases())})')
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise CaseError(f'{path}: not valid YAML: {err}') from None
    return case_from_dict(data, source=str(path))


def case_from_dict(data, source=''):
    where = source or 'case'
    try:
        tank_d = data['tank']
        liquid = data['liquid']
        rig_d = data['rig']
        kind = tank_d['kind']
        if kind == 'cylinder':
            tank = Tank('cylinder', height=_pos(tank_d, 'height', where),
                        radius=_pos(tank_d, 'radius', where))
        elif kind == 'rectangular':
            tank = Tank('rectangular', height=_pos(tank_d, 'height', where),
                        length=_pos(tank_d, 'length', where), width=_pos(tank_d, 'width', where))
        else:
            raise CaseError(f'{where}: tank.kind must be cylinder or rectangular, got {kind!r}')
        volume = _pos(liquid, 'volume', where)
        rho = _pos(liquid, 'density', where)
        nu = _pos(liquid, 'kinematic_viscosity', where)
        g = float(data.get('g', dodge.G0))
        depth = volume / tank.base_area
        if depth >= tank.height:
            raise CaseError(f'{where}: {volume} m^3 fills the tank to {depth:.3f} m, '
                            f'above its height {tank.height} m')
        count = int(data.get('modes', 3))
        m_liquid = rho * volume
        if kind == 'cylinder':
            props = dodge.cylinder_modes(tank.radius, depth, m_liquid, count, g)
            zeta1 = dodge.cylinder_damping_ratio(tank.radius, depth, nu, g)
        else:
            props = dodge.rectangular_modes(tank.length, depth, m_liquid, count, g)
            zeta1 = dodge.rectangular_damping_ratio(tank.length, depth, nu, g)
        # higher modes: same correlation scaled with sqrt(omega_1/omega_n) (viscous boundary layer)
        modes = tuple(SloshMode(p.n, p.omega, p.mass, zeta1 * math.sqrt(props[0].omega / p.omega),
                                p.height) for p in props)
        rig = Rig(_pos(rig_d, 'drive_bandwidth_hz', where), _nonneg(rig_d, 'drive_delay_s', where),
                  _pos(rig_d, 'sensor_bandwidth_hz', where))
        return PlantCase(
            name=str(data['name']), description=str(data.get('description', '')), tank=tank,
            volume=volume, rho=rho, g=g, m_structure=_pos(data, 'm_structure', where),
            modes=modes, rig=rig, uncertainty=dict(data.get('uncertainty', {})),
            truth_deviation=dict(data.get('truth_deviation', {})), source=source)
    except KeyError as err:
        raise CaseError(f'{where}: missing field {err}') from None
    except (TypeError, AttributeError) as err:
        raise CaseError(f'{where}: malformed case ({err})') from None


def _pos(d, key, where):
    value = d[key]
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise CaseError(f'{where}: {key} must be a positive number, got {value!r}')
    return float(value)


def _nonneg(d, key, where):
    value = d[key]
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise CaseError(f'{where}: {key} must be a non-negative number, got {value!r}')
    return float(value)
