"""Analysis of a designed controller on the uncertain loop.

- :func:`robustness`: robust-stability mu (margin ``1/peak``), robust-performance mu (the
  worst-case gain of the weighted loop over the uncertainty set is ``<= peak``), nominal
  performance, with lower bounds (certified perturbations, :func:`mu_bounds.mu_lower`).
- :func:`higher_mode_decay`: do the tank's slosh modes n >= 2 (not in the design model) still
  decay with the controller in the loop, over a grid of the real parameter box?
- :func:`worst_case_gain`: the worst case over the real parameters, searched, with the exact
  H-infinity norm at the worst point (``worstcase``).
- :func:`closed_loop` / :func:`engage_response`: the linear closed loop on a member of the
  uncertainty set, engaged at a maximum of the slosh force (``Delta = A0``, ``Delta' = 0``,
  controller state 0), with cycles to 10 % residual amplitude and the hexapod stroke (with the
  model's outer stroke loop).
- transfer functions: disturbance ``F_d -> Delta'`` open vs closed loop for random plants,
  noise -> command, controller frequency and impulse responses.
- :func:`run_statistics`: median / p95 / max of cycles to 10 % and stroke over runs.
- :func:`higher_mode_floor`: what damping the first mode at a given ratio leaves in the modes
  n >= 2, for a platform that moves as an ideal viscous damper of the first mode would.

The paper-like figures drawn from these are in ``analysis_plots``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import control as ct
import numpy as np

from slosh_model.metrics import cycles_to_fraction

from . import mu_bounds, mu_synthesis
from .lft_model import DesignModel, PERF_INPUTS

__all__ = ['closed_loop', 'engage_response', 'worst_case_gain', 'EngageMetrics', 'random_values',
           'robustness', 'Robustness', 'disturbance_responses', 'noise_to_command', 'impulse',
           'batch_linear', 'run_statistics', 'higher_mode_decay', 'describe_higher_modes',
           'higher_mode_floor']


def _integrators():
    v = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=['a_h'], outputs=['v_h'], states=['v_h'],
              name='int_v')
    x = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=['v_h'], outputs=['x_h'], states=['x_h'],
              name='int_x')
    return v, x


def closed_loop(dm: DesignModel, K, values=None, open_loop: bool = False) -> ct.StateSpace:
    """Physical loop at given uncertain values (missing: nominal) closed with ``u = K y``
    (with the model's stroke loop, if it has one). Inputs ``[n, F_d]``; outputs
    ``[Delta, Delta_dot, a_h, F_slosh, y, u, u_app, v_h, x_h]`` (``x_h``: the hexapod position,
    the acceleration integrated twice). ``open_loop=True`` gives the same with ``u = 0``."""
    G = dm.physical.sample(values or {})
    G = ct.ss(G.A, G.B, G.C, G.D, inputs=G.input_labels, outputs=G.output_labels,
              states=G.state_labels, name='plant')
    if open_loop:
        Kc = ct.ss([], [], [], [[0.0]], inputs=['y'], outputs=['u'], name='controller')
    else:
        K = ct.ss(K)
        Kc = ct.ss(K.A, K.B, K.C, K.D, inputs=['y'], outputs=['u'], name='controller',
                   **({'states': [f'K{i}' for i in range(K.nstates)]} if K.nstates else {}))
    vi, xi = _integrators()
    outs = ['Delta', 'Delta_dot', 'a_h', 'F_slosh', 'y', 'u', 'u_app', 'v_h', 'x_h']
    T = ct.interconnect([G, Kc, vi, xi], inplist=PERF_INPUTS, outlist=outs, check_unused=False)
    return ct.ss(T.A, T.B, T.C, T.D, inputs=PERF_INPUTS, outputs=outs, states=T.state_labels)


@dataclass
class EngageMetrics:
    cycles_to_10pct: float      # open-loop periods until the amplitude stays below 10 %
    stroke: float               # m, max |x_h| over the evaluation window
    peak_acceleration: float    # m/s^2
    terminal_velocity: float    # m/s, hexapod velocity at the end (the stroke loop removes it)
    stable: bool


def engage_response(dm: DesignModel, K, values=None, amplitude: float = 0.055,
                    periods: float = 8.0, samples_per_period: int = 400):
    """Linear closed-loop response after engaging at a slosh-force maximum (with the model's
    outer stroke loop, as in the graph). Returns ``(t, signals dict, EngageMetrics)``;
    amplitude is the energy-equivalent ``sqrt(Delta^2 + Delta'^2 / omega^2)`` with the plant's
    own omega; stroke is ``max |x_h|``."""
    cl = closed_loop(dm, K, values)
    case = dm.case
    k = (values or {}).get('k', case.k)
    omega = np.sqrt(k / case.m_s)
    labels = list(cl.state_labels)
    # the two output integrators (v_h, x_h) are downstream of the loop: leave them out
    loop = [i for i, n in enumerate(labels) if not n.startswith(('int_v', 'int_x'))]
    ev = np.linalg.eigvals(cl.A[np.ix_(loop, loop)])
    stable = bool(np.all(ev.real < 0))
    iD = next(i for i, n in enumerate(labels) if n.endswith('slosh_Delta'))
    x0 = np.zeros(cl.nstates)
    x0[iD] = amplitude
    T = periods * case.period
    t = np.linspace(0.0, T, int(periods * samples_per_period) + 1)
    r = ct.initial_response(cl, t, x0)
    y = np.asarray(r.outputs).reshape(len(cl.output_labels), -1)
    sig = dict(zip(cl.output_labels, y))
    amp = np.sqrt(sig['Delta'] ** 2 + (sig['Delta_dot'] / omega) ** 2) / amplitude
    cycles = cycles_to_fraction(t, amp, 0.0, case.period, reference=1.0) if stable else math.inf
    m = EngageMetrics(cycles, float(np.max(np.abs(sig['x_h']))),
                      float(np.max(np.abs(sig['u']))), float(sig['v_h'][-1]), stable)
    sig['amplitude'] = amp
    return t, sig, m


def random_values(dm: DesignModel, n: int, seed: int = 1, real_only: bool = True) -> list:
    """``n`` random members of the uncertainty set (reals uniform; complex blocks random
    stable systems of norm <= 1 unless ``real_only``)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = dm.physical.random_values(rng, complex_bandwidth=10 * dm.omega0)
        if real_only:
            v = {k: x for k, x in v.items() if dm.blocks[k].kind == 'real'}
        out.append(v)
    return out


def batch_linear(dm: DesignModel, K, values_list, **kw):
    """EngageMetrics for each set of values."""
    return [engage_response(dm, K, v, **kw)[2] for v in values_list]


# ---------------------------------------------------------------------------------------------
@dataclass
class Robustness:
    omega: np.ndarray
    rs: mu_bounds.MuSweep          # robust stability (uncertainty blocks)
    rp: mu_bounds.MuSweep          # robust performance (plus performance block)
    nominal_performance: np.ndarray   # max singular value of the weighted nominal loop

    @property
    def stability_margin(self) -> float:
        """1 / peak RS mu: the uncertainty set can grow by this factor before instability."""
        return 1.0 / self.rs.peak

    @property
    def worst_case_gain(self) -> float:
        """Upper bound of the worst-case H-infinity norm of the weighted loop over the set
        (mu RP peak; valid when <= 1 ... the skewed bound is not computed here)."""
        return self.rp.peak

    def summary(self) -> dict:
        return {'mu_rs_peak': self.rs.peak, 'mu_rs_lower': self.rs.lower_peak,
                'mu_rs_peak_omega': self.rs.peak_omega,
                'stability_margin': self.stability_margin,
                'mu_rp_peak': self.rp.peak, 'mu_rp_lower': self.rp.lower_peak,
                'mu_rp_peak_omega': self.rp.peak_omega,
                'nominal_performance_peak': float(np.max(self.nominal_performance))}


def robustness(dm: DesignModel, K, omega=None, lower_at: int = 3,
               lower_every: int = 0) -> Robustness:
    """RS and RP mu of the loop with ``K`` on ``omega`` (default the design grid); lower
    bounds at the ``lower_at`` highest local maxima and, with ``lower_every = k``, at every
    k-th grid point too (for plots). Raises ValueError if the nominal loop is unstable (mu of
    an unstable loop means nothing)."""
    omega = dm.omega_grid() if omega is None else np.asarray(omega, dtype=float)
    if lower_every < 0:
        raise ValueError(f'lower_every must be >= 0, got {lower_every}')
    N = mu_synthesis.closed_loop(dm.P(), K, dm.nmeas, dm.ncon)
    if not mu_synthesis._stable(N):
        raise ValueError(f'the controller ({ct.ss(K).nstates} states) does not stabilise the '
                         'nominal design loop; no robustness analysis')
    R = mu_bounds.freqresp(N, omega)
    n = dm.structure.n
    out = []
    for Rs, st in ((R[:n, :n], dm.structure), (R, dm.structure_rp)):
        sw = mu_bounds.mu_sweep(Rs, st, omega, lower_at=lower_at)
        if lower_every:
            low = np.full(len(omega), np.nan) if sw.lower is None else sw.lower.copy()
            for i in range(0, len(omega), lower_every):
                if np.isnan(low[i]):
                    low[i] = mu_bounds.mu_lower(Rs[:, :, i], st)[0]
            sw = mu_bounds.MuSweep(sw.omega, sw.upper, sw.d, sw.g, low)
        out.append(sw)
    nomp = np.array([np.linalg.norm(R[n:, n:, i], 2) for i in range(len(omega))])
    return Robustness(omega, out[0], out[1], nomp)


def higher_mode_band(case):
    """``(lo, hi, open_loop_decay)``: where closed-loop poles count as the modes n >= 2' (rad/s;
    0.85 w_2 .. 1.15 w_last sqrt(1 + k range): the modes move with k) and their slowest own
    decay rate (1/s). The case must have a second mode."""
    r = float(case.uncertainty['k'])
    return (0.85 * min(m.omega for m in case.modes[1:]),
            1.15 * max(m.omega for m in case.modes[1:]) * np.sqrt(1.0 + r),
            float(min(m.zeta * m.omega for m in case.modes[1:])))


def higher_mode_decay(case, K, k_points: int = 9) -> dict | None:
    """Slowest decay rate (1/s) of the closed-loop poles at the case's slosh modes n >= 2 with
    ``u = K y``, on the loop with those modes (``build_design_model(higher_modes=True)``) over a
    grid of the real parameters: ``k_points`` values of k (the modes' frequencies move with it,
    a lightly damped mode's growth is not monotonic in k), m_r and delay at their ends and
    nominal. Negative: a mode grows. None if the case has one mode.

    Returns ``{'open_loop_decay_1_s', 'closed_loop_slowest_decay_1_s', 'at': values,
    'band_rad_s'}`` (the keys of a fixed design's ``higher_modes`` record); the band is where
    poles count as the higher modes' (0.85 w_2 .. 1.15 w_last sqrt(1 + k range))."""
    from .lft_model import build_design_model
    if len(case.modes) < 2:
        return None
    dm = build_design_model(case, higher_modes=True)
    b = dm.blocks
    lo, hi, open_loop = higher_mode_band(case)
    K = ct.ss(K)
    worst = (np.inf, None)
    for k in np.linspace(b['k'].lo, b['k'].hi, k_points):
        for m_r in (b['m_r'].lo, b['m_r'].nominal, b['m_r'].hi):
            for delay in (b['delay'].lo, b['delay'].nominal, b['delay'].hi):
                vals = {'k': float(k), 'm_r': float(m_r), 'delay': float(delay)}
                p = ct.poles(ct.feedback(dm.loop_plant(vals), K, sign=+1))
                sel = p[(np.abs(p) >= lo) & (np.abs(p) <= hi)]
                if len(sel) and -np.max(sel.real) < worst[0]:
                    worst = (float(-np.max(sel.real)), vals)
    return {'open_loop_decay_1_s': open_loop,
            'closed_loop_slowest_decay_1_s': worst[0], 'at': worst[1],
            'band_rad_s': [float(lo), float(hi)]}


def describe_higher_modes(hm: dict) -> str:
    """One line for a :func:`higher_mode_decay` result, with a WARNING when the modes grow."""
    grows = hm['closed_loop_slowest_decay_1_s'] < 0
    at = ', '.join(f'{k}={v:.4g}' for k, v in (hm.get('at') or {}).items())
    return (f'{"WARNING: " if grows else ""}higher slosh modes (n >= 2): slowest closed-loop '
            f'decay {hm["closed_loop_slowest_decay_1_s"]:.4f} 1/s (open loop '
            f'{hm["open_loop_decay_1_s"]:.4f}){f" at {at}" if at else ""}'
            f'{": they grow with this controller" if grows else ""}')


def higher_mode_floor(case, zeta: float) -> list:
    """Energy-equivalent amplitude of each slosh mode n >= 2 (fraction of the first mode's
    initial amplitude) that damping the first mode at ratio ``zeta`` leaves behind, when the
    platform acceleration is that of an ideal viscous damper of the first mode,
    ``a = 2 zeta w1 x1'`` (then ``x1'' + 2 zeta w1 x1' + w1^2 x1 = 0``) and the modes n >= 2
    (``x_n'' + w_n^2 x_n = -a``, undamped: theirs is ~1e-3) start at rest. With ``r = w_n /
    w1`` the Laplace transform of ``a`` at ``i w_n`` gives the free oscillation left in mode n:
    ``sqrt(m_n / m_1) 2 zeta / |1 - r^2 + 2 i zeta r|`` (energy-equivalent: ``sqrt(k_n / k_1)``
    times the displacement). Not a bound for every controller (one that also damps mode n, or
    times its motion against it, does better), but what a first-mode damper that does not see
    the modes n >= 2 leaves, however well it is tuned. Returns ``[(omega_n, fraction)]``."""
    if not (math.isfinite(zeta) and 0.0 < zeta < 1.0):
        raise ValueError(f'zeta must be in (0, 1), got {zeta!r}')
    m1, w1 = case.modes[0].mass, case.modes[0].omega
    out = []
    for md in case.modes[1:]:
        r = md.omega / w1
        out.append((md.omega, math.sqrt(md.mass / m1) * 2.0 * zeta / abs(1.0 - r * r
                                                                        + 2j * zeta * r)))
    return out


def worst_case_gain(dm: DesignModel, K, starts: int = 6, seed: int = 0) -> dict:
    """Worst case over the real parameters (k, m_r, delay; searched: corners, random points,
    local refinement) of the weighted requirement of ``worstcase.requirement`` (performance
    block and each complex block's own loop), with the exact norm (ab13dd) at the worst point."""
    from . import worstcase as wc
    omega = dm.omega_grid()
    val, vals = wc.worst_case_search(dm, K, omega, starts=starts, seed=seed)
    sp = wc.sample_plant(dm, vals, omega)
    exact = wc.exact_requirement(sp, K) if val < 1e5 else float('inf')
    return {'gain': exact, 'grid_gain': val,
            'values': {k: float(f'{v:.5g}') for k, v in vals.items()}}


def disturbance_responses(dm: DesignModel, K, values_list, omega):
    """|F_d -> Delta'| (m/s per N) open and closed loop for each plant: arrays (n, nf)."""
    op, cl = [], []
    for v in values_list:
        for lst, ol in ((op, True), (cl, False)):
            T = closed_loop(dm, K, v, open_loop=ol)
            i, j = T.output_labels.index('Delta_dot'), T.input_labels.index('F_d')
            lst.append(np.abs(mu_bounds.freqresp(T[i, j], omega)[0, 0]))
    return np.array(op), np.array(cl)


def noise_to_command(dm: DesignModel, K, omega, values=None):
    """|n -> u| in (m/s^2) per N of measurement noise (n scaled by weights.noise removed)."""
    T = closed_loop(dm, K, values)
    i, j = T.output_labels.index('u'), T.input_labels.index('n')
    return np.abs(mu_bounds.freqresp(T[i, j], omega)[0, 0]) / dm.weights.noise


def impulse(sys, t):
    """Impulse response of a SISO system (without the Dirac part of a feedthrough)."""
    r = ct.impulse_response(ct.ss(sys), t)
    return np.asarray(r.outputs).ravel()



def run_statistics(cycles, strokes) -> dict:
    """median / p95 / max of cycles to 10 % and stroke (inf propagates: an unsettled run)."""
    cyc = np.asarray(list(cycles), dtype=float)
    st = np.asarray(list(strokes), dtype=float)
    if cyc.size == 0 or cyc.size != st.size:
        raise ValueError(f'run statistics need as many cycles as strokes, at least one; got '
                         f'{cyc.size} and {st.size}')
    return {'runs': int(cyc.size), 'cycles_p50': _percentile(cyc, 50),
            'cycles_p95': _percentile(cyc, 95), 'cycles_max': float(cyc.max()),
            'stroke_p50': _percentile(st, 50), 'stroke_p95': _percentile(st, 95),
            'stroke_max': float(st.max())}


def _percentile(x, q):
    """np.percentile where a percentile that reaches an inf sample is inf (numpy gives nan
    when it interpolates between two infs)."""
    big = np.finfo(float).max
    v = float(np.percentile(np.where(np.isposinf(x), big, x), q))
    return float('inf') if v > 1e300 else v
