"""Damping metrics against closed forms."""
import math

import numpy as np
import pytest

from slosh_model.metrics import (NOT_SETTLED, cycles_to_fraction, period_from_crossings,
                                 settling_time)


def test_period_from_zero_crossings_of_a_sine():
    t = np.arange(0, 20, 0.005)
    assert period_from_crossings(t, np.sin(4.46 * t + 0.3)) == pytest.approx(2 * math.pi / 4.46,
                                                                            rel=1e-4)


def test_period_needs_two_crossings():
    t = np.linspace(0.0, 1.0, 50)
    assert math.isnan(period_from_crossings(t, np.sin(2.0 * t)))
    assert math.isnan(period_from_crossings([], []))


def test_settling_of_an_exponential_decay():
    # a(t) = exp(-zeta w t) stays below 10 % after ln(10) / (zeta w)
    zeta, w = 0.15, 4.46
    t = np.arange(0, 30, 0.001)
    a = np.exp(-zeta * w * t)
    st = settling_time(t, a, 0.0)
    assert st.settled and st.reason == ''
    assert st.reference == pytest.approx(1.0)
    assert st.time == pytest.approx(math.log(10) / (zeta * w), abs=1e-6)
    period = 2 * math.pi / w
    assert cycles_to_fraction(t, a, 0.0, period) == pytest.approx(
        math.log(10) / (2 * math.pi * zeta), rel=1e-6)


def test_cycles_of_a_damped_oscillation_in_its_own_period():
    """x = exp(-zeta w t) cos(w_d t), envelope exp(-zeta w t): the envelope stays below 10 % after
    ln(10) / (zeta w) = ln(10) sqrt(1 - zeta^2) / (2 pi zeta) damped periods 2 pi / w_d."""
    zeta, w = 0.08, 4.46
    wd = w * math.sqrt(1 - zeta ** 2)
    t = np.arange(0, 40, 0.001)
    env = np.exp(-zeta * w * t)
    assert cycles_to_fraction(t, env, 0.0, 2 * math.pi / wd) == pytest.approx(
        math.log(10) * math.sqrt(1 - zeta ** 2) / (2 * math.pi * zeta), rel=1e-6)


def test_crossing_is_interpolated_independently_of_the_sampling():
    # a(t) = 1 - t / 5 crosses 0.1 at t = 4.5, on any grid (linear interpolation is exact)
    for dt in (0.07, 0.3, 1.1):
        t = np.arange(0.0, 6.0, dt)
        a = 1.0 - t / 5.0
        assert settling_time(t, a, 0.0).time == pytest.approx(4.5, abs=1e-12)


def test_the_last_crossing_counts_and_the_start_need_not_be_a_sample():
    # 1 until t = 1, 0.05 on [1, 2], back up to 0.5 at t = 3, then down to 0 at t = 4: it stays
    # below 0.1 from t = 3.8; from t_start = 0.25 that is 3.55 s
    tk = [0.0, 1.0, 1.0001, 2.0, 3.0, 4.0, 6.0]
    ak = [1.0, 1.0, 0.05, 0.05, 0.5, 0.0, 0.0]
    t = np.linspace(0.0, 6.0, 6001)
    a = np.interp(t, tk, ak)
    st = settling_time(t, a, 0.25)
    assert st.reference == pytest.approx(1.0)
    assert st.time == pytest.approx(3.55, abs=1e-9)
    assert cycles_to_fraction(t, a, 0.25, 0.5) == pytest.approx(7.1, abs=1e-8)


def test_given_reference_amplitude():
    """A(t) = A0 exp(-(t - t0) / tau) after engage at t0 stays below 10 % of A0 from
    t0 + tau ln 10 (A0 given, as the batch simulation does)."""
    t = np.arange(0.0, 20.0, 1e-3)
    t0, tau, period = 2.0, 1.3, 1.4
    amp = np.where(t < t0, 1.0, np.exp(-(t - t0) / tau))
    assert cycles_to_fraction(t, amp, t0, period, reference=1.0) == pytest.approx(
        tau * math.log(10) / period, abs=1e-6)
    # a reference of 0.5: below 0.05 from t0 + tau ln 20
    assert settling_time(t, amp, t0, reference=0.5).time == pytest.approx(tau * math.log(20),
                                                                          abs=1e-6)


def test_never_settling_is_inf_and_flagged():
    t = np.linspace(0, 10, 100)
    st = settling_time(t, np.ones_like(t), 1.0)
    assert st.time == NOT_SETTLED == math.inf
    assert not st.settled and 'end of the record' in st.reason
    assert cycles_to_fraction(t, np.ones_like(t), 1.0, 1.4) == math.inf
    t = np.arange(0.0, 20.0, 1e-3)
    assert cycles_to_fraction(t, np.ones_like(t), 2.0, 1.4, reference=1.0) == math.inf


def test_below_from_the_start_is_zero():
    t = np.linspace(0, 10, 100)
    a = np.where(t < 1.0, 1.0, 0.01)
    assert settling_time(t, a, 5.0, reference=1.0).time == 0.0


def test_undefined_is_nan():
    t = np.linspace(0, 10, 100)
    st = settling_time(t, np.ones_like(t), 11.0)
    assert math.isnan(st.time) and not st.settled and 'no sample' in st.reason
    a = np.exp(-t)
    assert math.isnan(cycles_to_fraction(t, a, 0.0, math.nan))
