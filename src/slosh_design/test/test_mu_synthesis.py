"""mu synthesis: the H-infinity K step against a published optimum."""
import control as ct
import numpy as np
import pytest

from slosh_design import mu_synthesis


# --- H-infinity synthesis against a published optimum ----------------------------------------
def scherer_p907():
    """Scherer, Gahinet, Chilali, IEEE TAC 42(7) 1997, Example 7 (p. 907), as in dkpy's
    examples; dkpy documents an optimal H-infinity gamma of 9.51 (Riccati and LMI)."""
    A = np.array([[0, 10, 2], [-1, 1, 0], [0, 2, -5]], dtype=float)
    B = np.array([[1, 0], [0, 1], [1, 0]], dtype=float)
    C = np.array([[1, 0, 0], [0, 0, 0], [0, 1, 0]], dtype=float)
    D = np.array([[0, 0], [0, 1], [2, 0]], dtype=float)
    return ct.ss(A, B, C, D)


def test_hinf_synthesis_reaches_the_published_optimum():
    P = scherer_p907()
    K, gamma = mu_synthesis.hinf_synthesis(P, 1, 1, rel_tol=1e-3)
    assert gamma == pytest.approx(9.51, rel=5e-3)
    cl = mu_synthesis.closed_loop(P, K, 1, 1)
    assert mu_synthesis._stable(cl)
    achieved, _ = ct.linfnorm(cl)                     # slycot ab13dd, independent of sb10ad
    assert gamma * 0.999 <= achieved <= 1.05 * gamma * 1.001


def test_hinf_synthesis_says_when_nothing_stabilises():
    # an unstable mode that u cannot reach: no gamma helps
    P = ct.ss([[1.0]], [[1.0, 0.0]], [[1.0], [1.0]], [[0.0, 1.0], [1.0, 0.0]])
    with pytest.raises(RuntimeError, match='no stabilising controller'):
        mu_synthesis.hinf_synthesis(P, 1, 1)
