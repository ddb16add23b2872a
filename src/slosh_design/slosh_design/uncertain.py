"""A small uncertain-system layer: LTI systems and uncertain blocks compose into an LFT.

An uncertain system is kept as an upper LFT ``F_u(M, Delta)``: ``M`` is a python-control
``StateSpace`` whose first ``nw`` inputs / outputs are the channels ``w = Delta z`` to the
uncertainty, followed by the ordinary inputs ``u`` and outputs ``y``::

        [z]   [M11 M12] [w]            w = Delta z,  Delta = diag(blocks)
        [y] = [M21 M22] [u]

Blocks are

- :class:`UReal` -- a real parameter in ``[lo, hi]``; in the LFT it enters through its
  normalised value ``delta in [-1, 1]`` by a linear, reciprocal or geometric (Moebius) map.
- :class:`UComplex` -- a full complex ``size x size`` block, ``||Delta||_inf <= 1``.

A block can occur several times (``repeat``): a parameter used in two places. The mu
structure then treats the occurrences as independent blocks (conservative; AB13MD has no
repeated real scalars).

Everything composes like python-control systems: ``*`` (series, right operand first), ``+``,
``-``, :meth:`USys.feedback`, and :func:`uconnect` (named signals, like
``control.interconnect``). Same-named blocks of the parts are merged, so a parameter stays one
uncertainty. Inspired by the uncertain-system types of Julia's RobustAndOptimalControl and
MATLAB's ``uss``; written from the LFT algebra, not copied.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import control as ct
import numpy as np
import scipy.linalg

__all__ = ['UReal', 'UComplex', 'USys', 'MuStructure', 'as_usys', 'ureal', 'ucomplex', 'udelay',
           'uconnect', 'random_complex_sample']


@dataclass(frozen=True)
class UReal:
    """Real uncertain parameter ``value in [lo, hi]`` with a nominal value.

    ``mapping`` says how the normalised ``delta in [-1, 1]`` maps onto the range (all are
    Moebius maps, so the parameter stays an LFT in delta):

    - ``'linear'``: ``value = c + h delta`` (midpoint c, half-range h);
    - ``'reciprocal'``: ``1/value`` linear in delta (a delay in a Pade approximant);
    - ``'geometric'``: ``value = g (1 + r delta) / (1 - r delta)``, ``g = sqrt(lo hi)``: symmetric
      on a log scale; the singular values 0 and infinity sit at ``delta = -+1/r``, far outside
      for wide ranges (a delay from 5 to 40 ms: ``1/r = 2.1`` instead of 1.29 for the others),
      so mu, which scales all blocks together, does not stretch the parameter to absurd values.
    """

    name: str
    nominal: float
    lo: float
    hi: float
    mapping: str = 'linear'

    kind = 'real'
    size = 1

    def __post_init__(self):
        vals = (self.nominal, self.lo, self.hi)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError(f'UReal {self.name!r}: non-finite range {vals}')
        if not self.lo < self.hi:
            raise ValueError(f'UReal {self.name!r}: need lo < hi, got [{self.lo}, {self.hi}]')
        if not self.lo <= self.nominal <= self.hi:
            raise ValueError(f'UReal {self.name!r}: nominal {self.nominal} outside '
                             f'[{self.lo}, {self.hi}]')
        if self.mapping not in ('linear', 'reciprocal', 'geometric'):
            raise ValueError(f'UReal {self.name!r}: mapping must be linear, reciprocal or '
                             f'geometric, got {self.mapping!r}')
        if self.mapping != 'linear' and self.lo <= 0:
            raise ValueError(f'UReal {self.name!r}: {self.mapping} mapping needs lo > 0')

    @classmethod
    def relative(cls, name: str, nominal: float, rel: float) -> 'UReal':
        """``nominal * (1 +- rel)``."""
        if not 0 < rel < 1:
            raise ValueError(f'UReal {name!r}: relative range must be in (0, 1), got {rel}')
        lo, hi = sorted((nominal * (1 - rel), nominal * (1 + rel)))
        return cls(name, float(nominal), float(lo), float(hi))

    def mobius(self) -> tuple[float, float, float, float]:
        """``(a, b, c, e)`` with ``value(delta) = (a + b delta) / (c + e delta)``."""
        lo, hi = self.lo, self.hi
        if self.mapping == 'linear':
            return 0.5 * (lo + hi), 0.5 * (hi - lo), 1.0, 0.0
        if self.mapping == 'reciprocal':
            return 1.0, 0.0, 0.5 * (1 / lo + 1 / hi), 0.5 * (1 / lo - 1 / hi)
        g = np.sqrt(lo * hi)
        q = np.sqrt(hi / lo)
        r = (q - 1) / (q + 1)
        return g, g * r, 1.0, -r

    def lft_coefficients(self, reciprocal: bool = False) -> tuple[float, float, float, float]:
        """``(m11, m12, m21, m22)`` with ``value(delta) = m22 + m21 delta (1 - m11 delta)^-1 m12``
        (of ``1/value`` with ``reciprocal``)."""
        a, b, c, e = self.mobius()
        if reciprocal:
            a, b, c, e = c, e, a, b
        return -e / c, 1.0, (b * c - a * e) / c ** 2, a / c

    def normalized(self, value: float) -> float:
        """delta of a value (|delta| > 1 outside the range)."""
        a, b, c, e = self.mobius()
        return (a - c * value) / (e * value - b)

    def value(self, delta: float) -> float:
        a, b, c, e = self.mobius()
        return (a + b * delta) / (c + e * delta)


@dataclass(frozen=True)
class UComplex:
    """Full complex ``size x size`` uncertainty, ``||Delta||_inf <= 1`` (unmodelled dynamics)."""

    name: str
    size: int = 1

    kind = 'complex'


Block = UReal | UComplex


@dataclass(frozen=True)
class MuStructure:
    """Block structure: ``nblock`` sizes, ``itype`` 1 = real, 2 = complex.

    A real block of size ``r > 1`` is a repeated real scalar ``delta I_r``; a complex block of
    size ``p`` is a full ``p x p`` complex block (the AB13MD convention, which itself only takes
    real blocks of size 1: :meth:`split` makes repeated reals independent, a superset)."""

    nblock: tuple[int, ...]
    itype: tuple[int, ...]
    labels: tuple[str, ...]

    @property
    def n(self) -> int:
        return int(sum(self.nblock))

    @property
    def has_repeated_real(self) -> bool:
        return any(t == 1 and n > 1 for n, t in zip(self.nblock, self.itype))

    def append(self, other: 'MuStructure') -> 'MuStructure':
        return MuStructure(self.nblock + other.nblock, self.itype + other.itype,
                           self.labels + other.labels)

    def split(self) -> 'MuStructure':
        """Repeated real scalars as independent real scalars (AB13MD form; conservative)."""
        nb, it, lab = [], [], []
        for n, t, name in zip(self.nblock, self.itype, self.labels):
            if t == 1 and n > 1:
                nb += [1] * n
                it += [1] * n
                lab += [f'{name}[{k}]' for k in range(n)]
            else:
                nb.append(n)
                it.append(t)
                lab.append(name)
        return MuStructure(tuple(nb), tuple(it), tuple(lab))

    def as_complex(self) -> 'MuStructure':
        """Every block complex (repeated reals become independent complex scalars): what
        complex-only tools can take, and the D-only bound of the D-K K step."""
        sp = self.split()
        return MuStructure(sp.nblock, tuple(2 for _ in sp.itype), sp.labels)

    @staticmethod
    def performance(size: int, label: str = 'performance') -> 'MuStructure':
        return MuStructure((size,), (2,), (label,))


def _static(D: np.ndarray) -> ct.StateSpace:
    D = np.atleast_2d(np.asarray(D, dtype=float))
    return ct.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)


def _plain(sys, inputs=None, outputs=None) -> ct.StateSpace:
    """A plain StateSpace copy (no interconnect bookkeeping), optionally relabelled."""
    s = ct.ss(sys)
    kw = {'states': list(s.state_labels)} if s.nstates else {}
    if inputs is not None:
        kw['inputs'] = list(inputs)
    if outputs is not None:
        kw['outputs'] = list(outputs)
    return ct.ss(s.A, s.B, s.C, s.D, **kw)


def _states(sys) -> dict:
    return {'states': list(sys.state_labels)} if sys.nstates else {}


def _channels(block: Block, repeat: int) -> int:
    return block.size * repeat


class USys:
    """Uncertain LTI system ``F_u(M, Delta)`` (see module docstring)."""

    def __init__(self, M, blocks: Sequence[tuple[Block, int]] = (), inputs=None, outputs=None):
        M = ct.ss(M)
        self.blocks: tuple[tuple[Block, int], ...] = tuple((b, int(r)) for b, r in blocks)
        names = [b.name for b, _ in self.blocks]
        if len(set(names)) != len(names):
            raise ValueError(f'duplicate block names {names}; merge them (repeat) instead')
        nw = sum(_channels(b, r) for b, r in self.blocks)
        if M.ninputs < nw or M.noutputs < nw:
            raise ValueError(f'M has {M.ninputs} inputs / {M.noutputs} outputs, blocks need {nw}')
        nu, ny = M.ninputs - nw, M.noutputs - nw
        inputs = list(inputs) if inputs is not None else list(M.input_labels[nw:])
        outputs = list(outputs) if outputs is not None else list(M.output_labels[nw:])
        if len(inputs) != nu or len(outputs) != ny:
            raise ValueError(f'labels: {len(inputs)} inputs / {len(outputs)} outputs given, system '
                             f'has {nu} / {ny}')
        self.inputs, self.outputs = inputs, outputs
        wl = [f'_w{j}' for j in range(nw)]
        zl = [f'_z{j}' for j in range(nw)]
        self.M = _plain(M, wl + inputs, zl + outputs)

    # ---- shape ------------------------------------------------------------------------------
    @property
    def nw(self) -> int:
        return sum(_channels(b, r) for b, r in self.blocks)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def nstates(self) -> int:
        return self.M.nstates

    def block(self, name: str) -> Block:
        for b, _ in self.blocks:
            if b.name == name:
                return b
        raise KeyError(f'no uncertain block named {name!r}; '
                       f'have {[b.name for b, _ in self.blocks]}')

    def __repr__(self):
        bl = ', '.join(f'{b.name}:{b.kind}{"x%d" % r if r > 1 else ""}' for b, r in self.blocks)
        return (f'USys({self.nu} in {self.inputs}, {self.ny} out {self.outputs}, '
                f'{self.nstates} states, blocks [{bl}])')

    # ---- the Delta structure ------------------------------------------------------------------
    def mu_structure(self, split: bool = False) -> MuStructure:
        """Block structure: a real parameter used ``r`` times is a repeated real scalar of size
        ``r``; a complex block used several times becomes independent copies (conservative).
        ``split=True``: repeated reals as independent scalars too (AB13MD form)."""
        nblock, itype, labels = [], [], []
        for b, r in self.blocks:
            if b.kind == 'real':
                nblock.append(r)
                itype.append(1)
                labels.append(b.name)
            else:
                for k in range(r):
                    nblock.append(b.size)
                    itype.append(2)
                    labels.append(b.name if r == 1 else f'{b.name}[{k}]')
        st = MuStructure(tuple(nblock), tuple(itype), tuple(labels))
        return st.split() if split else st

    # ---- evaluation -------------------------------------------------------------------------
    def _delta_system(self, values: Mapping[str, object], normalized: bool) -> ct.StateSpace:
        parts = []
        for b, r in self.blocks:
            v = values.get(b.name, None)
            if b.kind == 'real':
                if v is None:
                    d = b.normalized(b.nominal)
                else:
                    d = float(v) if normalized else b.normalized(float(v))
                parts += [_static([[d]])] * r
            else:
                if v is None:
                    D = _static(np.zeros((b.size, b.size)))
                elif isinstance(v, (ct.StateSpace, ct.TransferFunction)):
                    D = ct.ss(v)
                else:
                    D = np.atleast_2d(np.asarray(v))
                    if np.iscomplexobj(D) and np.any(np.imag(D) != 0):
                        raise ValueError(f'block {b.name!r}: a time-domain sample needs a real '
                                         'matrix or an LTI system; use freq_sample() for complex '
                                         'numbers')
                    D = _static(np.real(D))
                if (D.ninputs, D.noutputs) != (b.size, b.size):
                    raise ValueError(f'block {b.name!r}: sample is {D.noutputs}x{D.ninputs}, '
                                     f'needs {b.size}x{b.size}')
                parts += [D] * r
        return ct.append(*parts) if parts else None

    def _close(self, values, normalized) -> ct.StateSpace:
        nw = self.nw
        if nw == 0:
            return _plain(self.M, self.inputs, self.outputs)
        Dsys = self._delta_system(values, normalized)
        # put the Delta channels last, then close them with a lower LFT
        M = self.M
        perm_in = list(range(nw, M.ninputs)) + list(range(nw))
        perm_out = list(range(nw, M.noutputs)) + list(range(nw))
        Mp = ct.ss(M.A, M.B[:, perm_in], M.C[perm_out, :], M.D[np.ix_(perm_out, perm_in)],
                   **_states(M))
        closed = Mp.lft(Dsys, nu=nw, ny=nw)
        names = list(M.state_labels) + [f'_delta_x{j}' for j in range(Dsys.nstates)]
        return ct.ss(closed.A, closed.B, closed.C, closed.D, inputs=self.inputs,
                     outputs=self.outputs, **({'states': names} if closed.nstates else {}))

    def sample(self, values: Mapping[str, object] | None = None) -> ct.StateSpace:
        """The LTI system at given block values: reals in physical units, complex blocks as a
        real matrix or an LTI system (``||.||_inf <= 1`` for a member of the set). Missing
        blocks take their nominal value (real: ``nominal``, complex: 0)."""
        values = dict(values or {})
        self._check_names(values)
        return self._close(values, normalized=False)

    def sample_normalized(self, deltas: Mapping[str, object]) -> ct.StateSpace:
        """As :meth:`sample`, with real blocks given as normalised delta in [-1, 1]."""
        self._check_names(deltas)
        return self._close(dict(deltas), normalized=True)

    def nominal(self) -> ct.StateSpace:
        return self.sample({})

    def _check_names(self, values):
        known = {b.name for b, _ in self.blocks}
        unknown = set(values) - known
        if unknown:
            raise KeyError(f'unknown uncertain blocks {sorted(unknown)}; have {sorted(known)}')

    def substitute(self, values: Mapping[str, object]) -> 'USys':
        """Close some blocks at given values (as in :meth:`sample`); the others stay open."""
        self._check_names(values)
        keep = [(b, r) for b, r in self.blocks if b.name not in values]
        if not keep:
            return USys(self.sample(values), (), self.inputs, self.outputs)
        # open the kept channels as ordinary inputs/outputs, close the rest, re-wrap
        opened = self.open_blocks([b.name for b, _ in keep])
        closed = opened.sample(values)
        return USys(closed, keep, self.inputs, self.outputs)

    def open_blocks(self, names: Sequence[str] | None = None) -> 'USys':
        """The same LFT with the named blocks' channels turned into ordinary leading
        inputs/outputs (labelled ``<name>_w<i>`` / ``<name>_z<i>``); all by default."""
        names = [b.name for b, _ in self.blocks] if names is None else list(names)
        idx, off = {}, 0
        for b, r in self.blocks:
            n = _channels(b, r)
            idx[b.name] = list(range(off, off + n))
            off += n
        for n in names:
            if n not in idx:
                raise KeyError(f'unknown block {n!r}')
        opened = [j for n in names for j in idx[n]]
        rest = [(b, r) for b, r in self.blocks if b.name not in names]
        rest_idx = [j for b, _ in rest for j in idx[b.name]]
        nw = self.nw
        order_in = rest_idx + opened + list(range(nw, self.M.ninputs))
        order_out = rest_idx + opened + list(range(nw, self.M.noutputs))
        M = self.M
        Mp = ct.ss(M.A, M.B[:, order_in], M.C[order_out, :], M.D[np.ix_(order_out, order_in)],
                   **_states(M))
        lab_w = [f'{n}_w{k}' for n in names for k in range(len(idx[n]))]
        lab_z = [f'{n}_z{k}' for n in names for k in range(len(idx[n]))]
        return USys(Mp, rest, lab_w + self.inputs, lab_z + self.outputs)

    def freq_response_open(self, omega: np.ndarray) -> np.ndarray:
        """Frequency response of ``M`` (all channels), shape (noutputs, ninputs, len(omega))."""
        return np.asarray(self.M(1j * np.asarray(omega, dtype=float)))

    def random_values(self, rng: np.random.Generator, complex_bandwidth: float = 10.0) -> dict:
        """A random member of the set: reals uniform in their range, complex blocks random
        stable first-order systems of H-infinity norm <= 1 (see random_complex_sample)."""
        vals = {}
        for b, _ in self.blocks:
            if b.kind == 'real':
                vals[b.name] = b.value(rng.uniform(-1.0, 1.0))
            else:
                vals[b.name] = random_complex_sample(rng, b.size, complex_bandwidth)
        return vals

    # ---- composition ------------------------------------------------------------------------
    def lft(self, K, ny: int | None = None, nu: int | None = None) -> 'USys':
        """Lower LFT: the last ``ny`` outputs feed ``K`` (LTI), whose outputs drive the last
        ``nu`` inputs (positive feedback convention of Skogestad and ``StateSpace.lft``)."""
        K = ct.ss(K)
        ny = K.ninputs if ny is None else ny
        nu = K.noutputs if nu is None else nu
        closed = self.M.lft(K, nu=nu, ny=ny)
        return USys(closed, self.blocks, self.inputs[:self.nu - nu], self.outputs[:self.ny - ny])

    def __mul__(self, other):
        """``self * other``: other first, then self (series)."""
        other = as_usys(other)
        if other.ny != self.nu:
            raise ValueError(f'series: {other.ny} outputs into {self.nu} inputs')
        mid = [f'_m{j}' for j in range(self.nu)]
        a = other.relabel(outputs=mid)
        b = self.relabel(inputs=mid)
        ins = [f'_i{j}' for j in range(other.nu)]
        outs = [f'_o{j}' for j in range(self.ny)]
        res = uconnect([a.relabel(inputs=ins), b.relabel(outputs=outs)], ins, outs)
        return res.relabel(inputs=other.inputs, outputs=self.outputs)

    def __rmul__(self, other):
        return as_usys(other, ninputs=self.ny) * self

    def __add__(self, other):
        other = as_usys(other, ninputs=self.nu)
        if (other.nu, other.ny) != (self.nu, self.ny):
            raise ValueError('parallel: shapes differ')
        ins = [f'_i{j}' for j in range(self.nu)]
        o1 = [f'_a{j}' for j in range(self.ny)]
        o2 = [f'_b{j}' for j in range(self.ny)]
        outs = [f'_o{j}' for j in range(self.ny)]
        sj = [ct.summing_junction([o1[j], o2[j]], outs[j]) for j in range(self.ny)]
        res = uconnect([self.relabel(inputs=ins, outputs=o1), other.relabel(inputs=ins, outputs=o2)]
                       + sj, ins, outs)
        return res.relabel(inputs=self.inputs, outputs=self.outputs)

    __radd__ = __add__

    def __neg__(self):
        M = self.M
        nw = self.nw
        C, D = M.C.copy(), M.D.copy()
        C[nw:, :] *= -1
        D[nw:, :] *= -1
        return USys(ct.ss(M.A, M.B, C, D), self.blocks, self.inputs, self.outputs)

    def __sub__(self, other):
        return self + (-as_usys(other, ninputs=self.nu))

    def __rsub__(self, other):
        return as_usys(other, ninputs=self.nu) + (-self)

    def feedback(self, other=1, sign: int = -1) -> 'USys':
        """``u = r + sign * other * y`` around self (like ``control.feedback``)."""
        other = as_usys(other, ninputs=self.ny)
        r = [f'_r{j}' for j in range(self.nu)]
        e = [f'_e{j}' for j in range(self.nu)]
        y = [f'_y{j}' for j in range(self.ny)]
        f = [f'_f{j}' for j in range(self.nu)]
        s = '+' if sign > 0 else '-'
        sj = [ct.summing_junction([r[j], s + f[j]], e[j]) for j in range(self.nu)]
        res = uconnect([self.relabel(inputs=e, outputs=y), other.relabel(inputs=y, outputs=f)]
                       + sj, r, y)
        return res.relabel(inputs=self.inputs, outputs=self.outputs)

    def relabel(self, inputs=None, outputs=None) -> 'USys':
        return USys(self.M, self.blocks, self.inputs if inputs is None else list(inputs),
                    self.outputs if outputs is None else list(outputs))


def as_usys(x, ninputs: int | None = None) -> USys:
    """Wrap an LTI system, a matrix or a scalar (a static gain; a scalar times identity of
    ``ninputs`` if given) as a :class:`USys` without uncertainty."""
    if isinstance(x, USys):
        return x
    if isinstance(x, (ct.StateSpace, ct.TransferFunction)):
        s = ct.ss(x)
        return USys(s, (), list(s.input_labels), list(s.output_labels))
    D = np.asarray(x, dtype=float)
    if D.ndim == 0:
        D = D * np.eye(ninputs or 1)
    s = _static(D)
    return USys(s, (), [f'u[{j}]' for j in range(s.ninputs)],
                [f'y[{j}]' for j in range(s.noutputs)])


def ureal(p: UReal, input: str = 'u', output: str = 'y') -> USys:
    """The static gain ``y = p * u`` of an uncertain real parameter."""
    m11, m12, m21, m22 = p.lft_coefficients()
    return USys(_static([[m11, m12], [m21, m22]]), [(p, 1)], [input], [output])


def ucomplex(b: UComplex, inputs=None, outputs=None) -> USys:
    """The block itself, ``y = Delta u``."""
    n = b.size
    M = _static(np.block([[np.zeros((n, n)), np.eye(n)], [np.eye(n), np.zeros((n, n))]]))
    inputs = inputs or ([f'u[{j}]' for j in range(n)] if n > 1 else ['u'])
    outputs = outputs or ([f'y[{j}]' for j in range(n)] if n > 1 else ['y'])
    return USys(M, [(b, 1)], inputs, outputs)


def udelay(p: UReal, order: int = 2, input: str = 'u', output: str = 'y') -> USys:
    """Pade approximant of ``exp(-s T)`` with the uncertain delay ``T = p``.

    The unit-delay Pade realisation ``(A, B, C, D)`` (modal form) scaled in time,
    ``x' = theta (A x + B u)`` with ``theta = 1/T``, has theta in front of ``A x + B u``;
    pulling it out (``theta = m22 + m21 delta (1 - m11 delta)^-1 m12``) gives ``order``
    repetitions of the block.
    """
    num, den = ct.pade(1.0, order)
    unit = ct.ss(ct.tf(num, den))
    A, B, C, D = _modal(unit)
    n = A.shape[0]
    m11, m12, m21, m22 = p.lft_coefficients(reciprocal=True)
    # v = A x + B u;  x' = theta v = m22 v + m21 w;  z = m12 v + m11 w;  w = delta z
    AM = m22 * A
    BM = np.hstack([m21 * np.eye(n), m22 * B])
    CM = np.vstack([m12 * A, C])
    DM = np.block([[m11 * np.eye(n), m12 * B], [np.zeros((1, n)), D]])
    return USys(ct.ss(AM, BM, CM, DM), [(p, n)], [input], [output])


def _modal(sys):
    """Real modal realisation (2x2 rotation blocks for complex pole pairs): the split of a
    repeated real parameter into independent blocks is least conservative in it when blocks are
    treated as complex (D-K K step); for the unit second-order Pade the complex mu of the delay
    loop drops from 1.19 (companion form) to 0.90, the real mu is 0.78 in both."""
    A, B, C, D = sys.A, sys.B, sys.C, sys.D
    ev, V = np.linalg.eig(A)
    cols, done = [], set()
    for i, lam in enumerate(ev):
        if i in done:
            continue
        if abs(lam.imag) > 1e-12:
            j = next(j for j in range(len(ev)) if j not in done and j != i and
                     abs(ev[j] - lam.conjugate()) < 1e-9 * max(1.0, abs(lam)))
            done |= {i, j}
            cols += [V[:, i].real, V[:, i].imag]
        else:
            done.add(i)
            cols.append(V[:, i].real)
    T = np.column_stack(cols)
    Ti = np.linalg.inv(T)
    return Ti @ A @ T, Ti @ B, C @ T, D


def random_complex_sample(rng: np.random.Generator, size: int = 1, bandwidth: float = 10.0):
    """A random real-rational stable system with H-infinity norm <= 1: a random gain in
    [-1, 1] times either a first-order low-pass or an all-pass with a corner drawn
    log-uniformly around ``bandwidth`` rad/s (size 1) / a random contraction (size > 1)."""
    a = bandwidth * 10 ** rng.uniform(-1.0, 1.0)
    if size == 1:
        g = rng.uniform(-1.0, 1.0)
        if rng.random() < 0.5:
            return ct.ss(ct.tf([g * a], [1.0, a]))
        return ct.ss(ct.tf([-g, g * a], [1.0, a]))
    G = rng.normal(size=(size, size))
    G /= max(np.linalg.norm(G, 2), 1e-12)
    G *= rng.uniform(0.0, 1.0)
    return ct.ss(-a * np.eye(size), a * np.eye(size), G, np.zeros((size, size)))


def uconnect(parts: Sequence, inplist: Sequence[str], outlist: Sequence[str]) -> USys:
    """Interconnect uncertain and LTI systems by signal names (like
    ``control.interconnect`` with implicit connections: an input is driven by the output of
    the same name). ``inplist`` / ``outlist`` name the external signals. Blocks of the same
    name in several parts become one block with a summed repeat count."""
    syslist, w_names, z_names, blocks = [], [], [], []
    for i, p in enumerate(parts):
        if isinstance(p, USys):
            wl = [f'_p{i}w{j}' for j in range(p.nw)]
            zl = [f'_p{i}z{j}' for j in range(p.nw)]
            syslist.append(ct.ss(p.M.A, p.M.B, p.M.C, p.M.D, inputs=wl + p.inputs,
                                 outputs=zl + p.outputs, name=f'_part{i}', **_states(p.M)))
            w_names += wl
            z_names += zl
            blocks += list(p.blocks)
        else:
            s = p if isinstance(p, ct.InputOutputSystem) else ct.ss(p)
            if isinstance(s, ct.TransferFunction):
                s = ct.ss(s)
            syslist.append(s)
    T = ct.interconnect(syslist, inplist=w_names + list(inplist), outlist=z_names + list(outlist),
                        check_unused=False)
    T = _plain(T)
    return _merge_blocks(T, blocks, list(inplist), list(outlist))


def _merge_blocks(M: ct.StateSpace, blocks, inputs, outputs) -> USys:
    """Group channels of equal blocks (by name) next to each other; check consistency."""
    groups: dict[str, list] = {}
    order: list[str] = []
    off = 0
    for b, r in blocks:
        n = _channels(b, r)
        if b.name in groups:
            if groups[b.name][0] != b:
                raise ValueError(f'two different blocks named {b.name!r}: {groups[b.name][0]} '
                                 f'vs {b}')
        else:
            groups[b.name] = [b, 0, []]
            order.append(b.name)
        groups[b.name][1] += r
        groups[b.name][2] += list(range(off, off + n))
        off += n
    perm = [j for name in order for j in groups[name][2]]
    nw = off
    pin = perm + list(range(nw, M.ninputs))
    pout = perm + list(range(nw, M.noutputs))
    Mp = ct.ss(M.A, M.B[:, pin], M.C[pout, :], M.D[np.ix_(pout, pin)], **_states(M))
    return USys(Mp, [(groups[n][0], groups[n][1]) for n in order], inputs, outputs)


def block_diag_delta(structure: MuStructure, values: Sequence) -> np.ndarray:
    """Assemble the full Delta matrix of a structure from its blocks' values."""
    mats = []
    for n, v in zip(structure.nblock, values):
        mats.append(np.atleast_2d(np.asarray(v, dtype=complex)).reshape(n, n))
    return scipy.linalg.block_diag(*mats)
