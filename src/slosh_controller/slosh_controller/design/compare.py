"""Our D-K iteration next to dkpy's (D-K with complex blocks only) on the same problem.

dkpy 0.1.9 has no real blocks: the real parameters (k, m_r and the delay's two scalars) are
taken as complex blocks for it. Both run in the same process on the same partitioned plant and
frequency grid; each controller is then evaluated with both bounds (AB13MD with the real blocks
complex, and our mixed bound), so the peak values can be compared like for like.
"""
from __future__ import annotations

import time

import numpy as np

from . import mu
from .lft_model import build_design_model

__all__ = ['compare_dkpy']


def compare_dkpy(case, say=print, iterations: int = 3, fit_order: int = 4) -> dict:
    import dkpy
    dm = build_design_model(case)
    P = dm.P()
    omega = dm.omega_grid()
    mixed = dm.structure_rp
    cplx = mixed.as_complex()
    say(f'compare-dkpy {case.name}: plant order {P.nstates}, {len(omega)} frequencies, blocks '
        f'{cplx.labels} (real ones as complex for dkpy)')

    t = time.perf_counter()
    ours = mu.dk_iteration(P, mixed, 1, 1, omega, progress=None)
    t_ours = time.perf_counter() - t
    N_ours = mu.closed_loop(P, ours.K, 1, 1)

    t = time.perf_counter()
    dk = dkpy.DkIterFixedOrder(controller_synthesis=dkpy.HinfSynSlicot(),
                               structured_singular_value=dkpy.SsvLmiBisection(n_jobs=None),
                               d_scale_fit=dkpy.DScaleFitSlicot(), n_iterations=iterations,
                               fit_order=fit_order)
    blocks = [dkpy.ComplexFullBlock(n, n) for n in cplx.nblock]
    K_dk, N_dk, mu_dk, _, _ = dk.synthesize(P, 1, 1, omega, blocks)
    t_dk = time.perf_counter() - t

    out = {'ours_seconds': t_ours, 'dkpy_seconds': t_dk, 'dkpy_mu_own': float(mu_dk)}
    for tag, N in (('ours', N_ours), ('dkpy', N_dk)):
        out[f'{tag}_mu_complex'] = mu.mu_sweep(N, cplx, omega).peak
        out[f'{tag}_mu_mixed'] = mu.mu_sweep(N, mixed, omega).peak
        out[f'{tag}_order'] = int((ours.K if tag == 'ours' else K_dk).nstates)
    say(f'  ours: D-K with mixed mu, {len(ours.history)} iterations, order {out["ours_order"]}, '
        f'{t_ours:.1f} s; peak mu mixed {out["ours_mu_mixed"]:.4f}, with the real blocks '
        f'complex {out["ours_mu_complex"]:.4f}')
    say(f'  dkpy: D-K complex only, {iterations} iterations, fit order {fit_order}, order '
        f'{out["dkpy_order"]}, {t_dk:.1f} s; peak mu (its LMI bound) {mu_dk:.4f}, AB13MD '
        f'complex {out["dkpy_mu_complex"]:.4f}, mixed {out["dkpy_mu_mixed"]:.4f}')
    say(f'RESULT ours_mu={out["ours_mu_mixed"]:.4f} ours_seconds={t_ours:.1f} '
        f'dkpy_mu={mu_dk:.4f} dkpy_seconds={t_dk:.1f} dkpy_mu_mixed={out["dkpy_mu_mixed"]:.4f}')
    return out
