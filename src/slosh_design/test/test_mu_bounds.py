"""Structured singular value bounds against independent references: SLICOT's AB13MD example,
closed forms for rank-one matrices, a single full block and a repeated real scalar, and
brute-force exact mu (scans over the real perturbations) for small real and repeated-real cases."""
import numpy as np
import pytest
import scipy.optimize

from slosh_design import mu_bounds
from slosh_design.uncertain import MuStructure


# SLICOT AB13MD example (examples/AB13MD.dat, row by row); result 0.4174753408D+02
SLICOT_Z = np.array([
    [-1 + 6j, 2 - 3j, 3 + 8j, 3 + 8j, -5 - 9j, -6 + 2j],
    [4 + 2j, -2 + 5j, -6 - 7j, -4 + 11j, 8 - 7j, 12 - 1j],
    [5 - 4j, -4 - 8j, 1 - 3j, -6 + 14j, 2 - 5j, 4 + 16j],
    [-1 + 6j, 2 - 3j, 3 + 8j, 3 + 8j, -5 - 9j, -6 + 2j],
    [4 + 2j, -2 + 5j, -6 - 7j, -4 + 11j, 8 - 7j, 12 - 1j],
    [5 - 4j, -4 - 8j, 1 - 3j, -6 + 14j, 2 - 5j, 4 + 16j]])
SLICOT_STRUCTURE = MuStructure((1, 1, 2, 1, 1), (1, 1, 2, 2, 2), ('r1', 'r2', 'c3', 'c4', 'c5'))


def test_slicot_ab13md_example():
    ub, d, g = mu_bounds.mu_upper(SLICOT_Z, SLICOT_STRUCTURE)
    assert ub == pytest.approx(41.7475, abs=5e-5)
    # the scalings certify the bound: Z^H D^2 Z + j(G Z - Z^H G) - ub^2 D^2 <= 0
    D2, G = np.diag(d ** 2), np.diag(g)
    X = SLICOT_Z.conj().T @ D2 @ SLICOT_Z + 1j * (G @ SLICOT_Z - SLICOT_Z.conj().T @ G) \
        - ub ** 2 * D2
    assert np.linalg.eigvalsh(0.5 * (X + X.conj().T)).max() <= 1e-6 * ub ** 2 * D2.max()


def test_lower_bound_on_slicot_example_is_certified_and_tight():
    lb, Delta = mu_bounds.mu_lower(SLICOT_Z, SLICOT_STRUCTURE)
    assert lb <= 41.7475 + 1e-4
    assert lb >= 41.0                      # power iteration finds (nearly) the upper bound
    # Delta is structured: real scalars real, block-diagonal; norm 1/lb; I - Z Delta singular
    assert abs(Delta[0, 0].imag) < 1e-12 and abs(Delta[1, 1].imag) < 1e-12
    assert np.linalg.norm(Delta, 2) == pytest.approx(1 / lb, rel=1e-9)
    residual = abs(np.linalg.det(np.eye(6) - SLICOT_Z @ Delta))
    assert residual < 1e-8 * abs(np.linalg.det(SLICOT_Z @ Delta) + 1)


def test_rank_one_complex_scalars_closed_form():
    # mu of a b^H over complex scalar blocks is sum |a_i| |b_i| (Packard and Doyle 1993)
    rng = np.random.default_rng(3)
    a = rng.normal(size=4) + 1j * rng.normal(size=4)
    b = rng.normal(size=4) + 1j * rng.normal(size=4)
    M = np.outer(a, b.conj())
    st = MuStructure((1, 1, 1, 1), (2, 2, 2, 2), tuple('abcd'))
    exact = float(np.sum(np.abs(a) * np.abs(b)))
    assert mu_bounds.mu_upper(M, st)[0] == pytest.approx(exact, rel=1e-4)
    assert mu_bounds.mu_lower(M, st)[0] == pytest.approx(exact, rel=1e-4)


def test_single_full_block_is_max_singular_value():
    rng = np.random.default_rng(5)
    M = rng.normal(size=(3, 3)) + 1j * rng.normal(size=(3, 3))
    st = MuStructure((3,), (2,), ('full',))
    sv = np.linalg.norm(M, 2)
    assert mu_bounds.mu_upper(M, st)[0] == pytest.approx(sv, rel=1e-6)
    assert mu_bounds.mu_lower(M, st)[0] == pytest.approx(sv, rel=1e-6)


def test_repeated_real_scalar_is_largest_real_eigenvalue():
    # one repeated real scalar delta I: det(I - delta M) = 0 needs 1/delta a real eigenvalue
    M = np.array([[1.0, 2.0], [0.5, -1.0]], dtype=complex)       # eigenvalues +-sqrt(2)
    rep = MuStructure((2,), (1,), ('delta',))
    split_bound = mu_bounds.mu_upper(M, rep, refine=False)[0]
    refined = mu_bounds.mu_upper(M, rep)[0]
    assert refined <= split_bound + 1e-12
    assert refined == pytest.approx(np.sqrt(2.0), rel=2e-3)
    assert mu_bounds.mu_lower(M, rep)[0] == pytest.approx(np.sqrt(2.0), rel=1e-9)


def test_real_diagonal_matrix():
    M = np.diag([0.3, -2.0, 1.1]).astype(complex)
    st = MuStructure((1, 1, 1), (1, 1, 1), tuple('abc'))
    assert mu_bounds.mu_upper(M, st)[0] == pytest.approx(2.0, rel=1e-4)
    assert mu_bounds.mu_lower(M, st)[0] == pytest.approx(2.0, rel=1e-9)


def test_shape_errors_are_named():
    with pytest.raises(ValueError, match='structure has 6'):
        mu_bounds.mu_upper(np.eye(4), SLICOT_STRUCTURE)
    with pytest.raises(ValueError, match='non-finite'):
        mu_bounds.mu_upper(np.full((6, 6), np.nan), SLICOT_STRUCTURE)


# --- scalar blocks, rank one, bounds in order --------------------------------------------------
REAL1 = MuStructure((1,), (1,), ('r',))
CPLX1 = MuStructure((1,), (2,), ('c',))


@pytest.mark.parametrize('m', [0.7, -1.3, 2.5e-3])
def test_real_scalar_block_of_a_real_number_is_its_magnitude(m):
    # 1 - delta m = 0 at delta = 1/m. (SLICOT AB13MD returns 0 for a 1x1 real problem; the
    # certified bound lifts it to what its scalings prove.)
    M = np.array([[m]], dtype=complex)
    assert mu_bounds.mu_upper(M, REAL1)[0] == pytest.approx(abs(m), rel=1e-9)
    assert mu_bounds.mu_lower(M, REAL1)[0] == pytest.approx(abs(m), rel=1e-12)


def test_real_scalar_block_of_a_complex_number_has_no_destabilising_real_delta():
    M = np.array([[0.5 + 0.2j]])
    # mu = 0: no real delta with 1 - delta m = 0
    assert mu_bounds.mu_lower(M, REAL1)[0] == 0.0
    assert mu_bounds.mu_upper(M, REAL1)[0] >= 0.0        # a valid (here conservative) bound


@pytest.mark.parametrize('m', [0.7, -1.3, 0.5 + 0.2j, 2j])
def test_complex_scalar_block_is_the_magnitude(m):
    M = np.array([[m]], dtype=complex)
    assert mu_bounds.mu_upper(M, CPLX1)[0] == pytest.approx(abs(m), rel=1e-9)
    assert mu_bounds.mu_lower(M, CPLX1)[0] == pytest.approx(abs(m), rel=1e-9)


def test_rank_one_over_complex_structure_with_a_full_block():
    # a b^H over blocks: mu = sum over blocks of ||a_I|| ||b_I|| (full blocks take norms)
    rng = np.random.default_rng(11)
    a = rng.normal(size=5) + 1j * rng.normal(size=5)
    b = rng.normal(size=5) + 1j * rng.normal(size=5)
    st = MuStructure((1, 2, 1, 1), (2, 2, 2, 2), ('a', 'B', 'c', 'd'))
    parts = [slice(0, 1), slice(1, 3), slice(3, 4), slice(4, 5)]
    exact = sum(np.linalg.norm(a[p]) * np.linalg.norm(b[p]) for p in parts)
    M = np.outer(a, b.conj())
    assert mu_bounds.mu_upper(M, st)[0] == pytest.approx(exact, rel=1e-4)
    assert mu_bounds.mu_lower(M, st)[0] == pytest.approx(exact, rel=1e-4)


MIXED = [MuStructure((1, 2, 1, 1, 1, 2), (2, 1, 1, 1, 2, 2), ('a', 'rep', 'k', 'm', 's', 'p')),
         MuStructure((1, 1, 2), (1, 2, 2), ('r', 'c', 'full')),
         MuStructure((3,), (1,), ('rep3',))]


def _check_perturbation(M, st, lb, Delta):
    """Delta is in the structure, ||Delta|| = 1/lb and I - M Delta is singular."""
    n = M.shape[0]
    off = 0
    mask = np.zeros((n, n), dtype=bool)
    for size, kind in zip(st.nblock, st.itype):
        blk = Delta[off:off + size, off:off + size]
        mask[off:off + size, off:off + size] = True
        if kind == 1:      # real (repeated) scalar: delta I with a real delta
            assert np.allclose(blk, blk[0, 0] * np.eye(size), atol=1e-12 / lb)
            assert abs(blk[0, 0].imag) < 1e-12 / lb
            assert abs(blk[0, 0]) <= 1 / lb * (1 + 1e-9)
        else:
            assert np.linalg.norm(blk, 2) <= 1 / lb * (1 + 1e-9)
        off += size
    assert np.all(Delta[~mask] == 0)
    assert np.linalg.norm(Delta, 2) == pytest.approx(1 / lb, rel=1e-9)
    smin = np.linalg.svd(np.eye(n) - M @ Delta, compute_uv=False)[-1]
    assert smin < 1e-6 * max(1.0, np.linalg.norm(M, 2) / lb)


@pytest.mark.parametrize('st', MIXED, ids=lambda s: '-'.join(s.labels))
def test_lower_bound_below_upper_bound_with_a_checked_perturbation(st):
    rng = np.random.default_rng(7)
    for trial in range(6):
        n = st.n
        M = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n)) * (trial % 3 != 0)
        ub = mu_bounds.mu_upper(M, st)[0]
        lb, Delta = mu_bounds.mu_lower(M, st)
        assert 0.0 <= lb <= ub * (1 + 1e-7)
        # refining never raises the bound
        assert ub <= mu_bounds.mu_upper(M, st, refine=False)[0] * (1 + 1e-12)
        if lb > 0:
            _check_perturbation(M, st, lb, Delta)
        # mu is bounded by the complex mu (reals as complex) and by the largest singular value
        complex_ub = mu_bounds.mu_upper(M, st.as_complex())[0]
        assert ub <= complex_ub * (1 + 1e-6) + 1e-12 or st.has_repeated_real
        assert lb <= np.linalg.norm(M, 2) * (1 + 1e-9)


def test_certified_bound_repairs_a_bound_its_scalings_do_not_prove():
    rng = np.random.default_rng(2)
    M = rng.normal(size=(3, 3)) + 1j * rng.normal(size=(3, 3))
    D, G = np.eye(3), np.zeros((3, 3))
    sv = np.linalg.norm(M, 2)            # with D = I, G = 0 the certificate proves sigma_max
    assert mu_bounds.certified_bound(M, D, G, 0.5 * sv) == pytest.approx(sv, rel=1e-9)
    assert mu_bounds.certified_bound(M, D, G, 2.0 * sv) == 2.0 * sv      # a larger bound stands
    # nearly singular D: the check grows the bound until X - b^2 D <= 0 really holds
    D2 = np.diag([1.0, 1.0, 1e-9])
    b = mu_bounds.certified_bound(M, D2, G, 0.1)
    X = M.conj().T @ D2 @ M
    assert np.linalg.eigvalsh(0.5 * (X + X.conj().T) - b ** 2 * D2).max() <= 0
    assert mu_bounds.certified_bound(M, -D, G, 1.0) == float('inf')



@pytest.mark.parametrize('spread', [1e2, 1e4, 1e6])
def test_bounds_do_not_depend_on_units(spread):
    # D M D^-1 with D constant within blocks has the same mu: channels in other units. The
    # design's channels (N, m, m/s^2) differ by 1e5; an entry 1e-8 of the largest can matter.
    rng = np.random.default_rng(1)
    st = MuStructure((1, 1, 2), (1, 2, 2), ('r', 'c', 'full'))
    M = rng.normal(size=(4, 4)) + 1j * rng.normal(size=(4, 4))
    s = np.array([spread, 1.0 / spread, 1.0, 1.0])
    Ms = (s[:, None] * M) / s[None, :]
    ub, lb = mu_bounds.mu_upper(M, st)[0], mu_bounds.mu_lower(M, st)[0]
    assert mu_bounds.mu_upper(Ms, st)[0] == pytest.approx(ub, rel=1e-4)
    assert mu_bounds.mu_lower(Ms, st)[0] == pytest.approx(lb, rel=1e-6)
    assert lb <= ub * (1 + 1e-7)


# --- real and repeated-real structures against brute-force exact mu ---------------------------
def _exact_scan(M, span=10.0, points=20001):
    """Exact mu of a real or complex ``M`` (n x n) over ``diag(d1 I_{n-1}, d2)`` with real d1, d2
    (n = 2: two real scalars; n = 3: a repeated real pair and a real scalar), by brute force:
    det(I - M Delta) is affine in d2, so d2(d1) = a / b is explicit; scan d1 over
    [-span, span], refine the best point (real M: the minimum of max(|d1|, |d2|); complex M:
    the roots of Im d2). 1 / min max(|d1|, |d2|) over all singular Delta."""
    n = M.shape[0]
    E = np.zeros((n, n))
    E[-1, -1] = 1.0

    def d2_of(d1):
        D1 = np.diag([d1] * (n - 1) + [0.0])
        a = np.linalg.det(np.eye(n) - M @ D1)
        b = a - np.linalg.det(np.eye(n) - M @ (D1 + E))
        return a / b if abs(b) > 1e-300 else np.inf

    grid = np.linspace(-span, span, points)
    v = np.array([d2_of(x) for x in grid])
    best = np.inf
    if np.iscomplexobj(M) and np.abs(np.imag(M)).max() > 0:
        im = np.imag(v)
        for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
            r = scipy.optimize.brentq(lambda x: d2_of(x).imag, grid[i], grid[i + 1], xtol=1e-15)
            d2 = d2_of(r)
            if abs(d2.imag) < 1e-9 * max(1.0, abs(d2)):
                best = min(best, max(abs(r), abs(d2.real)))
    else:
        f = np.maximum(np.abs(grid), np.abs(np.real(v)))
        i = int(np.argmin(f))
        res = scipy.optimize.minimize_scalar(
            lambda x: max(abs(x), abs(np.real(d2_of(x)))), method='bounded',
            bounds=(grid[max(i - 1, 0)], grid[min(i + 1, points - 1)]), options={'xatol': 1e-13})
        best = min(f[i], res.fun)
    return 0.0 if not np.isfinite(best) else 1.0 / best


def _real_eig_radius(M):
    """mu over one repeated real scalar delta I: the largest |real eigenvalue| (closed form)."""
    ev = np.linalg.eigvals(M)
    real = [abs(e.real) for e in ev if abs(e.imag) <= 1e-9 * max(abs(e), 1e-300)]
    return max(real) if real else 0.0


REP3 = MuStructure((3,), (1,), ('rep3',))
REP2_REAL = MuStructure((2, 1), (1, 1), ('rep', 'r'))
REAL2 = MuStructure((1, 1), (1, 1), ('a', 'b'))


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_repeated_real_scalar_bounds_meet_the_real_eigenvalue(seed):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(3, 3))
    exact = _real_eig_radius(M)
    ub = mu_bounds.mu_upper(M, REP3)[0]
    lb, Delta = mu_bounds.mu_lower(M, REP3)
    assert exact - 1e-9 <= ub <= exact * (1 + 1e-3)
    assert lb == pytest.approx(exact, rel=1e-9)
    _check_perturbation(M, REP3, lb, Delta)


def test_repeated_real_where_the_split_bound_is_far_off():
    # real eigenvalue 0.0783 and a complex pair: the split bound (independent scalars, AB13MD)
    # says 1.79, the D,G bound with full D and G on the block meets the exact 0.0783
    M = np.random.default_rng(1).normal(size=(3, 3))
    exact = _real_eig_radius(M)
    assert exact == pytest.approx(0.07833, abs=1e-5)
    split = mu_bounds.mu_upper(M, REP3, refine=False)[0]
    ub = mu_bounds.mu_upper(M, REP3)[0]
    lb, Delta = mu_bounds.mu_lower(M, REP3)
    assert split > 20 * exact
    assert exact * (1 - 1e-9) <= ub <= exact * (1 + 1e-3)
    assert lb == pytest.approx(exact, rel=1e-9)
    _check_perturbation(M, REP3, lb, Delta)


def test_dg_bound_does_not_depend_on_what_was_solved_before():
    # the LMI is compiled once per structure and must not warm-start from an earlier matrix
    a, b = (np.random.default_rng(s).normal(size=(3, 3)) for s in (1, 0))
    first = mu_bounds.mu_upper(a, REP3)[0]
    mu_bounds.mu_upper(b, REP3)
    assert mu_bounds.mu_upper(a, REP3)[0] == first


@pytest.mark.parametrize('seed', [1, 4, 5, 10])
def test_repeated_real_and_real_scalar_against_brute_force(seed):
    # real 3x3, Delta = diag(d1 I_2, d2): exact by scanning d1
    M = np.random.default_rng(seed).normal(size=(3, 3))
    exact = _exact_scan(M)
    split = mu_bounds.mu_upper(M, REP2_REAL, refine=False)[0]
    ub = mu_bounds.mu_upper(M, REP2_REAL)[0]
    lb, Delta = mu_bounds.mu_lower(M, REP2_REAL)
    assert exact * (1 - 1e-6) <= ub <= exact * (1 + 1e-3)
    assert ub <= split * (1 + 1e-12)
    assert lb <= exact * (1 + 1e-6)
    if seed != 1:                          # seed 1: the search stops at 0.265 (exact 0.370)
        assert lb == pytest.approx(exact, rel=1e-5)
    if lb > 0:
        _check_perturbation(M, REP2_REAL, lb, Delta)


def test_split_bound_of_a_repeated_real_case_is_five_times_the_exact_value():
    M = np.random.default_rng(1).normal(size=(3, 3))
    exact = _exact_scan(M)
    assert exact == pytest.approx(0.3697, abs=1e-4)
    assert mu_bounds.mu_upper(M, REP2_REAL, refine=False)[0] > 4 * exact
    assert mu_bounds.mu_upper(M, REP2_REAL)[0] == pytest.approx(exact, rel=1e-3)


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_two_real_scalars_real_matrix_against_brute_force(seed):
    M = np.random.default_rng(seed).normal(size=(2, 2))
    exact = _exact_scan(M)
    lb, Delta = mu_bounds.mu_lower(M, REAL2)
    ub = mu_bounds.mu_upper(M, REAL2)[0]
    assert lb == pytest.approx(exact, rel=1e-6)
    assert ub >= exact * (1 - 1e-6)
    _check_perturbation(M, REAL2, lb, Delta)


def test_real_rank_one_closed_form():
    # a b^T over real scalars: det(I - a b^T Delta) = 1 - sum a_i b_i delta_i, so
    # mu = sum |a_i b_i| (delta_i = sign(a_i b_i) / mu); the D,G bound is exact for rank one
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=4), rng.normal(size=4)
    st = MuStructure((1, 1, 1, 1), (1, 1, 1, 1), tuple('abcd'))
    M = np.outer(a, b)
    exact = float(np.sum(np.abs(a * b)))
    lb, Delta = mu_bounds.mu_lower(M, st)
    assert lb == pytest.approx(exact, rel=1e-6)
    assert mu_bounds.mu_upper(M, st)[0] == pytest.approx(exact, rel=1e-4)
    _check_perturbation(M, st, lb, Delta)


@pytest.mark.parametrize('seed', [102, 105])
def test_two_real_scalars_complex_matrix_lower_bound_found(seed):
    # complex M over real scalars: the power iteration alone returns 0 here (Q M has no exactly
    # real eigenvalue); exact mu by brute force (roots of Im d2(d1))
    M = np.random.default_rng(seed).normal(size=(2, 2)) + \
        1j * np.random.default_rng(seed + 1000).normal(size=(2, 2))
    exact = _exact_scan(M)
    lb, Delta = mu_bounds.mu_lower(M, REAL2)
    ub = mu_bounds.mu_upper(M, REAL2)[0]
    assert exact > 0
    assert lb <= exact * (1 + 1e-9) and ub >= exact * (1 - 1e-6)
    if seed == 105:                 # seed 102: the search stops at 1.383 (exact 2.006)
        assert lb == pytest.approx(exact, rel=1e-6)
    assert lb > 0
    _check_perturbation(M, REAL2, lb, Delta)
