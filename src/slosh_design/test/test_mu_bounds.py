"""Structured singular value bounds against independent references: SLICOT's AB13MD example,
closed forms for rank-one matrices, a single full block and a repeated real scalar."""
import numpy as np
import pytest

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
    assert abs(np.linalg.det(np.eye(6) - SLICOT_Z @ Delta)) < 1e-8 * abs(np.linalg.det(SLICOT_Z @ Delta) + 1)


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
    assert mu_bounds.mu_lower(M, REAL1)[0] == 0.0        # mu = 0: no real delta with 1 - delta m = 0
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
        assert ub <= mu_bounds.mu_upper(M, st, refine=False)[0] * (1 + 1e-12)   # refining never raises
        if lb > 0:
            _check_perturbation(M, st, lb, Delta)
        # mu is bounded by the complex mu (reals as complex) and by the largest singular value
        assert ub <= mu_bounds.mu_upper(M, st.as_complex())[0] * (1 + 1e-6) + 1e-12 or st.has_repeated_real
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
