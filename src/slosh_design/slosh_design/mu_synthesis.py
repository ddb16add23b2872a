"""mu synthesis: H-infinity K step, D-scale fitting, D-K iteration and order reduction.

- :func:`hinf_synthesis`: H-infinity controller (slycot sb10ad, slightly suboptimal gamma).
- :func:`fit_dscales`: D scalings from a mu sweep fitted by stable minimum-phase systems
  (slycot sb10yd).
- :func:`dk_iteration`: K step and D step repeated while the peak mu (``mu_bounds``) falls.
- :func:`reduce_controller`: balanced truncation (control.balred) to the lowest order whose
  peak mu rises by at most a given fraction.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import control as ct
import numpy as np
import scipy.ndimage
import slycot

from .mu_bounds import (MuSweep, _block_slices, _check, _split_bound, freqresp, mu_sweep,
                        refine_sweep)
from .uncertain import MuStructure

__all__ = ['hinf_synthesis', 'fit_dscales', 'dk_iteration', 'DKResult', 'DKIterationRecord',
           'closed_loop', 'reduce_controller', 'ReductionStep']


# ---------------------------------------------------------------------------------------------
# H-infinity synthesis and D scalings
# ---------------------------------------------------------------------------------------------
def hinf_synthesis(P: ct.StateSpace, nmeas: int, ncon: int, backoff: float = 1.05,
                   rel_tol: float = 0.02, gamma_hint: float | None = None):
    """H-infinity controller of the partitioned plant (last ``nmeas`` outputs / ``ncon``
    inputs) by slycot sb10ad: the optimal gamma by bisection on ``log gamma`` with the
    suboptimal solver (``job=4``; a refusal means gamma is too small), to ``rel_tol``; then the
    controller at ``backoff`` times that gamma (an optimal controller has a pole running off to
    infinity). Returns ``(K, gamma_opt)``."""
    P = ct.ss(P)
    n, m, p = P.nstates, P.ninputs, P.noutputs
    args = (n, m, p, ncon, nmeas)

    def solve(g):
        try:
            return slycot.sb10ad(*args, g, P.A, P.B, P.C, P.D, job=4)
        except slycot.exceptions.SlycotError:
            return None

    # bracket [lo infeasible, hi feasible], from the hint (a previous gamma) if there is one
    step = 2.0 if gamma_hint else 10.0
    hi = float(gamma_hint) * 1.2 if gamma_hint else 1.0
    out = solve(hi)
    while out is None:
        hi *= step
        if hi > 1e12:
            raise RuntimeError('H-infinity synthesis: no stabilising controller up to gamma 1e12')
        out = solve(hi)
    lo = hi / step
    while lo > 1e-9 and solve(lo) is not None:
        hi, lo = lo, lo / step
    while hi - lo > rel_tol * hi:
        mid = np.sqrt(hi * lo) if lo > 0 else 0.5 * hi
        if solve(mid) is None:
            lo = mid
        else:
            hi = mid
    g = hi * backoff
    out = solve(g)
    while out is None:
        g *= 1.05
        out = solve(g)
    Ak, Bk, Ck, Dk = out[1:5]
    return ct.ss(Ak, Bk, Ck, Dk), float(hi)


def _fit_one(omega, mag, max_order, rel_tol, min_gain: float = 0.1):
    """Stable minimum-phase fit of a positive magnitude curve: the lowest order up to
    ``max_order`` within ``rel_tol`` (largest error on a log scale), else the best one, where a
    higher order counts as better only if it lowers the error by the fraction ``min_gain``.

    The margin makes the choice reproducible: the error of a fit (sb10yd's least squares) moves
    by several per cent when the data move in their last bits (another CPU's BLAS kernels), and
    with a near tie between two orders a plain "smaller error" picks either, which sends the
    D-K iteration down another path. Returns ``(StateSpace (biproper), error)``."""
    mag = np.maximum(np.asarray(mag, dtype=float), 1e-12)
    best = None
    for order in range(0, max_order + 1):
        if order == 0:
            # constant: geometric mean of the data weighted to the peak region
            c = float(np.exp(0.5 * (np.log(mag.max()) + np.log(mag.min()))))
            sys = ct.ss([], [], [], [[c]])
        else:
            try:
                nn, A, B, C, D = slycot.sb10yd(0, 1, len(omega), mag, np.zeros_like(mag), omega,
                                               order, 0)
            except slycot.exceptions.SlycotError:
                continue
            if nn == 0:
                sys = ct.ss([], [], [], D)
            else:
                sys = ct.ss(A, B, C, D)
            if abs(float(np.atleast_2d(D)[0, 0])) < 1e-12:
                continue
        fit = np.abs(freqresp(sys, omega)[0, 0])
        err = float(np.max(np.abs(np.log(fit / mag))))
        if best is None or err < best[0] * (1 - min_gain):
            best = (err, sys)
        if err <= rel_tol:
            break
    return best[1], best[0]


def _smooth_where_small(mag, upper, window: int = 15):
    """Pull scaling data towards a smooth neighbourhood value where mu is far below its
    peak: there the scaling hardly matters, and the fit spends its order where it counts."""
    wgt = np.clip(upper / upper.max(), 0.0, 1.0) ** 2
    lr = np.log(np.clip(mag, 1e-6, 1e6))
    ref = scipy.ndimage.uniform_filter1d(lr, window, mode='nearest')
    return np.exp(wgt * lr + (1 - wgt) * ref)


def fit_dscales(sweep: MuSweep, structure: MuStructure, max_order: int = 4,
                rel_tol: float = 0.15, gamma_scaling: bool = False):
    """Fit the scalings of each block (normalised to the last block) with stable,
    minimum-phase systems (slycot sb10yd). Returns ``(DL, DRinv, orders)``: block-diagonal
    StateSpace scalings for the z side and for the w side (``diag(DL, I) P diag(DRinv, I)``).

    Default: the D of the bound, ``DL = D``, ``DRinv = D^-1``. ``gamma_scaling``: also the
    G of a mixed bound as ``Gamma = (I + Ghat^2)^(-1/4)`` on both sides (``Ghat`` normalised
    as in ``sigma((D M D^-1 / mu - j Ghat)(I + Ghat^2)^(-1/2)) <= 1``), dropping the shift
    ``-j Ghat``: a real block then weighs in the K step only as far as its G leaves it
    effective."""
    sl = _block_slices(structure)
    last = sl[-1].start
    peak = np.maximum(sweep.upper, 1e-12)
    left, right, orders = [], [], []
    for k, s in enumerate(sl):
        n = s.stop - s.start
        if k == len(sl) - 1:
            one = ct.ss([], [], [], [[1.0]])
            left.append((one, n))
            right.append((one, n))
            orders.append(0)
            continue
        ratio = sweep.d[s.start] / np.maximum(sweep.d[last], 1e-300)
        if gamma_scaling and structure.itype[k] == 1:
            ghat = sweep.g[s.start] / (peak * sweep.d[s.start] ** 2)
            gam = (1.0 + ghat ** 2) ** -0.25
            fl, _ = _fit_one(sweep.omega, _smooth_where_small(ratio * gam, sweep.upper),
                             max_order, rel_tol)
            fr, _ = _fit_one(sweep.omega, _smooth_where_small(gam / ratio, sweep.upper),
                             max_order, rel_tol)
        else:
            fl, _ = _fit_one(sweep.omega, _smooth_where_small(ratio, sweep.upper), max_order,
                             rel_tol)
            fr = _inv(fl)
        left.append((fl, n))
        right.append((fr, n))
        orders.append(fl.nstates)
    DL = ct.append(*[ct.append(*([f] * n)) if n > 1 else f for f, n in left])
    DRinv = ct.append(*[ct.append(*([f] * n)) if n > 1 else f for f, n in right])
    return DL, DRinv, orders


def _inv(sys):
    """Inverse of a biproper SISO state space system."""
    sys = ct.ss(sys)
    Dinv = np.linalg.inv(sys.D)
    if sys.nstates == 0:
        return ct.ss([], [], [], Dinv)
    A = sys.A - sys.B @ Dinv @ sys.C
    return ct.ss(A, sys.B @ Dinv, -Dinv @ sys.C, Dinv)


def _scale_plant(P, DL, DRinv, nmeas, ncon):
    """diag(DL, I) P diag(DRinv, I)."""
    nz = DL.noutputs
    Lo = ct.append(DL, ct.ss([], [], [], np.eye(P.noutputs - nz)))
    Ri = ct.append(DRinv, ct.ss([], [], [], np.eye(P.ninputs - nz)))
    return ct.ss(Lo * ct.ss(P) * Ri)


# ---------------------------------------------------------------------------------------------
# D-K iteration
# ---------------------------------------------------------------------------------------------
@dataclass
class DKIterationRecord:
    iteration: int
    mu_peak: float
    gamma: float
    controller_order: int
    dscale_orders: list
    seconds: float


@dataclass
class DKResult:
    K: ct.StateSpace
    sweep: MuSweep
    history: list = field(default_factory=list)
    best_iteration: int = 0

    @property
    def mu_peak(self) -> float:
        return self.sweep.peak


def closed_loop(P, K, nmeas, ncon):
    return ct.ss(P).lft(ct.ss(K), nu=ncon, ny=nmeas)


def _stable(sys) -> bool:
    sys = ct.ss(sys)
    return sys.nstates == 0 or bool(np.all(np.linalg.eigvals(sys.A).real < 0))


def dk_iteration(P: ct.StateSpace, structure: MuStructure, nmeas: int, ncon: int, omega,
                 max_iter: int = 8, max_dscale_order: int = 4, min_improvement: float = 0.005,
                 dscales: str = 'complex', refine: str | bool = False,
                 progress: Callable[[str], None] | None = print, patience: int = 0,
                 initial: ct.StateSpace | None = None) -> DKResult:
    """D-K iteration on the partitioned plant ``P`` (inputs ``[w (structure.n), u]``,
    outputs ``[z (structure.n), y]``). Stops when the peak mu no longer falls by
    ``min_improvement`` (relative) or after ``max_iter``; returns the best controller.

    The peak of the mixed mu upper bound decides progress. The D scalings for the K step come
    from the D-only (complex) bound by default (``dscales='complex'``): the K step minimises
    ``||D N D^-1||_inf``, which is what those D minimise frequency by frequency; the D of the
    mixed bound work together with its G and can be poor without it (``dscales='mixed'``);
    ``refine`` is passed to :func:`mu_sweep` for the progress decision (the split bound by
    default: cheaper, and close to the refined one for this design's geometric delay map);
    ``dscales='dg'`` uses them with the G turned into a shrinking scaling of the real channels
    (see :func:`fit_dscales`).

    ``patience``: iterations without improvement to go on with before stopping (the next K step
    uses the scalings of the worse controller; a D-K path can rise once and fall below its
    earlier best after). The best controller seen is returned.

    ``initial``: a stabilising controller to start from instead of the unscaled H-infinity one
    (warm start; its record's gamma is nan). As the best controller seen is returned, the
    result is never worse than it: D-K from the unscaled K step can end far from a good
    controller (the slosh designs: peak 1.36-1.47 where a six-parameter damper has 1.12-1.25
    on the same weights, docs/design.md round 6)."""
    omega = np.asarray(omega, dtype=float)
    t0 = time.perf_counter()
    if initial is None:
        K, gam = hinf_synthesis(P, nmeas, ncon)
    else:
        K, gam = ct.ss(initial), float('nan')
        if not _stable(closed_loop(P, K, nmeas, ncon)):
            raise ValueError('the initial controller does not stabilise the design plant')
    history = []
    best = None
    it = 0
    stale = 0
    orders = []             # D-scale orders of the K step that gave the current K (none at first)
    while True:
        N = closed_loop(P, K, nmeas, ncon)
        if not _stable(N):
            if progress:
                progress(f'  iteration {it}: closed loop unstable, stopping')
            break
        sweep = mu_sweep(N, structure, omega, refine=refine)
        rec = DKIterationRecord(it, sweep.peak, gam, K.nstates,
                                list(orders), time.perf_counter() - t0)
        history.append(rec)
        if progress:
            progress(f'  D-K iteration {it}: peak mu {sweep.peak:.4f} at {sweep.peak_omega:.3g} '
                     f'rad/s, gamma {gam:.4f}, controller order {K.nstates}, D-scale orders '
                     f'{rec.dscale_orders}, {rec.seconds:.1f} s')
        improved = best is None or sweep.peak < best[1].peak * (1 - min_improvement)
        if best is None or sweep.peak < best[1].peak:
            best = (K, sweep, it)
        stale = 0 if improved else stale + 1
        if stale > patience:
            break
        if it >= max_iter:
            break
        dstruct = structure.as_complex() if dscales == 'complex' else structure.split()
        dsw = mu_sweep(N, dstruct, omega, refine=False)
        DL, DRinv, orders = fit_dscales(dsw, dstruct, max_dscale_order,
                                        gamma_scaling=(dscales == 'dg'))
        Ps = _scale_plant(P, DL, DRinv, nmeas, ncon)
        try:
            K, gam = hinf_synthesis(Ps, nmeas, ncon, gamma_hint=sweep.peak)
        except slycot.exceptions.SlycotError as e:
            if progress:
                progress(f'  iteration {it + 1}: H-infinity synthesis failed ({e}), stopping')
            break
        it += 1
    K, sweep, bi = best
    return DKResult(K, sweep, history, bi)


@dataclass
class ReductionStep:
    """One order tried by :func:`reduce_controller`. ``complete``: the whole curve was
    computed (``peak``, ``excess`` are its values); otherwise the order was rejected at the
    first frequency that broke a limit and ``peak``/``excess`` are lower estimates of those
    (inf: closed loop unstable or truncation refused)."""
    order: int
    peak: float
    excess: float
    complete: bool
    omega: float = float('nan')      # rad/s, where a rejected order broke the limit


def reduce_controller(P, K, structure, nmeas, ncon, omega, max_rise: float = 0.10,
                      reference: MuSweep | None = None, pointwise: bool = True,
                      progress=print, lower_at: int = 0, max_peak: float | None = None):
    """Balanced truncation of ``K`` (control.balred; an unstable part is kept) to the lowest
    order whose closed loop is stable and whose peak mu is at most ``(1 + max_rise)`` times
    that of the full controller. With ``pointwise`` the whole mu curve must also stay within
    ``max_rise * peak`` above the full controller's (the peak alone lets a reduced controller
    trade performance away at frequencies below the peak). Both use the split bound
    (``refine=False``) of ``reference`` and of each reduced loop.

    An order is rejected at the first frequency that breaks a limit, trying frequencies in
    decreasing order of the reference curve (where a rise first shows); the accepted order's
    curve is complete, refined at its peak, with lower bounds at ``lower_at`` local maxima.
    ``max_peak``: an absolute limit on the reduced peak too (1: keep robust performance).
    Returns ``(Kr, sweep_r, table)``, table a list of :class:`ReductionStep`."""
    K = ct.ss(K)
    omega = np.asarray(omega, dtype=float)
    if reference is None:
        reference = mu_sweep(closed_loop(P, K, nmeas, ncon), structure, omega, refine=False)
    full = reference.peak
    limit = full * (1 + max_rise)
    if max_peak is not None:
        limit = min(limit, float(max_peak))
    nf = len(omega)
    tries = np.argsort(-reference.upper)
    say = progress or (lambda s: None)
    table = []
    for order in range(1, K.nstates):
        try:
            Kr = ct.balred(K, order, method='truncate')
        except Exception:       # slycot refuses orders inside a Hankel-singular-value cluster
            table.append(ReductionStep(order, float('inf'), float('inf'), False))
            say(f'  reduced order {order}: truncation refused (Hankel singular value cluster)')
            continue
        N = closed_loop(P, Kr, nmeas, ncon)
        if not _stable(N):
            table.append(ReductionStep(order, float('inf'), float('inf'), False))
            say(f'  reduced order {order}: closed loop unstable')
            continue
        Nw = freqresp(N, omega)
        up = np.full(nf, np.nan)
        d = np.ones((structure.n, nf))
        g = np.zeros((structure.n, nf))
        broke = None
        for i in tries:
            try:
                up[i], d[:, i], g[:, i] = _split_bound(_check(Nw[:, :, i], structure), structure)
            except (slycot.exceptions.SlycotError, ArithmeticError):
                up[i] = np.linalg.norm(Nw[:, :, i], 2)
            if up[i] > limit or (pointwise and up[i] - reference.upper[i] > max_rise * full):
                broke = i
                break
        seen = ~np.isnan(up)
        peak = float(np.nanmax(up))
        excess = float(np.max(up[seen] - reference.upper[seen]))
        if broke is not None:
            table.append(ReductionStep(order, peak, excess, False, float(omega[broke])))
            say(f'  reduced order {order}: rejected at {omega[broke]:.3g} rad/s: mu '
                f'{up[broke]:.4f} against {reference.upper[broke]:.4f} of the full controller '
                f'(limits: peak {limit:.4f}, rise {max_rise * full:.4f})')
            continue
        table.append(ReductionStep(order, peak, excess, True))
        say(f'  reduced order {order}: peak mu {peak:.4f} ({100 * (peak / full - 1):+.1f} %), '
            f'largest rise over the full curve {excess:.4f}  <- accepted')
        sw = refine_sweep(Nw, structure, MuSweep(omega, up, d, g), lower_at=lower_at)
        return ct.ss(Kr), sw, table
    say(f'  no reduced order within the limits: keeping order {K.nstates}')
    N = freqresp(closed_loop(P, K, nmeas, ncon), omega)
    return K, refine_sweep(N, structure, reference, lower_at=lower_at), table
