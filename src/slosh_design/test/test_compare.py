"""The dkpy comparison's pieces: dkpy's LMI bound through our wrapper (dkpy's real API, each
matrix prebalanced, D mapped back) agrees with AB13MD, and its D scalings certify it."""
import numpy as np
import pytest

from slosh_design import compare, mu_bounds
from slosh_design.uncertain import MuStructure

dkpy = pytest.importorskip('dkpy')

ST = MuStructure((1, 1, 2), (2, 2, 2), ('a', 'b', 'full'))


@pytest.mark.parametrize('spread', [1.0, 1e4], ids=['plain', 'badly-scaled'])
def test_dkpy_lmi_bound_agrees_with_ab13md_and_its_scalings_certify_it(spread):
    rng = np.random.default_rng(1)
    N = rng.normal(size=(4, 4, 2)) + 1j * rng.normal(size=(4, 4, 2))
    s = np.array([spread, 1.0 / spread, 1.0, 1.0])     # units differ by spread^2 (mu unchanged)
    N = (s[:, None, None] * N) / s[None, :, None]
    blocks = [dkpy.ComplexFullBlock(n, n) for n in ST.nblock]
    ssv = compare._retrying_ssv(dkpy, ST)
    m, dl, dr, _ = ssv.compute_ssv(N, blocks)
    assert dl.shape == (4, 4, 2) and dr.shape == (4, 4, 2)
    for i in range(2):
        ref = mu_bounds.mu_upper(N[:, :, i], ST)[0]
        assert m[i] == pytest.approx(ref, rel=1e-3)
        # the returned D scale N itself: sigma_max(D_l N D_r^-1) is the bound
        scaled = dl[:, :, i] @ N[:, :, i] @ np.linalg.inv(dr[:, :, i])
        assert np.linalg.norm(scaled, 2) == pytest.approx(m[i], rel=2e-3)
