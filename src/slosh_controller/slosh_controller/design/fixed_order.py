"""Fixed-structure robust tuning of the paper's controller

    C(s) = V (s^2 + 2 z1 wn s + wn^2) / (s^2 + 2 z2 wn s + wn^2) * w1/(s + w1) * w2/(s + w2)

over ``(V, z1, z2, wn, w1, w2)``, after the paper's use of Apkarian's robust systune:

- hard goal: the worst-case weighted H-infinity requirement over the real uncertain parameters
  (k, m_r, delay; ``worstcase.requirement``), minimised over a growing model set: tune on the
  set, search the worst parameters for the tuned controller, add them, re-tune, until the worst
  found is not significantly (2 %) above the set's value;
- soft goals (penalties): open-loop shape (the last 0 dB crossing of ``L = -C G`` in a band
  around the reference controller's, slope at it within 10 dB/decade of the reference's -- the
  crossing sits on the flank of the slosh resonance, steeper than the textbook -20 dB/decade;
  without a reference -20 dB/decade), controller poles in a
  region (real part <= -0.05 omega0, modulus <= 100 omega0, damping >= 0.1), roll-off (above
  omega_c |C| under twice the reference's, or under a 20 dB/decade line), and a soft match of
  the mu controller's impulse response;
- several starts: the best of a coarse grid of shapes and of a least-squares fit of the
  structure to the reference (the mu controller may be non-minimum phase, which the structure
  cannot follow);
- exact norms (slycot ab13dd) on the final model set and the worst point.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg
import scipy.optimize

from . import mu as mu_mod
from . import worstcase as wc
from .lft_model import build_design_model
from .weights import PAPER_LIKE

__all__ = ['structure_tf', 'FixedDesign', 'design_fixed', 'PARAM_NAMES', 'Goals']

PARAM_NAMES = ('V', 'z1', 'z2', 'wn', 'w1', 'w2')


def structure_tf(V, z1, z2, wn, w1, w2) -> ct.TransferFunction:
    num = np.polymul([V, 2 * V * z1 * wn, V * wn ** 2], [w1 * w2])
    den = np.polymul(np.polymul([1.0, 2 * z2 * wn, wn ** 2], [1.0, w1]), [1.0, w2])
    return ct.tf(num, den)


def structure_response(p, omega):
    V, z1, z2, wn, w1, w2 = p
    s = 1j * np.asarray(omega)
    return V * (s ** 2 + 2 * z1 * wn * s + wn ** 2) / (s ** 2 + 2 * z2 * wn * s + wn ** 2) \
        * w1 / (s + w1) * w2 / (s + w2)


def structure_matrices(p):
    """State space of the structure (cascade: notch/lead section, then the two low-passes)."""
    V, z1, z2, wn, w1, w2 = p
    # section 1: V (s^2 + 2 z1 wn s + wn^2)/(s^2 + 2 z2 wn s + wn^2), states (x1, x1')
    a1 = np.array([[0.0, 1.0], [-wn ** 2, -2 * z2 * wn]])
    b1 = np.array([[0.0], [1.0]])
    c1 = V * np.array([[0.0, 2 * (z1 - z2) * wn]])      # numerator minus denominator
    d1 = V
    A = np.zeros((4, 4))
    A[:2, :2] = a1
    A[2, :2] = w1 * c1[0]
    A[2, 2] = -w1
    A[3, 2] = w2
    A[3, 3] = -w2
    B = np.zeros((4, 1))
    B[:2] = b1
    B[2, 0] = w1 * d1
    C = np.array([[0.0, 0.0, 0.0, 1.0]])
    return A, B, C, np.zeros((1, 1))


def structure_ss(p) -> ct.StateSpace:
    return ct.ss(*structure_matrices(p))


def structure_impulse(p, t):
    """Impulse response on a uniform time grid (the structure is strictly proper)."""
    A, B, C, _ = structure_matrices(p)
    Phi = scipy.linalg.expm(A * (t[1] - t[0]))
    x = B[:, 0].copy()
    h = np.empty(len(t))
    for i in range(len(t)):
        h[i] = C[0] @ x
        x = Phi @ x
    return h


@dataclass(frozen=True)
class Goals:
    shape_weight: float = 0.3        # open-loop shape penalty weight
    rolloff_weight: float = 0.3
    impulse_weight: float = 0.1      # soft match of the reference impulse response
    pole_weight: float = 1.0
    crossover_band: float = 2.0      # last crossover within [w_ref / band, w_ref * band]
    min_decay: float = 0.05          # controller poles: Re <= -min_decay omega0
    max_modulus: float = 100.0       # |p| <= max_modulus omega0
    min_damping: float = 0.1
    significant: float = 0.02        # a worst point 2 % above the set's value joins the set
    max_rounds: int = 6


# ---- parameter transform: x (unbounded) <-> p ---------------------------------------------
def _to_p(x, w0):
    V = x[0] * 1e-3
    z1 = float(np.clip(x[1], -1.0, 50.0))
    z2 = float(np.clip(abs(x[2]), 0.1, 10.0))
    wn, w1, w2 = (w0 * np.exp(np.clip(v, np.log(0.05), np.log(100.0))) for v in x[3:6])
    return np.array([V, z1, z2, wn, w1, w2])


def _to_x(p, w0):
    V, z1, z2, wn, w1, w2 = p
    return np.array([V * 1e3, z1, z2, np.log(wn / w0), np.log(w1 / w0), np.log(w2 / w0)])


# ---- soft goals -------------------------------------------------------------------------------
class _Soft:
    def __init__(self, dm, reference, goals: Goals, omega):
        self.goals = goals
        self.w0 = dm.omega0
        self.omega = omega
        nom = dm.physical.nominal()
        iy, iu = nom.output_labels.index('y'), nom.input_labels.index('u')
        self.G = mu_mod.freqresp(nom[iy, iu], omega)[0, 0]        # u -> y nominal
        self.wc = dm.weights.omega_c(self.w0)
        self.ref = reference
        if reference is not None:
            self.Kref = mu_mod.freqresp(reference, omega)[0, 0]
            self.x_ref = self._crossover(self.Kref) or 2.0 * self.w0
            self.slope_ref = self._slope(np.abs(self.Kref * self.G), self.x_ref)
            self.t = np.linspace(0.0, 2.0 * 2 * np.pi / self.w0, 300)
            r = ct.impulse_response(ct.ss(reference), self.t)
            self.h_ref = np.asarray(r.outputs).ravel()
            self.h_norm = float(np.sqrt(np.trapezoid(self.h_ref ** 2, self.t)))
        else:
            self.Kref, self.x_ref, self.slope_ref = None, 2.0 * self.w0, -1.0

    def _slope(self, L, wx):
        j = int(np.clip(np.searchsorted(self.omega, wx), 2, len(self.omega) - 3))
        return float((np.log(L[j + 2]) - np.log(L[j - 2])) /
                     (np.log(self.omega[j + 2]) - np.log(self.omega[j - 2])))

    def _crossover(self, C):
        L = np.abs(C * self.G)
        above = np.nonzero(L >= 1.0)[0]
        if len(above) == 0 or above[-1] == len(L) - 1:
            return None
        i = above[-1]
        # log-interpolated crossing between i and i + 1, and the slope there
        l0, l1 = np.log(L[i]), np.log(L[i + 1])
        f = l0 / (l0 - l1)
        return float(np.exp(np.log(self.omega[i]) + f * np.log(self.omega[i + 1] /
                                                                   self.omega[i])))

    def penalties(self, p, C):
        g = self.goals
        out = {}
        # open-loop shape: last crossover in the band, slope about -1 (20 dB/decade)
        L = np.abs(C * self.G)
        wx = self._crossover(C)
        if wx is None:
            out['shape'] = 1.0
        else:
            lo, hi = self.x_ref / g.crossover_band, self.x_ref * g.crossover_band
            miss = max(0.0, np.log(lo / wx), np.log(wx / hi))
            slope = self._slope(L, wx)
            out['shape'] = miss ** 2 + max(0.0, abs(slope - self.slope_ref) - 0.5) ** 2
        # roll-off above omega_c
        hf = self.omega >= self.wc
        mag = np.abs(C[hf])
        if self.Kref is not None:
            bound = 2.0 * np.abs(self.Kref[hf])
        else:
            i0 = np.argmin(np.abs(self.omega - self.wc))
            bound = np.abs(C[i0]) * self.wc / self.omega[hf]
        out['rolloff'] = float(np.mean(np.maximum(0.0, np.log(mag / bound)) ** 2))
        # controller poles in the region
        V, z1, z2, wn, w1, w2 = p
        poles = np.concatenate([np.roots([1.0, 2 * z2 * wn, wn ** 2]), [-w1, -w2]])
        pen = 0.0
        for q in poles:
            pen += max(0.0, q.real + g.min_decay * self.w0) / self.w0
            pen += max(0.0, abs(q) / (g.max_modulus * self.w0) - 1.0)
        pen += max(0.0, g.min_damping - z2)
        out['poles'] = pen ** 2
        # impulse response match
        if self.ref is not None:
            h = structure_impulse(p, self.t)
            out['impulse'] = float(np.trapezoid((h - self.h_ref) ** 2, self.t)) / self.h_norm ** 2
        else:
            out['impulse'] = 0.0
        return out

    def total(self, pen):
        g = self.goals
        return (g.shape_weight * pen['shape'] + g.rolloff_weight * pen['rolloff'] +
                g.pole_weight * pen['poles'] + g.impulse_weight * pen['impulse'])


@dataclass
class FixedDesign:
    params: np.ndarray
    K: ct.StateSpace
    worst_case: float                 # exact worst-case requirement found
    set_values: list                  # model set (real parameter values)
    set_norms: list                   # exact requirement on each member
    worst_values: dict
    penalties: dict
    mu_peak: float
    mu_rs_peak: float
    rounds: list = field(default_factory=list)
    seconds: float = 0.0

    def params_dict(self) -> dict:
        return {k: float(v) for k, v in zip(PARAM_NAMES, self.params)}

    def design_data(self) -> dict:
        return {
            'method': 'fixed-structure robust tuning over a growing worst-case model set '
                      '(paper: robust systune, Apkarian 2015), Nelder-Mead from several starts',
            'structure': 'V (s^2 + 2 z1 wn s + wn^2)/(s^2 + 2 z2 wn s + wn^2) w1/(s+w1) '
                         'w2/(s+w2)',
            'parameters': self.params_dict(),
            'worst_case_requirement_exact': self.worst_case,
            'worst_values': self.worst_values,
            'model_set': [{'values': v, 'requirement_exact': n}
                          for v, n in zip(self.set_values, self.set_norms)],
            'soft_goal_penalties': self.penalties,
            'mu_peak': self.mu_peak,
            'mu_rs_peak': self.mu_rs_peak,
            'robust_stability_margin': 1.0 / self.mu_rs_peak if self.mu_rs_peak > 0 else None,
            'rounds': self.rounds,
            'seconds': self.seconds,
        }


def _fit_structure(reference, w0, omega):
    """Least-squares fit of the structure to the reference frequency response (log magnitude
    and phase) between omega0/3 and 5 omega0: the first start."""
    band = (omega >= w0 / 3) & (omega <= 5 * w0)
    Kr = mu_mod.freqresp(reference, omega[band])[0, 0]

    def res(x):
        C = structure_response(_to_p(x, w0), omega[band])
        e = np.log(C / Kr)
        return np.concatenate([e.real, np.angle(C / Kr)])
    x0 = _to_x([np.abs(Kr).mean() * np.sign(np.real(Kr[0]) or 1.0), 0.5, 0.5, w0, 5 * w0,
                10 * w0], w0)
    best = None
    for V0 in (1.0, -1.0):
        x0[0] = abs(x0[0]) * V0
        r = scipy.optimize.least_squares(res, x0, method='lm', max_nfev=400)
        if best is None or r.cost < best.cost:
            best = r
    return _to_p(best.x, w0)


def design_fixed(case, reference=None, weights=PAPER_LIKE, goals: Goals = Goals(),
                 starts: int = 6, seed: int = 0, progress=print) -> FixedDesign:
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    dm = build_design_model(case, weights)
    w0 = dm.omega0
    omega = dm.omega_grid(60, 15)
    soft = _Soft(dm, reference, goals, omega)
    names = wc.real_block_names(dm)
    nominal_vals = {n: dm.blocks[n].nominal for n in names}
    model_set = [wc.sample_plant(dm, nominal_vals, omega)]

    def objective(x):
        p = _to_p(x, w0)
        C = structure_response(p, omega)
        Kss = structure_matrices(p)
        hard = 0.0
        for sp in model_set:
            a = wc.closed_loop_stable(sp, Kss)
            if a >= 0:
                return 1e3 + 1e3 * a
            hard = max(hard, wc.requirement(sp, C))
        return hard + soft.total(soft.penalties(p, C))

    # starting points: a coarse grid of shapes (gain set to the reference's |K(j omega0)|, both
    # signs) and the least-squares fit to the reference; the best few by the objective
    gain0 = (abs(mu_mod.freqresp(reference, [w0])[0, 0, 0]) if reference is not None
             else 1.5e-3)
    cands = []
    for wn_r in (1.0, 2.0, 4.0):
        for z1 in (0.5, 2.0, 5.0):
            for z2 in (0.2, 0.7):
                for wl in (5.0, 15.0):
                    p = np.array([1.0, z1, z2, wn_r * w0, wl * w0, wl * w0])
                    g1 = abs(structure_response(p, np.array([w0]))[0])
                    for sgn in (1.0, -1.0):
                        q = p.copy()
                        q[0] = sgn * gain0 / g1
                        cands.append(_to_x(q, w0))
    if reference is not None:
        p_fit = _fit_structure(reference, w0, omega)
        cands.append(_to_x(p_fit, w0))
    scored = sorted(((objective(x), i) for i, x in enumerate(cands)))
    x_starts = [cands[i] for _, i in scored[:starts]]
    say(f'fixed {case.name}: {len(cands)} candidate shapes, best start objective '
        f'{scored[0][0]:.4f}')

    rounds = []
    best_x = None
    for rnd in range(goals.max_rounds):
        results = []
        pool = x_starts if rnd == 0 else [best_x]
        for x0 in pool:
            r = scipy.optimize.minimize(objective, x0, method='Nelder-Mead',
                                        options={'maxfev': 1500, 'xatol': 1e-4,
                                                 'fatol': 1e-5, 'adaptive': True})
            results.append((r.fun, r.x))
        results.sort(key=lambda t: t[0])
        best_f, best_x = results[0]
        p = _to_p(best_x, w0)
        K = structure_ss(p)
        C = structure_response(p, omega)
        set_value = max(wc.requirement(sp, C) for sp in model_set)
        worst, worst_vals = wc.worst_case_search(dm, K, omega, seed=seed + rnd, Cresp=C)
        rounds.append({'round': rnd, 'set_size': len(model_set), 'objective': float(best_f),
                       'set_requirement': float(set_value), 'worst_found': float(worst),
                       'worst_values': worst_vals, 'params': dict(zip(PARAM_NAMES,
                                                                      map(float, p)))})
        say(f'  round {rnd}: {len(model_set)} plants, requirement on the set {set_value:.4f}, '
            f'worst found {worst:.4f} at {_fmt(worst_vals)}, objective {best_f:.4f}, '
            f'{time.perf_counter() - t0:.1f} s')
        if worst <= set_value * (1 + goals.significant):
            break
        model_set.append(wc.sample_plant(dm, worst_vals, omega))

    p = _to_p(best_x, w0)
    K = structure_ss(p)
    C = structure_response(p, omega)
    norms = [wc.exact_requirement(sp, K) for sp in model_set]
    worst_sp = wc.sample_plant(dm, worst_vals, omega)
    worst_exact = max(norms + [wc.exact_requirement(worst_sp, K)])
    pen = soft.penalties(p, C)
    # mixed mu of the result, for comparison with the mu design
    N = mu_mod.closed_loop(dm.P(), K, 1, 1)
    om_mu = dm.omega_grid()
    R = mu_mod.freqresp(N, om_mu)
    n = dm.structure.n
    rp = mu_mod.mu_sweep(R, dm.structure_rp, om_mu).peak
    rs = mu_mod.mu_sweep(R[:n, :n], dm.structure, om_mu).peak
    d = FixedDesign(p, K, worst_exact, [sp.values for sp in model_set], norms, worst_vals,
                    {k: float(v) for k, v in pen.items()}, rp, rs, rounds,
                    time.perf_counter() - t0)
    say(f'fixed {case.name}: {d.params_dict()}; worst-case requirement (exact, ab13dd) '
        f'{worst_exact:.4f}; mixed mu {rp:.4f}, robust stability mu {rs:.4f}; '
        f'{d.seconds:.1f} s')
    return d


def _fmt(vals):
    return '{' + ', '.join(f'{k}={v:.4g}' for k, v in vals.items()) + '}'
