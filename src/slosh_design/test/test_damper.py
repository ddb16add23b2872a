"""The worst-case damper: its figures against closed forms on ideal slosh plants, its structure
against the formula evaluated by hand, the goals' checks."""
import math

import control as ct
import numpy as np
import pytest

from slosh_model.plant_case import load_case
from slosh_design import damper


def ideal_slosh(omega, m_s, zeta0=0.0, extra_mode=None):
    """x'' + 2 zeta0 omega x' + omega^2 x = -u (u: base acceleration), y = m_s omega^2 x'.
    With u = g y the characteristic polynomial is s^2 + (2 zeta0 omega + g m_s omega^2) s
    + omega^2: damping ratio zeta0 + g m_s omega / 2. ``extra_mode``: an undamped mode at that
    frequency that y does not see (the loop cannot move it)."""
    A = [[0.0, 1.0], [-omega ** 2, -2 * zeta0 * omega]]
    B = [[0.0], [-1.0]]
    C = [[0.0, m_s * omega ** 2]]
    if extra_mode is not None:
        A = [[0.0, 1.0, 0.0, 0.0], [-omega ** 2, -2 * zeta0 * omega, 0.0, 0.0],
             [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -extra_mode ** 2, 0.0]]
        B = [[0.0], [-1.0], [0.0], [1.0]]
        C = [[0.0, m_s * omega ** 2, 0.0, 0.0]]
    return ct.ss(A, B, C, [[0.0]])


def test_worst_slosh_damping_is_the_closed_form_minimum():
    m_s, g = 300.0, 1e-4
    plants = [(ideal_slosh(w, m_s, 0.001), w) for w in (3.0, 4.0, 5.0)]
    K = ct.ss([], [], [], [[g]])
    expected = min(0.001 + g * m_s * w / 2 for w in (3.0, 4.0, 5.0))
    assert damper.worst_slosh_damping(plants, K) == pytest.approx(expected, rel=1e-9)
    # the opposite sign takes energy in: unstable, -1
    assert damper.worst_slosh_damping(plants, ct.ss([], [], [], [[-g * 100]])) == -1.0


def test_worst_other_damping_leaves_out_a_mode_the_loop_cannot_move():
    m_s, g, w = 300.0, 2e-4, 4.0
    plants = [(ideal_slosh(w, m_s, extra_mode=9.0), w)]
    K = ct.ss([], [], [], [[g]])
    # the undamped mode at 9 rad/s (damping 0) is not seen by y: only the slosh pole counts
    assert damper.worst_other_damping(plants, K, 2.0) == pytest.approx(g * m_s * w / 2,
                                                                        rel=1e-9)


def test_controller_is_the_formula_with_zero_dc_gain_and_roll_off():
    case = load_case('600L')
    p = {'V': 1.3, 'tau_omega0': 0.4, 'wz_omega0': 0.6, 'zeta_z': 1.5, 'wp_omega0': 1.1,
         'zeta_p': 1.2}
    K = damper.controller(case, p)
    w0 = case.omega0
    for w in (0.3 * w0, w0, 4.0 * w0):
        s = 1j * w
        tau, wz, wp = p['tau_omega0'] / w0, p['wz_omega0'] * w0, p['wp_omega0'] * w0
        by_hand = (p['V'] / case.k * (s / (s + 0.1 * w0)) ** 2 * s / (tau * s + 1) ** 2
                   * (s * s + 2 * p['zeta_z'] * wz * s + wz * wz)
                   / (s * s + 2 * p['zeta_p'] * wp * s + wp * wp) * wp * wp / (wz * wz))
        assert complex(K(s)) == pytest.approx(by_hand, rel=1e-9)
    # a force offset does not move it: zero at DC (to rounding; the gain at w0 is ~1e-4)
    assert abs(complex(K(0.0))) < 1e-15
    hi1, hi2 = abs(complex(K(1e3j * w0))), abs(complex(K(1e4j * w0)))
    assert hi2 / hi1 == pytest.approx(0.1, rel=1e-2)     # -20 dB/decade far above


def test_parameters_keep_the_lag_pair_damped():
    p = damper.parameters([0.0, 0.0, 0.0, -0.5, 0.0, -0.01])
    assert p['zeta_z'] == 0.5 and p['zeta_p'] == pytest.approx(0.01 + damper.MIN_ZETA_P)
    assert p['V'] == 1.0 and p['tau_omega0'] == 1.0


@pytest.mark.parametrize('kw, word', [({'pole_damping': 1.2}, 'pole_damping'),
                                      ({'higher_mode_ratio': math.nan}, 'higher_mode_ratio'),
                                      ({'grid': (3, 1, 3)}, 'grid')])
def test_goals_name_what_is_wrong(kw, word):
    with pytest.raises(ValueError, match=word):
        damper.DamperGoals(**kw)


def test_objective_scores_an_unstable_controller_above_any_stable_one():
    case = load_case('600L')
    ps = damper.PlantSet.for_case(case, damper.DamperGoals(grid=(2, 2, 2),
                                                           higher_mode_k_points=2))
    gentle = np.asarray(damper.STARTS[1]) - [1.0, 0, 0, 0, 0, 0]     # a third of the gain
    good = damper.objective(gentle, case, ps, damper.DamperGoals())
    bad = damper.objective(gentle + [4.0, 0, 0, 0, 0, 0], case, ps, damper.DamperGoals())
    assert good < 1.0 < 3.0 <= bad
