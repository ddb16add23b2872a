"""The uncertain-system layer: samples of composed LFTs against closed forms and
python-control's own Pade approximant."""
import control as ct
import numpy as np
import pytest

from slosh_design.uncertain import UComplex, UReal, as_usys, uconnect, ucomplex, udelay, ureal

W = np.array([0.1, 1.0, 7.0, 40.0, 300.0])


def resp(sys):
    return np.asarray(ct.ss(sys)(1j * W)).ravel()


@pytest.mark.parametrize('mapping', ['linear', 'reciprocal', 'geometric'])
def test_ureal_mapping_covers_the_range(mapping):
    p = UReal('T', 0.015, 0.005, 0.040, mapping=mapping)
    assert sorted([p.value(-1.0), p.value(1.0)]) == pytest.approx([0.005, 0.040])
    for v in (0.005, 0.015, 0.03):
        assert p.value(p.normalized(v)) == pytest.approx(v)
        assert abs(p.normalized(v)) <= 1 + 1e-12


@pytest.mark.parametrize('mapping', ['linear', 'reciprocal', 'geometric'])
def test_uncertain_delay_is_the_pade_of_the_sampled_delay(mapping):
    p = UReal('T', 0.015, 0.005, 0.040, mapping=mapping)
    D = udelay(p, 2)
    assert D.mu_structure().nblock == (2,)          # 1/T appears twice: repeated real
    for T in (0.005, 0.012, 0.040):
        num, den = ct.pade(T, 2)
        assert resp(D.sample({'T': T})) == pytest.approx(resp(ct.tf(num, den)), abs=1e-9)
    num, den = ct.pade(0.015, 2)
    assert resp(D.nominal()) == pytest.approx(resp(ct.tf(num, den)), abs=1e-9)


def test_feedback_with_uncertain_gain_closed_form():
    k = UReal.relative('k', 2.0, 0.5)
    G = ureal(k) * ct.tf([1.0], [1.0, 1.0])
    F = G.feedback(1)
    for kv in (1.0, 2.0, 3.0):
        assert resp(F.sample({'k': kv})) == pytest.approx(resp(ct.tf([kv], [1.0, 1.0 + kv])))


def test_same_block_in_two_places_is_one_repeated_block():
    k = UReal.relative('k', 2.0, 0.5)
    G = ureal(k) * ct.tf([1.0], [1.0, 1.0])
    H = G + G
    assert [(b.name, r) for b, r in H.blocks] == [('k', 2)]
    assert resp(H.sample({'k': 3.0})) == pytest.approx(resp(ct.tf([6.0], [1.0, 1.0])))


def test_complex_block_sample_and_substitute():
    d = UComplex('d')
    T = UReal('T', 0.02, 0.01, 0.04, mapping='geometric')
    k = UReal.relative('k', 2.0, 0.5)
    H = (1 + 0.2 * ucomplex(d)) * udelay(T) * ureal(k) * ct.tf([1.0], [1.0, 1.0])
    num, den = ct.pade(0.03, 2)
    ref = resp(ct.tf([1.2 * 2.5], [1.0, 1.0]) * ct.tf(num, den))
    assert resp(H.sample({'k': 2.5, 'T': 0.03, 'd': 1.0})) == pytest.approx(ref)
    S = H.substitute({'k': 2.5})
    names = [b.name for b, _ in S.blocks]
    assert names == ['d', 'T'] or set(names) == {'d', 'T'}
    assert resp(S.sample({'T': 0.03, 'd': 1.0})) == pytest.approx(ref)
    # a dynamic sample of the complex block: a first-order low-pass of norm 1
    lp = ct.tf([5.0], [1.0, 5.0])
    ref2 = resp((1 + 0.2 * lp) * ct.tf([2.0], [1.0, 1.0]) * ct.tf(*ct.pade(0.02, 2)))
    assert resp(H.sample({'d': lp, 'k': 2.0, 'T': 0.02})) == pytest.approx(ref2)


def test_uconnect_by_signal_names():
    k = UReal.relative('k', 4.0, 0.25)
    plant = ct.ss(ct.tf([1.0], [1.0, 0.0]), inputs=['e'], outputs=['x'])      # integrator
    gain = ureal(k, 'x', 'f')
    sj = ct.summing_junction(['r', '-f'], 'e')
    loop = uconnect([plant, gain, sj], ['r'], ['x'])
    for kv in (3.0, 5.0):
        assert resp(loop.sample({'k': kv})) == pytest.approx(resp(ct.tf([1.0], [1.0, kv])))


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match='nominal'):
        UReal('k', 5.0, 1.0, 2.0)
    k = UReal.relative('k', 2.0, 0.5)
    with pytest.raises(KeyError, match='unknown'):
        ureal(k).sample({'q': 1.0})
    with pytest.raises(ValueError, match='complex numbers'):
        ucomplex(UComplex('d')).sample({'d': 0.5j})
    assert as_usys(2.0).nominal().D[0, 0] == 2.0
