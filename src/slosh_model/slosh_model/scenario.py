"""Experiment scenarios: excitation profiles and phase timing.

Plain Python: the sequencer node plays a Scenario; the metrics of a run are in
``slosh_model.metrics``.
"""
from dataclasses import dataclass, replace
import math
from pathlib import Path

import yaml

SCENARIO_DIR = Path(__file__).resolve().parent / 'scenarios'


class ScenarioError(ValueError):
    pass


@dataclass(frozen=True)
class Excitation:
    """Hexapod acceleration profile a(t) for 0 <= t < duration, continuous everywhere (zero at
    both ends), ending at rest where it started.

    ``sine``: a tapered sine about the start position, ``x = X w(t) sin(omega t)`` for whole
    cycles, with the envelope ``w`` rising from 0 to 1 as a raised cosine over ``taper`` seconds
    (a whole number of half cycles), flat, and falling back symmetrically. ``w`` and ``w'`` are
    zero at both ends and ``sin`` is zero at every ramp junction, so ``a = x''`` is continuous
    and zero at start and end, and x, v end at 0: sampled and held by the bridge, the platform
    ends the excitation at rest near the centre (a jump in a would leave a velocity error of
    the order of the jump times the sampling jitter). ``step``: x = D/2 (1 - cos(pi t / T)),
    a smooth position step (the acceleration jumps at its ends; it is not a slosh build-up)."""
    kind: str             # 'sine', 'step', 'none'
    duration: float       # s
    amplitude: float      # m: position amplitude X (sine) or step distance (step)
    omega: float = 0.0    # rad/s (sine)
    taper: float = 0.0    # s, raised-cosine ramp of the sine's envelope at each end (0: one
                          # cycle or half the duration)

    def __post_init__(self):
        if self.kind == 'sine':
            if not (self.omega > 0 and self.duration > 0):
                raise ScenarioError('a sine excitation needs omega > 0 and a duration > 0')
            half = math.pi / self.omega
            if self.taper == 0.0:      # default: one cycle, or half the duration if shorter
                object.__setattr__(self, 'taper', min(2 * half, 0.5 * self.duration))
            for name, value in (('duration', self.duration), ('taper', self.taper)):
                if abs(value / half - round(value / half)) > 1e-6:
                    raise ScenarioError(f'sine excitation: {name} {value} s is not a whole '
                                        f'number of half cycles ({half:.6g} s)')
            if round(self.duration / half) % 2:
                raise ScenarioError('sine excitation: duration must be whole cycles')
            if not 0.0 < self.taper <= 0.5 * self.duration + 1e-12:
                raise ScenarioError(f'sine excitation: taper {self.taper} s must be in '
                                    f'(0, duration / 2]')

    def _envelope(self, t):
        """w, w', w'' of the sine's envelope at t (0 <= t <= duration)."""
        tr = self.taper
        if t < tr:
            s, sign = t, 1.0
        elif t > self.duration - tr:
            s, sign = self.duration - t, -1.0
        else:
            return 1.0, 0.0, 0.0
        c = math.pi / tr
        return (0.5 * (1.0 - math.cos(c * s)), sign * 0.5 * c * math.sin(c * s),
                0.5 * c * c * math.cos(c * s))

    def acceleration(self, t):
        if not 0.0 <= t < self.duration or self.kind == 'none':
            return 0.0
        if self.kind == 'sine':
            w, dw, ddw = self._envelope(t)
            om = self.omega
            sn, cs = math.sin(om * t), math.cos(om * t)
            return self.amplitude * (ddw * sn + 2.0 * dw * om * cs - w * om * om * sn)
        # step: x = D/2 (1 - cos(pi t / T))
        w = math.pi / self.duration
        return 0.5 * self.amplitude * w ** 2 * math.cos(w * t)

    def position(self, t):
        t = min(max(t, 0.0), self.duration)
        if self.kind == 'sine':
            return self.amplitude * self._envelope(t)[0] * math.sin(self.omega * t)
        if self.kind == 'step':
            return 0.5 * self.amplitude * (1.0 - math.cos(math.pi * t / self.duration))
        return 0.0

    def slosh_gain(self, omega0):
        """First-mode slosh amplitude (m) this profile leaves per metre of X in an undamped
        oscillator ``Delta'' + omega0^2 Delta = -a`` starting at rest (sine only). Since x and
        x' vanish at both ends, integrating by parts twice gives
        ``sqrt(Delta^2 + Delta'^2 / omega0^2) = omega0 |int_0^T x(s) exp(i omega0 s) ds|``."""
        from scipy.integrate import quad
        if self.kind != 'sine':
            raise ScenarioError('slosh_gain is defined for sine excitations')
        unit = replace(self, amplitude=1.0)
        n = max(50, int(4 * self.duration * max(omega0, self.omega) / math.pi))
        re = quad(lambda s: unit.position(s) * math.cos(omega0 * s), 0.0, self.duration,
                  limit=n)[0]
        im = quad(lambda s: unit.position(s) * math.sin(omega0 * s), 0.0, self.duration,
                  limit=n)[0]
        return omega0 * math.hypot(re, im)


@dataclass(frozen=True)
class Scenario:
    name: str
    excitation: Excitation
    free_motion: float     # s
    engage_mode: str       # 'at_force_maximum' or 'immediate'
    control: float         # s


def load_scenario(name_or_path, case):
    """The scenario by name (scenarios/<name>.yaml) or path, sized for the plant case."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f'{name_or_path}.yaml'
    if not path.is_file():
        known = ', '.join(sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml')))
        raise ScenarioError(f'no scenario {name_or_path!r} (known: {known})')
    data = yaml.safe_load(path.read_text())
    try:
        ex = data['excitation']
        kind = ex['kind']
        if kind == 'sine':
            cycles = int(ex['cycles'])
            if cycles < 1:
                raise ScenarioError(f'{path}: a sine excitation needs at least one cycle')
            omega = case.omega0 * float(ex.get('frequency_ratio', 1.0))
            # envelope ramps: taper_cycles (default 1) at each end, at most half the cycles
            taper_cycles = min(float(ex.get('taper_cycles', 1.0)), cycles / 2.0)
            period = 2 * math.pi / omega
            excitation = Excitation('sine', cycles * period, 1.0, omega, taper_cycles * period)
            if 'amplitude' in ex:
                amplitude = float(ex['amplitude'])
            else:
                # X that builds the target slosh at the nominal omega0 (undamped, from rest);
                # the target may be given per case: {600L: 0.12, 1100L: 0.15}
                target = ex['target_slosh_amplitude']
                if isinstance(target, dict):
                    if case.name not in target:
                        raise ScenarioError(f'{path}: target_slosh_amplitude has no value for '
                                            f'case {case.name!r} (it has {sorted(target)})')
                    target = target[case.name]
                amplitude = float(target) / excitation.slosh_gain(case.omega0)
            excitation = replace(excitation, amplitude=amplitude)
        elif kind == 'step':
            excitation = Excitation('step', float(ex['duration']), float(ex['distance']))
        elif kind == 'none':
            excitation = Excitation('none', 0.0, 0.0)
        else:
            raise ScenarioError(f'{path}: excitation kind must be sine, step or none, not {kind!r}')
        mode = data.get('engage_mode', 'at_force_maximum')
        if mode not in ('at_force_maximum', 'immediate'):
            raise ScenarioError(f'{path}: engage_mode must be at_force_maximum or immediate')
        scenario = Scenario(str(data['name']), excitation, float(data['free_motion']), mode,
                            float(data['control']))
    except KeyError as err:
        raise ScenarioError(f'{path}: missing field {err}') from None
    for field in ('free_motion', 'control'):
        if not getattr(scenario, field) >= 0:
            raise ScenarioError(f'{path}: {field} must be >= 0 s')
    return scenario

