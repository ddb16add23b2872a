"""Analysis of a designed controller on the uncertain loop, and the paper-like figures.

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
- figures (matplotlib, Agg), after the paper's: :func:`figure_mu_design` (its "mu design"
  figure: controller full vs reduced, mu upper/lower, disturbance transfer open vs closed for
  10 random plants, noise to command), :func:`figure_impulse` (controllers' frequency and
  impulse responses, closed-loop responses on random plants), :func:`figure_time` (time
  simulations on random plants, from the batch simulation's traces or the linear model);
  :func:`figures` writes all three.
"""
from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from . import mu_bounds, mu_synthesis
from .lft_model import DesignModel, PERF_INPUTS

__all__ = ['closed_loop', 'engage_response', 'worst_case_gain', 'EngageMetrics', 'random_values',
           'robustness', 'Robustness', 'disturbance_responses', 'noise_to_command', 'impulse',
           'figures', 'figure_mu_design', 'figure_impulse', 'figure_time', 'batch_linear',
           'run_statistics', 'higher_mode_decay', 'describe_higher_modes']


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
    above = np.nonzero(amp > 0.1)[0]
    cycles = float(t[above[-1]] / case.period) if len(above) else 0.0
    if not stable or (len(above) and above[-1] == len(t) - 1):
        cycles = float('inf')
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
    r = float(case.uncertainty['k'])
    lo = 0.85 * min(m.omega for m in case.modes[1:])
    hi = 1.15 * max(m.omega for m in case.modes[1:]) * np.sqrt(1.0 + r)
    K = ct.ss(K)
    worst = (np.inf, None)
    for k in np.linspace(b['k'].lo, b['k'].hi, k_points):
        for m_r in (b['m_r'].lo, b['m_r'].nominal, b['m_r'].hi):
            for delay in (b['delay'].lo, b['delay'].nominal, b['delay'].hi):
                vals = {'k': float(k), 'm_r': float(m_r), 'delay': float(delay)}
                G = dm.physical.sample(vals)
                Guy = G[G.output_labels.index('y'), G.input_labels.index('u')]
                p = ct.poles(ct.feedback(Guy, K, sign=+1))
                sel = p[(np.abs(p) >= lo) & (np.abs(p) <= hi)]
                if len(sel) and -np.max(sel.real) < worst[0]:
                    worst = (float(-np.max(sel.real)), vals)
    return {'open_loop_decay_1_s': float(min(m.zeta * m.omega for m in case.modes[1:])),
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


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path):
    from pathlib import Path
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def _label(name, K):
    return f'{name} ({ct.ss(K).nstates} states)'


def _tf_grid(dm, n=300):
    """Dense grid for transfer-function plots (cheap, unlike mu): 1e-3 .. 200 omega0."""
    return dm.omega0 * np.logspace(-3, np.log10(200.0), n)


def _gapped(x, y):
    """x, y with a NaN where the grid jumps by more than a decade (no line drawn across
    the frequencies the mu grid leaves out)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    cut = np.nonzero(x[1:] > 10 * x[:-1])[0] + 1
    return np.insert(x, cut, np.nan), np.insert(y, cut, np.nan)


def figure_mu_design(dm: DesignModel, controllers: dict, path, full=None, seed: int = 1,
                     robust: dict | None = None, plants: int = 10, omega=None):
    """The paper's mu-design figure: top left controller |K| (full vs reduced, and any other
    controllers), top right mu over frequency (RP upper bound as lines, certified lower bounds
    as markers, RS dashed), bottom left disturbance ``F_d -> Delta'`` open loop (grey) and
    closed loop with the first controller for ``plants`` random plants, bottom right
    measurement noise to command. ``robust``: name -> :class:`Robustness` already computed
    (else computed here on the design grid); ``omega``: the plot grid (default 200 points)."""
    plt = _plt()
    case = dm.case
    omega = _tf_grid(dm) if omega is None else np.asarray(omega, dtype=float)
    fhz = omega / (2 * np.pi)
    f0 = dm.omega0 / (2 * np.pi)
    robust = dict(robust or {})
    fig, ax = plt.subplots(2, 2, figsize=(13, 9))
    a = ax[0, 0]
    if full is not None:
        a.loglog(fhz, np.abs(mu_bounds.freqresp(full, omega)[0, 0]), 'k--', lw=1.2,
                 label=_label('mu full order', full))
    for j, (name, K) in enumerate(controllers.items()):
        a.loglog(fhz, np.abs(mu_bounds.freqresp(K, omega)[0, 0]), color=f'C{j}',
                 label=_label(name, K))
    a.set(title='controller |K(j2$\\pi$f)|', xlabel='f (Hz)', ylabel='(m/s$^2$) / N')
    a.axvline(f0, color='0.5', lw=0.6, ls=':')
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)

    a = ax[0, 1]
    items = list(controllers.items()) + ([('mu full order', full)] if full is not None else [])
    for j, (name, K) in enumerate(items):
        rb = robust.get(name) or robustness(dm, K, lower_at=3, lower_every=4)
        robust[name] = rb
        col = 'k' if K is full else f'C{j}'
        fh = rb.omega / (2 * np.pi)
        a.semilogx(*_gapped(fh, rb.rp.upper), color=col, lw=1.3, marker='.', ms=3,
                   label=f'{name}: RP upper, peak {rb.rp.peak:.3f}')
        if rb.rp.lower is not None:
            ok = ~np.isnan(rb.rp.lower)
            a.semilogx(fh[ok], rb.rp.lower[ok], 'o', color=col, ms=5, mfc='none',
                       label=f'{name}: RP lower (certified), max {np.nanmax(rb.rp.lower):.3f}')
        if K is not full:
            a.semilogx(*_gapped(fh, rb.rs.upper), '--', color=col, lw=1.0,
                       label=f'{name}: RS upper, peak {rb.rs.peak:.3f}')
    a.axhline(1.0, color='r', lw=0.8)
    a.set(title='structured singular value (mixed real/complex), design grid', xlabel='f (Hz)',
          ylabel='$\\mu$', ylim=(0, 1.6 * max(1.0, max(r.rp.peak for r in robust.values()))))
    a.legend(fontsize=7, loc='upper left', ncol=2, framealpha=0.9)
    a.grid(True, which='both', alpha=0.3)

    vals = random_values(dm, plants, seed)
    name0, K0 = next(iter(controllers.items()))
    op, cl = disturbance_responses(dm, K0, vals, omega)
    a = ax[1, 0]
    for k, o in enumerate(op):
        a.loglog(fhz, o, color='0.65', lw=0.8, label='open loop' if k == 0 else None)
    for k, c in enumerate(cl):
        a.loglog(fhz, c, color='C0', lw=0.8, label=f'closed loop, {name0}' if k == 0 else None)
    a.set(title=f"disturbance F$_d$ -> $\\dot\\Delta$, {plants} random plants", xlabel='f (Hz)',
          ylabel='(m/s) / N', xlim=(fhz[1], fhz[-1]))
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)

    a = ax[1, 1]
    for j, (name, K) in enumerate(controllers.items()):
        a.loglog(fhz, noise_to_command(dm, K, omega), color=f'C{j}', label=name)
    a.set(title='measurement noise -> acceleration command (nominal plant)', xlabel='f (Hz)',
          ylabel='(m/s$^2$) / N', xlim=(fhz[1], fhz[-1]))
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)
    fig.suptitle(f'{case.name}: mu design (f0 = {f0:.3f} Hz dotted)')
    fig.tight_layout()
    return _save(fig, path), robust


def figure_impulse(dm: DesignModel, controllers: dict, path, seed: int = 1, plants: int = 10,
                   omega=None):
    """After the paper's controller-comparison figure: top |K| of every controller (mu and
    fixed), bottom left the controllers' impulse responses, bottom right the closed loop's
    hexapod acceleration command after a disturbance impulse on F_d, for ``plants`` random
    plants and each controller."""
    plt = _plt()
    case = dm.case
    omega = _tf_grid(dm) if omega is None else np.asarray(omega, dtype=float)
    fhz = omega / (2 * np.pi)
    fig = plt.figure(figsize=(13, 9))
    gs = fig.add_gridspec(2, 2)
    a = fig.add_subplot(gs[0, :])
    for j, (name, K) in enumerate(controllers.items()):
        r = mu_bounds.freqresp(K, omega)[0, 0]
        a.loglog(fhz, np.abs(r), color=f'C{j}', label=_label(name, K))
    a.set(title='controller |K(j2$\\pi$f)|', xlabel='f (Hz)', ylabel='(m/s$^2$) / N')
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)
    t = np.linspace(0, 3 * case.period, 1200)
    a = fig.add_subplot(gs[1, 0])
    for j, (name, K) in enumerate(controllers.items()):
        h = impulse(K, t)
        peak = float(np.max(np.abs(h))) or 1.0
        a.plot(t, h / peak, color=f'C{j}', label=f'{name} (peak {peak:.3g} (m/s$^2$)/(N s))')
    a.set(title='controller impulse responses, each relative to its peak', xlabel='t (s)',
          ylabel='h(t) / max |h|')
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    a = fig.add_subplot(gs[1, 1])
    vals = random_values(dm, plants, seed)
    for j, (name, K) in enumerate(controllers.items()):
        for k, v in enumerate(vals):
            T = closed_loop(dm, K, v)
            i, jj = T.output_labels.index('u'), T.input_labels.index('F_d')
            r = ct.impulse_response(T[i, jj], t)
            a.plot(t, np.asarray(r.outputs).ravel(), color=f'C{j}', lw=0.7,
                   label=name if k == 0 else None)
    a.set(title=f'closed loop, {plants} random plants:\nacceleration command after an '
                f'impulse of F$_d$', xlabel='t (s)', ylabel='(m/s$^2$) / (N s)')
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    fig.suptitle(f'{case.name}: controllers compared')
    fig.tight_layout()
    return _save(fig, path)


def figure_time(case, runs: dict, path, source: str = ''):
    """Time simulations on random plants: per controller, the slosh amplitude relative to its
    value at engage over open-loop periods after engage, and the hexapod position; statistics
    in the titles. ``runs``: name -> list of dicts with arrays ``t`` (s after engage), ``amp``
    (relative), ``x`` (m), keys ``fluid``, ``period`` (s), ``cycles``, ``stroke``."""
    plt = _plt()
    names = list(runs)
    if not names:
        raise ValueError('figure_time: no runs')
    fig, ax = plt.subplots(len(names), 2, figsize=(13, 3.9 * len(names)), squeeze=False)
    fluids = sorted({r['fluid'] for rs in runs.values() for r in rs})
    styles = ['-', '--', ':', '-.']
    box = dict(boxstyle='round', fc='white', ec='0.7', alpha=0.9)
    for row, name in enumerate(names):
        rs = runs[name]
        st = run_statistics([r['cycles'] for r in rs], [r['stroke'] for r in rs])
        for r in rs:
            k = fluids.index(r['fluid'])
            kw = dict(color=f'C{k}', ls=styles[k % 4], lw=0.7, alpha=0.8)
            ax[row, 0].plot(r['t'] / r['period'], r['amp'], **kw)
            ax[row, 1].plot(r['t'], r['x'], **kw)
        for k, f in enumerate(fluids):
            ax[row, 0].plot([], [], color=f'C{k}', ls=styles[k % 4], label=f)
        ax[row, 0].axhline(0.1, color='r', lw=0.8, label='10 %')
        ax[row, 0].set(title=f'{name}: slosh amplitude / amplitude at engage',
                       xlabel='open-loop periods after engage', ylim=(0, 1.35), xlim=(-0.5, 6))
        ax[row, 0].text(0.97, 0.62, f'{st["runs"]} runs, cycles to 10 %:\np50 '
                        f'{st["cycles_p50"]:.2f}  p95 {st["cycles_p95"]:.2f}  max '
                        f'{st["cycles_max"]:.2f}', transform=ax[row, 0].transAxes, ha='right',
                        va='top', fontsize=9, bbox=box)
        ax[row, 0].legend(fontsize=8, loc='upper right')
        ax[row, 1].axhline(0.04, color='r', lw=0.8, ls=':', label='0.04 m')
        ax[row, 1].axhline(-0.04, color='r', lw=0.8, ls=':')
        ax[row, 1].set(title=f'{name}: hexapod position', xlabel='s after engage', ylabel='m',
                       xlim=(-1, 10), ylim=(-0.047, 0.047))
        ax[row, 1].text(0.97, 0.05, f'stroke (max |x|): p50 {st["stroke_p50"]:.4f}  p95 '
                        f'{st["stroke_p95"]:.4f}  max {st["stroke_max"]:.4f} m',
                        transform=ax[row, 1].transAxes, ha='right', va='bottom', fontsize=9,
                        bbox=box)
        ax[row, 1].legend(fontsize=8, loc='upper right')
        for a in ax[row]:
            a.grid(alpha=0.3)
    fig.suptitle(f'{case.name}: time simulations on random plants{" (" + source + ")" if source else ""}')
    fig.tight_layout()
    return _save(fig, path)


def linear_runs(dm: DesignModel, K, plants: int = 10, seed: int = 1, amplitude: float = 0.06):
    """:func:`figure_time` runs of the linear design model (real parameters random; what the
    time figure shows when the batch simulation is not available)."""
    out = []
    for v in random_values(dm, plants, seed):
        t, sig, m = engage_response(dm, K, v, amplitude=amplitude)
        k = v.get('k', dm.case.k)
        out.append({'t': t, 'amp': sig['amplitude'], 'x': sig['x_h'], 'fluid': 'linear model',
                    'period': 2 * np.pi / np.sqrt(k / dm.case.m_s), 'cycles': m.cycles_to_10pct,
                    'stroke': m.stroke})
    return out


def figures(dm: DesignModel, controllers: dict, outdir, full=None, runs: dict | None = None,
            seed: int = 1, prefix: str = '', robust: dict | None = None, source: str = '',
            plants: int = 10, omega=None):
    """All three figures into ``outdir``: ``<case>_mu_design.png``, ``<case>_controllers.png``,
    ``<case>_time.png``. ``controllers``: name -> StateSpace (the first is the primary one);
    ``full``: the full-order mu controller if known; ``runs``: as for :func:`figure_time`
    (default: the linear model on 10 random plants); ``plants``: random plants of the
    frequency-domain figures; ``omega``: their plot grid. Returns the written paths."""
    from pathlib import Path
    if not controllers:
        raise ValueError('figures: no controller given')
    out = Path(outdir)
    name = f'{prefix}{dm.case.name}'
    p1, robust = figure_mu_design(dm, controllers, out / f'{name}_mu_design.png', full=full,
                                  seed=seed, robust=robust, plants=plants, omega=omega)
    p2 = figure_impulse(dm, controllers, out / f'{name}_controllers.png', seed=seed,
                        plants=plants, omega=omega)
    if runs is None:
        runs = {n: linear_runs(dm, K, seed=seed) for n, K in controllers.items()}
        source = source or 'linear design model'
    p3 = figure_time(dm.case, runs, out / f'{name}_time.png', source=source)
    return [p1, p2, p3]
