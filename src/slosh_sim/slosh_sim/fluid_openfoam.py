"""The liquid as a volume-of-fluid CFD: OpenFOAM's interFoam in lockstep with the caller.

The case is generated from the plant case: a 2-D x-z slice whose first mode has the cylinder's
frequency (width ``pi R / xi_1``, the case's fill height; the fast option, ``geometry='slice2d'``)
or the upright cylinder itself (an O-grid made by blockMesh, ``geometry='cylinder'``). interFoam
runs on a static mesh in the tank frame: the tank's acceleration enters as the body force
``g = (-a, 0, -g_z)``. A function object compiled once by ``./bench setup --cfd``
(``tools/cfd/sloshFifoCouple``, loaded with ``libs``) sets it in memory before every solver step
and writes the loads back, one text line each way over two named pipes per step, both sides
blocking: the solver and this process advance together (lockstep).

Coupling in time. The solver steps ``couple_dt`` (default 5 ms). ``step(dt, a)`` collects the
caller's steps; when ``couple_dt`` is full, the solver advances over it with the time-weighted
mean acceleration (the exact impulse) and returns the loads at its end, which is the caller's
present time. Between exchanges (a caller at 1 kHz) the load is the last CFD load with its
instantaneous part replaced: ``F = -m_L a + s F_rel``, where ``F_rel = F_cfd - F_rigid(a_cfd)``
(the CFD load less that of the whole liquid moving rigidly, i.e. what the relative motion adds)
is extrapolated linearly over the interval. So the rigid response to a is exact at every step and
the slosh part lags by at most O(couple_dt^2).

Loads: pressure on every wall, ``sum (p - p_ref) S_f`` and its moment about the bottom centre
(wall shear of the laminar boundary layer, ~1e-3 of the slosh force, is left out). The 2-D slice
gives loads per metre of depth; they are mapped to the cylinder with the same split:
``F = F_rigid,case(a) + s F_rel`` with ``s = m_1(case) / m_1(slice)`` (Dodge's first-mode slosh
masses), which maps the first mode exactly (same frequency, same slosh mass, same mode height:
the vertical structure cosh k(z + h) is the same for both) and the higher modes approximately.

Truth (first mode). ``S_x = rho int alpha x dV`` is the liquid's first moment: with the free
surface zeta, ``S_x = rho int x zeta dA = sum_n m_n Delta_n`` (the momentum equivalence in
``slosh_sim.fluid``), so ``Delta = S_x / m_1`` is the first-mode displacement up to the higher
modes' share ``m_n Delta_n / m_1`` (m_2 / m_1 = 0.03 at 600 l), and ``Delta' = P_x / m_1`` with
``P_x = rho int alpha u_x dV`` the liquid's momentum relative to the tank (the solver's velocity
is the relative one). ``energy`` is the first-mode energy ``(k Delta^2 + m_s Delta'^2) / 2`` with
the case's k and m_s, ``amplitude = sqrt(2 energy / k)``; the CFD's full energy (kinetic plus
potential, zero at rest) is ``energy_cfd()``. ``wall_elevation()`` is the measured first azimuthal
harmonic of the wall wave height (``sum alpha S_x`` over the wall / (pi R), or / 2 D in 2-D).

The case's spring constant is followed like the multimodal model does (``follow_case_k``): the
solver's vertical gravity is ``g k_case / k_geometry``, which puts the first mode at the case's
frequency; the rigid loads use the true g. The case's damping is not followed (the CFD has its
own viscous and numerical damping).

Run directory (``run_dir``, default ``runs/cfd/<stamp>-<geometry>`` in the checkout): the
OpenFOAM case, ``log.interFoam``, ``coupling.dat`` (every exchange), fields at
``snapshot_times`` and ``free_surface.png`` (alpha = 0.5 isolines). Progress (simulated time,
wall time, expected end when ``duration`` is given) goes to stderr and ``progress.log``.
"""
from datetime import datetime, timedelta
import errno
import fcntl
import math
import os
from pathlib import Path
import re
import select
import shutil
import subprocess
import sys
import time
import weakref

import numpy as np
from scipy.special import jv, jvp

from slosh_model import dodge
from slosh_sim.fluid import FluidModelError, FluidTruth, wall_wave_height_per_displacement

SETUP_HINT = './bench setup --cfd'
LIBRARY = 'libsloshFifoCouple.so'
RHO_AIR = 1.0
NU_AIR = 1.48e-5
# cells: slice2d (nx, nz_water, nz_air); cylinder (n across the diameter, nz_water, nz_air)
RESOLUTIONS = {
    ('slice2d', 'coarse'): (30, 10, 10),
    ('slice2d', 'default'): (60, 20, 24),
    ('slice2d', 'fine'): (120, 40, 48),
    ('cylinder', 'coarse'): (20, 8, 8),
    ('cylinder', 'default'): (28, 12, 12),
    ('cylinder', 'fine'): (40, 16, 18),
}


class OpenFOAMNotAvailable(FluidModelError):
    """OpenFOAM or the project's coupling library is not installed here."""


# --- where things are ---------------------------------------------------------------------------

def cfd_home():
    """The directory ``./bench setup --cfd`` filled (``$SLOSH_CFD_HOME`` or ``.cfd`` in the
    checkout this module or the working directory is in), or None."""
    env = os.environ.get('SLOSH_CFD_HOME')
    if env:
        return Path(env)
    for start in (Path(__file__).resolve(), Path.cwd().resolve()):
        for d in (start, *start.parents):
            if (d / '.cfd' / 'lib' / LIBRARY).is_file():
                return d / '.cfd'
    return None


def availability():
    """(True, '') if the OpenFOAM fluid can run here, else (False, why)."""
    if shutil.which('interFoam') is None or shutil.which('blockMesh') is None:
        return False, f'OpenFOAM (interFoam) is not installed; run {SETUP_HINT}'
    home = cfd_home()
    if home is None or not (home / 'lib' / LIBRARY).is_file():
        where = home / 'lib' / LIBRARY if home is not None else f'.cfd/lib/{LIBRARY}'
        return False, f'the coupling library is not built (no {where}); run {SETUP_HINT}'
    return True, ''


def solver_env():
    """Environment for Debian's openfoam package (its etc/bashrc leaves these unset)."""
    env = dict(os.environ)
    env.update(WM_PROJECT_DIR='/usr/share/openfoam', WM_PROJECT='OpenFOAM',
               FOAM_LIBBIN='/usr/lib', FOAM_APPBIN='/usr/bin', FOAM_SIGFPE='true',
               OMP_NUM_THREADS='1')
    return env


def _checkout_root(home):
    return home.parent if home is not None and home.name == '.cfd' else Path.cwd()


# --- case generation ------------------------------------------------------------------------------

_HEADER = 'FoamFile {{ version 2.0; format ascii; class {cls}; object {obj}; }}\n'


def _foam(cls, obj, body):
    return _HEADER.format(cls=cls, obj=obj) + body


def _layers(h, height, nzw, nza, air_expansion):
    """z of the cell faces: nzw uniform layers in the water, nza in the air growing by
    ``air_expansion`` (last / first cell) towards the lid (blockMesh's simple grading)."""
    zw = np.linspace(0.0, h, nzw + 1)
    if nza == 1 or air_expansion == 1:
        za = np.linspace(h, height, nza + 1)
    else:
        r = air_expansion ** (1.0 / (nza - 1))
        sizes = r ** np.arange(nza)
        za = h + (height - h) * np.concatenate(([0.0], np.cumsum(sizes) / sizes.sum()))
    return np.concatenate((zw, za[1:]))


class CaseGeometry:
    """The CFD's tank: a 2-D slice (``slice2d``) or the cylinder (``cylinder``), its mesh and the
    first-mode quantities of the CFD's own liquid (Dodge's formulas for that geometry)."""

    def __init__(self, case, geometry='slice2d', resolution='default', air_expansion=None):
        tank = case.tank
        self.kind = geometry
        self.h = case.fill_height
        self.height = tank.height
        self.rho = case.rho
        if geometry not in ('slice2d', 'cylinder'):
            raise FluidModelError(f"openfoam: geometry must be 'slice2d' or 'cylinder', "
                                  f"got {geometry!r}")
        if isinstance(resolution, str):
            key = (geometry, resolution)
            if key not in RESOLUTIONS:
                raise FluidModelError(f'openfoam: resolution {resolution!r} unknown; known: '
                                      f'coarse, default, fine, or a tuple of cell counts')
            cells = RESOLUTIONS[key]
        else:
            cells = tuple(int(c) for c in resolution)
        self.cells = cells
        if geometry == 'slice2d':
            if len(cells) != 3:
                raise FluidModelError('openfoam slice2d: cells are (nx, nz_water, nz_air)')
            if tank.kind == 'cylinder':
                xi = dodge.cylinder_roots(1)[0]
                self.width = math.pi * tank.radius / xi        # same first-mode k = xi / R
                self.depth = 1.0                               # loads per metre
            else:
                self.width, self.depth = tank.length, tank.width
            self.k1 = math.pi / self.width
            self.m_water = self.rho * self.width * self.depth * self.h
            mode = dodge.rectangular_modes(self.width, self.h, self.m_water, 1, case.g)[0]
            self.air_expansion = 1.0 if air_expansion is None else air_expansion
        else:
            if tank.kind != 'cylinder':
                raise FluidModelError('openfoam: geometry cylinder needs a cylinder case')
            if len(cells) != 3:
                raise FluidModelError('openfoam cylinder: cells are (n across the diameter, '
                                      'nz_water, nz_air)')
            self.radius = tank.radius
            self.k1 = dodge.cylinder_roots(1)[0] / tank.radius
            self.air_expansion = 1.0 if air_expansion is None else air_expansion
            self.g = case.g
            self.set_water_mass(case.m_liquid)
            mode = None
        if mode is not None:
            self.m1 = mode.mass                 # first-mode slosh mass of the CFD's liquid
            self.omega1 = mode.omega            # at the true g
        nzw, nza = cells[-2], cells[-1]
        self.z_faces = _layers(self.h, self.height, nzw, nza, self.air_expansion)

    def set_water_mass(self, m_water):
        """The cylinder's liquid mass as meshed (the staircase wall holds a little more or less
        than pi R^2 h): Dodge's first mode for that mass."""
        self.m_water = float(m_water)
        mode = dodge.cylinder_modes(self.radius, self.h, self.m_water, 1, self.g)[0]
        self.m1, self.omega1 = mode.mass, mode.omega

    @property
    def patches_2d(self):
        return self.kind == 'slice2d'

    def wall_elevation_from(self, wx):
        """First azimuthal harmonic of the wall wave height from sum alpha S_x over the wall."""
        if self.kind == 'slice2d':
            return wx / (2.0 * self.depth)
        return wx / (math.pi * self.radius)

    def surface_amplitude(self, displacement):
        """Wall wave height of the first mode with first-moment displacement ``displacement``
        (m_1 Delta = rho int x eta dA for the CFD's own liquid)."""
        if self.kind == 'slice2d':
            return self.m1 * self.k1 ** 2 * displacement / (2.0 * self.rho * self.depth)
        xi = self.k1 * self.radius
        return self.m1 * xi * jv(1, xi) * displacement / (
            self.rho * math.pi * self.radius ** 3 * jv(2, xi))

    def mode_fields(self, c, displacement, velocity):
        """Free-surface height above the still level and velocity (u, v, w) at cell centres
        ``c`` (N x 3) of the first mode with first-moment displacement / velocity (linear
        potential flow: zeta = A f, phi = A' f cosh(k z) / (k sinh(k h)), z from the bottom)."""
        a, ad = self.surface_amplitude(displacement), self.surface_amplitude(velocity)
        k, h = self.k1, self.h
        x, y, z = c[:, 0], c[:, 1], c[:, 2]
        ch = np.cosh(k * np.minimum(z, h)) / np.sinh(k * h)
        sh = np.sinh(k * np.minimum(z, h)) / np.sinh(k * h)
        if self.kind == 'slice2d':
            f = np.sin(k * x)
            u = ad * np.cos(k * x) * ch
            v = np.zeros_like(x)
            w = ad * f * sh
        else:
            r = np.hypot(x, y)
            th = np.arctan2(y, x)
            xi = k * self.radius
            f = jv(1, k * r) / jv(1, xi) * np.cos(th)
            ur = ad * jvp(1, k * r) / jv(1, xi) * np.cos(th) * ch
            with np.errstate(invalid='ignore', divide='ignore'):
                ut = np.where(r > 1e-9, -ad * jv(1, k * r) / (k * r) / jv(1, xi) * np.sin(th) * ch,
                              0.0)
            u = ur * np.cos(th) - ut * np.sin(th)
            v = ur * np.sin(th) + ut * np.cos(th)
            w = ad * f * sh
        return a * f, np.column_stack((u, v, w))

    # ---- dictionaries
    def block_mesh_dict(self):
        nzw, nza = self.cells[-2], self.cells[-1]
        zg = (f'(({self.h:.10g} {nzw} 1) '
              f'({self.height - self.h:.10g} {nza} {self.air_expansion:.6g}))')
        H = self.height
        if self.kind == 'slice2d':
            nx = self.cells[0]
            w2, d2 = self.width / 2.0, self.depth / 2.0
            body = f"""scale 1;
vertices
(
{_box_vertices(w2, d2, H)}
);
blocks ( hex (0 1 2 3 4 5 6 7) ({nx} 1 {nzw + nza}) simpleGrading (1 1 {zg}) );
edges ();
boundary
(
    walls {{ type wall; faces ((0 4 7 3) (1 2 6 5) (0 3 2 1) (4 5 6 7)); }}
    frontBack {{ type empty; faces ((0 1 5 4) (3 7 6 2)); }}
);
"""
            return _foam('dictionary', 'blockMeshDict', body)
        # the cylinder: a Cartesian box cut to the cells whose centre is inside the circle
        # (topoSet + subsetMesh, staircase wall); orthogonal hexahedra stay stable under a
        # tilted g where a blockMesh O-grid did not (docs/fluid_cfd.md)
        n = self.cells[0]
        R = self.radius
        body = f"""scale 1;
vertices
(
{_box_vertices(R, R, H)}
);
blocks ( hex (0 1 2 3 4 5 6 7) ({n} {n} {nzw + nza}) simpleGrading (1 1 {zg}) );
edges ();
defaultPatch {{ name walls; type wall; }}
boundary ();
"""
        return _foam('dictionary', 'blockMeshDict', body)


def _box_vertices(hx, hy, height):
    """The eight corners of the box |x| <= hx, |y| <= hy, 0 <= z <= height, blockMesh order."""
    corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    return '\n'.join(f'    ({x:.10g} {y:.10g} {z:.10g})' for z in (0.0, height) for x, y in corners)


def _field(cls, obj, dims, internal, walls, empty):
    bnd = f'    walls {{ {walls} }}\n'
    if empty:
        bnd += '    frontBack { type empty; }\n'
    return _foam(cls, obj, f'dimensions {dims};\ninternalField {internal};\nboundaryField\n{{\n'
                           f'{bnd}}}\n')


def _write_case(run, geo, case, gz, couple_dt, substeps, end_time, lib):
    """The OpenFOAM case in ``run`` (system, constant, 0.orig)."""
    for d in ('system', 'constant', '0.orig'):
        (run / d).mkdir(parents=True, exist_ok=True)
    (run / 'system' / 'blockMeshDict').write_text(geo.block_mesh_dict())
    if geo.kind == 'cylinder':
        (run / 'system' / 'topoSetDict').write_text(_foam('dictionary', 'topoSetDict', f"""
actions
(
    {{ name tank; type cellSet; action new; source cylinderToCell;
       p1 (0 0 -1); p2 (0 0 {geo.height + 1:.10g}); radius {geo.radius:.10g}; }}
);
"""))
    dt = couple_dt / substeps
    ctrl = f"""application interFoam;
startFrom startTime; startTime 0; stopAt endTime; endTime {end_time:.10g};
deltaT {dt:.12g}; adjustTimeStep no; maxCo 1; maxAlphaCo 1; maxDeltaT {dt:.12g};
writeControl timeStep; writeInterval 100000000; purgeWrite 0;
writeFormat ascii; writePrecision 8; writeCompression off;
timeFormat general; timePrecision 8;
runTimeModifiable no;
libs ("{lib}");
functions
{{
    sloshCouple
    {{
        type sloshFifoCouple;
        executeControl timeStep; executeInterval {substeps};
        writeControl timeStep; writeInterval 100000000;
        gz {gz:.12g};
        rhoWater {case.rho:.10g};
        pRef 1e5;
        CofR (0 0 0);
        alpha alpha.water;
    }}
}}
"""
    (run / 'system' / 'controlDict').write_text(_foam('dictionary', 'controlDict', ctrl))
    (run / 'system' / 'fvSchemes').write_text(_foam('dictionary', 'fvSchemes', """
ddtSchemes { default Euler; }
gradSchemes { default Gauss linear; }
divSchemes
{
    div(rhoPhi,U)  Gauss linearUpwind grad(U);
    div(phi,alpha) Gauss vanLeer;
    div(phirb,alpha) Gauss linear;
    div(((rho*nuEff)*dev2(T(grad(U))))) Gauss linear;
}
laplacianSchemes { default Gauss linear corrected; }
interpolationSchemes { default linear; }
snGradSchemes { default corrected; }
"""))
    ncorr = 0 if geo.kind == 'slice2d' else 1
    (run / 'system' / 'fvSolution').write_text(_foam('dictionary', 'fvSolution', f"""
solvers
{{
    "alpha.water.*" {{ nAlphaCorr 1; nAlphaSubCycles 1; cAlpha 1; MULESCorr yes; nLimiterIter 3;
                      solver smoothSolver; smoother symGaussSeidel; tolerance 1e-8; relTol 0; }}
    "pcorr.*"  {{ solver PCG; preconditioner DIC; tolerance 1e-5; relTol 0; }}
    p_rgh      {{ solver GAMG; smoother DIC; tolerance 1e-7; relTol 0.05; }}
    p_rghFinal {{ $p_rgh; relTol 0; }}
    "U.*"      {{ solver smoothSolver; smoother symGaussSeidel; tolerance 1e-7; relTol 0; }}
}}
PIMPLE
{{
    momentumPredictor no;
    nOuterCorrectors 1;
    nCorrectors 3;
    nNonOrthogonalCorrectors {ncorr};
    correctPhi no;
    pRefPoint (0 0 {geo.height * 0.97:.10g});
    pRefValue 1e5;
}}
relaxationFactors {{ equations {{ ".*" 1; }} }}
"""))
    (run / 'constant' / 'g').write_text(_foam(
        'uniformDimensionedVectorField', 'g',
        f'dimensions [0 1 -2 0 0 0 0];\nvalue (0 0 {-gz:.12g});\n'))
    (run / 'constant' / 'transportProperties').write_text(_foam(
        'dictionary', 'transportProperties', f"""
phases (water air);
water {{ transportModel Newtonian; nu {case_nu(case):.6g}; rho {case.rho:.10g}; }}
air   {{ transportModel Newtonian; nu {NU_AIR:.6g}; rho {RHO_AIR:.6g}; }}
sigma 0;   // capillarity is irrelevant at this scale and gives parasitic air currents
"""))
    (run / 'constant' / 'turbulenceProperties').write_text(
        _foam('dictionary', 'turbulenceProperties', 'simulationType laminar;\n'))
    empty = geo.patches_2d
    z = '[0 0 0 0 0 0 0]'
    fields = {
        'U': _field('volVectorField', 'U', '[0 1 -1 0 0 0 0]', 'uniform (0 0 0)',
                    'type noSlip;', empty),
        'p': _field('volScalarField', 'p', '[1 -1 -2 0 0 0 0]', 'uniform 1e5',
                    'type calculated; value $internalField;', empty),
        'p_rgh': _field('volScalarField', 'p_rgh', '[1 -1 -2 0 0 0 0]', 'uniform 1e5',
                        'type fixedFluxPressure; value $internalField;', empty),
        'alpha.water': _field('volScalarField', 'alpha.water', z, 'uniform 0',
                              'type zeroGradient;', empty),
    }
    for name, text in fields.items():
        (run / '0.orig' / name).write_text(text)


def case_nu(case):
    """Kinematic viscosity of the case's liquid (the case file has it; PlantCase does not keep
    it, so water's)."""
    return getattr(case, 'nu', dodge.NU_WATER)


def _read_vectors(path):
    """internalField of an ascii volVectorField (nonuniform List<vector>)."""
    text = Path(path).read_text()
    m = re.search(r'internalField\s+nonuniform\s+List<vector>\s*(\d+)\s*\(', text)
    if not m:
        raise FluidModelError(f'openfoam: cannot read the cell centres in {path}')
    n = int(m.group(1))
    body = text[m.end():]
    vals = np.array(body[:body.index(')\n)') + 1].replace('(', ' ').replace(')', ' ').split(),
                    dtype=float)
    return vals[:3 * n].reshape(n, 3)


def read_scalar_field(path):
    """internalField of an ascii volScalarField (uniform or nonuniform)."""
    text = Path(path).read_text()
    m = re.search(r'internalField\s+nonuniform\s+List<scalar>\s*(\d+)\s*\(', text)
    if m:
        n = int(m.group(1))
        return np.array(text[m.end():].split(')', 1)[0].split(), dtype=float)[:n]
    m = re.search(r'internalField\s+uniform\s+([-+0-9.eE]+)', text)
    if m:
        return float(m.group(1))
    raise FluidModelError(f'openfoam: cannot read {path}')


def _list_field(cls, obj, dims, values, empty, walls):
    if values.ndim == 1:
        items = '\n'.join(f'{v:.10g}' for v in values)
        internal = f'nonuniform List<scalar>\n{len(values)}\n(\n{items}\n)'
    else:
        items = '\n'.join(f'({u:.10g} {v:.10g} {w:.10g})' for u, v, w in values)
        internal = f'nonuniform List<vector>\n{len(values)}\n(\n{items}\n)'
    return _field(cls, obj, dims, internal, walls, empty)


# --- the model ------------------------------------------------------------------------------------

_COLUMNS = ('k', 't', 'Fx', 'Fy', 'Fz', 'Mx', 'My', 'Mz', 'Sx', 'Px', 'Wx', 'KE', 'PE', 'Vw')


class OpenFOAMFluid:
    """interFoam in lockstep (module docstring). ``geometry`` 'slice2d' or 'cylinder';
    ``resolution`` 'coarse' | 'default' | 'fine' or a tuple of cell counts (``RESOLUTIONS``);
    ``couple_dt`` the solver step and exchange interval (s), ``substeps`` solver steps per
    exchange; ``duration`` (s, optional) only for the progress line's expected end."""

    name = 'openfoam'

    def __init__(self, case, geometry='slice2d', resolution='default', couple_dt=0.005,
                 substeps=1, run_dir=None, follow_case_k=True, snapshot_times=(),
                 duration=None, progress=True, progress_every_s=15.0, end_time=1.0e5,
                 air_expansion=None):
        ok, why = availability()
        if not ok:
            raise OpenFOAMNotAvailable(f'fluid model openfoam: {why}')
        for name, value in (('couple_dt', couple_dt), ('substeps', substeps)):
            if not (math.isfinite(value) and value > 0):
                raise FluidModelError(f'openfoam: {name} must be positive, got {value!r}')
        self.case = case
        self.geo = CaseGeometry(case, geometry, resolution, air_expansion)
        self.couple_dt = float(couple_dt)
        self.substeps = int(substeps)
        self.g = case.g
        k_geo = self._k_geometry(case)
        self.gz = case.g * case.k / k_geo if follow_case_k else case.g
        self.omega1 = self.geo.omega1 * math.sqrt(self.gz / case.g)   # of the CFD's liquid
        self.scale = (case.m_s / self.geo.m1 if geometry == 'slice2d'
                      else case.m_liquid / self.geo.m_water)
        self.m_liquid = case.m_liquid
        self.snapshot_times = tuple(sorted(float(t) for t in snapshot_times))
        self.duration = duration
        self.progress = progress
        self.progress_every_s = float(progress_every_s)
        self.end_time = float(end_time)
        self._eta_per_delta = wall_wave_height_per_displacement(case, 0)
        tank = case.tank
        self._half_width = tank.radius if tank.kind == 'cylinder' else tank.length / 2
        home = cfd_home()
        self.library = home / 'lib' / LIBRARY
        if run_dir is None:
            stamp = datetime.now().strftime('%Y%m%d-%H%M%S-%f')
            base = os.environ.get('SLOSH_CFD_RUNS') or _checkout_root(home) / 'runs' / 'cfd'
            run_dir = Path(base) / f'{stamp}-{geometry}'
        self.run_dir = Path(run_dir).resolve()
        self.proc = None
        self._finalizer = None
        self._prepare()
        self.reset()

    @staticmethod
    def _k_geometry(case):
        tank = case.tank
        if tank.kind == 'cylinder':
            mode = dodge.cylinder_modes(tank.radius, case.fill_height, case.m_liquid, 1, case.g)[0]
        else:
            mode = dodge.rectangular_modes(tank.length, case.fill_height, case.m_liquid, 1,
                                           case.g)[0]
        return mode.k

    # ---- set-up
    def _run_tool(self, *cmd):
        log = self.run_dir / f'log.{cmd[0]}'
        with open(log, 'w') as f:
            rc = subprocess.call(list(cmd) + ['-case', str(self.run_dir)], stdout=f,
                                 stderr=subprocess.STDOUT, env=solver_env())
        if rc != 0:
            tail = log.read_text()[-2000:]
            raise FluidModelError(f'openfoam: {cmd[0]} failed (rc {rc}), {log}:\n{tail}')

    def _prepare(self):
        run = self.run_dir
        if run.exists():
            shutil.rmtree(run)
        run.mkdir(parents=True)
        _write_case(run, self.geo, self.case, self.gz, self.couple_dt, self.substeps,
                    self.end_time, self.library)
        self._run_tool('blockMesh')
        if self.geo.kind == 'cylinder':
            self._run_tool('topoSet')
            self._run_tool('subsetMesh', 'tank', '-patch', 'walls', '-overwrite')
        shutil.rmtree(run / '0', ignore_errors=True)
        shutil.copytree(run / '0.orig', run / '0')
        self._run_tool('postProcess', '-funcs', '(writeCellCentres writeCellVolumes)', '-time', '0')
        self.centres = _read_vectors(run / '0' / 'C')
        volumes = read_scalar_field(run / '0' / 'V')
        if self.geo.kind == 'cylinder':
            water = volumes[self.centres[:, 2] < self.geo.h]
            self.geo.set_water_mass(self.case.rho * float(np.sum(water)))
            self.scale = self.case.m_liquid / self.geo.m_water
            self.omega1 = self.geo.omega1 * math.sqrt(self.gz / self.case.g)
        for extra in ('C', 'Cx', 'Cy', 'Cz', 'V'):
            (run / '0' / extra).unlink(missing_ok=True)
        zf = self.geo.z_faces
        layer = np.clip(np.searchsorted(zf, self.centres[:, 2]) - 1, 0, len(zf) - 2)
        self._z_lo, self._z_hi = zf[layer], zf[layer + 1]
        self.n_cells = len(self.centres)

    def _initial_fields(self, displacement, velocity):
        eta, vel = self.geo.mode_fields(self.centres, displacement, velocity)
        level = self.geo.h + eta
        alpha = np.clip((level - self._z_lo) / (self._z_hi - self._z_lo), 0.0, 1.0)
        vel = vel * (self.centres[:, 2] < level)[:, None]
        empty = self.geo.patches_2d
        z0 = self.run_dir / '0'
        (z0 / 'alpha.water').write_text(_list_field(
            'volScalarField', 'alpha.water', '[0 0 0 0 0 0 0]', alpha, empty, 'type zeroGradient;'))
        if velocity != 0.0:
            (z0 / 'U').write_text(_list_field('volVectorField', 'U', '[0 1 -1 0 0 0 0]', vel,
                                              empty, 'type noSlip;'))
        else:
            shutil.copy(self.run_dir / '0.orig' / 'U', z0 / 'U')

    # ---- solver process and pipes
    def _start(self):
        run = self.run_dir
        for name in ('fifo_out', 'fifo_in'):
            p = run / name
            if p.exists():
                p.unlink()
            os.mkfifo(p, 0o600)
        self._log = open(run / 'log.interFoam', 'w')
        self.proc = subprocess.Popen(['interFoam', '-case', str(run)], stdout=self._log,
                                     stderr=subprocess.STDOUT, env=solver_env(),
                                     start_new_session=True)
        self._finalizer = weakref.finalize(self, _kill, self.proc)
        self._rfd = os.open(run / 'fifo_out', os.O_RDONLY | os.O_NONBLOCK)
        t0 = time.monotonic()
        while True:     # the solver opens fifo_out, then fifo_in (as the function object does)
            try:
                self._wfd = os.open(run / 'fifo_in', os.O_WRONLY | os.O_NONBLOCK)
                break
            except OSError as err:
                if err.errno != errno.ENXIO:
                    raise
            if self.proc.poll() is not None:
                raise FluidModelError(f'openfoam: interFoam ended before the coupling started '
                                      f'(rc {self.proc.returncode}):\n{self._log_tail()}')
            if time.monotonic() - t0 > 600:
                raise FluidModelError('openfoam: interFoam did not open the pipes in 600 s')
            time.sleep(0.02)
        for fd in (self._rfd, self._wfd):
            fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        self._buf = b''
        self._dat = open(run / 'coupling.dat', 'w')
        self._dat.write('# ' + ' '.join(_COLUMNS) + ' a_next wall_s\n')

    def _log_tail(self, n=3000):
        try:
            self._log.flush()
            return (self.run_dir / 'log.interFoam').read_text()[-n:]
        except OSError:
            return ''

    def _recv(self):
        while b'\n' not in self._buf:
            ready, _, _ = select.select([self._rfd], [], [], 2.0)
            if not ready:
                if self.proc.poll() is not None:
                    raise FluidModelError(f'openfoam: interFoam ended (rc {self.proc.returncode})'
                                          f':\n{self._log_tail()}')
                continue
            chunk = os.read(self._rfd, 65536)
            if not chunk:
                self.proc.wait(timeout=30)
                raise FluidModelError(f'openfoam: interFoam closed the pipe (rc '
                                      f'{self.proc.returncode}):\n{self._log_tail()}')
            self._buf += chunk
        line, self._buf = self._buf.split(b'\n', 1)
        vals = np.array(line.split(), dtype=float)
        if len(vals) != len(_COLUMNS) or not np.all(np.isfinite(vals)):
            raise FluidModelError(f'openfoam: bad line from the solver: {line!r} (diverged?)\n'
                                  f'{self._log_tail()}')
        return vals

    def _send(self, cmd, a=0.0):
        msg = f'{cmd} {a:.17g}\n' if cmd != 'Q' else 'Q\n'
        try:
            os.write(self._wfd, msg.encode())
        except BrokenPipeError:
            raise FluidModelError(f'openfoam: interFoam is gone:\n{self._log_tail()}') from None

    def _stop(self):
        if self.proc is None:
            return
        self._dat.write(' '.join(f'{v:.10g}' for v in self._rows[-1]) +
                        f' nan {time.monotonic() - self._wall0:.3f}\n')
        self._report(final=True)
        if self.proc.poll() is None:
            try:
                self._send('Q')
                self.proc.wait(timeout=60)
            except (FluidModelError, subprocess.TimeoutExpired):
                _kill(self.proc)
        for fd in (self._rfd, self._wfd):
            try:
                os.close(fd)
            except OSError:
                pass
        self._dat.close()
        self._log.close()
        if self._finalizer is not None:
            self._finalizer.detach()
        self.proc = None

    def close(self):
        """Stop the solver (cleanly: it ends after the current exchange) and draw the snapshots."""
        self._stop()
        if self in _MADE:
            _MADE.remove(self)
        if self.snapshot_times and not getattr(self, '_drawn', False):
            self._drawn = True
            try:
                plot_snapshots(self, self.run_dir / 'free_surface.png')
            except Exception as err:  # noqa: BLE001 - a picture must not cost the run
                print(f'openfoam: free-surface picture not drawn: {err}', file=sys.stderr)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- the fluid model interface
    def reset(self, displacement=0.0, velocity=0.0):
        displacement, velocity = float(displacement), float(velocity)
        if not (math.isfinite(displacement) and math.isfinite(velocity)):
            raise FluidModelError('openfoam: displacement and velocity must be finite')
        self._stop()
        for d in self.run_dir.iterdir():        # fields written by an earlier run
            if d.is_dir() and d.name not in ('0', '0.orig', 'constant', 'system'):
                try:
                    float(d.name)
                    shutil.rmtree(d)
                except ValueError:
                    pass
        self._initial_fields(displacement, velocity)
        self._start()
        self.time = 0.0                 # caller's time
        self.t_cfd = 0.0                # solver's time (last exchange)
        self._acc_t = 0.0               # caller's time since the last exchange
        self._acc_int = 0.0             # int a dt since the last exchange
        self.acceleration = 0.0
        self._a_cfd = 0.0               # acceleration the solver used in its last interval
        self._snap = [t for t in self.snapshot_times if t > 0]
        self.snapshots = [(0.0, '0')] if len(self._snap) < len(self.snapshot_times) else []
        self._wall0 = time.monotonic()
        self._last_progress = self._wall0
        row = self._recv()
        self._first = row
        self._pe_rest = row[_COLUMNS.index('PE')] - self._pe_offset(displacement)
        self._rows = [row]
        self.history = [row]
        # the solver's pressure at the start time is not yet its solution (it has the initial
        # p_rgh), so the loads at t = 0 are linear theory's for the initial first mode at rest
        self._rel_now = self._rel_initial(displacement)
        self._rel_prev = self._rel_now
        self._truth_now = self._truth_parts(row)

    def _pe_offset(self, displacement):
        """Potential energy of the initial first-mode surface above rest (linear theory)."""
        return 0.5 * self.geo.m1 * self.omega1 ** 2 * displacement ** 2

    def _rel_initial(self, displacement):
        """(Fx, Fz, My) of the first mode held at ``displacement`` (at rest), linear theory for
        the CFD's liquid: k Delta and (H_1 k + m_1 g_z) Delta."""
        geo = self.geo
        k1 = geo.m1 * self.omega1 ** 2
        h1 = geo.h * (1.0 - math.tanh(geo.k1 * geo.h / 2.0) / (geo.k1 * geo.h))
        return np.array((k1 * displacement, 0.0, (h1 * k1 + geo.m1 * self.gz) * displacement))

    def _rel(self, row, a):
        """(Fx, Fz, My) of the CFD less those of its whole fluid moving rigidly under a."""
        geo = self.geo
        m_w = self.case.rho * row[_COLUMNS.index('Vw')]
        m_air = RHO_AIR * row[_COLUMNS.index('Vw')] * (geo.height - geo.h) / geo.h
        fx = row[2] + (m_w + m_air) * a
        fz = row[4] + (m_w + m_air) * self.gz
        my = row[6] + a * (m_w * geo.h / 2.0 + m_air * (geo.h + geo.height) / 2.0)
        return np.array((fx, fz, my))

    def _truth_parts(self, row):
        m1 = self.geo.m1
        return (row[_COLUMNS.index('Sx')] / m1, row[_COLUMNS.index('Px')] / m1)

    def step(self, dt, tank_acceleration):
        dt = float(dt)
        a = float(tank_acceleration)
        if not (math.isfinite(dt) and dt > 0):
            raise FluidModelError(f'dt must be positive and finite, got {dt!r}')
        if not math.isfinite(a):
            raise FluidModelError(f'tank_acceleration must be finite, got {a!r}')
        if self.proc is None:
            raise FluidModelError('openfoam: the solver is stopped (closed); call reset()')
        eps = 1e-9 * self.couple_dt
        remaining = dt
        while remaining > eps:
            piece = min(self.couple_dt - self._acc_t, remaining)
            self._acc_int += a * piece
            self._acc_t += piece
            remaining -= piece
            if self._acc_t >= self.couple_dt - eps:
                self._exchange(self._acc_int / self._acc_t)
        self.time += dt
        self.acceleration = a

    def _exchange(self, a_mean):
        cmd = 'A'
        if self._snap and self.t_cfd >= self._snap[0] - 0.5 * self.couple_dt:
            cmd = 'W'
            self.snapshots.append((self.t_cfd, None))
            self._snap.pop(0)
        self._send(cmd, a_mean)
        row = self._recv()
        if cmd == 'W':
            t_snap = self.snapshots[-1][0]
            self.snapshots[-1] = (t_snap, _time_dir_name(self.run_dir, t_snap))
        self._dat.write(' '.join(f'{v:.10g}' for v in self._rows[-1]) +
                        f' {a_mean:.10g} {time.monotonic() - self._wall0:.3f}\n')
        self._rows = [row]
        self.history.append(row)
        self._a_cfd = a_mean
        self.t_cfd = row[1]
        self._rel_prev, self._rel_now = self._rel_now, self._rel(row, a_mean)
        self._truth_now = self._truth_parts(row)
        self._acc_t = 0.0
        self._acc_int = 0.0
        self._report()

    def _report(self, final=False):
        now = time.monotonic()
        if not self.progress or (not final and now - self._last_progress < self.progress_every_s):
            return
        self._last_progress = now
        wall = now - self._wall0
        t = max(self.t_cfd, 1e-9)
        line = (f'openfoam {self.geo.kind} {self.n_cells} cells: simulated {self.t_cfd:.2f} s, '
                f'wall {wall:.0f} s ({wall / t:.1f} s per simulated s)')
        if self.duration:
            rest = max(self.duration - self.t_cfd, 0.0) * wall / t
            end = datetime.now() + timedelta(seconds=rest)
            line += f', expected end {end:%H:%M:%S} (of {self.duration:.1f} s)'
        print(line, file=sys.stderr, flush=True)
        with open(self.run_dir / 'progress.log', 'a') as f:
            f.write(line + '\n')

    def _rel_at(self):
        tau = self._acc_t
        return self._rel_now + (self._rel_now - self._rel_prev) * (tau / self.couple_dt)

    def force(self):
        """(Fx, Fz, My) of the liquid on the tank at the caller's time (module docstring)."""
        a = self.acceleration
        fx, fz, my = self.scale * self._rel_at()
        return (-self.m_liquid * a + fx, -self.m_liquid * self.g + fz,
                -self.m_liquid * a * self.geo.h / 2.0 + my)

    def displacement_velocity(self):
        d, v = self._truth_now
        return d + v * self._acc_t, v

    def truth(self):
        d, v = self.displacement_velocity()
        case = self.case
        energy = 0.5 * case.k * d * d + 0.5 * case.m_s * v * v
        amplitude = math.sqrt(2.0 * energy / case.k)
        # from the liquid's first moment: every mode of a slice moves liquid along x
        return FluidTruth(displacement=d, velocity=v, amplitude=amplitude,
                          wave_angle=math.atan(self._eta_per_delta * d / self._half_width),
                          energy=energy, amplitude_x_coupled=amplitude)

    # ---- more of the CFD
    def wall_elevation(self):
        """Measured first azimuthal harmonic of the wall wave height (m) at the last exchange."""
        return self.geo.wall_elevation_from(self.history[-1][_COLUMNS.index('Wx')])

    def energy_cfd(self):
        """Kinetic + potential energy of the CFD's fluid above rest (J; per metre in 2-D)."""
        row = self.history[-1]
        return row[_COLUMNS.index('KE')] + row[_COLUMNS.index('PE')] - self._pe_rest

    def history_array(self):
        """Every exchange so far: columns ``_COLUMNS`` (raw CFD values), one row each."""
        return np.array(self.history)

    def relative_force_history(self):
        """t, and Fx of the CFD less the rigid part -m a (raw, per metre in 2-D), per exchange."""
        h = self.history_array()
        return h[:, 1], h[:, 2]

    def describe(self):
        return (f'openfoam {self.geo.kind} {self.geo.cells} ({self.n_cells} cells), '
                f'dt {self.couple_dt / self.substeps * 1e3:.2f} ms, exchange every '
                f'{self.couple_dt * 1e3:.2f} ms, g_z {self.gz:.4f}, load scale {self.scale:.4f}, '
                f'run {self.run_dir}')


def _time_dir_name(run, t):
    best = None
    for d in run.iterdir():
        try:
            v = float(d.name)
        except ValueError:
            continue
        if d.is_dir() and v > 0 and (best is None or abs(v - t) < abs(best[0] - t)):
            best = (v, d.name)
    return best[1] if best else None


def _kill(proc):
    if proc.poll() is None:
        proc.kill()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass


def plot_snapshots(model, path, slab=None):
    """alpha = 0.5 isolines of the written snapshots in the x-z plane (cells within ``slab`` of
    y = 0 for the cylinder), the tank outline, and the wall wave height over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    geo = model.geo
    c = model.centres
    half = geo.width / 2 if geo.kind == 'slice2d' else geo.radius
    if geo.kind == 'slice2d':
        sel = np.ones(len(c), bool)
    else:
        slab = slab or 1.2 * half / max(model.geo.cells[0], 1)     # the rows next to y = 0
        sel = np.abs(c[:, 1]) < slab
    tri = Triangulation(c[sel, 0], c[sel, 2])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={'width_ratios': [1.2, 1]})
    ax.plot([-half, half, half, -half, -half], [geo.height, geo.height, 0, 0, geo.height], 'k-',
            lw=1)
    ax.axhline(geo.h, color='0.7', lw=0.8, ls='--')
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(model.snapshots), 1)))
    for (t, name), col in zip(model.snapshots, colors):
        if not name:
            continue
        alpha = read_scalar_field(model.run_dir / name / 'alpha.water')
        if np.isscalar(alpha):
            continue
        ax.tricontour(tri, alpha[sel], levels=[0.5], colors=[col], linewidths=1.5)
        ax.plot([], [], color=col, label=f't = {t:.2f} s')
    ax.set_aspect('equal')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('z (m)')
    ax.set_title(f'free surface (alpha = 0.5), {geo.kind}')
    ax.legend(fontsize=8, loc='upper right')
    h = model.history_array()
    ax2.plot(h[:, 1], geo.wall_elevation_from(h[:, _COLUMNS.index('Wx')]), 'b-', lw=1)
    ax2.set_xlabel('t (s)')
    ax2.set_ylabel('wall wave height, first harmonic (m)', color='b')
    for t, _ in model.snapshots:
        ax2.axvline(t, color='0.7', lw=0.6)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def make_openfoam(case, **options):
    """Factory of FLUID_MODELS['openfoam']: the 2-D slice at the default resolution. Options as
    OpenFOAMFluid; ``SLOSH_CFD_GEOMETRY`` / ``SLOSH_CFD_RESOLUTION`` in the environment choose
    geometry and resolution for callers that only pass the case (the rig simulator), and
    ``SLOSH_CFD_RUNS`` the directory the run directories go to."""
    options.setdefault('geometry', os.environ.get('SLOSH_CFD_GEOMETRY', 'slice2d'))
    options.setdefault('resolution', os.environ.get('SLOSH_CFD_RESOLUTION', 'default'))
    if os.environ.get('SLOSH_CFD_DURATION'):
        options.setdefault('duration', float(os.environ['SLOSH_CFD_DURATION']))
    if os.environ.get('SLOSH_CFD_SNAPSHOTS'):
        options.setdefault('snapshot_times',
                           tuple(float(v) for v in os.environ['SLOSH_CFD_SNAPSHOTS'].split(',')))
    model = OpenFOAMFluid(case, **options)
    _MADE.append(model)
    return model


_MADE = []      # models made by the factory (closed_loop closes them; the solvers end at exit)

# --- checks against what the project trusts (./bench cfd-check) -----------------------------------

def pulse_run(case, geometry='slice2d', resolution='default', accel=0.2, pulse_s=1.5,
              seconds=6.0, run_dir=None, couple_dt=0.005, snapshot_times=(), progress=True):
    """The paper's pulse test on the CFD: ``accel`` for ``pulse_s``, then free, to ``seconds``;
    solver and case at the nominal geometry (``follow_case_k=False``). Returns a dict of arrays
    per exchange: t, a (over the interval ending at t), Fx (liquid on tank, the case's scale),
    F_rel (raw CFD: Fx_cfd + m_cfd a, per metre in 2-D), displacement, wall (wall elevation),
    and the model's description and timings."""
    model = OpenFOAMFluid(case, geometry, resolution, couple_dt, run_dir=run_dir,
                          follow_case_k=False, snapshot_times=snapshot_times, duration=seconds,
                          progress=progress)
    n = int(round(seconds / couple_dt))
    out = {k: np.zeros(n + 1) for k in ('t', 'a', 'Fx', 'F_rel', 'displacement', 'wall')}
    wall0 = time.monotonic()

    def record(i, a):
        out['t'][i] = model.t_cfd
        out['a'][i] = a
        out['Fx'][i] = model.force()[0]
        out['F_rel'][i] = model._rel_now[0]
        out['displacement'][i] = model.truth().displacement
        out['wall'][i] = model.wall_elevation()

    record(0, 0.0)
    try:
        for i in range(n):
            a = accel if (i + 0.5) * couple_dt < pulse_s else 0.0
            model.step(couple_dt, a)
            record(i + 1, a)
    finally:
        model.close()
    out.update(describe=model.describe(), wall_s=time.monotonic() - wall0, geo=model.geo,
               run_dir=model.run_dir, accel=accel, pulse_s=pulse_s, n_cells=model.n_cells)
    return out


def fit_free_oscillation(t, y, t_from, omega_guess):
    """Damped sine plus offset fitted to y(t) for t >= t_from: (omega, zeta, amplitude at
    t_from, fit curve on those t)."""
    from scipy.optimize import curve_fit
    sel = t >= t_from
    tt, yy = t[sel] - t_from, y[sel]

    def f(x, amp, om, zeta, ph, c):
        wd = om * np.sqrt(max(1 - zeta ** 2, 0))
        return amp * np.exp(-zeta * om * x) * np.cos(wd * x + ph) + c

    amp0 = 0.5 * (yy.max() - yy.min())
    best = None
    for ph0 in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        try:
            p, _ = curve_fit(f, tt, yy, p0=(amp0, omega_guess, 0.005, ph0, float(np.mean(yy))),
                             maxfev=20000)
        except RuntimeError:
            continue
        res = float(np.sum((f(tt, *p) - yy) ** 2))
        if best is None or res < best[0]:
            best = (res, p)
    p = best[1]
    amp, om, zeta = abs(p[0]), abs(p[1]), p[2]
    return om, zeta, amp, (t[sel], f(tt, *p))


def _unit_mass_response(t, a, omega, zeta):
    """F_rel / m_1 = a + omega^2 Delta + 2 zeta omega Delta' of one linear mode under a held
    over each interval ending at t (Delta'' = -omega^2 Delta - 2 zeta omega Delta' - a)."""
    from scipy.signal import cont2discrete, dlsim
    dt = float(t[1] - t[0])
    A = np.array([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]])
    B = np.array([[0.0], [-1.0]])
    C = np.array([[omega ** 2, 2 * zeta * omega]])
    ad, bd, cd, dd, _ = cont2discrete((A, B, C, np.zeros((1, 1))), dt, method='zoh')
    _, y, _ = dlsim((ad, bd, cd, dd, dt), np.append(a[1:], 0.0))
    return a + np.concatenate(([0.0], y[:-1, 0]))


def fit_linear_mode(t, a, f_rel, omega_guess, t_from=0.05):
    """(m_1, omega, zeta) of the linear mode whose relative-motion force best fits f_rel over
    the whole record (pulse and free part; least squares, m_1 solved linearly)."""
    from scipy.optimize import least_squares
    sel = t >= t_from

    def shape(p):
        return _unit_mass_response(t, a, p[0], p[1])[sel]

    def resid(p):
        g = shape(p)
        m = float(g @ f_rel[sel] / (g @ g))
        return m * g - f_rel[sel]

    sol = least_squares(resid, x0=(omega_guess, 0.002), x_scale=(omega_guess, 0.01))
    g = shape(sol.x)
    return float(g @ f_rel[sel] / (g @ g)), float(sol.x[0]), float(sol.x[1])


def design_slosh_force(case, t, a):
    """The paper's design model (eqs. 1-3) under the hexapod acceleration a (held over each
    interval ending at t): slosh force k Delta + c Delta' at t (exact zero-order hold)."""
    from scipy.signal import cont2discrete, dlsim
    dt = float(t[1] - t[0])
    A = np.array([[0.0, 1.0], [-case.k / case.m_s, -case.c / case.m_s]])
    B = np.array([[0.0], [-1.0]])
    C = np.array([[case.k, case.c]])
    ad, bd, cd, dd, _ = cont2discrete((A, B, C, np.zeros((1, 1))), dt, method='zoh')
    # input of the interval (t_{i-1}, t_i] is a[i]; dlsim applies u[i] over (t_i, t_{i+1}]
    _, y, _ = dlsim((ad, bd, cd, dd, dt), np.append(a[1:], 0.0))
    return np.concatenate(([0.0], y[:-1, 0]))


def multimodal_slosh_force(case, t, a, substeps=5):
    """The multimodal model under the same acceleration record: slosh force Fx + (m_L - m_s) a
    at t (its force() is the mean over its last sub-step)."""
    from slosh_sim.fluid_multimodal import make_multimodal
    model = make_multimodal(case)
    model.reset()
    dt = float(t[1] - t[0]) / substeps
    out = np.zeros(len(t))
    for i in range(1, len(t)):
        for _ in range(substeps):
            model.step(dt, a[i])
        out[i] = model.force()[0] + (case.m_liquid - case.m_s) * a[i]
    return out


def _zero_crossings(t, y):
    s = np.sign(y)
    idx = np.flatnonzero(s[:-1] * s[1:] < 0)
    return t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])


def check_frequency_and_mass(run, case, path):
    """First-mode frequency and slosh mass from the free force after a small pulse, against
    Dodge (cylinder) and the rectangular-tank formula (slice). Returns the numbers; draws
    ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    geo = run['geo']
    t, y = run['t'], run['F_rel']
    om_ref = geo.omega1
    om, zeta, amp, (tf, yf) = fit_free_oscillation(t, y, run['pulse_s'] + 0.2, om_ref)
    # the slosh mass from the whole record (during the pulse F_rel = m_1 a cos(omega t)): the
    # free amplitude alone, m_1 a 2 |sin(omega T / 2)|, is ill-conditioned when the pulse lasts
    # about one period (600 l: T = 1.41 s)
    m1_cfd, om_all, zeta_all = fit_linear_mode(t, run['a'], y, om_ref)
    tank = case.tank
    om_cyl = dodge.cylinder_modes(tank.radius, case.fill_height, case.m_liquid, 1, case.g)[0].omega
    res = {'geometry': geo.kind, 'cells': run['n_cells'], 'omega_cfd': om, 'zeta_cfd': zeta,
           'omega_cylinder_dodge': om_cyl, 'omega_ref': om_ref, 'm1_cfd': m1_cfd,
           'm1_ref': geo.m1, 'omega_err': om / om_ref - 1.0, 'm1_err': m1_cfd / geo.m1 - 1.0,
           'omega_whole_fit': om_all, 'zeta_whole_fit': zeta_all}
    ref_name = ('rectangular formula, W = pi R / 1.8412' if geo.kind == 'slice2d'
                else 'Dodge, cylinder')
    unit = 'kg/m' if geo.kind == 'slice2d' else 'kg'
    fig, ax = plt.subplots(figsize=(10, 4.2))
    ax.plot(t, y, 'b-', lw=1, label='CFD: Fx + m a (relative motion)')
    ax.plot(tf, yf, 'r--', lw=1, label='damped-sine fit (free part)')
    ax.axvspan(0, run['pulse_s'], color='0.9', label=f'pulse {run["accel"]} m/s^2')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('N/m' if geo.kind == 'slice2d' else 'N')
    ax.set_title(f'{case.name} {geo.kind} ({run["n_cells"]} cells): omega {om:.4f} rad/s vs '
                 f'{om_ref:.4f} ({ref_name}) {100 * res["omega_err"]:+.2f} %; cylinder (Dodge) '
                 f'{om_cyl:.4f}\nslosh mass (linear mode fitted to the whole record) '
                 f'{m1_cfd:.1f} vs {geo.m1:.1f} {unit} {100 * res["m1_err"]:+.1f} %, zeta: free '
                 f'part {zeta:.4f}, whole record {zeta_all:.4f}', fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return res


def check_against(run, case, reference, label, path, cycles=3):
    """CFD slosh force (Fx + (m_L - m_s) a, the case's scale) against ``reference`` (same
    times): error over the first ``cycles`` periods and over the whole run, relative to the
    CFD's peak, and the shift of the zero crossings per cycle. Draws ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = run['t']
    cfd = run['Fx'] + (case.m_liquid - case.m_s) * run['a']
    peak = float(np.max(np.abs(cfd)))
    T = case.period
    first = t <= cycles * T
    err_first = float(np.max(np.abs(cfd - reference)[first]) / peak)
    err_all = float(np.max(np.abs(cfd - reference)) / peak)
    # each zero crossing of the reference against the nearest one of the CFD (within T/4),
    # in degrees of the first mode: > 0, the CFD lags
    zc_c = _zero_crossings(t, cfd)
    zc_r = _zero_crossings(t, reference)
    times, shift = [], []
    for tr in zc_r:
        if zc_c.size:
            tc = zc_c[np.argmin(np.abs(zc_c - tr))]
            if abs(tc - tr) < T / 4:
                times.append(tr)
                shift.append((tc - tr) / T * 360.0)
    res = {'reference': label, 'err_first_cycles': err_first, 'err_all': err_all,
           'peak': peak, 'phase_deg_at_crossings': shift, 'crossing_times': times}
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True,
                                  gridspec_kw={'height_ratios': [2.2, 1]})
    ax.plot(t, cfd, 'b-', lw=1.2, label=f'CFD ({run["geo"].kind}, {run["n_cells"]} cells)')
    ax.plot(t, reference, 'r--', lw=1.2, label=label)
    ax.axvspan(0, run['pulse_s'], color='0.92')
    ax.axvline(cycles * T, color='k', lw=0.8, ls=':')
    ax.set_ylabel('slosh force (N)')
    ax.set_title(f'{case.name}: pulse {run["accel"]} m/s^2 for {run["pulse_s"]} s, then free. '
                 f'max error / peak: first {cycles} cycles {100 * err_first:.1f} %, '
                 f'whole run {100 * err_all:.1f} %', fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax2.plot(times, shift, 'ko-', ms=3)
    ax2.set_ylabel('CFD lag at zero crossings (deg)', fontsize=8)
    ax2.set_xlabel('t (s)')
    ax2.axvline(cycles * T, color='k', lw=0.8, ls=':')
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return res


def cfd_check(case_name='600L', geometries=('slice2d',), resolution='default', out_dir=None,
              small=0.2, large=1.0, pulse_s=1.5, seconds=6.0):
    """The checks of docs/fluid_cfd.md on each geometry: (1) frequency and slosh mass after a
    small pulse against Dodge / the rectangular formula, (2) the multimodal model against the
    CFD on that small pulse, (3) the paper's pulse test, CFD against the design model over the
    first three cycles, at ``large``. Figures and ``cfd_check.json`` go to ``out_dir``."""
    import json
    from slosh_model.plant_case import load_case
    case = load_case(case_name)
    home = cfd_home()
    if out_dir is None:
        out_dir = _checkout_root(home) / 'runs' / 'cfd' / (
            'check-' + datetime.now().strftime('%Y%m%d-%H%M%S'))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {'case': case_name, 'resolution': resolution}
    for geom in geometries:
        r = {}
        snaps = (0.75, 1.5, 1.5 + case.period / 4, 1.5 + case.period / 2)
        run_s = pulse_run(case, geom, resolution, small, pulse_s, seconds,
                          out_dir / f'{geom}-small')
        r['small_run'] = {'describe': run_s['describe'], 'wall_s': run_s['wall_s'],
                          'simulated_s': seconds}
        r['frequency'] = check_frequency_and_mass(run_s, case, out_dir / f'frequency_{geom}.png')
        mm = multimodal_slosh_force(case, run_s['t'], run_s['a'])
        r['multimodal'] = check_against(run_s, case, mm, 'multimodal model',
                                        out_dir / f'multimodal_vs_cfd_{geom}.png')
        run_l = pulse_run(case, geom, resolution, large, pulse_s, seconds,
                          out_dir / f'{geom}-large', snapshot_times=snaps)
        r['large_run'] = {'describe': run_l['describe'], 'wall_s': run_l['wall_s'],
                          'simulated_s': seconds}
        ref = design_slosh_force(case, run_l['t'], run_l['a'])
        r['design'] = check_against(run_l, case, ref, 'design model (Dodge parameters)',
                                    out_dir / f'pulse_vs_design_{geom}.png')
        mm_l = multimodal_slosh_force(case, run_l['t'], run_l['a'])
        r['multimodal_large'] = check_against(run_l, case, mm_l, 'multimodal model',
                                              out_dir / f'multimodal_vs_cfd_large_{geom}.png')
        results[geom] = r
        f = r['frequency']
        print(f'RESULT cfd_check geometry={geom} cells={f["cells"]} omega_cfd={f["omega_cfd"]:.4f} '
              f'omega_ref={f["omega_ref"]:.4f} omega_err={100 * f["omega_err"]:+.2f}% '
              f'm1_err={100 * f["m1_err"]:+.1f}% zeta_cfd={f["zeta_cfd"]:.4f} '
              f'multimodal_err3={100 * r["multimodal"]["err_first_cycles"]:.1f}% '
              f'design_err3={100 * r["design"]["err_first_cycles"]:.1f}% '
              f'design_err_all={100 * r["design"]["err_all"]:.1f}% '
              f'wall_s={run_s["wall_s"] + run_l["wall_s"]:.0f}', flush=True)
    (out_dir / 'cfd_check.json').write_text(json.dumps(results, indent=1, default=str) + '\n')
    print(f'figures and cfd_check.json in {out_dir}')
    return results


def closed_loop(case_name='600L', controller='fixed_600L', geometry='slice2d',
                resolution='default', compare=('linear', 'multimodal'), amplitude=None,
                out_dir=None):
    """The batch simulator's closed loop (``slosh_sim.batch.simulate``: the rig core with the
    graph's driver and controller cores, no ROS) on the case's simulated truth with this fluid,
    and with the ``compare`` fluids for reference. Prints a RESULT line per fluid."""
    from dataclasses import asdict, replace
    from slosh_model.plant_case import load_case
    from slosh_sim import batch
    case = load_case(case_name)
    loop = batch.LoopConfig()
    if amplitude is not None:
        loop = replace(loop, initial_amplitude=float(amplitude))
    cf = batch.load_controller(controller, 1.0 / loop.control_rate_hz)
    plant = case.truth()
    seconds = loop.settle_s + loop.engage_timeout_s + loop.control_s + 1.0
    env = {'SLOSH_CFD_GEOMETRY': geometry, 'SLOSH_CFD_RESOLUTION': resolution,
           'SLOSH_CFD_DURATION': str(seconds), 'SLOSH_CFD_SNAPSHOTS': '0.0,0.4,2.0,5.0,8.0'}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    results, traces = {}, {}
    try:
        for fluid in ('openfoam',) + tuple(compare):
            t0 = time.monotonic()
            r = batch.simulate(case, plant, cf, fluid, seed=1, loop=loop, record=True)
            wall = time.monotonic() - t0
            run_dir = ''
            while _MADE:
                model = _MADE.pop()
                run_dir = str(model.run_dir)
                model.close()
            results[fluid] = dict(asdict(r), wall_s=wall, run_dir=run_dir)
            traces[fluid] = np.array(r.trace, dtype=float)
            print(f'RESULT closed_loop fluid={fluid} controller={cf.name} case={case_name} '
                  f'engaged={r.engaged} cycles_to_10pct={r.cycles_to_10pct:.3f} '
                  f'max_stroke_m={r.max_stroke:.4f} peak_accel_mps2={r.peak_accel:.3f} '
                  f'amplitude_at_engage_m={r.amplitude_at_engage:.4f} '
                  f'final_amplitude_m={r.final_amplitude:.5f} violations={r.limit_violations} '
                  f'initial_amplitude_m={loop.initial_amplitude:.3f} '
                  f'wall_s={wall:.0f}' + (f' run_dir={run_dir}' if run_dir else ''), flush=True)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if out_dir is not None:
        _plot_closed_loop(traces, results, Path(out_dir) / (
            f'closed_loop_{controller}_{loop.initial_amplitude:.3f}m.png'),
            f'{case_name}, controller {cf.name}, batch closed loop, initial amplitude '
            f'{loop.initial_amplitude} m, CFD {geometry} {resolution}')
    return results


def _plot_closed_loop(traces, results, path, title):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    for fluid, tr in traces.items():
        r = results[fluid]
        lab = f'{fluid}: cycles_to_10pct {r["cycles_to_10pct"]:.2f}'
        axes[0].plot(tr[:, 0], tr[:, 5], lw=1, label=lab)
        axes[1].plot(tr[:, 0], tr[:, 1], lw=0.8, label=fluid)
        axes[2].plot(tr[:, 0], tr[:, 6], lw=0.8, label=fluid)
    engaged = next((tr[np.argmax(tr[:, 7] > 0), 0] for tr in traces.values() if tr[:, 7].any()),
                   None)
    for ax, lab in zip(axes, ('slosh amplitude (m)', 'estimated slosh force (N)',
                              'platform position (m)')):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        if engaged is not None:
            ax.axvline(engaged, color='k', lw=0.7, ls=':')
    axes[0].legend(fontsize=8)
    axes[0].set_title(title, fontsize=9)
    axes[2].set_xlabel('t (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    """``./bench cfd-check``: the checks above (docs/fluid_cfd.md)."""
    import argparse
    p = argparse.ArgumentParser(prog='./bench cfd-check', description=cfd_check.__doc__)
    p.add_argument('--case', default='600L')
    p.add_argument('--geometry', default='slice2d', help='slice2d, cylinder or both')
    p.add_argument('--resolution', default='default', help='coarse, default, fine')
    p.add_argument('--small', type=float, default=0.2, help='small pulse, m/s^2')
    p.add_argument('--large', type=float, default=1.0, help='pulse of the design check, m/s^2')
    p.add_argument('--seconds', type=float, default=6.0, help='simulated s per run')
    p.add_argument('--out', default=None, help='output directory')
    p.add_argument('--closed-loop', metavar='CONTROLLER', default=None,
                   help='instead: the batch closed loop with this controller (e.g. fixed_600L)')
    p.add_argument('--amplitude', type=float, default=None,
                   help='closed loop: initial first-mode displacement, m (default the batch\'s)')
    p.add_argument('--compare', default='linear,multimodal',
                   help='closed loop: reference fluids run the same way')
    args = p.parse_args(argv)
    geoms = ('slice2d', 'cylinder') if args.geometry == 'both' else (args.geometry,)
    ok, why = availability()
    if not ok:
        print(f'cfd-check: {why}', file=sys.stderr)
        return 1
    if args.closed_loop:
        out = Path(args.out or _checkout_root(cfd_home()) / 'runs' / 'cfd')
        out.mkdir(parents=True, exist_ok=True)
        closed_loop(args.case, args.closed_loop, geoms[0], args.resolution,
                    tuple(f for f in args.compare.split(',') if f), args.amplitude, out)
        return 0
    cfd_check(args.case, geoms, args.resolution, args.out, args.small, args.large,
              seconds=args.seconds)
    return 0
