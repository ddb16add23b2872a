"""Closed-loop batch simulation: plant sampling within the case's ranges, and one closed loop
through all runtime cores (the metric itself: slosh_model/test/test_metrics.py)."""
import math

import control as ct
import numpy as np
import pytest

from slosh_controller import controller_file
from slosh_model.plant_case import load_case
from slosh_sim.batch import LoopConfig, random_plants, simulate, summarise


@pytest.fixture(scope='module')
def case():
    return load_case('600L')


def derivative_controller(case, zeta_n=0.3, w1=11.5, w2=20.4):
    """K(s) = Kd s / ((s/w1+1)(s/w2+1)), Kd = 2 zeta_n omega0 / k: with a kinematic hexapod
    Delta'' + w0^2 Delta = -a, a = Kd k Delta' gives the damping ratio zeta_n (ideal)."""
    kd = 2 * zeta_n * case.omega0 / case.k
    sys_c = ct.ss(ct.tf([kd, 0.0], np.polymul([1 / w1, 1], [1 / w2, 1])))
    return controller_file.from_document(
        controller_file.make_document('test_derivative', 'first', case, sys_c, rates=(200.0,)))


def test_random_plants_within_case_ranges(case):
    plants = random_plants(case, 200, np.random.default_rng(3))
    k = np.array([p.k for _, p in plants]) / case.k
    m_r = np.array([p.m_r for _, p in plants]) / case.m_r
    delay = np.array([p.rig.drive_delay_s for _, p in plants])
    assert 0.8 <= k.min() and k.max() <= 1.2 and k.max() - k.min() > 0.3
    assert 0.85 <= m_r.min() and m_r.max() <= 1.15
    assert 0.005 <= delay.min() and delay.max() <= 0.040
    masses = np.array([p.m_s for _, p in plants])
    assert np.allclose(masses, case.m_s)          # k varies the frequency, not the slosh mass


def test_closed_loop_damps_within_bounds(case):
    cf = derivative_controller(case)
    loop = LoopConfig(control_s=5.0)
    r = simulate(case, case.truth(), cf, 'pendulum', seed=4, loop=loop)
    assert r.engaged
    # engaged at a force maximum: the slosh amplitude is still ~ the initial 6 cm
    assert r.amplitude_at_engage == pytest.approx(0.06, rel=0.05)
    ideal = math.log(10) / (2 * math.pi * 0.3)          # 1.22 periods for the ideal derivative
    assert ideal * 0.9 < r.cycles_to_10pct < 3.0
    assert r.max_stroke < 0.04
    assert r.peak_accel < 3.0
    assert r.limit_violations == 0
    s = summarise([r])['pendulum']
    assert s['runs'] == 1 and s['settled'] == 1
