"""Mixed real/complex structured singular value: bounds for one matrix and over a frequency
grid.

- :func:`mu_upper`: the D,G upper bound of Fan, Tits and Doyle: SLICOT AB13MD (slycot) with
  repeated real scalars split, then, for repeated reals, the optimal bound of the true
  structure with full D and G on each repeated scalar (:func:`dg_upper`, an LMI in cvxpy /
  Clarabel). Every bound is checked by an eigenvalue computation (:func:`certified_bound`).
- :func:`mu_lower`: lower bound with the perturbation that attains it (``det(I - M Delta) =
  0``, checked): the power iteration for mixed mu (Young, Newlin and Doyle) and, with real
  blocks, a search for the smallest destabilising perturbation.
- :func:`mu_sweep`, :func:`refine_sweep`: both over a frequency grid of a closed loop.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg
import scipy.optimize
import slycot

from .uncertain import MuStructure

__all__ = ['mu_upper', 'dg_upper', 'refine_upper', 'certified_bound', 'mu_lower', 'mu_sweep',
           'refine_sweep',
           'MuSweep', 'freqresp']


# ---------------------------------------------------------------------------------------------
# bounds for one matrix
# ---------------------------------------------------------------------------------------------
def _check(M: np.ndarray, structure: MuStructure) -> np.ndarray:
    M = np.asarray(M, dtype=complex)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f'mu needs a square matrix, got shape {M.shape}')
    if M.shape[0] != structure.n:
        raise ValueError(f'matrix is {M.shape[0]}x{M.shape[0]}, structure has {structure.n} '
                         'channels')
    if not np.all(np.isfinite(M)):
        raise ValueError('mu: matrix has non-finite entries')
    return M


def mu_upper(M, structure: MuStructure, refine: bool = True):
    """Upper bound of mu(M) for the structure, with scalings.

    Returns ``(bound, d, g)`` with ``M^H D M + j (G M - M^H G) - bound^2 D <= 0`` for
    ``D = diag(d)^2``, ``G = diag(g)`` (AB13MD's convention; for a repeated real block the
    refined D and G are full on the block and ``d``/``g`` report their diagonals).

    AB13MD (slycot) computes Fan, Tits and Doyle's D,G bound; it takes real blocks of size 1
    only, so repeated real scalars go in split into independent ones (a superset, diagonal D
    and G on them). With ``refine`` and repeated reals, the bound is then lowered to the
    optimal D,G bound of the true structure, full Hermitian D and G on each repeated scalar
    (:func:`dg_upper`, an LMI); the result is checked by an eigenvalue computation, so it is
    a valid bound whatever the solver does. (AB13MD's warm start ``FACT = 'F'`` is not used:
    through slycot 0.7.1 it can hang.)
    """
    M = _check(M, structure)
    bound, d, g = _split_bound(M, structure)
    if refine:
        return refine_upper(M, structure, bound, d, g)
    return bound, d, g


def _split_bound(M, structure: MuStructure):
    """AB13MD on the prebalanced matrix, repeated reals split; scalings for ``M`` itself."""
    sp = structure.split()
    nb = np.asarray(sp.nblock, dtype=int)
    it = np.asarray(sp.itype, dtype=int)
    d0 = _prebalance(M, sp)
    Mb = (d0[:, None] * M) / d0[None, :]
    # exact zeros instead of round-off dust for AB13MD (it slows down on it), judged after
    # balancing: before it, entries 1e-8 of the largest can be real couplings between
    # channels in different units. The bound is certified on the matrix itself.
    Mz = np.where(np.abs(Mb) < 1e-14 * np.abs(Mb).max(), 0.0, Mb)
    bound, d, g, _ = slycot.ab13md(Mz, nb, it)
    d, g = np.asarray(d, dtype=float), np.asarray(g, dtype=float)
    bound = certified_bound(Mb, np.diag(d ** 2), np.diag(g), bound)
    # scalings of Mb = D0 M D0^-1 carry over to M as d * d0, g * d0^2
    return bound, d * d0, g * d0 ** 2


def certified_bound(M, D, G, bound: float) -> float:
    """The smallest ``b >= bound`` for which ``X - b^2 D <= 0``, ``X = M^H D M + j(G M -
    M^H G)``, holds by an eigenvalue check with a margin for its rounding: the certificate
    of Fan, Tits and Doyle that ``mu(M) <= b`` (``D > 0`` and ``G`` Hermitian, both
    commuting with the structure). A solver's bound can sit slightly below what its own
    scalings certify, and far below when ``D`` is nearly singular (a generalized eigenvalue
    with an ill-conditioned ``D`` is inaccurate); then ``b`` grows by
    ``lambda_max(X - bound^2 D) / lambda_min(D)``, which makes the check hold. ``inf`` if ``D``
    is not positive definite."""
    M = np.asarray(M, dtype=complex)
    D = np.asarray(D, dtype=complex)
    G = np.asarray(G, dtype=complex)
    lam_d = float(np.linalg.eigvalsh(0.5 * (D + D.conj().T))[0])
    if not lam_d > 0:
        return float('inf')
    X = M.conj().T @ D @ M + 1j * (G @ M - M.conj().T @ G)
    X = 0.5 * (X + X.conj().T)
    b2 = max(float(bound), 0.0) ** 2
    lam = float(np.linalg.eigvalsh(X - b2 * D)[-1])
    tol = 16 * M.shape[0] * np.finfo(float).eps * (np.linalg.norm(X, 2) +
                                                   b2 * np.linalg.norm(D, 2))
    if lam + tol > 0:
        b2 += (lam + tol) / lam_d
    return float(np.sqrt(b2))


def refine_upper(M, structure: MuStructure, bound: float, d, g, lower: float = 0.0):
    """The split bound ``(bound, d, g)`` of ``M`` (from AB13MD) lowered for repeated real
    scalars to the optimal D,G bound of the true structure (:func:`dg_upper`); unchanged
    without repeated reals. ``lower``: a known lower bound of mu (ends the search early).
    Returns ``(bound, d, g)``; the bound is checked on ``M``, never above the input (``d``,
    ``g`` then report the diagonals of the full blocks)."""
    M = np.asarray(M, dtype=complex)
    if not structure.has_repeated_real or bound <= 0:
        return float(bound), d, g
    b, D, G = dg_upper(M, structure, upper=bound, lower=lower)
    if D is not None and b < bound:
        return b, np.sqrt(np.real(np.diag(D))), np.real(np.diag(G))
    return float(bound), d, g


class _DGProblem:
    """The LMI of the D,G upper bound for one structure, compiled once (cvxpy, parameters for
    the matrix): ``minimize t`` subject to ``M^H D M + j(G M - M^H G) - lam D <= t I`` over
    ``D``, ``G`` that commute with the structure -- a full complex block ``d I``; a real
    (repeated) scalar of size r a full Hermitian ``D_r > 0`` and a full Hermitian ``G_r`` --
    normalised ``trace D = n``, ``D_b >= eps I``, ``|G_r| <= g_max``. ``t < 0`` proves
    ``mu <= sqrt(lam)`` (Fan, Tits and Doyle); the problem is bounded whatever ``lam``."""

    def __init__(self, structure: MuStructure, eps: float = 1e-5, g_max: float = 1e4):
        import cvxpy as cp
        n = structure.n
        self.n = n
        self.basis_d, self.basis_g = [], []       # (block index, Hermitian n x n basis matrix)
        off = 0
        for bi, (r, t) in enumerate(zip(structure.nblock, structure.itype)):
            if t == 2:
                E = np.zeros((n, n), dtype=complex)
                E[off:off + r, off:off + r] = np.eye(r)
                self.basis_d.append((bi, E))
            else:
                for i in range(r):
                    for j in range(i, r):
                        pairs = [(1.0, 1.0)] if i == j else [(1.0, 1.0), (1j, -1j)]
                        for up, lo in pairs:
                            E = np.zeros((n, n), dtype=complex)
                            E[off + i, off + j] = up
                            E[off + j, off + i] = lo
                            self.basis_d.append((bi, E))
                            self.basis_g.append((bi, E.copy()))
            off += r
        nd, ng = len(self.basis_d), len(self.basis_g)
        self.x = cp.Variable(nd)
        self.y = cp.Variable(ng) if ng else None
        self.t = cp.Variable()
        self.lam = cp.Parameter(nonneg=True)
        self.A = [cp.Parameter((n, n), hermitian=True) for _ in range(nd)]   # M^H E M
        self.B = [cp.Parameter((n, n), hermitian=True) for _ in range(ng)]   # j(E M - M^H E)
        D = sum(self.x[k] * E for k, (_, E) in enumerate(self.basis_d))
        F = sum(self.x[k] * self.A[k] for k in range(nd)) - self.lam * D - self.t * np.eye(n)
        if ng:
            F = F + sum(self.y[k] * self.B[k] for k in range(ng))
        cons = [F << 0, cp.real(cp.trace(D)) == n]
        off = 0
        for bi, (r, t) in enumerate(zip(structure.nblock, structure.itype)):
            sl = slice(off, off + r)
            Db = D[sl, sl]
            cons.append((Db >> eps * np.eye(r)) if r > 1 else (cp.real(Db) >= eps))
            if t == 1:
                Gb = sum(self.y[k] * E for k, (b, E) in enumerate(self.basis_g) if b == bi)[sl, sl]
                if r > 1:
                    cons += [Gb << g_max * np.eye(r), Gb >> -g_max * np.eye(r)]
                else:
                    cons += [cp.abs(cp.real(Gb)) <= g_max]
            off += r
        self.problem = cp.Problem(cp.Minimize(self.t), cons)

    def solve(self, M, lam):
        """``(t, D, G)`` at ``lam`` for ``M``; None if the solver fails."""
        import cvxpy as cp
        Mh = M.conj().T
        for k, (_, E) in enumerate(self.basis_d):
            A = Mh @ E @ M
            self.A[k].value = 0.5 * (A + A.conj().T)
        for k, (_, E) in enumerate(self.basis_g):
            B = 1j * (E @ M - Mh @ E)
            self.B[k].value = 0.5 * (B + B.conj().T)
        self.lam.value = float(lam)
        try:
            with warnings.catch_warnings():      # 'inaccurate': the bound is checked anyway
                warnings.simplefilter('ignore', UserWarning)
                self.problem.solve(solver='CLARABEL', warm_start=False)
        except (cp.error.SolverError, ValueError, ArithmeticError):
            return None
        if self.problem.status not in ('optimal', 'optimal_inaccurate') or self.x.value is None:
            return None
        D = sum(v * E for v, (_, E) in zip(self.x.value, self.basis_d))
        G = sum(v * E for v, (_, E) in zip(self.y.value, self.basis_g)) if self.basis_g else \
            np.zeros((self.n, self.n), dtype=complex)
        return float(self.t.value), 0.5 * (D + D.conj().T), 0.5 * (G + G.conj().T)


_DG_PROBLEMS: dict = {}


def _dg_problem(structure: MuStructure) -> _DGProblem:
    key = (structure.nblock, structure.itype)
    if key not in _DG_PROBLEMS:
        _DG_PROBLEMS[key] = _DGProblem(structure)
    return _DG_PROBLEMS[key]


def _pencil_bound(M, D, G) -> float:
    """``sqrt(lambda_max(X, D))``, ``X = M^H D M + j(G M - M^H G)``: the bound the scalings
    prove (before the rounding margin of :func:`certified_bound`); inf if D is not definite."""
    X = M.conj().T @ D @ M + 1j * (G @ M - M.conj().T @ G)
    try:
        lam = scipy.linalg.eigh(0.5 * (X + X.conj().T), D, eigvals_only=True)[-1]
    except (np.linalg.LinAlgError, ValueError):
        return float('inf')
    return float(np.sqrt(max(lam, 0.0)))


def dg_upper(M, structure: MuStructure, upper: float | None = None, lower: float = 0.0,
             rtol: float = 1e-4, max_solves: int = 30):
    """The optimal D,G upper bound of mu (Fan, Tits and Doyle) for the true structure, with
    full Hermitian D and G on repeated real scalars (AB13MD takes real blocks of size 1 only):
    the generalized-eigenvalue problem ``min lam`` s.t. ``X(D, G) <= lam D`` by bisection on
    ``lam`` with one LMI per step (cvxpy, Clarabel; :class:`_DGProblem`), on the prebalanced
    matrix. Starts from ``upper`` (default: the split AB13MD bound) and ``lower`` (a lower
    bound of mu); every step that proves a bound lowers ``upper`` to what its scalings prove.
    Stops when ``upper - lower <= rtol upper`` or the solver fails.

    Returns ``(bound, D, G)`` for ``M``, the bound checked by :func:`certified_bound` (valid
    whatever the solver does); ``D``, ``G`` None if no step proved a bound below ``upper``
    (then ``bound = upper``)."""
    M = _check(M, structure)
    d0 = _prebalance(M, structure)
    Mb = (d0[:, None] * M) / d0[None, :]
    if upper is None:
        upper = _split_bound(M, structure)[0]
    upper = float(upper)
    best, best_b = None, upper
    hi, lo = upper, max(float(lower), 0.0)
    prob = _dg_problem(structure)
    solves = 0
    while hi - lo > rtol * hi and solves < max_solves:
        mid = np.sqrt(hi * lo) if lo > 0 else 0.5 * hi
        out = prob.solve(Mb, mid ** 2)
        solves += 1
        if out is None:
            break
        t, D, G = out
        # the bisection follows the pencil's value; the result is the best certified one
        # (with a nearly singular D the rounding margin of the check can cost more than a step)
        b = _pencil_bound(Mb, D, G)
        bc = certified_bound(Mb, D, G, b)
        if bc < best_b:
            best_b, best = bc, (D, G)
        hi = min(hi, b)
        if t >= 0 and b > mid:
            lo = mid
    if best is None:
        return upper, None, None
    D, G = best
    b = best_b
    # scalings of Mb = D0 M D0^-1 carry over to M as D0 D D0, D0 G D0
    return b, (d0[:, None] * D) * d0[None, :], (d0[:, None] * G) * d0[None, :]


def _prebalance(M, structure, sweeps: int = 6, limit: float = 1e8):
    """Structured diagonal similarity D0 (constant within blocks) that equilibrates the block
    row and column norms of M (Osborne-type sweeps). mu is invariant under it, AB13MD is not
    numerically: channels in N, m and m/s^2 differ by 1e5 and more in this design."""
    sl = _block_slices(structure)
    A = np.abs(M)
    nbk = len(sl)
    B = np.array([[A[si, sj].sum() for sj in sl] for si in sl])
    np.fill_diagonal(B, 0.0)
    logd = np.zeros(nbk)
    for _ in range(sweeps):
        for i in range(nbk):
            r = np.sum(B[i, :] * np.exp(logd[i] - logd))
            c = np.sum(B[:, i] * np.exp(logd - logd[i]))
            if r > 0 and c > 0:
                logd[i] += 0.5 * np.log(c / r)
        logd -= logd.mean()
        np.clip(logd, -np.log(limit), np.log(limit), out=logd)
    d0 = np.empty(M.shape[0])
    for i, s in enumerate(sl):
        d0[s] = np.exp(logd[i])
    return d0


def _block_slices(structure: MuStructure):
    out, off = [], 0
    for n in structure.nblock:
        out.append(slice(off, off + n))
        off += n
    return out


def _q_matrix(structure, sl, q, b, w):
    """Q of the current iterate: real blocks q_i, complex blocks w_i b_i^H / (|w_i| |b_i|)."""
    n = structure.n
    Q = np.zeros((n, n), dtype=complex)
    ci = 0
    for k, (s, t) in enumerate(zip(sl, structure.itype)):
        if t == 1:
            Q[s, s] = q[k] * np.eye(s.stop - s.start)
        else:
            bb, ww = b[s], w[s]
            nb, nw = np.linalg.norm(bb), np.linalg.norm(ww)
            if nb < 1e-300 or nw < 1e-300:
                Q[s, s] = np.eye(s.stop - s.start)
            else:
                Q[s, s] = np.outer(ww / nw, (bb / nb).conj())
            ci += 1
    return Q


def _certify(M, structure, sl, Q):
    """Largest ``beta`` with ``det(beta I - s Q_theta M) = 0`` for a real ``beta``, where
    ``Q_theta`` rotates the complex blocks by ``exp(j theta)`` and ``s = +-1`` (``-1`` only
    without complex blocks); then ``Delta = s Q_theta / beta`` is structured and makes
    ``I - M Delta`` singular. Returns ``(beta, theta, s)``, beta 0 if none was found."""
    n = structure.n
    cplx = np.zeros(n, dtype=bool)
    for s_, t in zip(sl, structure.itype):
        if t == 2:
            cplx[s_] = True

    def eigs(theta):
        R = np.where(cplx, np.exp(1j * theta), 1.0)
        return np.linalg.eigvals((R[:, None] * Q) @ M)

    best = (0.0, 0.0, 1.0)
    lam = eigs(0.0)
    tol = 1e-9
    for ev in lam:
        if abs(ev.imag) <= tol * max(abs(ev), 1e-300) and ev.real > best[0]:
            best = (float(ev.real), 0.0, 1.0)
    if not cplx.any():
        # all real: negative real eigenvalues count too (Delta = -Q/|beta| is allowed)
        for ev in lam:
            if abs(ev.imag) <= tol * max(abs(ev), 1e-300) and -ev.real > best[0]:
                best = (float(-ev.real), 0.0, -1.0)
        return best
    # follow each of the largest eigenvalues in theta until it is real and positive
    order = np.argsort(-np.abs(lam))[:3]
    for j in order:
        lam0 = lam[j]
        if abs(lam0) < 1e-300:
            continue

        def track(theta, target):
            e = eigs(theta)
            k = np.argmin(np.abs(e - target[0]))
            target[0] = e[k]
            return e[k]

        # phase of the eigenvalue as a function of theta; it has to reach 0 (mod 2 pi)
        thetas = np.linspace(0.0, 2 * np.pi, 73)
        tgt = [lam0]
        vals = np.asarray([track(th, tgt) for th in thetas])
        ang = np.angle(vals)
        for i in range(len(thetas) - 1):
            a0, a1 = ang[i], ang[i + 1]
            if np.sign(a0) != np.sign(a1) and abs(a0 - a1) < np.pi and \
                    vals[i].real > 0 and vals[i + 1].real > 0:
                tg = [vals[i]]
                try:
                    th = scipy.optimize.brentq(lambda x: np.angle(track(x, tg)), thetas[i],
                                               thetas[i + 1], xtol=1e-14)
                except ValueError:
                    continue
                e = eigs(th)
                k = np.argmin(np.abs(np.angle(e)) + (e.real <= 0) * 10)
                if abs(e[k].imag) <= 1e-7 * abs(e[k]) and e[k].real > best[0]:
                    best = (float(e[k].real), float(th), 1.0)
    return best


def mu_lower(M, structure: MuStructure, iterations: int = 60, restarts: int = 4,
             rng: np.random.Generator | None = None, search_starts: int = 4,
             upper: float | None = None):
    """Lower bound of mu(M); returns ``(bound, Delta)`` with a structured ``Delta`` of norm
    ``1/bound`` and ``I - M Delta`` singular (checked; ``Delta`` None if the bound is 0).

    Two methods, the larger result wins: the power iteration for mixed mu (Young, Newlin and
    Doyle; :func:`_power_lower`) and, with real blocks, a search for the smallest destabilising
    perturbation (:func:`_perturbation_search`: ``min ||Delta||`` subject to
    ``det(I - M Delta) = 0`` by SLSQP from the power iteration's answer and from random
    vertices of the real box, then Newton on the exact singularity). The power iteration alone
    rarely finds anything for purely real structures: ``Q M`` must have an exactly real
    eigenvalue, which for a complex ``M`` and a real ``Q`` it generically has not. ``upper``:
    a known upper bound; the search is skipped when the power iteration is within 1e-4 of it.
    """
    M = _check(M, structure)
    rng = np.random.default_rng(0) if rng is None else rng
    best, delta = _power_lower(M, structure, iterations, restarts, rng)
    tight = upper is not None and best >= (1 - 1e-4) * upper
    if 1 in structure.itype and search_starts > 0 and not tight:
        b2, d2 = _perturbation_search(M, structure, delta, search_starts, rng)
        if b2 > best:
            best, delta = b2, d2
    return best, delta


def _power_lower(M, structure, iterations, restarts, rng):
    """Power iteration lower bound ``(bound, Delta)``, certified by :func:`_certify`."""
    n = structure.n
    sl = _block_slices(structure)
    it = structure.itype
    best, best_delta = 0.0, None
    for r in range(restarts):
        if r == 0:
            # start from the dominant singular vectors
            U, S, Vh = np.linalg.svd(M)
            a = Vh[0].conj().copy()
            w = U[:, 0].copy()
        else:
            a = rng.normal(size=n) + 1j * rng.normal(size=n)
            w = rng.normal(size=n) + 1j * rng.normal(size=n)
        a /= np.linalg.norm(a)
        w /= np.linalg.norm(w)
        q = np.array([1.0 if t == 1 else 0.0 for t in it])
        if r % 2 == 1:
            q = rng.choice([-1.0, 1.0], size=len(it)) * (np.asarray(it) == 1)
        for _ in range(iterations):
            b = M @ a
            nb = np.linalg.norm(b)
            if nb < 1e-300:
                break
            b /= nb
            z = np.empty(n, dtype=complex)
            for k, s in enumerate(sl):
                if it[k] == 1:
                    z[s] = q[k] * w[s]
                else:
                    z[s] = np.linalg.norm(w[s]) * b[s] / max(np.linalg.norm(b[s]), 1e-300)
            w = M.conj().T @ z
            nw = np.linalg.norm(w)
            if nw < 1e-300:
                break
            w /= nw
            anew = np.empty(n, dtype=complex)
            for k, s in enumerate(sl):
                if it[k] == 1:
                    g = np.real(np.vdot(w[s], b[s])) / max(np.linalg.norm(w[s]) *
                                                        np.linalg.norm(b[s]), 1e-300)
                    q[k] = float(np.clip(q[k] + g, -1.0, 1.0))
                    anew[s] = q[k] * b[s]
                else:
                    anew[s] = np.linalg.norm(b[s]) * w[s] / max(np.linalg.norm(w[s]), 1e-300)
            na = np.linalg.norm(anew)
            if na < 1e-300:
                break
            a = anew / na
        Q = _q_matrix(structure, sl, q, b, w)
        qn = np.linalg.norm(Q, 2)
        if qn <= 0:
            continue
        beta, theta, sign = _certify(M, structure, sl, Q)
        # Delta = sign Q_theta / beta has norm ||Q|| / beta (real q may sit inside [-1, 1])
        if beta / qn > best:
            best, best_delta = beta / qn, (Q, theta, sign, beta)
    if best <= 0:
        return 0.0, None
    Q, theta, sign, beta = best_delta
    R = np.ones(n, dtype=complex)
    for s_, t in zip(sl, it):
        if t == 2:
            R[s_] = np.exp(1j * theta)
    return float(best), sign * (R[:, None] * Q) / beta


class _Perturbation:
    """Structured ``Delta`` from a real vector: a real (repeated) scalar ``delta I`` per real
    block, ``c E`` per complex block with a complex ``c`` and a fixed unit-norm direction ``E``
    (``I`` for a scalar block, a rank-one ``u v^H`` for a full block)."""

    def __init__(self, structure, dirs):
        self.sl = _block_slices(structure)
        self.itype = structure.itype
        self.n = structure.n
        self.dirs = dirs
        self.idx = []           # per block: variable indices
        k = 0
        for t in self.itype:
            self.idx.append([k] if t == 1 else [k, k + 1])
            k += 1 if t == 1 else 2
        self.nvar = k

    def delta(self, x):
        D = np.zeros((self.n, self.n), dtype=complex)
        for s_, t, ix, E in zip(self.sl, self.itype, self.idx, self.dirs):
            c = x[ix[0]] if t == 1 else x[ix[0]] + 1j * x[ix[1]]
            D[s_, s_] = c * E
        return D

    def norms(self, x):
        return np.array([abs(x[ix[0]]) if t == 1 else np.hypot(x[ix[0]], x[ix[1]])
                         for t, ix in zip(self.itype, self.idx)])

    def from_delta(self, Delta):
        x = np.zeros(self.nvar)
        for s_, t, ix, E in zip(self.sl, self.itype, self.idx, self.dirs):
            c = np.vdot(E, Delta[s_, s_]) / np.vdot(E, E)
            x[ix[0]] = c.real
            if t == 2:
                x[ix[1]] = c.imag
        return x


def _perturbation_search(M, structure, delta0, starts, rng):
    """Smallest destabilising perturbation near local minima of ``max_i |Delta_i|`` subject
    to ``det(I - M Delta) = 0``; ``(bound, Delta)`` with the singularity made exact by
    :func:`_make_singular` and checked, ``(0, None)`` if no start converges."""
    n = structure.n
    sl = _block_slices(structure)
    # directions of the complex blocks: from the power iteration's Delta or the dominant
    # singular vectors of the block
    U, S, Vh = np.linalg.svd(M)
    dirs = []
    for s_, t in zip(sl, structure.itype):
        r = s_.stop - s_.start
        if t == 1 or r == 1:
            dirs.append(np.eye(r, dtype=complex))
            continue
        blk = None if delta0 is None else delta0[s_, s_]
        if blk is None or np.linalg.norm(blk) < 1e-300:
            blk = np.outer(Vh[0, s_].conj(), U[s_, 0].conj())
        u, _, vh = np.linalg.svd(blk)
        dirs.append(np.outer(u[:, 0], vh[0]))
    par = _Perturbation(structure, dirs)
    scale = 1.0 / max(S[0], 1e-300)            # ||Delta|| >= 1 / sigma_max(M)
    x_starts = []
    if delta0 is not None:
        x_starts.append(par.from_delta(delta0))
    for _ in range(starts):
        x = np.zeros(par.nvar)
        for t, ix in zip(structure.itype, par.idx):
            if t == 1:
                x[ix[0]] = rng.choice([-1.0, 1.0])
            else:
                ph = rng.uniform(0, 2 * np.pi)
                x[ix] = np.cos(ph), np.sin(ph)
        x_starts.append(x * scale * rng.uniform(1.0, 3.0))
    eye = np.eye(n)

    def det_parts(z):
        dv = np.linalg.det(eye - M @ par.delta(z[:-1]))
        return np.array([dv.real, dv.imag])

    best, best_delta = 0.0, None
    for x0 in x_starts:
        z0 = np.append(x0, par.norms(x0).max())
        cons = [{'type': 'eq', 'fun': det_parts}]
        for t, ix in zip(structure.itype, par.idx):
            if t == 1:
                cons += [{'type': 'ineq', 'fun': lambda z, i=ix[0]: z[-1] - z[i]},
                         {'type': 'ineq', 'fun': lambda z, i=ix[0]: z[-1] + z[i]}]
            else:
                cons.append({'type': 'ineq',
                             'fun': lambda z, i=ix: z[-1] ** 2 - z[i[0]] ** 2 - z[i[1]] ** 2})
        try:
            res = scipy.optimize.minimize(lambda z: z[-1], z0, method='SLSQP',
                                          constraints=cons, options={'maxiter': 200,
                                                                     'ftol': 1e-12})
        except (ValueError, np.linalg.LinAlgError):
            continue
        out = _make_singular(M, par, res.x[:-1])
        if out is None:
            continue
        b, Delta = out
        if b > best:
            best, best_delta = b, Delta
    return best, best_delta


def _make_singular(M, par, x):
    """Turn an approximately destabilising ``x`` into an exact one: scale it by ``alpha`` and
    move one more parameter (``tau``: a common phase of the complex blocks, else the real
    scalar farthest inside its bound) until the eigenvalue of ``M Delta`` nearest 1 is 1;
    ``(1 / ||Delta||, Delta)`` if ``I - M Delta`` is then singular to rounding, else None."""
    n = par.n
    cplx = [k for k, t in enumerate(par.itype) if t == 2]
    nrm = par.norms(x)
    if not nrm.max() > 0:
        return None
    real_free = [k for k, t in enumerate(par.itype) if t == 1]
    j = min(real_free, key=lambda k: nrm[k] / nrm.max()) if real_free and not cplx else None

    def build(p):
        alpha, tau = p
        y = x.copy()
        if cplx:
            for k in cplx:
                i0, i1 = par.idx[k]
                c = (y[i0] + 1j * y[i1]) * np.exp(1j * tau)
                y[i0], y[i1] = c.real, c.imag
        elif j is not None:
            y[par.idx[j][0]] += tau
        return alpha * y

    def resid(p):
        lam = np.linalg.eigvals(M @ par.delta(build(p)))
        k = np.argmin(np.abs(lam - 1))
        return [lam[k].real - 1, lam[k].imag]

    try:
        sol = scipy.optimize.root(resid, [1.0, 0.0], method='hybr', tol=1e-14)
    except (ValueError, np.linalg.LinAlgError):
        return None
    y = build(sol.x)
    Delta = par.delta(y)
    nd = np.linalg.norm(Delta, 2)
    if not nd > 0:
        return None
    smin = np.linalg.svd(np.eye(n) - M @ Delta, compute_uv=False)[-1]
    if smin > 1e-9 * (1 + np.linalg.norm(M, 2) * nd):
        return None
    # ||Delta|| of a block diagonal is its largest block norm
    return 1.0 / float(nd), Delta


# ---------------------------------------------------------------------------------------------
# frequency sweeps
# ---------------------------------------------------------------------------------------------
def freqresp(sys, omega) -> np.ndarray:
    """Frequency response array (noutputs, ninputs, len(omega))."""
    sys = ct.ss(sys)
    resp = sys(1j * np.asarray(omega, dtype=float))
    resp = np.asarray(resp)
    if resp.ndim == 1:
        resp = resp.reshape(1, 1, -1)
    return resp


@dataclass
class MuSweep:
    omega: np.ndarray
    upper: np.ndarray
    d: np.ndarray            # (n, nf) D scalings
    g: np.ndarray            # (n, nf) G scalings
    lower: np.ndarray | None = None    # NaN where not computed

    @property
    def peak(self) -> float:
        return float(np.max(self.upper))

    @property
    def peak_omega(self) -> float:
        return float(self.omega[int(np.argmax(self.upper))])

    @property
    def lower_peak(self) -> float:
        if self.lower is None:
            return float('nan')
        return float(np.nanmax(self.lower))


def mu_sweep(N, structure: MuStructure, omega, lower_at: int = 0,
             refine: str | bool = 'peak') -> MuSweep:
    """Mixed-mu upper bound of ``N(j omega)`` (an LTI system or a response array) over a
    grid, and a power-iteration lower bound at the ``lower_at`` highest upper-bound points.

    With repeated real scalars the AB13MD bound (split scalars) is refined
    (:func:`refine_sweep`): ``refine='peak'`` refines frequencies in decreasing order of the
    split bound until none left can exceed the refined peak (the peak is that of the refined
    bound, elsewhere the split bound, also valid, may remain); ``'all'`` refines every point;
    ``False`` none. One AB13MD call per frequency."""
    omega = np.asarray(omega, dtype=float)
    Nw = _response(N, omega, structure)
    nf = len(omega)
    up = np.zeros(nf)
    d = np.zeros((structure.n, nf))
    g = np.zeros((structure.n, nf))
    for i in range(nf):
        Mi = Nw[:, :, i]
        try:
            up[i], d[:, i], g[:, i] = _split_bound(_check(Mi, structure), structure)
        except (slycot.exceptions.SlycotError, ArithmeticError):
            # fall back on the (valid, conservative) maximum singular value
            up[i] = np.linalg.norm(Mi, 2)
            d[:, i], g[:, i] = 1.0, 0.0
    return refine_sweep(Nw, structure, MuSweep(omega, up, d, g), lower_at=lower_at,
                        refine=refine)


def _response(N, omega, structure):
    Nw = N if isinstance(N, np.ndarray) else freqresp(N, omega)
    if Nw.ndim != 3 or Nw.shape[:2] != (structure.n, structure.n) or \
            Nw.shape[2] != len(omega):
        raise ValueError(f'mu sweep: response of shape {Nw.shape} does not fit the structure '
                         f'({structure.n} channels) and {len(omega)} frequencies')
    return Nw


def refine_sweep(N, structure: MuStructure, sweep: MuSweep, lower_at: int = 0,
                 refine: str | bool = 'peak') -> MuSweep:
    """A copy of ``sweep`` (the upper bound of ``N`` on ``sweep.omega``, e.g. from a
    ``refine=False`` sweep) with the repeated-real refinement of :func:`mu_sweep` and lower
    bounds at the ``lower_at`` highest local maxima, without computing the split bound again.
    Lower bounds already in ``sweep`` are kept."""
    omega = sweep.omega
    Nw = _response(N, omega, structure)
    nf = len(omega)
    up, d, g = sweep.upper.copy(), sweep.d.copy(), sweep.g.copy()
    if refine and structure.has_repeated_real:
        best = 0.0
        for i in np.argsort(-up):
            if refine == 'peak' and up[i] <= best:
                break
            try:
                up[i], d[:, i], g[:, i] = refine_upper(Nw[:, :, i], structure, up[i], d[:, i],
                                                       g[:, i])
            except (ArithmeticError, np.linalg.LinAlgError, ValueError):
                pass
            best = max(best, up[i])
    low = None if sweep.lower is None else sweep.lower.copy()
    if lower_at > 0:
        low = np.full(nf, np.nan) if low is None else low
        # local maxima of the upper bound, highest first
        idx = [i for i in range(nf) if (i == 0 or up[i] >= up[i - 1]) and
               (i == nf - 1 or up[i] >= up[i + 1])]
        idx = sorted(idx, key=lambda i: -up[i])[:lower_at]
        for i in idx:
            if np.isnan(low[i]):
                low[i] = mu_lower(Nw[:, :, i], structure, upper=up[i])[0]
    return MuSweep(omega, up, d, g, low)
