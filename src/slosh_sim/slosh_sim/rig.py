"""The simulated rig: hexapod drive -> tank acceleration -> fluid -> load cells, stepped at 1 kHz.

Pure and deterministic (no sockets, no wall clock): the rig simulator node, the batch simulation
and the tests all drive this core. One ``step()``:

1. the drive (``drive.HexapodDrive``) advances dt and gives the platform's (x, v, a), a held over
   the step;
2. the fluid model (``fluid.make_fluid_model``) advances dt with that acceleration and returns the
   force (Fx, Fz, My) the whole liquid exerts on the tank (about the tank bottom centre);
3. the tank structure (mass ``m_structure`` above the cells, centre of mass at
   ``structure_cg_height``) is a rigid body translating with the platform, so the wrench the
   platform exerts on the tank, about the origin of ``load_cell_frame`` (centre of the
   platform-tank interface; the tank bottom is ``tank_bottom_height`` above it), is

       Fx = m_structure a - Fx_liquid
       Fz = m_structure g - Fz_liquid                     (Fz_liquid includes the water's weight)
       My = m_structure h_cg a - (My_liquid + z_bottom Fx_liquid)

   For the linear model this is the paper's eq. 3: ``Fx = m_r a - k Delta - c Delta'``;
4. the six cell forces follow from ``LoadCellGeometry.forces(wrench)``, plus a per-cell offset
   (drawn once) and white noise, both from a seeded ``numpy.random.Generator`` (one row per
   tick, drawn from the start; the noise is added from ``noise_start_s`` of rig time on).

The simulated plant is ``case.truth()`` (the case's ``truth_deviation`` applied), unless
``truth=False`` is asked (the batch simulation passes its own perturbed plants). The structural
mass of the simulated plant is the one that reproduces its rigid mass:
``m_structure = plant.m_r - (plant.m_liquid - plant.m_s)`` (the case's deviation of m_r lands in
the structure; the water's mass is known from its volume).
"""
from dataclasses import dataclass
import math

import numpy as np

from hexapod_driver.load_cells import LoadCellGeometry
from slosh_sim.drive import DriveLimits, HexapodDrive
from slosh_sim.fluid import FluidTruth, make_fluid_model

RIG_LIMITS = DriveLimits(stroke=0.10, velocity=0.5, acceleration=6.0)   # the bench's hexapod


@dataclass(frozen=True)
class RigConfig:
    fluid_model: str = 'linear'
    dt: float = 0.001                      # s, rig step (1 kHz)
    seed: int = 0
    noise: float = 0.5                     # N, standard deviation of each cell's white noise
    noise_start_s: float = 0.0             # s, rig time from which the noise is on (drawn from
                                           # the start all the same: the stream is per tick)
    cell_offset: float = 2.0               # N, standard deviation of the per-cell offsets
    cell_offsets: tuple = None             # N, explicit offsets (overrides cell_offset)
    structure_cg_height: float = 0.5       # m, tank structure's centre of mass above the cells
    tank_bottom_height: float = 0.0        # m, tank inner bottom above the load-cell frame
    initial_amplitude: float = 0.0         # m, first-mode slosh displacement at start (at rest)
    limits: DriveLimits = RIG_LIMITS
    brake_timeout_s: float = 0.1
    tracking_hz: float = 25.0
    geometry_path: str = None              # load-cell geometry YAML (None: hexapod_driver's)

    def __post_init__(self):
        for name in ('dt',):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'rig {name} must be positive and finite, got {value!r}')
        for name in ('noise', 'cell_offset', 'noise_start_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'rig {name} must be non-negative and finite, got {value!r}')
        for name in ('structure_cg_height', 'tank_bottom_height', 'initial_amplitude'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f'rig {name} must be finite, got {value!r}')


@dataclass(slots=True)
class RigSample:
    """One rig step: what the rig's sensors give and the simulator's ground truth (a snapshot;
    not frozen only because frozen dataclasses cost 4x more to build at 1 kHz)."""
    time: float                 # s, rig clock at the end of the step
    position: float             # m, platform
    velocity: float             # m/s
    acceleration: float         # m/s^2, held over the step
    wrench: tuple               # (Fx, Fy, Fz, Mx, My, Mz) platform on tank, noise free
    cells: tuple                # six measured cell forces (N, tension positive): offset + noise
    cells_true: tuple           # six noise- and offset-free cell forces
    fluid: FluidTruth           # slosh ground truth
    drive_limited: bool         # a drive limit acted in this step
    drive_faulted: bool         # setpoints stopped: the drive braked to rest

    @property
    def force_x(self):
        return self.wrench[0]


class Rig:
    def __init__(self, case, config=RigConfig(), truth=True, geometry=None):
        self.config = config
        self.case = case
        self.plant = case.truth() if truth else case
        plant = self.plant
        self.m_structure = plant.m_r - (plant.m_liquid - plant.m_s)
        if self.m_structure <= 0:
            raise ValueError(f'plant {plant.name}: rigid mass {plant.m_r:.1f} kg leaves no '
                             f'structural mass')
        self.g = plant.g
        self.geometry = (geometry if geometry is not None
                         else LoadCellGeometry.load(config.geometry_path))
        self.fluid = make_fluid_model(config.fluid_model, plant)
        self.drive = HexapodDrive(delay_s=plant.rig.drive_delay_s,
                                  bandwidth_hz=plant.rig.drive_bandwidth_hz, limits=config.limits,
                                  tracking_hz=config.tracking_hz,
                                  brake_timeout_s=config.brake_timeout_s)
        self.rng = np.random.default_rng(config.seed)
        if config.cell_offsets is not None:
            offsets = np.asarray(config.cell_offsets, dtype=float)
            if offsets.shape != (6,) or not np.all(np.isfinite(offsets)):
                raise ValueError(f'cell_offsets must be six finite numbers, '
                                 f'got {config.cell_offsets!r}')
        else:
            offsets = self.rng.normal(0.0, config.cell_offset, 6)
        self.cell_offsets = offsets
        # cell forces per unit Fx, Fz, My (the only non-zero wrench components): columns of
        # the geometry's inverse calibration, from its own solver, once
        unit = self.geometry.forces(np.eye(6))
        self._per_wrench = tuple(zip(*(tuple(float(v) for v in unit[i]) for i in (0, 2, 4))))
        self._offsets = tuple(float(v) for v in offsets)
        self._noise_block = np.zeros((0, 6))
        self._noise_index = 0
        self.reset()

    def reset(self, initial_amplitude=None):
        amp = (self.config.initial_amplitude if initial_amplitude is None
               else float(initial_amplitude))
        self.drive.reset(0.0)
        self.fluid.reset(displacement=amp, velocity=0.0)
        self.steps = 0
        self.sample = self._measure()

    @property
    def time(self):
        return self.steps * self.config.dt

    def setpoint(self, position, velocity, acceleration, at=None, stamp=None, sequence=None):
        """A setpoint received now (or at rig time ``at``), valid at rig time ``stamp`` (None: its
        arrival), with the sender's ``sequence`` number; see ``HexapodDrive.command``."""
        return self.drive.command(position, velocity, acceleration, at=at, stamp=stamp,
                                  sequence=sequence)

    def step(self):
        dt = self.config.dt
        _, _, a = self.drive.step(dt)
        self.fluid.step(dt, a)
        self.steps += 1
        self.drive.time = self.steps * dt     # keep the drive clock on the rig's integer grid
        self.sample = self._measure()
        return self.sample

    def wrench(self, acceleration, fluid_force):
        """Platform-on-tank wrench about the load-cell frame origin (module docstring)."""
        fx_l, fz_l, my_l = fluid_force
        cfg = self.config
        m = self.m_structure
        fx = m * acceleration - fx_l
        fz = m * self.g - fz_l
        my = m * cfg.structure_cg_height * acceleration - (my_l + cfg.tank_bottom_height * fx_l)
        return (fx, 0.0, fz, 0.0, my, 0.0)

    def _noise(self):
        """Six white-noise samples; drawn from the seeded generator in blocks of 1000 rows
        (the same sequence as row-by-row draws)."""
        if self._noise_index >= len(self._noise_block):
            self._noise_block = self.rng.normal(0.0, self.config.noise, (1000, 6))
            self._noise_index = 0
        row = self._noise_block[self._noise_index]
        self._noise_index += 1
        return row.tolist()

    def _measure(self):
        drive = self.drive
        w = self.wrench(drive.acceleration, self.fluid.force())
        fx, fz, my = w[0], w[2], w[4]
        cells_true = tuple(px * fx + pz * fz + pm * my for px, pz, pm in self._per_wrench)
        if self.config.noise > 0:
            noise = self._noise()
            if self.steps * self.config.dt < self.config.noise_start_s - 1e-9:
                noise = (0.0,) * 6
            cells = tuple(c + o + n for c, o, n in zip(cells_true, self._offsets, noise))
        else:
            cells = tuple(c + o for c, o in zip(cells_true, self._offsets))
        return RigSample(time=self.time, position=drive.position, velocity=drive.velocity,
                         acceleration=drive.acceleration, wrench=w, cells=cells,
                         cells_true=cells_true, fluid=self.fluid.truth(),
                         drive_limited=drive.limited, drive_faulted=drive.faulted)

    @property
    def total_weight(self):
        return (self.m_structure + self.plant.m_liquid) * self.g
