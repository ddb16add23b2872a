"""The paper-like figures of a designed controller (matplotlib, Agg), from ``analysis``:

- :func:`figure_mu_design`, the paper's "mu design" figure: controller full vs reduced, mu
  upper / lower, disturbance transfer open vs closed for random plants, noise to command;
- :func:`figure_impulse`: the controllers' frequency and impulse responses, closed-loop
  responses on random plants;
- :func:`figure_time`: time simulations on random plants, from the batch simulation's traces or
  the linear model (:func:`linear_runs`);
- :func:`figures` writes all three.
"""
from __future__ import annotations

import control as ct
import numpy as np

from . import mu_bounds
from .analysis import (closed_loop, disturbance_responses, engage_response, impulse,
                       noise_to_command, random_values, robustness, run_statistics)
from .lft_model import DesignModel

__all__ = ['figures', 'figure_mu_design', 'figure_impulse', 'figure_time', 'linear_runs']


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
    fig.suptitle(f'{case.name}: time simulations on random plants'
                 f'{" (" + source + ")" if source else ""}')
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
