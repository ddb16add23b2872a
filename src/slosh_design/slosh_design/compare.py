"""Our D-K iteration next to dkpy's (D-K with complex blocks only) on the same problem.

dkpy 0.1.9 (``dkpy.DkIterFixedOrder``: K step ``HinfSynSlicot`` = ``control.hinfsyn``, mu by
``SsvLmiBisection`` = an LMI per frequency solved by cvxpy/Clarabel, D-scale fit
``DScaleFitSlicot`` = slycot sb10yd) has no real blocks: the real parameters (k, m_r and the
delay's two scalars) are complex blocks for it. In the same process, on the same partitioned
plant and frequency grid, three runs:

- ``ours``: our D-K on the mixed structure (what ``./bench design mu`` does before reduction);
- ``ours_complex``: our D-K on dkpy's problem (every block complex), the like-for-like run;
- ``dkpy``: dkpy with the same maximum D-scale order and three iterations (its default
  example), single process (``n_jobs=None``).

Each controller is then evaluated with both bounds (AB13MD with the real blocks complex, and
our mixed bound), so the peak values compare like for like. dkpy returns the controller of its
last iteration (not the best one); its per-iteration peaks are reported as well.

dkpy gets each frequency's matrix prebalanced: its LMI runs on ``S N S^-1`` with ``S`` the
Osborne balancing of that matrix, constant within each block (mu is unchanged: ``S`` commutes
with Delta), and the D scalings it returns are mapped back (``D S``), so D-K sees exactly the
D of ``N``. dkpy needs it: the raw matrices (channels in N, m, m/s^2, entries from 1e-10 to
1e3) make its LMI bound loose and its solver fail (docs/history.md); scaling the plant instead
would make the H-infinity steps ill-conditioned. Where a frequency still fails, it is retried
with ``lmi_strictness=1e-6``, then ``objective='minimize'`` (counted in the output). A dkpy
failure beyond that is reported, not hidden.
"""
from __future__ import annotations

import time
import warnings

import numpy as np

from . import mu_bounds, mu_synthesis
from .lft_model import build_design_model

__all__ = ['compare_dkpy']


def _dkpy():
    try:
        import dkpy
    except ImportError as err:
        raise RuntimeError(f'compare-dkpy needs the dkpy package ({err}); it is pinned in '
                           'requirements/constraints.txt') from None
    return dkpy


def _is_fatal(err):
    return isinstance(err, (KeyboardInterrupt, SystemExit, GeneratorExit))


def _retrying_ssv(dkpy, structure):
    """dkpy's SsvLmiBisection per frequency on the prebalanced matrix (D mapped back),
    retried with other settings where it fails. ``structure``: our MuStructure of the blocks
    (for the balancing, constant within blocks)."""

    class RetryingSsv(dkpy.SsvLmiBisection):
        fallbacks = ({}, {'lmi_strictness': 1e-6}, {'objective': 'minimize'})

        def __init__(self):
            super().__init__(n_jobs=None)
            self.retried = 0

        def compute_ssv(self, N_omega, block_structure=None):
            mus, dls, drs = [], [], []
            for i in range(N_omega.shape[2]):
                Ni = N_omega[:, :, i]
                sc = mu_bounds._prebalance(Ni, structure, sweeps=50)
                sc = sc / sc[-1]                  # dkpy fixes the last block's D to I
                Nb = (sc[:, None] * Ni) / sc[None, :]
                last = None
                for k, kw in enumerate(self.fallbacks):
                    try:
                        with warnings.catch_warnings():
                            warnings.simplefilter('ignore')
                            m, dl, dr, _ = dkpy.SsvLmiBisection(n_jobs=None, **kw).compute_ssv(
                                Nb[:, :, None], block_structure)
                        if m[0] is None:
                            raise RuntimeError('no feasible bound')
                        break
                    except BaseException as err:      # Clarabel panics are BaseExceptions
                        if _is_fatal(err):
                            raise
                        last = err
                else:
                    raise RuntimeError(f'dkpy SsvLmiBisection failed at frequency index {i} '
                                       f'with every setting tried: {type(last).__name__}: '
                                       f'{str(last)[:120]}')
                self.retried += k > 0
                mus.append(float(m[0]))
                # X = D^H D certifies S N S^-1; D S certifies N
                dls.append(dl[:, :, 0] * sc[None, :])
                drs.append(dr[:, :, 0] * sc[None, :])
            return np.array(mus), np.stack(dls, -1), np.stack(drs, -1), {}

    return RetryingSsv()


def compare_dkpy(case, say=print, iterations: int = 3, fit_order: int = 4, omega=None) -> dict:
    """Run the three D-K iterations of the module docstring; returns a dict of peaks, orders
    and wall times (and prints a summary and a RESULT line through ``say``)."""
    if iterations < 1:
        raise ValueError(f'compare-dkpy: iterations must be >= 1, got {iterations}')
    if fit_order < 0:
        raise ValueError(f'compare-dkpy: fit_order must be >= 0, got {fit_order}')
    dkpy = _dkpy()
    dm = build_design_model(case)
    P = dm.P()
    omega = dm.omega_grid() if omega is None else np.asarray(omega, dtype=float)
    mixed = dm.structure_rp
    cplx = mixed.as_complex()
    say(f'compare-dkpy {case.name}: plant order {P.nstates}, {len(omega)} frequencies, blocks '
        f'{cplx.labels} (sizes {cplx.nblock}); ours: mixed (real k, m_r, delay) and all '
        f'complex; dkpy: all complex; D-scale order <= {fit_order}')

    def hist(h):
        return ' -> '.join(f'{x:.4f}' for x in h)

    t = time.perf_counter()
    ours = mu_synthesis.dk_iteration(P, mixed, 1, 1, omega, max_dscale_order=fit_order,
                                     progress=None)
    t_ours = time.perf_counter() - t
    say(f'  ours (mixed) done: {hist([r.mu_peak for r in ours.history])}, {t_ours:.1f} s')
    t = time.perf_counter()
    ours_c = mu_synthesis.dk_iteration(P, cplx, 1, 1, omega, max_dscale_order=fit_order,
                                       progress=None)
    t_ours_c = time.perf_counter() - t
    say(f'  ours (complex) done: {hist([r.mu_peak for r in ours_c.history])}, {t_ours_c:.1f} s')

    ssv = _retrying_ssv(dkpy, cplx)
    dk = dkpy.DkIterFixedOrder(controller_synthesis=dkpy.HinfSynSlicot(),
                               structured_singular_value=ssv,
                               d_scale_fit=dkpy.DScaleFitSlicot(), n_iterations=iterations,
                               fit_order=fit_order)
    blocks = [dkpy.ComplexFullBlock(n, n) for n in cplx.nblock]
    t = time.perf_counter()
    dk_error = None
    caught = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always')
            K_dk, N_dk, mu_dk, iters, _ = dk.synthesize(P, 1, 1, omega, blocks)
        if K_dk is None:
            dk_error = 'the H-infinity synthesis (control.hinfsyn) found no controller'
    except BaseException as err:
        if _is_fatal(err):
            raise
        dk_error = f'{type(err).__name__}: {str(err)[:200]}'
    t_dk = time.perf_counter() - t
    if dk_error:
        K_dk, mu_dk, iters = None, float('nan'), []
        say(f'  dkpy FAILED after {t_dk:.1f} s: {dk_error}')
    dk_history = [float(np.max(r.mu_omega)) for r in iters] + ([float(mu_dk)] if K_dk is not None
                                                                else [])

    out = {'case': case.name, 'frequencies': len(omega), 'fit_order': fit_order,
           'ours_seconds': t_ours, 'ours_complex_seconds': t_ours_c, 'dkpy_seconds': t_dk,
           'dkpy_mu_own': float(mu_dk), 'dkpy_history': dk_history, 'dkpy_error': dk_error,
           'dkpy_retried_frequencies': ssv.retried,
           'ours_history': [r.mu_peak for r in ours.history],
           'ours_complex_history': [r.mu_peak for r in ours_c.history],
           'dkpy_warnings': len(caught)}
    for tag, K in (('ours', ours.K), ('ours_complex', ours_c.K), ('dkpy', K_dk)):
        if K is None:
            out[f'{tag}_order'], out[f'{tag}_stable'] = 0, False
            out[f'{tag}_mu_complex'] = out[f'{tag}_mu_mixed'] = float('nan')
            continue
        N = mu_synthesis.closed_loop(P, K, 1, 1)
        out[f'{tag}_order'] = int(K.nstates)
        out[f'{tag}_stable'] = mu_synthesis._stable(N)
        if not out[f'{tag}_stable']:
            # mu of an unstable loop bounds nothing (dkpy does not check this)
            out[f'{tag}_mu_complex'] = out[f'{tag}_mu_mixed'] = float('inf')
            continue
        R = mu_bounds.freqresp(N, omega)
        out[f'{tag}_mu_complex'] = mu_bounds.mu_sweep(R, cplx, omega).peak
        out[f'{tag}_mu_mixed'] = mu_bounds.mu_sweep(R, mixed, omega).peak

    say(f'  ours (mixed):   {len(ours.history)} iterations ({hist(out["ours_history"])}), '
        f'order {out["ours_order"]}, {t_ours:.1f} s; peak mu mixed {out["ours_mu_mixed"]:.4f}, '
        f'real blocks as complex {out["ours_mu_complex"]:.4f}')
    say(f'  ours (complex): {len(ours_c.history)} iterations ({hist(out["ours_complex_history"])}'
        f'), order {out["ours_complex_order"]}, {t_ours_c:.1f} s; peak mu complex '
        f'{out["ours_complex_mu_complex"]:.4f}, mixed {out["ours_complex_mu_mixed"]:.4f}')
    if K_dk is None:
        say(f'  dkpy (complex): failed after {t_dk:.1f} s ({dk_error})')
    else:
        say(f'  dkpy (complex): {iterations} iterations ({hist(dk_history)}; the last is '
            f'returned), order {out["dkpy_order"]}, {t_dk:.1f} s; peak mu by its LMI bound '
            f'{mu_dk:.4f}, '
            + (f'AB13MD complex {out["dkpy_mu_complex"]:.4f}, mixed {out["dkpy_mu_mixed"]:.4f}'
               if out['dkpy_stable'] else 'but its controller does NOT stabilise the nominal '
               'loop (its mu is then meaningless)')
            + f'; {ssv.retried} frequency solves retried with other LMI settings'
            + (f', {len(caught)} warnings from dkpy/cvxpy' if caught else ''))
    say(f'RESULT ours_mu={out["ours_mu_mixed"]:.4f} ours_seconds={t_ours:.1f} '
        f'ours_complex_mu={out["ours_complex_mu_complex"]:.4f} '
        f'ours_complex_seconds={t_ours_c:.1f} dkpy_mu={mu_dk:.4f} dkpy_seconds={t_dk:.1f} '
        f'dkpy_mu_mixed={out["dkpy_mu_mixed"]:.4f} dkpy_stable={out["dkpy_stable"]} '
        f'dkpy_status={"failed" if dk_error else "ok"}')
    return out
