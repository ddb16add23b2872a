"""Rig composition: load cells, the paper's eq. 3 at the cells, drive kinematics, determinism."""
import math

import numpy as np
import pytest

from hexapod_driver.load_cells import LoadCellGeometry
from slosh_model.plant_case import load_case
from slosh_sim.rig import Rig, RigConfig

G = 9.80665


@pytest.fixture(scope='module')
def case():
    return load_case('600L')


@pytest.fixture(scope='module')
def geometry():
    return LoadCellGeometry.load()


def quiet(**kw):
    return RigConfig(noise=0.0, cell_offset=0.0, **kw)


def test_static_weight_shared_and_summing_to_total(case, geometry):
    rig = Rig(case, quiet(), geometry=geometry)
    for _ in range(10):
        s = rig.step()
    truth = case.truth()
    weight = (truth.m_r + truth.m_s) * G            # structure + all the water, at rest
    assert weight == pytest.approx((case.m_structure + case.m_liquid) * G
                                   + (truth.m_r - case.m_r) * G, rel=1e-12)
    cells = np.asarray(s.cells_true)
    # the tank rests on six symmetric cells: equal compression, vertical components = weight
    assert np.all(cells < 0)
    assert np.allclose(cells, cells.mean(), rtol=1e-7)     # geometry file has 9 digits
    assert float(np.sum(cells * geometry.axes[:, 2])) == pytest.approx(weight, rel=1e-12)
    assert float(np.sum(cells * geometry.axes[:, 0])) == pytest.approx(0.0, abs=1e-9)


def test_cells_carry_eq3_force(case, geometry):
    """Platform force on the tank in x (from the six cells) is the paper's eq. 3,
    F_s = m_r x_h'' - k Delta - c Delta', with the simulated truth's m_r, k, c."""
    truth = case.truth()
    rig = Rig(case, quiet(initial_amplitude=0.03), geometry=geometry)
    worst = 0.0
    for k in range(1500):
        t = k * rig.config.dt
        w = 2 * math.pi * 0.7                       # consistent a = 0.5 sin(w t) trajectory
        rig.setpoint(0.5 / w * t - 0.5 / w ** 2 * math.sin(w * t),
                     0.5 / w * (1 - math.cos(w * t)), 0.5 * math.sin(w * t))
        s = rig.step()
        fx_cells = float(np.asarray(s.cells_true) @ geometry.axes[:, 0])
        eq3 = (truth.m_r * s.acceleration - truth.k * s.fluid.displacement
               - truth.c * s.fluid.velocity)
        worst = max(worst, abs(fx_cells - eq3))
    assert worst < 1e-6
    assert abs(s.acceleration) > 0.0


def test_measured_cells_offsets_and_noise(case, geometry):
    cfg = RigConfig(noise=0.8, cell_offset=3.0, seed=7)
    rig = Rig(case, cfg, geometry=geometry)
    samples = np.array([np.subtract(rig.step().cells, rig.sample.cells_true) for _ in range(4000)])
    assert np.allclose(samples.mean(axis=0), rig.cell_offsets, atol=4 * 0.8 / math.sqrt(4000))
    assert samples.std(axis=0) == pytest.approx(np.full(6, 0.8), rel=0.06)
    # deterministic for a seed
    again = Rig(case, cfg, geometry=geometry)
    first = [again.step().cells for _ in range(5)]
    rig2 = Rig(case, cfg, geometry=geometry)
    assert np.array_equal(np.array(first), np.array([rig2.step().cells for _ in range(5)]))


def test_constant_acceleration_setpoint_moves_platform(case, geometry):
    """x = a t'^2 / 2 after the truth's drive delay, through the drive's low-pass."""
    rig = Rig(case, quiet(), geometry=geometry)
    delay = case.truth().rig.drive_delay_s
    tau = 1 / (2 * math.pi * case.truth().rig.drive_bandwidth_hz)
    a = 0.3
    dt = rig.config.dt
    for k in range(600):
        t = k * dt
        if k % 5 == 0:                              # a 200 Hz bridge
            rig.setpoint(0.5 * a * t * t, a * t, a)
        s = rig.step()
        if s.time <= delay + 1e-9:
            assert s.position == 0.0
    tt = s.time - delay
    expected = 0.5 * a * (tt ** 2 - 2 * tau * tt + 2 * tau ** 2 * (1 - math.exp(-tt / tau)))
    assert s.position == pytest.approx(expected, rel=1e-6)
    assert s.position == pytest.approx(0.5 * a * (tt - tau) ** 2 + 0.5 * a * tau ** 2, rel=1e-5)


def test_initial_amplitude_and_free_decay(case, geometry):
    rig = Rig(case, quiet(initial_amplitude=0.05, fluid_model='pendulum'), geometry=geometry)
    assert rig.sample.fluid.displacement == pytest.approx(0.05)
    assert rig.sample.fluid.amplitude == pytest.approx(0.05, rel=2e-3)
    a0 = rig.sample.fluid.amplitude
    for _ in range(int(10 * case.truth().period / rig.config.dt)):
        s = rig.step()
    # energy decays with exp(-2 zeta w t) (the truth's damping), amplitude with exp(-zeta w t)
    truth = case.truth()
    decay = math.exp(-truth.zeta * truth.omega0 * s.time)
    assert s.fluid.amplitude == pytest.approx(a0 * decay, rel=0.01)
    assert s.position == 0.0 and s.acceleration == 0.0        # no setpoint: the drive idles


def test_truth_option(case, geometry):
    nominal = Rig(case, quiet(), truth=False, geometry=geometry)
    assert nominal.m_structure == pytest.approx(case.m_structure, rel=1e-12)
    assert nominal.drive.delay_s == case.rig.drive_delay_s
    simulated = Rig(case, quiet(), geometry=geometry)
    assert simulated.drive.delay_s == pytest.approx(case.rig.drive_delay_s
                                                    + case.truth_deviation['drive_delay_s'])
    assert simulated.plant.k == pytest.approx(case.k * (1 + case.truth_deviation['k']))
