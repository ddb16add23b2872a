"""Six uniaxial load cells between tank base and platform: cell forces <-> platform wrench.

Geometry (``data/load_cell_geometry.yaml``, frame ``load_cell_frame``: z up, x = control axis,
origin at the centre of the platform-tank interface): cell i attaches to the tank at ``r_i`` and
pushes/pulls along the unit axis ``u_i`` = direction of the force on the tank per +1 N reading
(tension positive). The wrench the platform exerts on the tank, about the origin, is

    w = (Fx, Fy, Fz, Mx, My, Mz) = A f,   column i of A = [u_i ; r_i x u_i]

and ``forces(w)`` solves A f = w (LU factorisation, computed once). No rclpy here.
"""
import functools
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import scipy.linalg
import yaml

N_CELLS = 6
DEFAULT_GEOMETRY = 'load_cell_geometry.yaml'
# of A with moments scaled by the cell radius; beyond that a geometry is refused
MAX_CONDITION = 1e4


class GeometryError(ValueError):
    """A load-cell geometry file or array is unusable; the message names the problem."""


def calibration_matrix(geometry, axes=None):
    """6x6 A with wrench = A @ cell_forces; columns [u_i; r_i x u_i].

    ``geometry`` is a LoadCellGeometry, or the (6, 3) attachment points with ``axes`` (6, 3).
    """
    if axes is None:
        points, axes = geometry.points, geometry.axes
    else:
        points = geometry
    points = np.asarray(points, dtype=float)
    axes = np.asarray(axes, dtype=float)
    if points.shape != (N_CELLS, 3) or axes.shape != (N_CELLS, 3):
        raise GeometryError(f'points and axes must be {N_CELLS}x3, got {points.shape} '
                            f'and {axes.shape}')
    return np.vstack([axes.T, np.cross(points, axes).T])


def default_geometry_path():
    return Path(str(resources.files('hexapod_driver').joinpath('data', DEFAULT_GEOMETRY)))


def _vector(cell, key, where):
    value = cell.get(key)
    try:
        vec = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GeometryError(f'{where}: {key} must be three numbers, got {value!r}') from None
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise GeometryError(f'{where}: {key} must be three finite numbers, got {value!r}')
    return vec


@dataclass(frozen=True, eq=False)
class LoadCellGeometry:
    points: np.ndarray          # (6, 3) m, attachment points on the tank
    axes: np.ndarray            # (6, 3) unit force directions on the tank per +1 N reading
    names: tuple = tuple(f'cell_{i + 1}' for i in range(N_CELLS))
    frame: str = 'load_cell_frame'
    source: str = ''
    matrix: np.ndarray = field(init=False, repr=False)
    _lu: tuple = field(init=False, repr=False)

    def __post_init__(self):
        points = np.array(self.points, dtype=float)
        axes = np.array(self.axes, dtype=float)
        if points.shape != (N_CELLS, 3) or axes.shape != (N_CELLS, 3):
            raise GeometryError(f'need {N_CELLS} cells with 3-vectors, got points {points.shape}, '
                                f'axes {axes.shape}')
        if not (np.all(np.isfinite(points)) and np.all(np.isfinite(axes))):
            raise GeometryError('geometry has non-finite numbers')
        norms = np.linalg.norm(axes, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-6)
        if bad.size:
            raise GeometryError(f'axis of {self.names[bad[0]]} is not a unit vector '
                                f'(norm {norms[bad[0]]:.9g})')
        axes = axes / norms[:, None]
        matrix = calibration_matrix(points, axes)
        radius = max(float(np.max(np.linalg.norm(points[:, :2], axis=1))), 1e-3)
        cond = np.linalg.cond(np.diag([1, 1, 1, 1 / radius, 1 / radius, 1 / radius]) @ matrix)
        if not np.isfinite(cond) or cond > MAX_CONDITION:
            raise GeometryError(f'load-cell geometry is (nearly) singular: '
                                f'condition number {cond:.3g}')
        for name, value in (('points', points), ('axes', axes), ('matrix', matrix)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, 'names', tuple(self.names))
        object.__setattr__(self, '_lu', scipy.linalg.lu_factor(matrix))

    @classmethod
    def load(cls, path=None):
        """Read a geometry YAML file; ``None`` = the package's default geometry."""
        path = default_geometry_path() if path in (None, '') else Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as error:
            raise GeometryError(f'cannot read load-cell geometry {path}: {error}') from None
        except yaml.YAMLError as error:
            raise GeometryError(f'{path}: not valid YAML: {error}') from None
        if not isinstance(data, dict) or not isinstance(data.get('cells'), list):
            raise GeometryError(f'{path}: expected a mapping with a list "cells"')
        cells = data['cells']
        if len(cells) != N_CELLS:
            raise GeometryError(f'{path}: expected {N_CELLS} cells, got {len(cells)}')
        points, axes, names = [], [], []
        for i, cell in enumerate(cells):
            if not isinstance(cell, dict):
                raise GeometryError(f'{path}: cell {i + 1} is not a mapping')
            name = str(cell.get('name', f'cell_{i + 1}'))
            where = f'{path}: {name}'
            point = _vector(cell, 'tank_point', where)
            axis = _vector(cell, 'axis', where)
            if 'platform_point' in cell:
                leg = _vector(cell, 'platform_point', where) - point
                length = np.linalg.norm(leg)
                if length <= 0 or np.linalg.norm(leg / length - axis / np.linalg.norm(axis)) > 1e-6:
                    raise GeometryError(f'{where}: axis does not point from tank_point '
                                        f'to platform_point')
            points.append(point)
            axes.append(axis)
            names.append(name)
        return cls(np.array(points), np.array(axes), tuple(names),
                   str(data.get('frame', 'load_cell_frame')), str(path))

    def wrench(self, forces):
        """(Fx, Fy, Fz, Mx, My, Mz) of the platform on the tank from six cell forces (or rows of
        them)."""
        forces = np.asarray(forces, dtype=float)
        if forces.shape[-1:] != (N_CELLS,):
            raise ValueError(f'need {N_CELLS} cell forces (last axis), got shape {forces.shape}')
        return forces @ self.matrix.T

    def forces(self, wrench):
        """The six cell forces that produce ``wrench`` (or rows of wrenches)."""
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape[-1:] != (6,):
            raise ValueError(f'need a 6-component wrench (last axis), got shape {wrench.shape}')
        if wrench.ndim == 1:
            return scipy.linalg.lu_solve(self._lu, wrench, check_finite=False)
        flat = wrench.reshape(-1, 6)
        return scipy.linalg.lu_solve(self._lu, flat.T, check_finite=False).T.reshape(wrench.shape)


@functools.lru_cache(maxsize=1)
def default_geometry():
    """The package's geometry, loaded once."""
    return LoadCellGeometry.load()


def cell_forces(wrench, geometry=None):
    """Six cell forces for ``wrench`` with the given (default: package) geometry."""
    return (geometry or default_geometry()).forces(wrench)
