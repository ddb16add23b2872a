"""Fixed-structure damper tuned for the worst-case slosh damping over the uncertainty box.

    K(s) = V / k * W(s) * s / (tau s + 1)^2 * (s^2 + 2 zz wz s + wz^2) / (s^2 + 2 zp wp s + wp^2)
           * wp^2 / wz^2,        W(s) = (s / (s + 0.1 omega0))^2

velocity feedback of the slosh force (``s``: the command follows the force's rate, in
quadrature with the slosh displacement, which is what takes energy out of it), shaped by one
lead/lag pair (wz, wp) and rolled off by a double pole at 1/tau; W is the double washout of the
mu files (zero DC gain: a force offset cannot walk the platform, and a switch-on leaves no
position offset). ``V / k``: the gain in (m/s^2) per (N/m) of the case's nominal spring, so
the parameters are alike across cases.

Tuning (``tune``): maximise the smallest damping ratio of the closed-loop slosh pole over a
(k, m_r, delay) grid of the design LFT (``verify.slosh_pole``, the same figure as verify's
``zeta_min``), subject to, as penalties of the objective:

- the slosh modes n >= 2 (the loop with them, ``build_design_model(higher_modes=True)``) decay
  at least at ``higher_mode_ratio`` times their open-loop rate on a finer k grid: the first-mode
  model does not see them;
- every other closed-loop pole above omega0 / 2 has a damping ratio of at least
  ``pole_damping`` (a pole cancelled by the plant's own is left out): the slosh pole alone
  does not show a fast loop mode that the drive delay and the high m_r corner drive near the
  axis, where the cell noise keeps it ringing (found in the time domain: a 25 rad/s ring at
  k +20 %, m_r +15 %, delay 40 ms that kept the amplitude above 10 %);
- closed-loop stability on every grid plant (an unstable member scores by its unstable poles).

The optimiser is scipy's Nelder-Mead on log-scaled parameters from seeded starts; the result is
the best start. This is the worst-case tuning of the paper's fixed-structure step with the
damping as the worst-case objective instead of a weighted H-infinity norm: the time-domain
goals (cycles to 10 %) follow the damping ratio, not the norm.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.optimize

from slosh_controller import controller_file

from .analysis import higher_mode_band
from .lft_model import build_design_model
from .verify import slosh_pole

WASHOUT = 0.1           # omega0: the double washout's corner
MIN_ZETA_P = 0.05       # the lag pair's damping stays above this (a lightly damped pole pair
                        # in the controller would ring on noise)
# starts (the optimiser's parameter vector: log V, log tau w0, log wz/w0, zz, log wp/w0, zp - 0.05)
STARTS = ((0.28417, -1.12980, -0.51011, 1.55402, 0.10148, 1.34193),   # a plain damper
          (0.0, -1.3, -0.51011, 1.55402, 0.10148, 1.34193),               # less gain, roll-off
          (0.635, -0.947, -0.620, 1.208, -0.017, 1.503))                   # more lead


@dataclass(frozen=True)
class DamperGoals:
    pole_damping: float = 0.1          # every other closed-loop pole above omega0 / 2
    higher_mode_ratio: float = 0.1     # higher modes decay at least at this x their own rate
    grid: tuple = (3, 3, 3)            # k, m_r, delay points of the slosh-damping grid
    higher_mode_k_points: int = 7
    max_iter: int = 500

    def __post_init__(self):
        for name in ('pole_damping', 'higher_mode_ratio'):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ValueError(f'{name} must be in [0, 1), got {v!r}')
        if len(self.grid) != 3 or any(int(n) != n or n < 2 for n in self.grid):
            raise ValueError(f'grid must be three integers >= 2, got {self.grid!r}')


def parameters(x):
    """The named parameters of an optimiser vector."""
    lg, ltau, lwz, zz, lwp, zp = (float(v) for v in x)
    return {'V': math.exp(lg), 'tau_omega0': math.exp(ltau), 'wz_omega0': math.exp(lwz),
            'zeta_z': abs(zz), 'wp_omega0': math.exp(lwp), 'zeta_p': abs(zp) + MIN_ZETA_P}


def controller(case, params) -> ct.StateSpace:
    """K(s) of the named parameters for ``case`` (its nominal omega0 and k), as the series of
    its sections in state space: multiplying the polynomials out first spreads the triple zero
    at s = 0 by ~1e-5 in the conversion, enough to put a closed-loop pole on the wrong side."""
    w0 = case.omega0
    tau = params['tau_omega0'] / w0
    wz, wp = params['wz_omega0'] * w0, params['wp_omega0'] * w0
    zz, zp = params['zeta_z'], params['zeta_p']
    washout = ct.ss(ct.tf([1.0, 0.0], [1.0, WASHOUT * w0]))
    rate = ct.ss(ct.tf([params['V'] / case.k, 0.0], [tau * tau, 2.0 * tau, 1.0]))
    lead_lag = ct.ss(ct.tf(np.array([1.0, 2 * zz * wz, wz * wz]) * (wp * wp / (wz * wz)),
                           [1.0, 2 * zp * wp, wp * wp]))
    return washout * washout * rate * lead_lag


@dataclass
class PlantSet:
    """The plants the objective looks at: (G_yu, slosh omega) of the first-mode grid and G_yu
    of the higher-mode grid, with the higher modes' band and open-loop decay rate."""
    first: list
    higher: list = field(default_factory=list)
    band: tuple = (0.0, 0.0)
    open_loop_decay: float = 0.0
    omega0: float = 1.0

    @classmethod
    def for_case(cls, case, goals=DamperGoals()):
        dm = build_design_model(case)
        b = dm.blocks
        first = []
        for k, m_r, d in itertools.product(*(np.linspace(b[n].lo, b[n].hi, int(p))
                                             for n, p in zip(('k', 'm_r', 'delay'), goals.grid))):
            first.append((dm.loop_plant({'k': k, 'm_r': m_r, 'delay': d}),
                          math.sqrt(k / case.m_s)))
        out = cls(first, omega0=case.omega0)
        if len(case.modes) > 1:
            dmh = build_design_model(case, higher_modes=True)
            lo, hi, out.open_loop_decay = higher_mode_band(case)
            out.band = (lo, hi)
            for k, m_r, d in itertools.product(
                    np.linspace(b['k'].lo, b['k'].hi, goals.higher_mode_k_points),
                    (b['m_r'].lo, b['m_r'].hi), (b['delay'].lo, b['delay'].hi)):
                out.higher.append(dmh.loop_plant({'k': k, 'm_r': m_r, 'delay': d}))
        return out


def worst_slosh_damping(plants, K):
    """Smallest damping ratio of the closed-loop slosh pole over ``plants`` ([(G_yu, omega)],
    ``u = K y``); -1 if a member is unstable."""
    worst = math.inf
    for G, omega in plants:
        p = slosh_pole(G, K, omega)
        if p is None:
            return -1.0
        worst = min(worst, float(-p.real / abs(p)))
    return worst


def worst_other_damping(plants, K, omega_min):
    """Smallest damping ratio of the closed-loop poles above ``omega_min`` over ``plants``,
    leaving out poles that sit on an open-loop pole of the plant or of K (cancelled: the loop
    does not move them)."""
    worst = math.inf
    for G, _ in plants:
        p = ct.poles(ct.feedback(G, K, sign=+1))
        fixed = np.concatenate((ct.poles(G), ct.poles(K)))
        for z in p[np.abs(p) > omega_min]:
            if np.min(np.abs(fixed - z)) > 1e-6 * (1.0 + abs(z)):
                worst = min(worst, float(-z.real / abs(z)))
    return worst


def slowest_higher_mode_decay(plant_set, K):
    """Slowest decay rate (1/s) of the closed-loop poles in the higher modes' band; -inf if a
    member is unstable, inf if the set has no higher modes."""
    lo, hi = plant_set.band
    worst = math.inf
    for G in plant_set.higher:
        p = ct.poles(ct.feedback(G, K, sign=+1))
        if np.any(p.real > 0):
            return -math.inf
        sel = p[(np.abs(p) >= lo) & (np.abs(p) <= hi)]
        if len(sel):
            worst = min(worst, float(-np.max(sel.real)))
    return worst


def _unstable_measure(plants, K, omega0):
    """How unstable: the sum of the positive real parts (per omega0) over the members."""
    total = 0.0
    for G, _ in plants:
        total += float(np.sum(np.clip(ct.poles(ct.feedback(G, K, sign=+1)).real, 0.0, None)))
    return total / omega0


def objective(x, case, plant_set, goals):
    """What Nelder-Mead minimises: minus the worst slosh damping plus the penalties."""
    try:
        K = controller(case, parameters(x))
    except (ValueError, np.linalg.LinAlgError, ZeroDivisionError, OverflowError):
        return 10.0
    zeta = worst_slosh_damping(plant_set.first, K)
    if zeta < 0:
        return 3.0 + _unstable_measure(plant_set.first, K, plant_set.omega0)
    penalty = 0.0
    if plant_set.higher:
        decay = slowest_higher_mode_decay(plant_set, K)
        need = goals.higher_mode_ratio * plant_set.open_loop_decay
        penalty += 200.0 * max(0.0, need - decay) if math.isfinite(decay) else 3.0
    if goals.pole_damping > 0:
        other = worst_other_damping(plant_set.first, K, 0.5 * plant_set.omega0)
        penalty += 2.0 * max(0.0, goals.pole_damping - other)
    return -zeta + penalty


@dataclass
class DamperDesign:
    params: dict
    K: ct.StateSpace
    worst_damping: float
    worst_other_damping: float
    higher_mode_decay: float
    open_loop_higher_mode_decay: float
    objective: float
    starts: list          # (start index, objective) of every start
    goals: DamperGoals

    def design_data(self):
        return {'method': 'fixed-structure damper, worst-case slosh damping over the box '
                          '(slosh_design.damper)',
                'structure': 'V/k (s/(s+0.1 w0))^2 s/(tau s+1)^2 (s^2+2 zz wz s+wz^2)/'
                             '(s^2+2 zp wp s+wp^2) wp^2/wz^2',
                'parameters': self.params,
                'worst_damping': self.worst_damping,
                'worst_other_damping': self.worst_other_damping,
                'higher_modes': {'open_loop_decay_1_s': self.open_loop_higher_mode_decay,
                                 'closed_loop_slowest_decay_1_s': self.higher_mode_decay},
                'objective': self.objective,
                'starts': self.starts,
                'goals': {'pole_damping': self.goals.pole_damping,
                          'higher_mode_ratio': self.goals.higher_mode_ratio,
                          'grid': list(self.goals.grid),
                          'higher_mode_k_points': self.goals.higher_mode_k_points,

                          'max_iter': self.goals.max_iter}}


def tune(case, goals=DamperGoals(), starts=None, say=lambda *_: None) -> DamperDesign:
    """The best of Nelder-Mead runs from ``starts`` (optimiser vectors; default ``STARTS``)."""
    plant_set = PlantSet.for_case(case, goals)
    starts = [np.asarray(s, dtype=float) for s in (STARTS if starts is None else starts)]
    if not starts:
        raise ValueError('tune: no starting point')
    best, log = None, []
    for i, x0 in enumerate(starts):
        r = scipy.optimize.minimize(objective, x0, args=(case, plant_set, goals),
                                    method='Nelder-Mead',
                                    options={'maxiter': goals.max_iter, 'xatol': 1e-4,
                                             'fatol': 1e-5})
        log.append([i, float(r.fun)])
        say(f'  start {i}: objective {r.fun:.4f}')
        if best is None or r.fun < best.fun:
            best = r
    params = parameters(best.x)
    # the sections' series form would excite the slow poles on a cold start (verify at
    # k -20 %, m_r -15 %: platform drifts of 25-45 mm after engage against 14-17 mm)
    K = controller_file.cold_start_realisation(controller(case, params))
    return DamperDesign(
        params=params, K=K, worst_damping=worst_slosh_damping(plant_set.first, K),
        worst_other_damping=worst_other_damping(plant_set.first, K, 0.5 * plant_set.omega0),
        higher_mode_decay=slowest_higher_mode_decay(plant_set, K),
        open_loop_higher_mode_decay=plant_set.open_loop_decay, objective=float(best.fun),
        starts=log, goals=goals)
