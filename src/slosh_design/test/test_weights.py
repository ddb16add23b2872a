"""Weights of the mu design against their definitions (weights.py docstring), relative to the
slosh frequency."""
import dataclasses

import control as ct
import numpy as np
import pytest

from slosh_design.weights import PAPER_LIKE, Weights
from slosh_model.plant_case import load_case

s = ct.tf('s')


def mag(tf, w):
    return np.abs(np.asarray(ct.ss(tf)(1j * np.asarray(w))).ravel())


@pytest.mark.parametrize('order', [1, 2])
def test_effort_weight_is_its_formula(order):
    wt = dataclasses.replace(PAPER_LIKE, stroke_order=order)
    case = load_case('600L')
    w0, m_s = case.omega0, case.m_s
    wc, wl = wt.omega_c(w0), wt.stroke_corner * w0
    g = wt.stroke_gain ** (1 / order)
    ref = (m_s / wt.effort_margin) * (1 + s / wc) / (1 + s / (wt.rolloff_ratio * wc)) * \
        ((s + wl) / (s + wl / g)) ** order
    w = w0 * np.logspace(-4, 3, 50)
    np.testing.assert_allclose(mag(wt.W_c(m_s, w0), w), mag(ref, w), rtol=1e-9)
    assert mag(wt.W_c(m_s, w0), [0.0])[0] == pytest.approx(m_s / wt.effort_margin *
                                                           wt.stroke_gain, rel=1e-9)


def test_second_order_stroke_rise_is_the_stroke_law():
    # between the two corners |W_c| ~ 1/omega^2, like the stroke x = a / omega^2 of an
    # acceleration a: a factor 2 in frequency is a factor ~4 in the weight
    wt = dataclasses.replace(PAPER_LIKE, stroke_order=2, stroke_gain=1e4, stroke_corner=1.0)
    w0 = 1.0
    lo, hi = mag(wt.W_c(1.0, w0), [0.1, 0.2])
    assert lo / hi == pytest.approx(4.0, rel=0.1)


def test_defaults_are_the_shipped_design_weights():
    assert (PAPER_LIKE.stroke_order, PAPER_LIKE.stroke_gain, PAPER_LIKE.stroke_corner) == \
        (2, 100.0, 0.8)


@pytest.mark.parametrize('kw, text', [({'stroke_order': 3}, 'stroke_order must be 1 or 2'),
                                      ({'zeta_target': 0.0}, 'zeta_target must be positive'),
                                      ({'noise': float('nan')}, 'noise must be positive'),
                                      ({'stroke_gain': 'x'}, 'stroke_gain must be positive')])
def test_bad_weights_are_named(kw, text):
    with pytest.raises(ValueError, match=text):
        Weights(**kw)
