"""The OpenFOAM fluid model: the clear error without OpenFOAM, and a short coupled run (0.3 s of
simulated time on a coarse 2-D slice) checked against closed forms and conservation laws:
hydrostatics at rest, Newton's law for the liquid (wall force = rate of change of its momentum),
the kinematics of its first moment, the impulsive response of a liquid at rest, lockstep timing.

The coupled tests run only where ``./bench setup --cfd`` was done; elsewhere they are skipped
with the reason."""
import math

import numpy as np
import pytest

from slosh_model.plant_case import load_case
from slosh_sim import fluid_openfoam
from slosh_sim.fluid import FluidModelError, make_fluid_model

AVAILABLE, WHY = fluid_openfoam.availability()
needs_openfoam = pytest.mark.skipif(not AVAILABLE, reason=f'OpenFOAM fluid not set up here: {WHY}')

DT = 0.005
ACCEL = 0.3
STEPS = 60          # 0.3 s


def test_without_openfoam_the_error_names_the_setup_command(monkeypatch, tmp_path):
    monkeypatch.setenv('PATH', str(tmp_path))           # no interFoam on it
    monkeypatch.setenv('SLOSH_CFD_HOME', str(tmp_path / 'nothing'))
    ok, why = fluid_openfoam.availability()
    assert not ok and './bench setup --cfd' in why
    with pytest.raises(FluidModelError, match=r'openfoam.*\./bench setup --cfd'):
        make_fluid_model('openfoam', load_case('600L'))


def test_slice_has_the_cylinders_first_mode():
    """W = pi R / xi_1 gives the rectangular-tank formula the cylinder's frequency (Dodge)."""
    case = load_case('600L')
    geo = fluid_openfoam.CaseGeometry(case, 'slice2d', 'coarse')
    R, h, g = case.tank.radius, case.fill_height, case.g
    xi = 1.8411837813
    omega_cyl = math.sqrt(g * xi / R * math.tanh(xi * h / R))
    k = math.pi / geo.width
    assert math.sqrt(g * k * math.tanh(k * h)) == pytest.approx(omega_cyl, rel=1e-9)
    assert geo.omega1 == pytest.approx(omega_cyl, rel=1e-9)
    # rectangular slosh mass per metre: m1 = m_L 8 tanh(k h) / (pi^3 h / W)
    m_l = case.rho * geo.width * h
    assert geo.m1 == pytest.approx(m_l * 8 * math.tanh(k * h) / (math.pi ** 3 * h / geo.width))


def test_bad_geometry_and_resolution_are_named():
    case = load_case('600L')
    with pytest.raises(FluidModelError, match='geometry'):
        fluid_openfoam.CaseGeometry(case, 'sphere')
    with pytest.raises(FluidModelError, match='resolution'):
        fluid_openfoam.CaseGeometry(case, 'slice2d', 'huge')


@pytest.fixture(scope='module')
def coupled_run(tmp_path_factory):
    """0.05 s at rest, then a step of ACCEL, 0.3 s in all, 1 ms caller steps (five per
    exchange), through the rig simulator's interface."""
    if not AVAILABLE:
        pytest.skip(f'OpenFOAM fluid not set up here: {WHY}')
    case = load_case('600L')
    run_dir = tmp_path_factory.mktemp('cfd') / 'run'
    model = fluid_openfoam.OpenFOAMFluid(case, 'slice2d', 'coarse', couple_dt=DT,
                                         run_dir=run_dir, follow_case_k=False, progress=False,
                                         snapshot_times=(0.2,))
    rows = []
    times = []
    try:
        for i in range(STEPS * 5):
            a = 0.0 if i < 50 else ACCEL
            model.step(0.001, a)
            times.append(model.time)
            if (i + 1) % 5 == 0:
                rows.append((model.t_cfd, a, *model.force(), model.truth().displacement,
                             model.truth().velocity))
        hist = model.history_array()
    finally:
        model.close()
    return case, model, np.array(rows), hist, np.array(times)


@needs_openfoam
def test_lockstep_time_and_run_directory(coupled_run):
    case, model, rows, hist, times = coupled_run
    assert len(hist) == STEPS + 1                         # one exchange per 5 ms, plus t = 0
    assert np.allclose(hist[:, 1], DT * np.arange(STEPS + 1), atol=1e-9)
    assert np.allclose(rows[:, 0], times[4::5], atol=1e-9)   # solver time = caller time
    assert model.proc is None                             # closed: the solver ended
    for name in ('log.interFoam', 'coupling.dat', 'system/controlDict', 'free_surface.png'):
        assert (model.run_dir / name).is_file(), name
    assert 'End' in (model.run_dir / 'log.interFoam').read_text()


@needs_openfoam
def test_hydrostatics_at_rest(coupled_run):
    """Still liquid: Fx = 0, Fz = -m_L g, My = 0."""
    case, _, rows, _, _ = coupled_run
    rest = rows[1:10]                                     # t = 0.01 .. 0.05 s, a = 0
    assert np.max(np.abs(rest[:, 2])) < 1e-4 * case.m_liquid * case.g
    assert np.allclose(rest[:, 3], -case.m_liquid * case.g, rtol=1e-4)
    assert np.max(np.abs(rest[:, 4])) < 1e-4 * case.m_liquid * case.g * case.fill_height


@needs_openfoam
def test_wall_force_is_the_rate_of_change_of_the_liquids_momentum(coupled_run):
    """Newton's law for the fluid in the tank frame (raw CFD values): Fx_walls = -m a - dP/dt,
    P = rho int alpha u_x dV (the air's momentum is ~1e-3 of it); and dS_x/dt = P for the
    liquid's first moment S_x = rho int alpha x dV."""
    case, model, rows, hist, _ = coupled_run
    t, fx, sx, px = hist[:, 1], hist[:, 2], hist[:, 8], hist[:, 9]
    a = np.concatenate(([0.0], rows[:, 1]))              # a over the interval ending at t
    m = case.rho * hist[0, 13]
    mid = slice(15, None)                                 # after the step's first steps
    dpdt = np.gradient(px, t)
    newton = fx + m * a + dpdt
    scale = np.max(np.abs(fx[mid] + m * a[mid]))
    assert np.max(np.abs(newton[mid][1:-1])) < 0.03 * scale
    dsdt = np.gradient(sx, t)
    assert np.max(np.abs(dsdt[mid] - px[mid])) < 0.04 * np.max(np.abs(px[mid]))


@needs_openfoam
def test_step_response_of_the_liquid_at_rest(coupled_run):
    """Linear theory (the design model, eqs. 1-3) for a step of a from rest: the relative-motion
    force m_1 a + k Delta starts at m_1 a and falls as m_1 a cos(omega t); Delta follows
    -a (1 - cos(omega t)) / omega^2. The coarse mesh catches both within 15 % / 8 %."""
    case, model, rows, hist, _ = coupled_run
    geo = model.geo
    t0 = 0.05
    sel = rows[:, 0] > t0 + 0.04
    tt = rows[sel, 0] - t0
    f_rel = hist[1:, 2][sel] + case.rho * hist[0, 13] * ACCEL          # raw, per metre
    ref = geo.m1 * ACCEL * np.cos(geo.omega1 * tt)
    assert np.max(np.abs(f_rel - ref)) < 0.15 * geo.m1 * ACCEL
    d_ref = -ACCEL * (1 - np.cos(geo.omega1 * tt)) / geo.omega1 ** 2
    assert np.max(np.abs(rows[sel, 5] - d_ref)) < 0.08 * np.max(np.abs(d_ref))


@needs_openfoam
def test_the_rig_simulator_runs_it(monkeypatch, tmp_path):
    """The rig builds the fluid from FLUID_MODELS by name and steps it at 1 kHz."""
    from slosh_sim.rig import Rig, RigConfig
    monkeypatch.setenv('SLOSH_CFD_RESOLUTION', 'coarse')
    monkeypatch.setenv('SLOSH_CFD_RUNS', str(tmp_path))
    rig = Rig(load_case('600L'), RigConfig(fluid_model='openfoam', noise=0.0, cell_offset=0.0))
    try:
        for _ in range(20):
            s = rig.step()
        assert s.fluid.amplitude < 1e-4                  # at rest: nothing sloshes
        w = rig.wrench(0.0, rig.fluid.force())
        assert w[2] == pytest.approx(rig.total_weight, rel=1e-3)
    finally:
        rig.fluid.close()
