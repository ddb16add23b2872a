"""Worst-case gain of the weighted loop over the real uncertain parameters.

For values of the real blocks (k, m_r, delay) the loop is an LTI system whose remaining complex
blocks (actuator, sensor) stay open as channels. The requirement is the paper's worst-case
H-infinity norm: the weighted performance channels ``[n, F_d] -> [e_d, e_c]`` and, for each
complex block, its own loop ``w_i -> z_i`` (small gain: ``< 1`` keeps that block from
destabilising). Frequency responses of the sampled plants are computed once; the controller is
a frequency response too, so a requirement value costs a few array operations. Exact H-infinity
norms (slycot ab13dd via ``control.linfnorm``) for final checks.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.optimize

from .lft_model import DesignModel
from . import mu_bounds

__all__ = ['SampledPlant', 'sample_plant', 'requirement', 'requirement_channels',
           'worst_case_search', 'hinf_norm', 'exact_requirement', 'real_block_names',
           'closed_loop_matrix', 'closed_loop_stable']


def real_block_names(dm: DesignModel) -> list:
    return [b.name for b, _ in dm.generalized.blocks if b.kind == 'real']


@dataclass
class SampledPlant:
    values: dict              # real block values (physical)
    P: ct.StateSpace          # inputs [w_c..., n, F_d, u], outputs [z_c..., e_d, e_c, y]
    R: np.ndarray             # its frequency response on omega
    ncomplex: int             # number of complex channels (leading)


def sample_plant(dm: DesignModel, values: dict, omega) -> SampledPlant:
    names = real_block_names(dm)
    vals = {k: float(values[k]) for k in names if k in values}
    U = dm.generalized.substitute(vals)
    M = U.M
    return SampledPlant(vals, M, mu_bounds.freqresp(M, omega), U.nw)


def _lft_response(R, C):
    """N = R11 + R12 C (1 - R22 C)^-1 R21 per frequency; R (no, ni, nf), C (nf,)."""
    R11, R12 = R[:-1, :-1, :], R[:-1, -1:, :]
    R21, R22 = R[-1:, :-1, :], R[-1, -1, :]
    g = C / (1.0 - R22 * C)
    return R11 + np.einsum('ikf,f,kjf->ijf', R12, g, R21)


def requirement_channels(sp: SampledPlant, C) -> np.ndarray:
    """Per channel and frequency, shape ``(1 + ncomplex, nf)``: sigma_max of the weighted
    performance block, then ``|w_i -> z_i|`` of each complex block. ``C``: controller frequency
    response on the plant's grid."""
    C = np.asarray(C)
    if C.shape != sp.R.shape[-1:]:
        raise ValueError(f'controller response has {C.shape} points, the plant grid '
                         f'{sp.R.shape[-1]}')
    N = _lft_response(sp.R, C)
    nc = sp.ncomplex
    perf = np.moveaxis(N[nc:, nc:, :], -1, 0)
    out = np.empty((1 + nc, N.shape[-1]))
    out[0] = np.linalg.svd(perf, compute_uv=False)[:, 0]
    for i in range(nc):
        out[1 + i] = np.abs(N[i, i, :])
    return out


def requirement(sp: SampledPlant, C) -> float:
    """Max over frequency of: sigma_max of the 2x2 performance block, |w_i -> z_i| of each
    complex block (:func:`requirement_channels`). ``C``: controller frequency response on the
    plant's grid."""
    return float(np.max(requirement_channels(sp, C)))


def closed_loop_matrix(P: ct.StateSpace, K) -> np.ndarray:
    """A of the loop ``u = K y`` around the last input/output of P (SISO K, positive feedback
    as in ``StateSpace.lft``); ``K`` a StateSpace or a tuple (A, B, C, D)."""
    Ak, Bk, Ck, Dk = (K.A, K.B, K.C, K.D) if isinstance(K, ct.StateSpace) else K
    A, B2, C2, d = P.A, P.B[:, -1:], P.C[-1:, :], float(P.D[-1, -1])
    dk = float(np.asarray(Dk).ravel()[0])
    r = 1.0 / (1.0 - d * dk)
    top = np.hstack([A + B2 @ C2 * (dk * r), B2 @ Ck * r])
    bot = np.hstack([Bk @ C2 * r, Ak + Bk @ Ck * (r * d)])
    return np.vstack([top, bot])


def closed_loop_stable(sp: SampledPlant, K) -> float:
    """Spectral abscissa of the closed loop (negative: stable)."""
    Acl = closed_loop_matrix(sp.P, K)
    if Acl.size == 0:
        return -np.inf
    return float(np.max(np.linalg.eigvals(Acl).real))


def hinf_norm(sys, return_frequency: bool = False):
    """Exact H-infinity norm (slycot ab13dd through control.linfnorm); ``inf`` for an unstable
    system. With ``return_frequency``: ``(norm, peak frequency in rad/s)``."""
    sys = ct.ss(sys)
    if sys.nstates and np.max(np.linalg.eigvals(sys.A).real) >= 0:
        return (np.inf, np.nan) if return_frequency else np.inf
    g, w = ct.linfnorm(sys)
    return (float(g), float(w)) if return_frequency else float(g)


def exact_requirement(sp: SampledPlant, K, return_frequency: bool = False):
    """:func:`requirement` with exact norms of the closed loop (ab13dd); with
    ``return_frequency`` also the frequency of the largest channel's peak."""
    cl = sp.P.lft(ct.ss(K), nu=1, ny=1)
    nc = sp.ncomplex
    perf = cl[list(range(nc, cl.noutputs)), list(range(nc, cl.ninputs))]
    best = hinf_norm(perf, return_frequency=True)
    for i in range(nc):
        v = hinf_norm(cl[i, i], return_frequency=True)
        if v[0] > best[0]:
            best = v
    return best if return_frequency else best[0]


def worst_case_search(dm: DesignModel, K, omega, starts: int = 6, seed: int = 0,
                      Cresp=None):
    """Maximise :func:`requirement` over the real blocks (box of normalised deltas): corners,
    random points, then a bounded local search from the best few. Returns (value, values)."""
    names = real_block_names(dm)
    blocks = [dm.blocks[n] for n in names]
    Cw = np.asarray(mu_bounds.freqresp(K, omega)[0, 0]) if Cresp is None else Cresp
    Kss = ct.ss(K)

    def value(deltas):
        vals = {b.name: b.value(float(np.clip(d, -1, 1))) for b, d in zip(blocks, deltas)}
        sp = sample_plant(dm, vals, omega)
        if closed_loop_stable(sp, Kss) >= 0:
            return 1e6, vals
        return requirement(sp, Cw), vals

    rng = np.random.default_rng(seed)
    cands = [np.array(c, dtype=float) for c in itertools.product((-1.0, 1.0), repeat=len(blocks))]
    cands += [np.zeros(len(blocks))] + [rng.uniform(-1, 1, len(blocks)) for _ in range(starts)]
    scored = sorted(((value(c)[0], tuple(c)) for c in cands), reverse=True)
    best_v, best_d = scored[0][0], np.array(scored[0][1])
    for v0, d0 in scored[:3]:
        res = scipy.optimize.minimize(lambda d: -value(d)[0], np.array(d0), method='Powell',
                                      bounds=[(-1, 1)] * len(blocks),
                                      options={'maxfev': 40, 'xtol': 1e-2, 'ftol': 1e-3})
        if -res.fun > best_v:
            best_v, best_d = -res.fun, np.clip(res.x, -1, 1)
    return best_v, value(best_d)[1]
