"""Figure of a verification (``verify.verify``): cycles to 10 % over the uncertainty box."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ['figure_cycles_over_box']


def _finite(values, cap):
    """inf (not settled) drawn at ``cap``."""
    return np.array([cap if not math.isfinite(v) else v for v in values])


def figure_cycles_over_box(result, path):
    """Left: the plants in the (k, m_r) plane, middle: in the (k, delay) plane, each coloured
    by its worst cycles to 10 % over fluids, scenarios and engage instants (unsettled runs at
    the top of the scale, ringed red); right: every run's cycles per fluid and scenario."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    runs = result.runs
    if not runs:
        raise ValueError('figure_cycles_over_box: no runs')
    finite = [r.result.cycles_to_10pct for r in runs if math.isfinite(r.result.cycles_to_10pct)]
    cap = max(finite + [1.0]) * 1.1
    plants = {}
    for r in runs:
        plants.setdefault(r.plant, []).append(r.result.cycles_to_10pct)
    ps = list(plants)
    worst = [max(plants[p]) for p in ps]
    colour = _finite(worst, cap)
    fig, ax = plt.subplots(1, 3, figsize=(16, 5.2), gridspec_kw={'width_ratios': (1, 1, 1.4)})
    vmin, vmax = min(colour.min(), 1.0), cap
    for a, (yname, ylab) in zip(ax[:2], (('m_r', 'm_r / nominal'), ('delay', 'drive delay (s)'))):
        x = np.array([p.k for p in ps])
        y = np.array([getattr(p, yname) for p in ps])
        sc = a.scatter(x, y, c=colour, cmap='viridis_r', vmin=vmin, vmax=vmax, s=70,
                       edgecolors=['r' if not math.isfinite(w) else 'k' for w in worst])
        for p, w, xi, yi in zip(ps, worst, x, y):
            if p.kind != 'random' or w == max(worst):
                a.annotate(f'{w:.2f}' if math.isfinite(w) else 'inf', (xi, yi), fontsize=7,
                           xytext=(4, 4), textcoords='offset points')
        a.set(xlabel='k / nominal', ylabel=ylab, title='worst cycles to 10 % per plant')
        a.grid(alpha=0.3)
    fig.colorbar(sc, ax=ax[:2], label='cycles to 10 % (worst over runs)')
    a = ax[2]
    groups = sorted({(r.fluid, r.scenario) for r in runs})
    for i, g in enumerate(groups):
        vals = _finite([r.result.cycles_to_10pct for r in runs if (r.fluid, r.scenario) == g],
                       cap)
        jitter = np.random.default_rng(i).uniform(-0.25, 0.25, len(vals))
        a.scatter(np.full(len(vals), i) + jitter, vals, s=8, alpha=0.6, color=f'C{i % 10}')
        a.plot([i - 0.35, i + 0.35], [np.percentile(vals, 95)] * 2, color='k', lw=1.2)
    a.set_xticks(range(len(groups)))
    a.set_xticklabels([f'{f}\n{s}' for f, s in groups], fontsize=8)
    a.axhline(1.5, color='r', lw=0.8, ls=':', label='1.5 cycles')
    a.set(ylabel='cycles to 10 %', title='every run (bar: p95; unsettled at the top)',
          ylim=(0, cap * 1.05))
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    st = result.statistics()
    fig.suptitle(f'{result.controller} on {result.case}: {st["runs"]} runs, cycles p95 '
                 f'{st["cycles_p95"]:.2f} max {st["cycles_max"]:.2f}, stroke max '
                 f'{st["stroke_max"]:.4f} m, zeta_min {result.zeta_min:.3f}')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
