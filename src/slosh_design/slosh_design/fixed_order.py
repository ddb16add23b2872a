"""Fixed-structure robust tuning of the paper's controller

    C(s) = V (s^2 + 2 z1 wn s + wn^2) / (s^2 + 2 z2 wn s + wn^2) * w1/(s + w1) * w2/(s + w2)

over ``(V, z1, z2, wn, w1, w2)``, after the paper's use of Apkarian's robust systune:

- hard goal: the worst-case weighted H-infinity requirement over the real uncertain parameters
  (k, m_r, delay; ``worstcase.requirement``: the weighted performance channels and the small-gain
  loop of each complex block), minimised over a growing model set: tune on the set (first: the
  nominal plant and the corners of the (k, m_r, delay) box), search the worst parameters for the
  tuned controller, add them, re-tune, until the worst found is not significantly
  (``Goals.significant``, 2 %) above the set's value. The max over plants and
  frequencies is minimised in epigraph form (``min t + soft  s.t.  t >= g_i``, one constraint per
  plant, frequency and channel, SLSQP), closed-loop stability of every member and the controller
  pole region as constraints;
- controller poles in a region (hard, constraints and bounds): real part <= -min_decay omega0,
  modulus <= max_modulus omega0, damping of the complex pair >= min_damping;
- the higher slosh modes (hard, constraints): the design model has the first mode only, the tank
  has more (Dodge n = 2, 3 at about 1.9 and 2.5 omega0, a few % of the first mode's mass, damped
  ~5e-4). With each member's loop closed over them (:func:`higher_modes_loop`) they must decay at
  least at ``higher_mode_decay`` times their open-loop rate: the H-infinity requirement on the
  first-mode model does not see them, and a controller tuned without it can destabilise mode 2;
- soft goals (penalties added to the objective): open-loop shape (the last 0 dB crossing of
  ``L = -C G`` in a band around the reference controller's, the slope there within 50 % of the
  reference's -- the crossing sits on the flank of the slosh resonance, where the slope is about
  ``-2 w^2 / (w^2 - w0^2)``, -8 for the mu controller, not the textbook -1: a band of 10
  dB/decade would pin the crossing within 1 % in frequency), the hexapod stroke of the linear
  engage response on the nominal loop (max |x_h| at most ``stroke_per_amplitude`` times the slosh
  amplitude at engage), roll-off (above omega_c |C| under twice the reference's, or under a 20
  dB/decade line from omega_c without a reference), a soft match of the mu controller's impulse
  response, and a closed-loop damping goal on the model set (every closed-loop pole between
  omega0/2 and 2 omega0 damped at least ``zeta_cl``: the slosh must fall to 10 % within about
  2.5 periods on every member; the weighted H-infinity requirement alone does not force that);
- several starts: the best of a coarse grid of shapes (both signs of V) and of a least-squares fit
  of the structure to the reference (z1 < 0 gives the structure right-half-plane zeros like the
  mu controller's, but only as a pair);
- the frequency grid follows the exact norms: after each round the exact norm (slycot ab13dd) of
  the worst member is computed; if it is above the gridded value, its peak frequency joins the grid;
- exact norms (ab13dd) on the final model set and the worst point.

``design_fixed(case, reference=K_mu)`` returns a :class:`FixedDesign`; without a reference the
shape band is centred at 1.3 omega0 with no slope goal, the roll-off is the 20 dB/decade line
and there is no impulse goal.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal
from slosh_controller import controller_file

from . import mu_bounds, mu_synthesis
from . import worstcase as wc
from .lft_model import build_design_model
from .weights import PAPER_LIKE

__all__ = ['structure_tf', 'structure_response', 'structure_matrices', 'structure_ss',
           'structure_impulse', 'check_params', 'FixedDesign', 'design_fixed', 'PARAM_NAMES',
           'Goals']

PARAM_NAMES = ('V', 'z1', 'z2', 'wn', 'w1', 'w2')


def check_params(p) -> np.ndarray:
    """The parameter vector as floats; ValueError naming the problem if it is not a structure
    (wrong length, non-finite, non-positive frequency or denominator damping)."""
    p = np.asarray(p, dtype=float).ravel()
    if p.shape != (6,):
        raise ValueError(f'fixed structure: need 6 parameters {PARAM_NAMES}, got {p.shape[0]}')
    bad = [n for n, v in zip(PARAM_NAMES, p) if not np.isfinite(v)]
    if bad:
        raise ValueError(f'fixed structure: parameter(s) {", ".join(bad)} not finite')
    for n in ('z2', 'wn', 'w1', 'w2'):
        v = p[PARAM_NAMES.index(n)]
        if v <= 0:
            raise ValueError(f'fixed structure: {n} must be positive (stable controller), got {v}')
    return p


def structure_tf(V, z1, z2, wn, w1, w2) -> ct.TransferFunction:
    V, z1, z2, wn, w1, w2 = check_params([V, z1, z2, wn, w1, w2])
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
    return ct.ss(*structure_matrices(check_params(p)))


def structure_impulse(p, t):
    """Impulse response at the points of a uniform time grid starting at 0 (the structure is
    strictly proper): ``h(t_k) = C Phi^k B`` with ``Phi = expm(A dt)``, run as the discrete
    filter ``C (zI - Phi)^-1 B`` (scipy) on a unit pulse."""
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0]
    A, B, C, _ = structure_matrices(p)
    Phi = scipy.linalg.expm(A * dt)
    b, a = scipy.signal.ss2tf(Phi, B, C, np.zeros((1, 1)))
    pulse = np.zeros(len(t) + 1)
    pulse[0] = 1.0
    return scipy.signal.lfilter(b[0], a, pulse)[1:]


@dataclass(frozen=True)
class Goals:
    shape_weight: float = 0.3        # open-loop shape penalty weight
    rolloff_weight: float = 0.3
    impulse_weight: float = 0.1      # soft match of the reference impulse response
    damping_weight: float = 10.0     # closed-loop damping on the model set
    zeta_cl: float = 0.15            # wanted damping of the closed-loop poles near omega0
    stroke_weight: float = 3.0       # hexapod stroke of the engage response (nominal plant)
    stroke_per_amplitude: float = 0.45   # wanted max |x_h| / slosh amplitude at engage
    crossover_band: float = 2.0      # last crossover within [w_ref / band, w_ref * band]
    slope_tolerance: float = 0.5     # slope of |L| there within this fraction of the reference's
    min_decay: float = 0.05          # controller poles: Re <= -min_decay omega0
    max_modulus: float = 100.0       # |p| <= max_modulus omega0
    min_damping: float = 0.1         # damping of the controller's complex pair
    higher_modes: bool = True        # the case's slosh modes n >= 2 must not be destabilised:
    higher_mode_decay: float = 0.5   # ... closed-loop decay rate >= this x their open-loop one
    significant: float = 0.02        # a worst point 2 % above the set's value joins the set
    max_rounds: int = 6

    def __post_init__(self):
        for k in ('shape_weight', 'rolloff_weight', 'impulse_weight', 'damping_weight',
                  'zeta_cl', 'significant', 'higher_mode_decay', 'stroke_weight',
                  'stroke_per_amplitude'):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'goal {k} must be >= 0 and finite, got {v!r}')
        for k in ('crossover_band', 'min_decay', 'max_modulus', 'min_damping', 'slope_tolerance'):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'goal {k} must be positive and finite, got {v!r}')
        if self.crossover_band <= 1.0:
            raise ValueError(f'goal crossover_band must be > 1, got {self.crossover_band}')
        if self.max_rounds < 1:
            raise ValueError(f'goal max_rounds must be >= 1, got {self.max_rounds}')


# ---- parameter transform: x (optimiser) <-> p, the sign of V fixed per start -----------------
# x = (log |V|, asinh z1, log z2, log wn/w0, log w1/w0, log w2/w0): z1 linear near 0 (notch,
# right-half-plane zeros for z1 < 0), logarithmic when large (z1 >> 1: zeros at wn / (2 z1) and
# 2 z1 wn, a differentiator in between)
Z1_RANGE = (-3.0, 1000.0)


def _bounds(goals: Goals):
    return [(np.log(1e-9), np.log(1.0)), tuple(np.arcsinh(Z1_RANGE)),
            (np.log(goals.min_damping), np.log(10.0)),
            (np.log(0.05), np.log(50.0)),
            (np.log(goals.min_decay), np.log(goals.max_modulus)),
            (np.log(goals.min_decay), np.log(goals.max_modulus))]


def _to_p(x, w0, sign):
    return np.array([sign * np.exp(x[0]), np.sinh(x[1]), np.exp(x[2]), w0 * np.exp(x[3]),
                     w0 * np.exp(x[4]), w0 * np.exp(x[5])])


def _to_x(p, w0):
    V, z1, z2, wn, w1, w2 = p
    return np.array([np.log(abs(V)), np.arcsinh(z1), np.log(z2), np.log(wn / w0),
                     np.log(w1 / w0), np.log(w2 / w0)])


def _clip_x(x, bounds):
    lo, hi = np.array(bounds).T
    return np.clip(x, lo, hi)


def _notch_poles(p):
    _V, _z1, z2, wn, _w1, _w2 = p
    return np.roots([1.0, 2 * z2 * wn, wn ** 2])


# ---- soft goals -------------------------------------------------------------------------------
def _tamed(x, knee=1e3):
    """``x`` up to ``knee``, logarithmic above it (inf: a large finite number): the optimiser's
    trial steps can leave the stable set, where the engage response grows to 1e200 and more;
    squared, that overflowed the objective (found tuning damper_600L's reference at 600 l)."""
    if x <= knee:
        return x
    return knee * (1.0 + math.log(min(x, 1e300) / knee))


class _Soft:
    def __init__(self, dm, reference, goals: Goals, omega):
        self.goals = goals
        self.w0 = dm.omega0
        self.omega = omega
        self.logw = np.log(omega)
        nom = dm.physical.nominal()
        iy, iu = nom.output_labels.index('y'), nom.input_labels.index('u')
        self.G = mu_bounds.freqresp(nom[iy, iu], omega)[0, 0]        # u -> y nominal
        self.wc = dm.weights.omega_c(self.w0)
        self._engage_model(nom)
        self.ref = reference
        if reference is not None:
            self.Kref = mu_bounds.freqresp(reference, omega)[0, 0]
            self.x_ref = self._crossover(self.Kref) or 1.3 * self.w0
            self.slope_ref = self._slope(np.abs(self.Kref * self.G), self.x_ref)
            self.t = np.linspace(0.0, 2.0 * 2 * np.pi / self.w0, 300)
            r = ct.impulse_response(ct.ss(reference), self.t)
            self.h_ref = np.asarray(r.outputs).ravel()
            self.h_norm = float(np.sqrt(np.trapezoid(self.h_ref ** 2, self.t)))
        else:
            self.Kref, self.x_ref, self.slope_ref = None, 1.3 * self.w0, None

    def _engage_model(self, G):
        """Matrices of the nominal loop for the engage response: plant u -> (y, a_h), the slosh
        displacement state, the time step (a 40th of the period) and horizon (5 periods)."""
        iu = G.input_labels.index('u')
        iy, ia = G.output_labels.index('y'), G.output_labels.index('a_h')
        self.eng_P = ct.ss(G.A, G.B[:, iu:iu + 1], G.C[iy:iy + 1], G.D[iy:iy + 1, iu:iu + 1])
        self.eng_Ca = G.C[ia]
        self.eng_Dau = float(G.D[ia, iu])
        self.eng_iD = next(i for i, n in enumerate(G.state_labels) if n.endswith('slosh_Delta'))
        self.eng_h = 2 * np.pi / self.w0 / 40
        self.eng_steps = 200

    def stroke_ratio(self, p):
        """max |x_h| / Delta(0) of the linear engage response on the nominal loop: slosh
        displaced, everything else at rest, the hexapod position the applied acceleration
        integrated twice (the stroke loop in the plant brings it back)."""
        Ak, Bk, Ck, Dk = structure_matrices(p)          # strictly proper: u = Ck xk
        Acl = wc.closed_loop_matrix(self.eng_P, (Ak, Bk, Ck, Dk))
        n, nk = self.eng_P.nstates, Ak.shape[0]
        N = Acl.shape[0]
        A = np.zeros((N + 2, N + 2))
        A[:N, :N] = Acl
        A[N, :n] = self.eng_Ca                          # v_h' = a_h
        A[N, n:n + nk] = self.eng_Dau * Ck[0]
        A[N + 1, N] = 1.0                               # x_h' = v_h
        # states at t_k = k h, k = 0 .. 2^m - 1, by doubling: [X, Phi^m X]
        P = scipy.linalg.expm(A * self.eng_h)
        X = np.zeros((N + 2, 1))
        X[self.eng_iD, 0] = 1.0
        with np.errstate(over='ignore', invalid='ignore'):     # a growing response: inf below
            while X.shape[1] <= self.eng_steps:
                X = np.hstack([X, P @ X])
                P = P @ P
        r = float(np.max(np.abs(X[-1, :self.eng_steps + 1])))
        return r if math.isfinite(r) else math.inf

    def _slope(self, L, wx):
        """d log|L| / d log omega at wx, interpolated (continuous in the parameters)."""
        s = np.gradient(np.log(L), self.logw)
        return float(np.interp(np.log(wx), self.logw, s))

    def _crossover(self, C):
        L = np.abs(C * self.G)
        above = np.nonzero(L >= 1.0)[0]
        if len(above) == 0 or above[-1] == len(L) - 1:
            return None
        i = above[-1]
        l0, l1 = np.log(L[i]), np.log(L[i + 1])
        f = l0 / (l0 - l1)
        return float(np.exp(self.logw[i] + f * (self.logw[i + 1] - self.logw[i])))

    def penalties(self, p, C):
        g = self.goals
        out = {}
        # open-loop shape: last crossover in the band, slope like the reference's
        L = np.abs(C * self.G)
        wx = self._crossover(C)
        if wx is None:
            out['shape'] = 1.0
        else:
            lo, hi = self.x_ref / g.crossover_band, self.x_ref * g.crossover_band
            miss = max(0.0, np.log(lo / wx), np.log(wx / hi))
            slope = 0.0 if self.slope_ref is None else \
                max(0.0, abs(self._slope(L, wx) / self.slope_ref - 1.0) - g.slope_tolerance)
            out['shape'] = miss ** 2 + slope ** 2
        # roll-off above omega_c
        hf = self.omega >= self.wc
        mag = np.abs(C[hf])
        if self.Kref is not None:
            bound = 2.0 * np.abs(self.Kref[hf])
        else:
            c_wc = np.abs(structure_response(p, np.array([self.wc])))[0]
            bound = c_wc * self.wc / self.omega[hf]
        out['rolloff'] = float(np.mean(np.maximum(0.0, np.log(mag / bound)) ** 2))
        # hexapod stroke of the engage response
        out['stroke_ratio'] = self.stroke_ratio(p)
        out['stroke'] = _tamed(max(0.0, out['stroke_ratio'] / g.stroke_per_amplitude - 1.0)) ** 2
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
                g.impulse_weight * pen['impulse'] + g.damping_weight * pen.get('damping', 0.0) +
                g.stroke_weight * pen['stroke'])


def _closed_loop_poles(sp, Kss):
    return np.linalg.eigvals(wc.closed_loop_matrix(sp.P, Kss))


def _damping_shortfall(poles, w0, zeta_cl):
    """Largest shortfall of the damping ratio below zeta_cl among the closed-loop poles with
    modulus in [w0/2, 2 w0] (the slosh mode and whatever the loop puts next to it)."""
    m = np.abs(poles)
    sel = poles[(m >= 0.5 * w0) & (m <= 2.0 * w0)]
    if len(sel) == 0:
        return 0.0
    zeta = -sel.real / np.abs(sel)
    return float(max(0.0, zeta_cl - zeta.min()))


def higher_modes_loop(dm, values):
    """``u -> y`` of the physical loop at the real block ``values`` with the case's higher slosh
    modes (Dodge, n >= 2; the design model has the first only) in the estimate, or None if the
    case has no higher mode. Mode n moves its mass ``m_n`` relative to the tank, which the
    estimator counts as rigid (``m_r`` includes it): the estimate gains
    ``LP_sensor m_n s^2 / (s^2 + 2 zeta_n w_n s + w_n^2) a_h``, with ``w_n`` scaled like the
    first mode by the value of k."""
    case = dm.case
    modes = case.modes[1:]
    if not modes:
        return None
    G = dm.physical.sample(values)
    iu = G.input_labels.index('u')
    P2 = ct.ss(G.A, G.B[:, iu:iu + 1],
               G.C[[G.output_labels.index('y'), G.output_labels.index('a_h')], :],
               G.D[[G.output_labels.index('y'), G.output_labels.index('a_h')], iu:iu + 1])
    kf = np.sqrt(float(values.get('k', case.k)) / case.k)
    H = None
    for m in modes:
        w = m.omega * kf
        Hn = ct.ss(ct.tf([m.mass, 0.0, 0.0], [1.0, 2 * m.zeta * w, w * w]))
        H = Hn if H is None else ct.parallel(H, Hn)
    ws = 2 * np.pi * case.rig.sensor_bandwidth_hz
    H = ct.series(H, ct.ss(ct.tf([ws], [1.0, ws])))
    # [y, a_h] -> y + H a_h
    M = ct.ss(H.A, np.hstack([np.zeros((H.nstates, 1)), H.B]), H.C, [[1.0, float(H.D[0, 0])]])
    return ct.series(P2, M)


def higher_modes_decay(case):
    """Smallest open-loop decay rate ``zeta_n w_n`` (1/s) of the modes n >= 2."""
    return min((m.zeta * m.omega for m in case.modes[1:]), default=np.inf)


# ---- the tuning problem on a model set --------------------------------------------------------
class _Problem:
    """Hard requirement, constraints and soft goals for one sign of V, with a cache (SLSQP asks
    objective and constraints at the same points)."""

    def __init__(self, dm, soft: _Soft, goals: Goals, model_set, sign, hm_cache=None,
                 hm_points=None):
        self.dm, self.soft, self.goals, self.set, self.sign = dm, soft, goals, model_set, sign
        # the higher modes are checked on their own points (the corners of the box besides the
        # set): their growth is largest at a corner, which the worst-case search need not visit
        self.hm_points = hm_points if hm_points is not None else [sp.values for sp in model_set]
        self.w0 = dm.omega0
        self.bounds = _bounds(goals)
        self._key, self._val = None, None
        self.evaluations = 0
        self.hm_cache = {} if hm_cache is None else hm_cache
        self.hm_rate = goals.higher_mode_decay * higher_modes_decay(dm.case)
        self.use_hm = goals.higher_modes and np.isfinite(self.hm_rate)

    def hm_plant(self, values):
        key = tuple(sorted(values.items()))
        if key not in self.hm_cache:
            self.hm_cache[key] = higher_modes_loop(self.dm, values)
        return self.hm_cache[key]

    def eval(self, x):
        key = (x.tobytes(), len(self.set), len(self.hm_points), len(self.soft.omega))
        if key == self._key:
            return self._val
        self.evaluations += 1
        p = _to_p(x, self.w0, self.sign)
        C = structure_response(p, self.soft.omega)
        Kss = structure_matrices(p)
        g, absc, damp, hm = [], [], 0.0, []
        for sp in self.set:
            ev = _closed_loop_poles(sp, Kss)
            absc.append(float(np.max(ev.real)) if len(ev) else -np.inf)
            g.append(wc.requirement_channels(sp, C))
            damp = max(damp, _damping_shortfall(ev, self.w0, self.goals.zeta_cl))
        if self.use_hm:
            for values in self.hm_points:
                ev = np.linalg.eigvals(wc.closed_loop_matrix(self.hm_plant(values), Kss))
                hm.append(float(np.max(ev.real)))
        pen = self.soft.penalties(p, C)
        pen['damping'] = damp ** 2 / max(self.goals.zeta_cl, 1e-9) ** 2
        g = np.concatenate([q.ravel() for q in g])
        val = {'p': p, 'C': C, 'g': g, 'hard': float(np.max(g)), 'abscissa': np.array(absc),
               'hm_abscissa': np.array(hm), 'pen': pen, 'soft': self.soft.total(pen)}
        self._key, self._val = key, val
        return val

    def feasible(self, x):
        """Every member's loop stable (and its higher modes decaying at the asked rate)."""
        v = self.eval(x)
        return bool(np.all(v['abscissa'] < 0) and np.all(v['hm_abscissa'] <= -self.hm_rate))

    def total(self, x):
        """Hard requirement on the set plus the soft goals; inf if infeasible."""
        v = self.eval(x)
        if not self.feasible(x):
            return np.inf
        return v['hard'] + v['soft']

    def start_score(self, x):
        """For ranking starting points: inf if a member is unstable, else the objective plus
        the higher modes' shortfall (SLSQP can still reach their constraint)."""
        v = self.eval(x)
        if not np.all(v['abscissa'] < 0):
            return np.inf
        short = float(np.sum(np.maximum(0.0, -self.hm_margin(x))))
        return v['hard'] + v['soft'] + short

    def hm_margin(self, x):
        """Constraint values for the higher modes (>= 0: decaying at the asked rate)."""
        v = self.eval(x)
        return -v['hm_abscissa'] / self.hm_rate - 1.0 if self.use_hm else np.zeros(0)

    def pole_margin(self, x):
        """>= 0 inside the controller pole region: Re <= -min_decay w0, |p| <= max_mod w0."""
        q = _notch_poles(_to_p(x, self.w0, self.sign))
        return np.array([-np.max(q.real) / (self.goals.min_decay * self.w0) - 1.0,
                         1.0 - np.max(np.abs(q)) / (self.goals.max_modulus * self.w0)])

    def tune(self, x0, maxiter=120):
        """SLSQP on the epigraph ``min t + soft(x) s.t. t >= g(x), stable, poles in region``."""
        x0 = _clip_x(np.asarray(x0, dtype=float), self.bounds)
        t0 = self.eval(x0)['hard'] * 1.001
        n = len(x0)
        margin = 1e-4 * self.w0

        def fun(z):
            return z[-1] + self.eval(z[:n])['soft']

        def cons(z):
            v = self.eval(z[:n])
            return np.concatenate([z[-1] - v['g'], -v['abscissa'] / margin - 1.0,
                                   self.pole_margin(z[:n]), self.hm_margin(z[:n])])

        res = scipy.optimize.minimize(
            fun, np.append(x0, t0), method='SLSQP',
            bounds=self.bounds + [(0.0, None)],
            constraints=[{'type': 'ineq', 'fun': cons}],
            options={'maxiter': maxiter, 'ftol': 1e-7})
        x = _clip_x(res.x[:n], self.bounds)
        # SLSQP may end on an infeasible point: keep the start if it is better
        if not (self.total(x) <= self.total(x0)):
            x = x0
        return x, self.total(x)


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
    goals: Goals = field(default_factory=Goals)
    reference: bool = False
    higher_modes: dict = field(default_factory=dict)
    converged: bool = False           # the last worst point was within `significant` of the set
    K_shaped: ct.StateSpace | None = None   # F C with a shaping filter (else C)

    def params_dict(self) -> dict:
        return {k: float(v) for k, v in zip(PARAM_NAMES, self.params)}

    def design_data(self) -> dict:
        g = self.goals
        return {
            'method': 'fixed-structure robust tuning over a growing worst-case model set '
                      '(paper: robust systune, Apkarian 2015): epigraph SLSQP on the gridded '
                      'requirement from several starts, exact norms (slycot ab13dd)',
            'structure': 'V (s^2 + 2 z1 wn s + wn^2)/(s^2 + 2 z2 wn s + wn^2) w1/(s+w1) '
                         'w2/(s+w2)',
            'parameters': self.params_dict(),
            'goals': {k: getattr(g, k) for k in g.__dataclass_fields__},
            'impulse_reference': self.reference,
            'worst_case_requirement_exact': self.worst_case,
            'worst_values': {k: float(v) for k, v in self.worst_values.items()},
            'model_set': [{'values': {k: float(x) for k, x in v.items()},
                           'requirement_exact': float(n)}
                          for v, n in zip(self.set_values, self.set_norms)],
            'soft_goal_penalties': self.penalties,
            'higher_modes': self.higher_modes,
            'mu_peak': self.mu_peak,
            'mu_rs_peak': self.mu_rs_peak,
            'robust_stability_margin': 1.0 / self.mu_rs_peak if self.mu_rs_peak > 0 else None,
            'rounds': self.rounds,
            'converged': self.converged,
            'seconds': self.seconds,
        }


def _fit_structure(reference, w0, omega, goals):
    """Least-squares fit of the structure to the reference frequency response (log magnitude
    and phase) between omega0/3 and 5 omega0: the first start. Returns (x, sign)."""
    band = (omega >= w0 / 3) & (omega <= 5 * w0)
    Kr = mu_bounds.freqresp(reference, omega[band])[0, 0]
    lo, hi = np.array(_bounds(goals)).T
    best = None
    for sign in (1.0, -1.0):
        def res(x):
            e = structure_response(_to_p(x, w0, sign), omega[band]) / Kr
            return np.concatenate([np.log(np.abs(e)), np.angle(e)])
        x0 = _to_x([np.abs(Kr).mean(), 0.5, 0.5, w0, 5 * w0, 10 * w0], w0)
        r = scipy.optimize.least_squares(res, x0, bounds=(lo, hi), max_nfev=300)
        if best is None or r.cost < best[0]:
            best = (r.cost, r.x, sign)
    return best[1], best[2]


def design_fixed(case, reference=None, weights=PAPER_LIKE, goals: Goals = Goals(),
                 starts: int = 4, seed: int = 0, progress=print, grid=(80, 40),
                 worst_starts: int = 6, mu_check: bool = True,
                 initial_set: str = 'corners', shaping=None) -> FixedDesign:
    """Tune the structure for ``case`` (see the module docstring). ``reference``: the mu
    controller (an LTI system) for the shape, roll-off and impulse goals. ``grid``: (points,
    dense points near omega0) of the design frequency grid. ``mu_check``: compute the mixed mu
    of the result (robust performance and stability) for the report. ``initial_set``:
    ``'corners'`` (nominal and the corners of the real parameter box, the default) or
    ``'nominal'`` (the nominal plant alone; it can end in a brittle local optimum that the
    re-tunes on the growing set do not leave, docs/history.md). ``shaping``: a fixed filter
    ``F`` (transfer function) in series with the structure, inside every model of the tuning
    (``lft_model.build_design_model(shaping=F)``); the controller is then ``F C``
    (:attr:`FixedDesign.K_shaped`)."""
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    if starts < 1:
        raise ValueError(f'fixed design: starts must be >= 1, got {starts}')
    if reference is not None:
        reference = ct.ss(reference)
        if reference.ninputs != 1 or reference.noutputs != 1:
            raise ValueError(f'fixed design: the reference controller must be SISO (slosh force '
                             f'in, acceleration out), got {reference.noutputs}x'
                             f'{reference.ninputs}')
        if reference.nstates and np.max(np.linalg.eigvals(reference.A).real) >= 0:
            raise ValueError('fixed design: the reference controller is unstable; its impulse '
                             'response cannot be a goal')
    dm = build_design_model(case, weights, shaping=shaping)
    w0 = dm.omega0
    omega = dm.omega_grid(*grid)
    soft = _Soft(dm, reference, goals, omega)
    names = wc.real_block_names(dm)
    model_set = [wc.sample_plant(dm, {n: dm.blocks[n].nominal for n in names}, omega)]
    blocks = [dm.blocks[n] for n in names]
    corners = [{b.name: b.value(d) for b, d in zip(blocks, corner)}
               for corner in itertools.product((-1.0, 1.0), repeat=len(blocks))]
    if initial_set == 'corners':
        model_set += [wc.sample_plant(dm, vals, omega) for vals in corners]
    elif initial_set != 'nominal':
        raise ValueError(f"fixed design: initial_set must be 'nominal' or 'corners', got "
                         f"{initial_set!r}")
    hm_cache = {}
    hm_points = [sp.values for sp in model_set]
    hm_points += [vals for vals in corners if vals not in hm_points]
    problems = {s: _Problem(dm, soft, goals, model_set, s, hm_cache, hm_points)
                for s in (1.0, -1.0)}

    # starting points: a coarse grid of shapes (gain set to the reference's |K(j omega0)|, both
    # signs) and the least-squares fit to the reference; the best few stable ones
    gain0 = (abs(mu_bounds.freqresp(reference, [w0])[0, 0, 0]) if reference is not None
             else 0.8 * 2 * goals.zeta_cl * w0 ** 2 / case.k)   # a_h ~ 2 zeta w0 Delta'
    cands = []
    for wn_r in (0.5, 1.0, 2.0, 4.0):
        for z1 in (0.5, 2.0, 8.0, 100.0):
            for z2 in (0.3, 0.8):
                for wl in (5.0, 15.0):
                    p = np.array([1.0, z1, z2, wn_r * w0, wl * w0, 2 * wl * w0])
                    p[0] = gain0 / abs(structure_response(p, np.array([w0]))[0])
                    for sgn in (1.0, -1.0):
                        cands.append((_to_x(p, w0), sgn))
    if reference is not None:
        cands.append(_fit_structure(reference, w0, omega, goals))
    scored = sorted(((problems[s].start_score(x), i) for i, (x, s) in enumerate(cands)),
                    key=lambda t: t[0])
    picked = [cands[i] for v, i in scored if np.isfinite(v)][:starts]
    if not picked:
        raise RuntimeError(f'fixed design {case.name}: none of {len(cands)} start shapes '
                           'stabilises the nominal loop')
    say(f'fixed {case.name}: omega0 {w0:.3f} rad/s, {len(omega)} frequencies, {len(cands)} '
        f'start shapes, {len(picked)} stable ones tuned (best start {scored[0][0]:.4f}), '
        f'{time.perf_counter() - t0:.1f} s')

    rounds = []
    results = []
    for j, (x0, s) in enumerate(picked):
        x, f = problems[s].tune(x0)
        results.append((f, j, x, s))
        say(f'  start {j}: V {"+" if s > 0 else "-"}, objective {problems[s].start_score(x0):.4f}'
            f' -> {f:.4f}, {time.perf_counter() - t0:.1f} s')
    results.sort(key=lambda r: r[0])
    best_f, _, best_x, best_s = results[0]
    if not np.isfinite(best_f):
        raise RuntimeError(f'fixed design {case.name}: no start reached a point where every '
                           'member is stable' + (' and the higher slosh modes decay at '
                                                 f'{problems[best_s].hm_rate:.3g} 1/s'
                                                 if problems[best_s].use_hm else ''))
    # keep the runner-up of another shape as a second start for the later rounds
    second = next(((x, s) for f, _, x, s in results[1:] if np.isfinite(f) and
                   np.linalg.norm(x - best_x) > 0.3), None)
    worst_vals = {}
    converged = False
    for rnd in range(goals.max_rounds):
        if rnd > 0:
            pool = [(best_x, best_s)] + ([second] if second is not None else [])
            tuned = [(problems[s].tune(x) + (s,)) for x, s in pool]
            tuned.sort(key=lambda r: r[1])
            if second is not None:
                second = (tuned[1][0], tuned[1][2]) if len(tuned) > 1 else None
            best_x, best_f, best_s = tuned[0]
        prob = problems[best_s]
        p = _to_p(best_x, w0, best_s)
        K = structure_ss(p)
        C = structure_response(p, omega)
        set_value = prob.eval(best_x)['hard']
        worst, worst_vals = wc.worst_case_search(dm, K, omega, starts=worst_starts,
                                                 seed=seed + rnd, Cresp=C)
        # the grid follows the exact norm of the worst point
        wsp = wc.sample_plant(dm, worst_vals, omega)
        exact, w_peak = wc.exact_requirement(wsp, K, return_frequency=True)
        grid_note = ''
        if exact > worst * (1 + 0.5 * goals.significant) and w_peak > 0 and \
                np.min(np.abs(omega - w_peak)) > 1e-6 * w_peak:
            omega = np.unique(np.append(omega, w_peak))
            _regrid(dm, soft, model_set, omega, reference)
            wsp = wc.sample_plant(dm, worst_vals, omega)
            set_value = prob.eval(best_x)['hard']
            grid_note = f', grid + {w_peak:.3g} rad/s'
        worst = max(worst, exact)
        pen = prob.eval(best_x)['pen']
        rounds.append({'round': rnd, 'set_size': len(model_set), 'objective': float(best_f),
                       'set_requirement': float(set_value), 'worst_found': float(worst),
                       'worst_values': {k: float(v) for k, v in worst_vals.items()},
                       'params': dict(zip(PARAM_NAMES, map(float, p))),
                       'penalties': {k: float(v) for k, v in pen.items()}})
        say(f'  round {rnd}: {len(model_set)} plants, requirement on the set {set_value:.4f}, '
            f'worst found {worst:.4f} (exact) at {_fmt(worst_vals)}, objective {best_f:.4f} '
            f'(soft {_fmt(pen)}){grid_note}, {time.perf_counter() - t0:.1f} s')
        if worst <= set_value * (1 + goals.significant):
            converged = True
            break
        model_set.append(wsp)
        hm_points.append(wsp.values)
    else:
        say(f'  stopped after {goals.max_rounds} rounds: the worst point is still '
            f'{100 * (worst / set_value - 1):.1f} % above the set')

    p = _to_p(best_x, w0, best_s)
    K = structure_ss(p)
    norms = [wc.exact_requirement(sp, K) for sp in model_set]
    worst_exact = max(norms + [wc.exact_requirement(wc.sample_plant(dm, worst_vals, omega), K)])
    final = problems[best_s].eval(best_x)
    pen = {k: float(v) for k, v in final['pen'].items()}
    hm = {}
    if len(case.modes) > 1:
        hm_abs = [float(np.max(np.linalg.eigvals(wc.closed_loop_matrix(
            higher_modes_loop(dm, v), structure_matrices(p))).real)) for v in hm_points]
        hm = {'modes': [{'n': m.n, 'omega_rad_s': m.omega, 'mass_kg': m.mass, 'zeta': m.zeta}
                        for m in case.modes[1:]],
              'constrained': bool(goals.higher_modes),
              'open_loop_decay_1_s': float(higher_modes_decay(case)),
              'closed_loop_slowest_decay_1_s': float(-max(hm_abs))}
        say(f'  higher slosh modes {", ".join(f"{m.omega:.2f}" for m in case.modes[1:])} rad/s: '
            f'in the loop, its slowest pole on the set and the corners decays at '
            f'{-max(hm_abs):.4f} 1/s '
            f'(their open loop {higher_modes_decay(case):.4f})')
    rp = rs = float('nan')
    if mu_check:
        # mixed mu of the result, for comparison with the mu design
        N = mu_synthesis.closed_loop(dm.P(), K, 1, 1)
        om_mu = dm.omega_grid()
        R = mu_bounds.freqresp(N, om_mu)
        n = dm.structure.n
        rp = mu_bounds.mu_sweep(R, dm.structure_rp, om_mu).peak
        rs = mu_bounds.mu_sweep(R[:n, :n], dm.structure, om_mu).peak
    if shaping is not None:
        d_shaped = ct.ss(ct.series(K, ct.ss(shaping)))
    d = FixedDesign(p, K, worst_exact, [sp.values for sp in model_set], norms, worst_vals,
                    pen, rp, rs, rounds, time.perf_counter() - t0, goals, reference is not None,
                    hm, converged)
    say(f'fixed {case.name}: {_fmt(d.params_dict())}; worst-case requirement (exact, ab13dd) '
        f'{worst_exact:.4f}; mixed mu {rp:.4f}, robust stability mu {rs:.4f}; '
        f'{d.seconds:.1f} s')
    # what the file holds: the files start cold, and the series form comes back late
    d.K_shaped = controller_file.cold_start_realisation(K if shaping is None else d_shaped)
    return d


def _regrid(dm, soft, model_set, omega, reference):
    """Recompute the frequency responses of the set and the soft goals on a new grid."""
    for i, sp in enumerate(model_set):
        model_set[i] = wc.sample_plant(dm, sp.values, omega)
    fresh = _Soft(dm, reference, soft.goals, omega)
    soft.__dict__.update(fresh.__dict__)


def _fmt(vals):
    return '{' + ', '.join(f'{k}={v:.4g}' for k, v in vals.items()) + '}'
