"""mu synthesis: the H-infinity K step against a published optimum."""
import math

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


# --- D-K warm start ----------------------------------------------------------------------------
def _design_plant_and_damper():
    from slosh_model.plant_case import load_case
    from slosh_design import damper
    from slosh_design.lft_model import build_design_model
    case = load_case('600L')
    dm = build_design_model(case)
    K = damper.controller(case, damper.parameters(damper.STARTS[0]))
    return dm, K, dm.omega_grid(n=30, dense=6)


def test_warm_started_dk_starts_from_the_given_controller_and_never_ends_worse():
    from slosh_design.mu_bounds import mu_sweep
    dm, K, omega = _design_plant_and_damper()
    P = dm.P()
    # dk_iteration judges progress on the split bound (refine=False)
    start = mu_sweep(mu_synthesis.closed_loop(P, K, dm.nmeas, dm.ncon), dm.structure_rp,
                     omega, refine=False).peak
    res = mu_synthesis.dk_iteration(P, dm.structure_rp, dm.nmeas, dm.ncon, omega, max_iter=1,
                                    progress=None, initial=K)
    first = res.history[0]
    assert first.controller_order == K.nstates and math.isnan(first.gamma)
    assert first.mu_peak == pytest.approx(start, rel=1e-9)
    assert res.mu_peak <= start * (1 + 1e-12)
    assert mu_synthesis._stable(mu_synthesis.closed_loop(P, res.K, dm.nmeas, dm.ncon))


def test_warm_start_refuses_a_controller_that_does_not_stabilise_the_design_plant():
    dm, K, omega = _design_plant_and_damper()
    P = dm.P()
    bad = -30.0 * K                               # positive rate feedback: the slosh mode grows
    assert not mu_synthesis._stable(mu_synthesis.closed_loop(P, bad, dm.nmeas, dm.ncon))
    with pytest.raises(ValueError, match='does not stabilise'):
        mu_synthesis.dk_iteration(P, dm.structure_rp, dm.nmeas, dm.ncon, omega, max_iter=1,
                                  progress=None, initial=bad)
