"""load_cells: calibration round trip, and physical checks independent of the solver: equal share
of a vertical load in the 3-fold symmetric geometry, statics of a rigid tank on the cells."""
import numpy as np
import pytest
import yaml

from hexapod_driver import load_cells
from hexapod_driver.load_cells import GeometryError, LoadCellGeometry, calibration_matrix

G = 9.80665


@pytest.fixture(scope='module')
def geometry():
    return LoadCellGeometry.load()


def test_default_geometry_is_the_package_file(geometry):
    assert geometry.source.endswith('hexapod_driver/data/load_cell_geometry.yaml')
    assert geometry.frame == 'load_cell_frame'
    assert geometry.matrix.shape == (6, 6)
    np.testing.assert_allclose(np.linalg.norm(geometry.axes, axis=1), 1.0, atol=1e-12)
    # realistic: attachment ring inside a 1.4 m tank, well conditioned
    radii = np.linalg.norm(geometry.points[:, :2], axis=1)
    assert np.all(radii < 0.7)
    scale = np.diag([1, 1, 1] + [1 / radii.max()] * 3)
    assert np.linalg.cond(scale @ geometry.matrix) < 3.0


def test_round_trip_known_wrench(geometry):
    wrench = np.array([120.0, -35.0, 9000.0, 40.0, -310.0, 15.0])
    forces = geometry.forces(wrench)
    np.testing.assert_allclose(geometry.wrench(forces), wrench, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(geometry.matrix @ forces, wrench, rtol=1e-12, atol=1e-9)
    rows = np.vstack([wrench, -wrench, np.zeros(6)])
    np.testing.assert_allclose(geometry.wrench(geometry.forces(rows)), rows, atol=1e-9)


def test_pure_vertical_load_shares_equally(geometry):
    # 3-fold symmetric, every cell leans at the same angle: each carries Fz / (6 u_z), by statics
    fz = 1000.0 * G
    forces = geometry.forces([0, 0, fz, 0, 0, 0])
    uz = geometry.axes[:, 2]
    np.testing.assert_allclose(uz, uz[0], rtol=1e-9)
    np.testing.assert_allclose(forces, fz / (6 * uz[0]), rtol=1e-8)
    assert np.all(forces < 0)              # the weight compresses the cells


def test_off_centre_weight_by_statics(geometry):
    # a mass m with its centre of gravity at (cx, cy): platform on tank Fz = m g, and the moment
    # about the origin must cancel gravity's: Mx = -cy * (-m g) ... i.e. M = -(c x (0,0,-mg))
    m, c = 800.0, np.array([0.05, -0.02, 0.6])
    weight = np.array([0, 0, -m * G])
    support_force = -weight
    support_moment = -np.cross(c, weight)
    wrench = np.concatenate([support_force, support_moment])
    forces = geometry.forces(wrench)
    # independent check: sum of the cell force vectors and their moments, computed cell by cell
    total_f = sum(f * u for f, u in zip(forces, geometry.axes))
    total_m = sum(np.cross(r, f * u) for f, r, u in zip(forces, geometry.points, geometry.axes))
    np.testing.assert_allclose(total_f, support_force, atol=1e-8)
    np.testing.assert_allclose(total_m, support_moment, atol=1e-8)
    # moment about x only from the y offset: Mx = cy * m g, My = -cx * m g
    assert wrench[3] == pytest.approx(c[1] * m * G) and wrench[4] == pytest.approx(-c[0] * m * G)


def test_calibration_matrix_columns():
    points = np.eye(3).tolist() + (-np.eye(3)).tolist()
    axes = [[0, 0, 1]] * 6
    a = calibration_matrix(points, axes)
    # column 0: u = z at r = x: r x u = (0, -1, 0)
    np.testing.assert_array_equal(a[:, 0], [0, 0, 1, 0, -1, 0])
    g = LoadCellGeometry.load()
    np.testing.assert_array_equal(calibration_matrix(g), g.matrix)


def test_cell_forces_function_uses_default(geometry):
    w = [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(load_cells.cell_forces(w), geometry.forces(w))


def _write(tmp_path, data):
    path = tmp_path / 'geom.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_bad_geometry_files_are_refused(tmp_path, geometry):
    good = yaml.safe_load(open(geometry.source))
    with pytest.raises(GeometryError, match='expected 6 cells'):
        LoadCellGeometry.load(_write(tmp_path, dict(cells=good['cells'][:5])))
    bad = yaml.safe_load(open(geometry.source))
    bad['cells'][2]['axis'] = [0, 0, 2]
    with pytest.raises(GeometryError, match='not a unit vector|platform_point'):
        LoadCellGeometry.load(_write(tmp_path, bad))
    flat = yaml.safe_load(open(geometry.source))
    for cell in flat['cells']:            # all vertical: no horizontal force -> singular
        cell['axis'] = [0, 0, -1]
        cell.pop('platform_point')
    with pytest.raises(GeometryError, match='singular'):
        LoadCellGeometry.load(_write(tmp_path, flat))
    nan = yaml.safe_load(open(geometry.source))
    nan['cells'][0]['tank_point'] = [float('nan'), 0, 0]
    with pytest.raises(GeometryError, match='finite'):
        LoadCellGeometry.load(_write(tmp_path, nan))
    with pytest.raises(GeometryError, match='cannot read'):
        LoadCellGeometry.load(tmp_path / 'missing.yaml')
