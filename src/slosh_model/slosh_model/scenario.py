"""Experiment scenarios: excitation profiles and phase timing.

Plain Python: the sequencer node plays a Scenario; the metrics of a run are in
``slosh_model.metrics``.
"""
from dataclasses import dataclass
import math
from pathlib import Path

import yaml

SCENARIO_DIR = Path(__file__).resolve().parent / 'scenarios'


class ScenarioError(ValueError):
    pass


@dataclass(frozen=True)
class Excitation:
    """Hexapod acceleration profile a(t) for 0 <= t < duration; position and velocity return to
    their start values at the end (sine) or end at rest (step)."""
    kind: str             # 'sine', 'step', 'none'
    duration: float       # s
    amplitude: float      # m: position amplitude X (sine) or step distance (step)
    omega: float = 0.0    # rad/s (sine)

    def acceleration(self, t):
        if not 0.0 <= t < self.duration or self.kind == 'none':
            return 0.0
        if self.kind == 'sine':
            # x = X (1 - cos w t): starts and ends at rest after whole cycles
            return self.amplitude * self.omega ** 2 * math.cos(self.omega * t)
        # step: x = D/2 (1 - cos(pi t / T))
        w = math.pi / self.duration
        return 0.5 * self.amplitude * w ** 2 * math.cos(w * t)

    def position(self, t):
        t = min(max(t, 0.0), self.duration)
        if self.kind == 'sine':
            return self.amplitude * (1.0 - math.cos(self.omega * t))
        if self.kind == 'step':
            return 0.5 * self.amplitude * (1.0 - math.cos(math.pi * t / self.duration))
        return 0.0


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
            omega = case.omega0 * float(ex.get('frequency_ratio', 1.0))
            if 'amplitude' in ex:
                amplitude = float(ex['amplitude'])
            else:
                # at resonance the slosh amplitude grows by pi X per cycle (undamped)
                amplitude = float(ex['target_slosh_amplitude']) / (math.pi * cycles)
            excitation = Excitation('sine', cycles * 2 * math.pi / omega, amplitude, omega)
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

