"""Mixed real/complex structured singular value: bounds for one matrix and over a frequency
grid.

- :func:`mu_upper`: upper bound with D and G scalings (SLICOT AB13MD via slycot).
- :func:`mu_lower`: lower bound by a power iteration on ``(a, b, z, w)`` (Packard/Doyle for the
  complex blocks, a saturated gradient step for the real scalars, after Young and Doyle),
  certified: the returned value is ``1 / max|Delta|`` of a structured ``Delta`` with
  ``det(I - M Delta) = 0`` that the iteration constructed and that was checked.
- :func:`mu_sweep`, :func:`refine_sweep`: both over a frequency grid of a closed loop.
"""
from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg
import scipy.optimize
import slycot

from .uncertain import MuStructure

__all__ = ['mu_upper', 'refine_upper', 'certified_bound', 'mu_lower', 'mu_sweep', 'refine_sweep',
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

    AB13MD (slycot) computes the bound with repeated real scalars split into independent ones
    (a superset). With ``refine`` and repeated reals, the bound is then lowered by a local
    descent over full Hermitian D and G blocks on the repeated scalars (Fan, Tits and Doyle's
    bound for the true structure); the result is checked by an eigenvalue computation, so it is
    a valid bound whatever the descent does. (AB13MD's warm start ``FACT = 'F'`` is not used:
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


def refine_upper(M, structure: MuStructure, bound: float, d, g):
    """The split bound ``(bound, d, g)`` of ``M`` (from AB13MD) lowered for repeated real
    scalars by the full-block descent of :func:`mu_upper`; unchanged without repeated reals.
    Returns ``(bound, d, g)``; the bound is re-checked on ``M``, never above the input."""
    M = np.asarray(M, dtype=complex)
    if not structure.has_repeated_real or bound <= 0:
        return float(bound), d, g
    b2, D, G = _refine_repeated(M, structure, d, g, bound)
    if b2 < bound:
        return b2, np.sqrt(np.real(np.diag(D))), np.real(np.diag(G))
    return float(bound), d, g


class _DG:
    """Parameterisation of the D and G scalings of a structure with repeated real scalars:
    complex blocks ``d I`` (``d = exp(2 x)``), real scalars ``d, g``, repeated real blocks
    ``D = L L^H`` (L lower triangular, positive diagonal ``exp(x)``) and full Hermitian G. The
    last block's d is fixed to 1. Gives D, G and the gradient of the largest eigenvalue of the
    pencil ``(M^H D M + j(G M - M^H G), D)``, whose square root bounds mu."""

    def __init__(self, structure):
        self.n = structure.n
        self.items = []          # (kind, block offset, size, i, j)
        self.blocks = []
        off = 0
        last = len(structure.nblock) - 1
        for bi, (r, t) in enumerate(zip(structure.nblock, structure.itype)):
            self.blocks.append((off, r, t))
            if t == 2:
                if bi != last:
                    self.items.append(('cd', off, r, 0, 0))
            elif r == 1:
                if bi != last:
                    self.items.append(('cd', off, 1, 0, 0))
                self.items.append(('g', off, 1, 0, 0))
            else:
                self.items += [('Ld', off, r, i, i) for i in range(r)]
                for i in range(r):
                    for j in range(i):
                        self.items += [('Lre', off, r, i, j), ('Lim', off, r, i, j)]
                self.items += [('Gd', off, r, i, i) for i in range(r)]
                for i in range(r):
                    for j in range(i):
                        self.items += [('Gre', off, r, i, j), ('Gim', off, r, i, j)]
            off += r

    def build(self, x):
        n = self.n
        D = np.eye(n, dtype=complex)
        G = np.zeros((n, n), dtype=complex)
        Ls = {o: np.zeros((r, r), dtype=complex) for o, r, t in self.blocks if t == 1 and r > 1}
        for k, (kind, o, r, i, j) in enumerate(self.items):
            v = x[k]
            if kind == 'cd':
                D[o:o + r, o:o + r] = np.exp(2 * v) * np.eye(r)
            elif kind == 'g':
                G[o, o] = v
            elif kind == 'Ld':
                Ls[o][i, i] = np.exp(v)
            elif kind == 'Lre':
                Ls[o][i, j] += v
            elif kind == 'Lim':
                Ls[o][i, j] += 1j * v
            elif kind == 'Gd':
                G[o + i, o + i] = v
            elif kind == 'Gre':
                G[o + i, o + j] += v
                G[o + j, o + i] += v
            else:
                G[o + i, o + j] += 1j * v
                G[o + j, o + i] -= 1j * v
        for o, L in Ls.items():
            r = L.shape[0]
            D[o:o + r, o:o + r] = L @ L.conj().T
        return D, G, Ls

    def value_grad(self, x, M):
        D, G, Ls = self.build(x)
        X = M.conj().T @ D @ M + 1j * (G @ M - M.conj().T @ G)
        X = 0.5 * (X + X.conj().T)
        try:
            w, V = scipy.linalg.eigh(X, D)
        except (np.linalg.LinAlgError, ValueError):
            return np.inf, np.zeros_like(x)
        lam, v = w[-1], V[:, -1]            # V^H D V = I
        u = M @ v
        grad = np.zeros_like(x)
        for k, (kind, o, r, i, j) in enumerate(self.items):
            if kind == 'cd':
                sl = slice(o, o + r)
                grad[k] = 2 * np.exp(2 * x[k]) * (np.vdot(u[sl], u[sl]).real -
                                                  lam * np.vdot(v[sl], v[sl]).real)
            elif kind == 'g':
                grad[k] = -2 * np.imag(np.conj(v[o]) * u[o])
            elif kind in ('Ld', 'Lre', 'Lim'):
                L = Ls[o]
                dL = np.zeros((r, r), dtype=complex)
                dL[i, j] = L[i, i] if kind == 'Ld' else (1.0 if kind == 'Lre' else 1j)
                dD = dL @ L.conj().T + L @ dL.conj().T
                uu, vv = u[o:o + r], v[o:o + r]
                grad[k] = (np.vdot(uu, dD @ uu) - lam * np.vdot(vv, dD @ vv)).real
            else:
                dG = np.zeros((r, r), dtype=complex)
                if kind == 'Gd':
                    dG[i, i] = 1.0
                elif kind == 'Gre':
                    dG[i, j] = dG[j, i] = 1.0
                else:
                    dG[i, j], dG[j, i] = 1j, -1j
                grad[k] = -2 * np.imag(np.vdot(v[o:o + r], dG @ u[o:o + r]))
        return float(lam), grad

    def x0(self, d, g):
        """Parameters of a diagonal solution (d, g in AB13MD's convention), normalised to the
        last block."""
        s = d[self.blocks[-1][0]]
        d2 = (d / s) ** 2
        gg = g / s ** 2
        x = []
        for kind, o, r, i, j in self.items:
            if kind == 'cd':
                x.append(0.5 * np.log(d2[o]))
            elif kind == 'g':
                x.append(gg[o])
            elif kind == 'Ld':
                x.append(0.5 * np.log(d2[o + i]))
            elif kind == 'Gd':
                x.append(gg[o + i])
            else:
                x.append(0.0)
        return np.asarray(x, dtype=float)


def _refine_repeated(M, structure, d, g, bound):
    """Lower the AB13MD bound of split repeated reals by a descent (BFGS with the exact
    gradient) over full D and G blocks; the result is re-checked on M."""
    dg = _DG(structure)
    d0 = _prebalance(M, structure)
    Mb = (d0[:, None] * M) / d0[None, :]
    x0 = dg.x0(d / d0, g / d0 ** 2)
    f0, _ = dg.value_grad(x0, Mb)
    res = scipy.optimize.minimize(dg.value_grad, x0, args=(Mb,), jac=True, method='BFGS',
                                  options={'maxiter': 100, 'gtol': 1e-6 * max(abs(f0), 1e-12)})
    x = res.x if res.fun < f0 else x0
    D, G, _ = dg.build(x)
    # the certificate, checked on the balanced matrix (better conditioned, same mu)
    try:
        X = Mb.conj().T @ D @ Mb + 1j * (G @ Mb - Mb.conj().T @ G)
        b = float(np.sqrt(max(scipy.linalg.eigh(0.5 * (X + X.conj().T), D,
                                                eigvals_only=True)[-1], 0.0)))
    except (np.linalg.LinAlgError, ValueError):
        return float('inf'), D, G
    b = certified_bound(Mb, D, G, b)
    D = (d0[:, None] * D) * d0[None, :]
    G = (d0[:, None] * G) * d0[None, :]
    return b, D, G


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
    for l in lam:
        if abs(l.imag) <= tol * max(abs(l), 1e-300) and l.real > best[0]:
            best = (float(l.real), 0.0, 1.0)
    if not cplx.any():
        # all real: negative real eigenvalues count too (Delta = -Q/|beta| is allowed)
        for l in lam:
            if abs(l.imag) <= tol * max(abs(l), 1e-300) and -l.real > best[0]:
                best = (float(-l.real), 0.0, -1.0)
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
             rng: np.random.Generator | None = None):
    """Lower bound of mu(M) by power iteration; returns ``(bound, Delta)`` with a structured
    ``Delta`` of norm ``1/bound`` and ``det(I - M Delta) = 0`` (``Delta`` None if 0)."""
    M = _check(M, structure)
    rng = np.random.default_rng(0) if rng is None else rng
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
                low[i] = mu_lower(Nw[:, :, i], structure)[0]
    return MuSweep(omega, up, d, g, low)
