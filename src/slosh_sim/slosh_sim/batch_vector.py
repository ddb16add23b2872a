"""Vectorised closed-loop batch simulation: many plants at once, arrays over the plants.

The same closed loop as ``slosh_sim.batch.simulate`` (rig 1 kHz -> load cells -> block average
and 6x6 wrench -> estimator -> engage logic -> controller file's discretisation -> command
bridge (sum of sources, NL block, stroke-safe envelope) -> after the loop latency the rig drive
-> tank + fluid; the stroke loop answers every applied setpoint), with every core's arithmetic
written as a loop over the runs and compiled (``batch_kernels``: one call per control period
for the drive, each fluid group, the rig side and the control side). Each run has its own plant
(k, m_r, modes, drive delay), noise seed, initial slosh, arm instant and end; the design side
(estimator, stroke loop, controller) is the same for all. ``simulate_many`` returns one
``batch.RunResult`` per run, equal to ``batch.simulate`` on that run up to round-off.

Fluids: ``linear`` and ``two_mode`` (exact ZOH per mode, per plant coefficients as
``fluid.LinearModes``), ``pendulum`` (RK4) and ``multimodal`` in a cylinder (AB2, per run
restoring term and damping) are compiled; any other registered model is stepped per run (one
scalar model each, in a loop; the rest of the loop stays compiled).

Scope (checked, else ValueError): the controller starts cold with a state that can cancel the
feed-through (the node's default; the file may add a gain ramp) or tracks with a ramp; inputs
are always valid (the batch has no faults); setpoints arrive every control period, so the
drive's watchdog never acts.

A run may also play an excitation as the graph's sequencer does (``Schedule.excitation``: the
profile's value at the sequencer's ticks, held by the bridge as its excitation source) and
engage immediately instead of at a force maximum (``Schedule.engage_mode``).
"""
from dataclasses import dataclass, replace
from collections import deque
from concurrent.futures import ThreadPoolExecutor
import math
import time as _time

import numpy as np
from scipy.linalg import expm

from hexapod_driver.command_shaper import (LIMIT_ACCELERATION, LIMIT_JERK, LIMIT_STROKE,
                                           LIMIT_VELOCITY, ShaperParameters, _POSITION_MARGIN,
                                           CommandShaper)
from hexapod_driver.load_cell_pipeline import block_size_for
from hexapod_driver.load_cells import LoadCellGeometry, default_geometry
from slosh_controller.engage_logic import EngageLogic, MODE_AT_MAXIMUM, MODE_IMMEDIATE
from slosh_controller.estimator import SloshEstimator
from slosh_controller.linear_controller import LinearController
from slosh_controller.stroke_loop import StrokeLoop
from slosh_model.metrics import AMPLITUDE_METRICS as METRICS, interpolated_crossing
from slosh_sim.batch import _STAMP_TOLERANCE, LoopConfig, RunResult
from slosh_sim.batch_kernels import (control_period, drive_block, linear_block, multimodal_block,
                                   multimodal_init, pendulum_block, rig_block, violations)
from slosh_sim.drive import HexapodDrive
from slosh_sim.fluid import LinearModes, Pendulum, make_fluid_model
from slosh_sim.rig import RigConfig

__all__ = ['Schedule', 'ExcitationSource', 'simulate_many', 'VECTOR_FLUIDS']

VECTOR_FLUIDS = ('linear', 'two_mode', 'pendulum', 'multimodal')   # others: per plant
_EPS_T = 1e-9


class ExcitationSource:
    """The sequencer's excitation command on the rig clock: ticks at ``start + k / rate_hz``;
    a tick at elapsed time e sends ``excitation.acceleration(e)`` while e < duration, the first
    tick after it 0.0. ``__call__(t)`` gives the bridge's latest (command, tick time) at t, or
    None before the first tick."""

    def __init__(self, excitation, start=0.0, rate_hz=100.0):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f'excitation rate must be positive, got {rate_hz!r}')
        self.excitation = excitation
        self.start = float(start)
        self.rate_hz = float(rate_hz)

    def tick(self, t):
        """Index of the newest tick at time t (-1 before the first)."""
        return math.floor((t - self.start) * self.rate_hz + 1e-9)

    def __call__(self, t):
        k = self.tick(t)
        if k < 0:
            return None
        elapsed = k / self.rate_hz
        ex = self.excitation
        value = ex.acceleration(elapsed) if elapsed < ex.duration else 0.0
        return value, self.start + elapsed

    @property
    def end(self):
        """Rig time of the tick that ends the excitation (the free motion starts)."""
        return self.start + math.ceil(self.excitation.duration * self.rate_hz - 1e-9) / self.rate_hz


@dataclass(frozen=True)
class Schedule:
    """What a run does, on the rig clock. Scalars apply to every run, sequences give one value
    per run. Default: ``batch.simulate``'s run (initial slosh, armed at ``settle_s``, engage at
    the next force maximum)."""
    initial_amplitude: object = None    # m, first-mode slosh at start (None: the loop's)
    arm_time: object = None             # s, engage logic armed (None: loop.settle_s)
    engage_mode: str = MODE_AT_MAXIMUM  # or MODE_IMMEDIATE
    excitation: object = None           # ExcitationSource or None
    excitation_scale: object = None     # factor on the excitation's command per run (None: 1)
    tare_samples: int = 0               # force-sensor tare over the first samples (0: none)


def _per_run(value, n, default, name='value'):
    if value is None:
        value = default
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: need numbers, got {value!r:.80}') from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f'{name}: need one value per run ({n}), got shape {arr.shape}')
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f'{name}: not finite for {bad.size} of {n} runs (run {bad[0]}: '
                         f'{arr[bad[0]]!r})')
    return arr


# --- fluids -----------------------------------------------------------------------------------

class _LinearVec:
    def __init__(self, plants, n_modes, dt, amp, metric):
        models = [LinearModes(p, n_modes) for p in plants]
        n = len(plants)
        # per run and mode: the ZOH coefficients (the matrices of LinearModes._discretisation,
        # one batched expm) and the force parameters
        self.phi = np.zeros((n, n_modes, 6))
        for i in range(n_modes):
            aug = np.zeros((n, 3, 3))
            for j, m in enumerate(models):
                md = m.modes[i]
                aug[j] = np.array([[0.0, 1.0, 0.0], [-md.k / md.mass, -md.c / md.mass, -1.0],
                                   [0.0, 0.0, 0.0]]) * dt
            self.phi[:, i] = expm(aug)[:, :2, :].reshape(n, 6)
        self.par = np.array([[m._params[i] for i in range(n_modes)] for m in models], dtype=float)
        f = lambda name: np.array([getattr(m, name) for m in models], dtype=float)  # noqa: E731
        self.consts = (f('m_rigid'), f('h_rigid'), f('m_liquid'), f('g'),
                       np.array([p.k for p in plants], dtype=float))
        self.d = np.zeros((n, n_modes))
        self.v = np.zeros((n, n_modes))
        self.d[:, 0] = amp
        self.n_part = 1 if metric == 'first_mode' else n_modes    # every mode has an x force

    def block(self, acc, live, runs, out):
        linear_block(acc, live, runs, self.phi, self.par, *self.consts, self.d, self.v,
                     self.n_part, out)


class _PendulumVec:
    def __init__(self, plants, amp, dt):
        models = [Pendulum(p) for p in plants]
        for m, a in zip(models, amp):
            m.reset(displacement=float(a))
        if any(m.substeps != 1 for m in models):
            raise ValueError('vector pendulum: one RK4 step per rig step only')
        self.par = np.array([[m.g, m.m, m.length, m.height, m.damping, m.m_rigid, m.h_rigid,
                              p.k] for m, p in zip(models, plants)], dtype=float)
        self.theta = np.array([m.theta for m in models], dtype=float)
        self.omega = np.array([m.omega for m in models], dtype=float)
        self.dt = dt

    def block(self, acc, live, runs, out):
        pendulum_block(acc, live, runs, self.dt, self.par, self.theta, self.omega, out)


class _MultimodalVec:
    """``fluid_multimodal`` (Adams-Bashforth 2, the default integrator) over a vector of runs:
    the coefficient matrices are the geometry's (one tank for all runs, one scalar model builds
    them); the restoring term (the plant's k through the wave gravity), the modal damping and
    the reference k are per run, scaled from that model's."""

    def __init__(self, plants, amp, dt, metric):
        geo = {(p.tank.radius, p.tank.height, p.fill_height, p.rho, p.g) for p in plants}
        if len(geo) != 1:
            raise ValueError('vector multimodal: the runs need one tank geometry')
        ref = make_fluid_model('multimodal', plants[0])
        if ref.integrator != 'ab2':
            raise ValueError('vector multimodal: AB2 integrator only')
        # the plant's k enters as the wave gravity g_wave = g k / k_geometry (potential term
        # gN ~ g_wave, frequencies ~ sqrt(g_wave)); damping 2 zeta sqrt(omega_1 omega_i)
        n = len(plants)
        ratio = np.array([p.k for p in plants]) / plants[0].k
        zr = np.array([p.zeta for p in plants]) / plants[0].zeta
        gN = np.ascontiguousarray(ref._gN[None, :] * ratio[:, None])
        damp = np.ascontiguousarray(ref._damp[None, :] * (zr * np.sqrt(ratio))[:, None])
        y0 = {}
        for a in set(float(x) for x in amp):
            ref.reset(displacement=a, velocity=0.0)
            y0[a] = ref.y.copy()
        self.y = np.array([y0[float(a)] for a in amp])
        nm = ref._nm
        self.coef = (multimodal_coefficients(ref._M, ref._Qn, nm),
                     np.ascontiguousarray(ref._mlam, dtype=float), gN, damp)
        self.consts = (np.ascontiguousarray(ref._LN), np.ascontiguousarray(ref._G01),
                       float(ref.m_liquid), float(ref.depth))
        self.g = float(ref.g)
        self.k_ref = np.array([p.k for p in plants], dtype=float)
        self.nm = nm
        # the modes of the partial amplitude: the first, or every mode with a horizontal force
        self.part = np.eye(nm)[0] if metric == 'first_mode' else ref.x_coupled
        self.dt = dt
        self.started = np.zeros(n, dtype=bool)
        self.ar = np.empty((n, nm))
        self.d = np.empty((n, 2, 2 * nm))
        self.d_prev = np.empty_like(self.d)
        self.mom = np.empty((n, 5))
        multimodal_init(self.y, *self.coef, *self.consts, nm, self.ar, self.d, self.mom)

    def block(self, acc, live, runs, out):
        bad = multimodal_block(acc, live, runs, self.dt, self.y, self.d, self.d_prev, self.started,
                               *self.coef, *self.consts, self.g, self.k_ref, self.nm, self.ar,
                               self.mom, self.part, out)
        if bad >= 0:
            raise ValueError('multimodal state became non-finite (amplitude far outside the '
                             'model range)')


def multimodal_coefficients(M, Qn, nm, tol=1e-12):
    """The multimodal model's coefficient products as sparse entries over the runs' products
    of distinct pairs (beta_i beta_j and R_i R_j, i <= j, are symmetric; the two columns of a
    pair add up): J, A = M [beta, beta (x) beta, 1] and the dynamic term
    [R (x) R, R (x) R (x) beta] Qn = y1 [Q1 | Q2] contracted with beta. Entries below ``tol``
    of the largest are the quadrature's round-off of coefficients that vanish by symmetry
    (1e-17 against 1e-5 for the smallest real one) and are left out. Returns the tuple
    ``batch_kernels.multimodal_block`` takes."""
    def fold(mat, first):          # columns [first block | pair block (nm x nm) | rest]
        cols = [mat[:, :first]]
        for i in range(nm):
            for j in range(i, nm):
                c = mat[:, first + i * nm + j].copy()
                if j != i:
                    c += mat[:, first + j * nm + i]
                cols.append(c[:, None])
        cols.append(mat[:, first + nm * nm:])
        return np.hstack(cols)

    def entries(mat):
        mat = np.where(np.abs(mat) > tol * np.abs(mat).max(), mat, 0.0)
        r, c = np.nonzero(mat)                      # row-major: by r, then c
        return r.astype(np.int64), c.astype(np.int64), mat[r, c].astype(float)

    mf = fold(np.asarray(M, dtype=float), nm)       # rows: J (nm^2), A (nm^2)
    q2 = Qn[nm * nm:].reshape(nm * nm, nm, nm)      # [a, j, k]
    qcat = np.hstack((Qn[:nm * nm], q2.reshape(nm * nm, nm * nm)))     # (pair a, out)
    qf = fold(np.ascontiguousarray(qcat.T), 0)      # (out, pair)
    return (*entries(mf), *entries(qf), mf.shape[0], qf.shape[0])


class _PerPlant:
    """Fallback: one scalar fluid model per run, stepped in a loop."""

    def __init__(self, name, plants, amp, dt, metric):
        if metric == 'first_mode':
            raise ValueError(f"fluid {name}: the batch has no first-mode amplitude of it (its "
                             f"truth gives the energy and the x-coupled ones)")
        self.models = [make_fluid_model(name, p) for p in plants]
        for m, a in zip(self.models, amp):
            m.reset(displacement=float(a), velocity=0.0)
        self.dt = dt

    def block(self, acc, live, runs, out):
        for m, i in zip(self.models, runs):
            if not live[i]:
                continue
            for k in range(acc.shape[0]):
                m.step(self.dt, float(acc[k, i]))
                out[:3, k, i] = m.force()
                truth = m.truth()
                out[3, k, i] = truth.amplitude
                out[4, k, i] = truth.amplitude_x_coupled


def _make_fluid(name, plants, dt, amp, metric):
    """The vector model of fluid ``name`` for these runs: ``block(acc, live, runs, out)``
    advances its live runs by the steps of ``acc`` (steps x all runs), loads and amplitudes into
    ``out`` (5 x steps x all runs: Fx, Fz, My, the energy amplitude, the partial one of
    ``metric``: the first mode's, or that of the modes with a horizontal force); ``runs``: the
    indices of its runs among all."""
    if name in ('linear', 'two_mode'):
        return _LinearVec(plants, 1 if name == 'linear' else 2, dt, amp, metric)
    if name == 'pendulum':
        return _PendulumVec(plants, amp, dt)
    if name == 'multimodal' and all(p.tank.kind == 'cylinder' for p in plants):
        return _MultimodalVec(plants, amp, dt, metric)
    return _PerPlant(name, plants, amp, dt, metric)


# --- bridge -----------------------------------------------------------------------------------

class _ShaperVec:
    """``CommandShaper`` in MODE_RUN over a vector of runs (the batch never stops the bridge):
    its state and limit counters; ``batch_kernels.control_period`` steps it
    (``batch_kernels.shaper_step``)."""

    def __init__(self, params, n):
        self.p = params
        ref = CommandShaper(params)
        self.max_brake_steps = ref._max_brake_steps
        self.par = np.array([params.dt, params.stroke, params.velocity, params.acceleration,
                             params.max_delta, _POSITION_MARGIN])
        self.x = np.full(n, ref.x)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        self.counts = np.zeros((n, 4), dtype=np.int64)
        self.limit_counts = {b: self.counts[:, i] for i, b in
                             enumerate((LIMIT_ACCELERATION, LIMIT_JERK, LIMIT_VELOCITY,
                                        LIMIT_STROKE))}

    def violation(self, x, v, a, margin=_POSITION_MARGIN):
        """``CommandShaper.violation`` for arrays of states."""
        p = self.p
        out = np.zeros(len(x), dtype=np.int64)
        violations(np.asarray(x, dtype=float), np.asarray(v, dtype=float),
                   np.asarray(a, dtype=float), p.stroke - margin, p.velocity, p.dt, p.max_delta,
                   p.acceleration, self.max_brake_steps, out)
        return out


# --- drive ------------------------------------------------------------------------------------

class _DriveVec:
    """``HexapodDrive`` for setpoints that arrive without stamps at the same rig steps for every
    run (the batch's case), each run with its own delay (``batch_kernels.drive_block``)."""

    def __init__(self, plants, limits, tracking_hz, dt, ring=256):
        n = len(plants)
        bw = {p.rig.drive_bandwidth_hz for p in plants}
        if len(bw) != 1:
            raise ValueError('vector drive: one drive bandwidth for all runs')
        ref = HexapodDrive(bandwidth_hz=bw.pop(), limits=limits, tracking_hz=tracking_hz)
        (p00, _, _, p03, p04, p05), (p11, _, _, p14, p15), (p22, _, _, p25) = \
            ref._transition(dt)
        self.phi = np.array([p00, p03, p04, p05, p11, p14, p15, p22, p25], dtype=float)
        self.w = float(ref.w_track)
        self.lim = np.array([limits.stroke, limits.velocity, limits.acceleration], dtype=float)
        self.dt = dt
        self.delay = np.array([p.rig.drive_delay_s for p in plants], dtype=float)
        self.ring = ring
        self.spx, self.spv, self.spa = (np.zeros((ring, n)) for _ in range(3))   # setpoints
        self.sp_time = np.zeros(ring)          # arrival times (common to all runs)
        self.count = 0                         # setpoints received
        self.active = np.full(n, -1, dtype=np.int64)   # active setpoint (-1: start hold)
        self.t0 = np.zeros(n)
        self.sp = np.zeros((n, 3))             # its x, v, a
        self.ref = np.zeros((n, 3))            # the reference filter
        self.state = np.zeros((n, 3))          # x, v, a

    @property
    def x(self):
        return self.state[:, 0]

    def command(self, arrival, x, v, a, live):
        """One setpoint of each run (arrays), arriving at rig time ``arrival`` (common); it acts
        from ``arrival`` + the run's delay. ``live``: the runs still stepped."""
        i = self.count % self.ring
        if live.any() and self.count - self.active[live].min() >= self.ring - 1:
            raise RuntimeError('vector drive: setpoint ring overflow (delay too long)')
        self.sp_time[i] = arrival
        self.spx[i], self.spv[i], self.spa[i] = x, v, a
        self.count += 1

    def block(self, step0, live, xs, acs):
        """Rig steps ``step0 ..`` (one per row of ``xs``, ``acs``: position and acceleration
        after each) of the live runs."""
        drive_block(step0, self.dt, live, self.phi, self.w, self.lim, self.delay, self.sp_time,
                    self.spx, self.spv, self.spa, self.count, self.active, self.t0, self.sp,
                    self.ref, self.state, xs, acs)


# --- the loop ---------------------------------------------------------------------------------

def _check_controller(ctl):
    if ctl.stroke_schedule:
        raise ValueError('vector batch: the stroke schedule (schedule kind stroke) is not in '
                         'the compiled kernels; simulate such a file with slosh_sim.batch')
    if ctl.state_init == 'track' and ctl.engage_ramp_s > 0:
        return            # tracking with its ramp (a split engage, if any, needs both)
    if ctl.state_init != 'zero' or not ctl._can_cancel:
        raise ValueError('vector batch: the controller must run cold-started with a state that '
                         'cancels its feed-through (the batch defaults; a gain ramp may follow), '
                         'or track with a ramp (a file that says so)')


def simulate_many(case, plants, controller, fluid_model='linear', seeds=None, loop=LoopConfig(),
                  rig_config=None, schedule=Schedule(), record=False, metric='energy', workers=1):
    """One closed-loop run per plant of ``plants`` (PlantCases; the rig simulates each as is),
    all at once; ``fluid_model``: a name, or one name per run (runs of several fluids share
    the loop). ``case``: the nominal design case; ``controller``: a ControllerFile; ``seeds``:
    one rig seed per run (default 0); ``schedule``: see :class:`Schedule`. ``record``: keep
    each run's amplitude and platform position (``result.trace_t``, ``.trace_amp``, ``.trace_x``,
    every control period). Returns a list of ``batch.RunResult`` (``.speed`` on the first:
    simulated seconds per wall second of the time stepping, all runs together; ``.cpu_speed``:
    per CPU second of the stepping threads, which a loaded machine does not change as much;
    ``.startup_s``: wall seconds before the stepping, the models' set-up and loading (or, after
    an install, compiling) the compiled kernels). ``metric``: the amplitude of cycles_to_10pct
    (``slosh_model.metrics.AMPLITUDE_METRICS``): ``'energy'`` (all modes, energy-equivalent),
    ``'first_mode'`` (the first mode's alone) or ``'x_coupled'`` (the modes with a horizontal
    force); with the last two each result also carries ``higher_mode_amplitude_at_engage`` and
    ``higher_mode_amplitude_final``, the rest of the energy as an amplitude. ``workers``:
    threads that share the runs (every ``workers``-th run each; the runs are independent, so
    the results are the same; the compiled kernels run without the interpreter lock, so the
    threads use as many cores); 1 when recording."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f'workers must be an integer >= 1, got {workers!r}')
    plants = list(plants)
    n = len(plants)
    args = dict(case=case, controller=controller, loop=loop, rig_config=rig_config,
                record=record, metric=metric)
    if workers == 1 or record or n < 2 * workers:
        results, timing = _simulate(plants=plants, fluid_model=fluid_model, seeds=seeds,
                                    schedule=schedule, **args)
        _set_speed(results, [timing], timing['step_wall'])
        return results
    wall0 = _time.perf_counter()
    names = [fluid_model] * n if isinstance(fluid_model, str) else list(fluid_model)
    seeds = [0] * n if seeds is None else list(seeds)
    if len(names) != n or len(seeds) != n:
        raise ValueError(f'simulate_many: {len(names)} fluid models and {len(seeds)} seeds for '
                         f'{n} plants')
    per_run = {f: (None if getattr(schedule, f) is None else
                   _per_run(getattr(schedule, f), n, 0.0, f.replace('_', ' ')))
               for f in ('initial_amplitude', 'arm_time', 'excitation_scale')}

    def part(idx):
        sch = replace(schedule, **{f: (None if v is None else v[idx]) for f, v in
                                   per_run.items()})
        return dict(plants=[plants[i] for i in idx], fluid_model=[names[i] for i in idx],
                    seeds=[seeds[i] for i in idx], schedule=sch, **args)

    # load (or compile) the kernels once, on one short run of each fluid, before the threads
    warm = part(np.array(sorted({nm: i for i, nm in reversed(list(enumerate(names)))}.values())))
    warm['loop'] = replace(loop, control_s=5.0 / loop.control_rate_hz)
    _simulate(**warm)
    t_warm = _time.perf_counter()
    parts = [np.arange(w, n, workers) for w in range(workers)]
    with ThreadPoolExecutor(workers - 1) as pool:
        futures = [pool.submit(_simulate, **part(idx)) for idx in parts[1:]]
        out = [_simulate(**part(parts[0]))] + [f.result() for f in futures]
    results = [None] * n
    for idx, (res, _) in zip(parts, out):
        for i, r in zip(idx, res):
            results[i] = r
    startup = (t_warm - wall0) + max(t['startup_wall'] for _, t in out)
    _set_speed(results, [t for _, t in out], _time.perf_counter() - wall0 - startup,
               startup)
    return results


def _set_speed(results, timings, step_wall, startup=None):
    sim = sum(t['sim'] for t in timings)
    cpu = sum(t['step_cpu'] for t in timings)
    results[0].speed = sim / step_wall if step_wall > 0 else math.inf
    results[0].cpu_speed = sim / cpu if cpu > 0 else math.inf
    results[0].startup_s = timings[0]['startup_wall'] if startup is None else startup


def _simulate(case, plants, controller, fluid_model, seeds, loop, rig_config, schedule, record,
              metric):
    """:func:`simulate_many` in this process; returns (results, timing)."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}")
    wall0 = _time.perf_counter()
    plants = list(plants)
    n = len(plants)
    if n < 1:
        raise ValueError('simulate_many: no plant')
    seeds = [0] * n if seeds is None else [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f'simulate_many: {len(seeds)} seeds for {n} plants')
    if schedule.engage_mode not in (MODE_AT_MAXIMUM, MODE_IMMEDIATE):
        raise ValueError(f'engage mode {schedule.engage_mode!r}')
    amp0 = _per_run(schedule.initial_amplitude, n, loop.initial_amplitude, 'initial amplitude')
    arm_time = _per_run(schedule.arm_time, n, loop.settle_s, 'arm time')
    dt_ctl = 1.0 / loop.control_rate_hz
    cfg = replace(rig_config or RigConfig(), fluid_model=fluid_model)
    geometry = default_geometry() if cfg.geometry_path is None else \
        LoadCellGeometry.load(cfg.geometry_path)
    dt = cfg.dt
    block = block_size_for(1.0 / dt, loop.control_rate_hz)
    latency_steps = max(0, int(round(loop.loop_latency_s / dt)))
    if latency_steps >= block:
        raise ValueError('vector batch: loop latency must be shorter than a control period')
    if loop.lowpass_cutoff_hz:
        raise ValueError('vector batch: no force-sensor low-pass')
    if cfg.brake_timeout_s <= block * dt:
        raise ValueError('vector batch: the drive watchdog would act between setpoints')

    # rig: structure, cell map, offsets and noise per run
    m_struct = np.array([p.m_r - (p.m_liquid - p.m_s) for p in plants])
    if np.any(m_struct <= 0):
        raise ValueError('a plant leaves no structural mass')
    g = np.array([p.g for p in plants])
    unit = geometry.forces(np.eye(6))
    px, pz, pm = unit[0], unit[2], unit[4]            # cell forces per unit Fx, Fz, My
    rngs = [np.random.default_rng(s) for s in seeds]
    if cfg.cell_offsets is not None:
        offsets = np.tile(np.asarray(cfg.cell_offsets, dtype=float), (n, 1))
    else:
        offsets = np.array([r.normal(0.0, cfg.cell_offset, 6) for r in rngs])
    wx = geometry.matrix[0]                            # Fx row of the calibration
    # only Fx of the wrench is used: the cells' block average and the 6x6 matrix are linear,
    # so each sample's contribution to Fx is summed instead of the six cells
    cx_fx, cx_fz, cx_my = px @ wx, pz @ wx, pm @ wx
    off_x = offsets @ wx
    noisy = cfg.noise > 0

    def noise_chunk():      # each run's next 1000 samples of cell noise, as the rig draws them
        return np.stack([r.normal(0.0, cfg.noise, (1000, 6)) @ wx for r in rngs], axis=1)
    noise_x = np.zeros((0, n))
    noise_index = 0
    if noisy:          # the rig's first sample (at reset) used row 0 of the first block
        noise_x = noise_chunk()
        noise_index = 1

    # fluid: one model name for all runs, or one per run (grouped, one vector model a group)
    names = [fluid_model] * n if isinstance(fluid_model, str) else list(fluid_model)
    if len(names) != n:
        raise ValueError(f'simulate_many: {len(names)} fluid models for {n} plants')
    cfg = replace(cfg, fluid_model=names[0])
    groups = {}
    for i, name in enumerate(names):
        groups.setdefault(name, []).append(i)
    fluids = [(np.array(idx, dtype=np.int64), _make_fluid(name, [plants[i] for i in idx], dt,
                                                          amp0[idx], metric))
              for name, idx in groups.items()]
    drive = _DriveVec(plants, cfg.limits, cfg.tracking_hz, dt)

    # design side: the real cores give the coefficients
    est = SloshEstimator.from_case(case, dt_ctl)
    model = est.model
    n_est = model._c.shape[1]
    est_ad = np.array([np.asarray(ad, dtype=float) for ad, _, _ in model._pieces])
    est_bd = np.array([np.asarray(bd, dtype=float).reshape(n_est) for _, bd, _ in model._pieces])
    est_lag = np.array([lag for _, _, lag in model._pieces], dtype=np.int64)
    est_c = np.ascontiguousarray(model._c[0], dtype=float)
    x_est = np.zeros((n, n_est))
    hist = np.zeros((n, model._history.maxlen))       # oldest .. newest applied accelerations
    logic_ref = EngageLogic(dt_ctl, window_s=loop.engage_window_s, min_force=loop.engage_min_force,
                            rise_threshold=loop.engage_rise_threshold,
                            timeout_s=loop.engage_timeout_s)
    win = logic_ref.window
    logic_c = np.array([logic_ref._c_value, logic_ref._c_slope, logic_ref._c_curv], dtype=float)
    fbuf = np.zeros((n, win))
    fcount = 0
    start = controller.engage or {}
    ctl_ref = LinearController.from_discretisation(controller.discrete(dt_ctl),
                                                   schedule=controller.schedule,
                                                   output_limit=loop.output_limit,
                                                   fade_s=loop.fade_s,
                                                   engage_ramp_s=start.get('ramp_s', 0.0),
                                                   state_init=start.get('state_init', 'zero'),
                                                   engage_split_s=start.get('split_s', 0.0))
    ramp_phase = np.zeros(n)
    split = np.zeros((n, 2))          # split engage: samples since the engage, second ramp's phase
    sched_f = ctl_ref.schedule_force          # amplitude schedule (inf: none)
    sched_buf = np.zeros((n, ctl_ref.schedule_window))
    sched_i = 0
    _check_controller(ctl_ref)
    nk = ctl_ref.order
    ctl_abc = (np.ascontiguousarray(ctl_ref.a, dtype=float).reshape(nk, nk),
               np.ascontiguousarray(ctl_ref.b[:, 0], dtype=float),
               np.ascontiguousarray(ctl_ref.c[0], dtype=float),
               np.ascontiguousarray(ctl_ref._c_pinv[:, 0], dtype=float))
    xk = np.zeros((n, nk))
    stroke = StrokeLoop.for_case(case, loop.stroke_ratio, loop.stroke_zeta, loop.stroke_limit)
    lim = loop.setpoint_limits
    shaper = _ShaperVec(ShaperParameters.from_rate(
        loop.control_rate_hz, stroke=lim.stroke, velocity=lim.velocity,
        acceleration=lim.acceleration, jerk=loop.jerk_limit), n)
    exc = schedule.excitation
    exc_scale = _per_run(schedule.excitation_scale, n, 1.0, 'excitation scale')
    tare_n = int(schedule.tare_samples)
    # the control period's scalars (batch_kernels.control_period): fp[0] the time, fp[11] the
    # excitation command (nan: none)
    fp = np.array([0.0, est.m_r, logic_ref.dt, loop.engage_timeout_s, loop.engage_min_force,
                   loop.engage_rise_threshold, sched_f, float(ctl_ref.d[0, 0]), dt_ctl,
                   ctl_ref.engage_ramp_s, loop.output_limit, math.nan, stroke.omega, stroke.zeta,
                   stroke.output_limit, stroke.centre, loop.control_s, lim.stroke, lim.velocity,
                   lim.acceleration], dtype=float)
    ip = np.array([schedule.engage_mode == MODE_IMMEDIATE, 0, 0,
                   ctl_ref.state_init == 'track',       # state runs while disengaged, ramp
                   0, 0, ctl_ref._split_steps], dtype=np.int64)

    # run state
    stroke_cmd = np.zeros(n)
    stroke_next = np.zeros(n)
    source_lag = loop.source_lag_periods * dt_ctl   # stroke loop, excitation: the graph's rule
    stroke_queue = deque()                       # (step time from which it acts, commands)
    flags = np.zeros((n, 5), dtype=bool)       # armed, logic armed, rising, engaged, fired now
    engaged = flags[:, 3]
    ftimes = np.zeros((n, 6))                  # armed time, previous sign of the force, engage
    ftimes[:, 2:5] = math.nan                  # time, amplitude and higher-mode amplitude at
    ftimes[:, 5] = math.inf                    # engage, end time
    threshold = np.full(n, math.nan)       # 10 % of the amplitude at engage
    done = np.zeros(n, dtype=bool)
    st = np.zeros((n, 8))                  # per run, rig_block's figures:
    st[:, 5] = math.nan                    # max stroke, peak acceleration, amplitude at the
    st[:, 4] = math.nan                    # last sample >= 10 % after engage and after it,
    ist = np.zeros((n, 2), dtype=np.int64)     # final amplitude, final higher-mode amplitude
    ist[:, 0] = -1                         # (a partial metric), tare sum and value; the
    violations = np.zeros(n, dtype=np.int64)   # rig step of that sample, the final step
    max_steps = np.round((arm_time + loop.engage_timeout_s + loop.control_s + 1.0) / dt).astype(
        np.int64)
    rec = ([], [], []) if record else None
    xs, acs = np.zeros((block, n)), np.zeros((block, n))
    fl = np.zeros((5, block, n))
    cell_sum, amp, hm_now = np.zeros(n), np.zeros(n), np.zeros(n)
    timed_out = np.zeros(n, dtype=bool)
    cx3 = np.array([cx_fx, cx_fz, cx_my], dtype=float)
    partial = metric != 'energy'
    step = 0
    wall1 = cpu1 = None
    while not done.all():
        if step == block:               # the first period done: the kernels are loaded
            wall1, cpu1 = _time.perf_counter(), _time.thread_time()
        # --- one control period of rig steps (setpoints already in the drive's ring) ---
        live = ~done
        drive.block(step, live, xs, acs)
        for runs, fluid in fluids:
            fluid.block(acs, live, runs, fl)
        if noisy and noise_index + block > noise_x.shape[0]:
            noise_x = np.concatenate((noise_x[noise_index:], noise_chunk()))
            noise_index = 0
        noise = noise_x[noise_index:noise_index + block] if noisy else noise_x
        noise_index += block
        timed_out[:] = False
        rig_block(step, live, xs, acs, fl, m_struct, g, cfg.structure_cg_height,
                  cfg.tank_bottom_height, cx3, off_x, noise, partial, engaged, threshold,
                  max_steps, tare_n, st, ist, done, cell_sum, amp, hm_now, timed_out)
        step += block
        t = step * dt
        if done.all():
            break
        live = ~done
        force_x = cell_sum / block
        if tare_n:
            force_x = force_x - st[:, 7]
        # --- estimator, engage logic, controller, bridge (batch_kernels.control_period) ---
        fcount += 1
        while stroke_queue and stroke_queue[0][0] <= t + _STAMP_TOLERANCE:
            stroke_cmd = stroke_queue.popleft()[1]
        fp[0] = t
        fp[11] = math.nan
        if exc is not None:
            cmd = exc(t - source_lag + _STAMP_TOLERANCE)
            if cmd is not None and t - cmd[1] <= 0.5:
                fp[11] = cmd[0]
        stroke_due = round(t / dt_ctl) % loop.stroke_every == 0
        ip[1:3] = fcount >= win, sched_i
        ip[4:6] = stroke_due, step
        if control_period(fp, ip, live, force_x, amp, hm_now, stroke_cmd, exc_scale, arm_time,
                          est_ad, est_bd, est_lag, est_c, hist, x_est, logic_c, fbuf, flags,
                          ftimes, sched_buf, *ctl_abc, xk, ramp_phase, split, shaper.x, shaper.v,
                          shaper.a, shaper.par, shaper.max_brake_steps, shaper.counts, st, ist,
                          violations, stroke_next):
            raise RuntimeError('vector shaper: a state left the envelope (the scalar shaper '
                               'would hard-clamp it; never expected)')
        sched_i = (sched_i + 1) % sched_buf.shape[1]
        np.multiply(0.1, ftimes[:, 3], out=threshold)
        if stroke_due:
            stroke_queue.append((t + source_lag, stroke_next.copy()))
        drive.command((step + latency_steps) * dt, shaper.x, shaper.v, shaper.a, live)
        if record:
            rec[0].append(t)
            rec[1].append(amp.copy())
            rec[2].append(drive.x.copy())
        done |= timed_out | (live & (t >= ftimes[:, 5]))
    wall2, cpu2 = _time.perf_counter(), _time.thread_time()
    if wall1 is None:
        wall1, cpu1 = wall2, cpu2
    results = []
    for i, p in enumerate(plants):
        r = RunResult(names[i], {}, seeds[i], bool(engaged[i]), period=p.period)
        r.max_stroke = float(st[i, 0])
        r.peak_accel = float(st[i, 1])
        r.final_amplitude = float(st[i, 4])
        r.final_position = float(drive.x[i])     # a done run's drive is no longer stepped
        r.limit_violations = int(violations[i])
        if partial:
            r.higher_mode_amplitude_at_engage = float(ftimes[i, 4])
            r.higher_mode_amplitude_final = float(st[i, 5])
        r.shaper_limit_counts = {str(b): int(c[i]) for b, c in shaper.limit_counts.items()}
        if engaged[i]:
            r.engage_time = float(ftimes[i, 2])
            r.amplitude_at_engage = float(ftimes[i, 3])
            if ist[i, 0] == ist[i, 1]:
                r.cycles_to_10pct = math.inf
            else:
                crossing = interpolated_crossing(ist[i, 0] * dt, st[i, 2],
                                                 (ist[i, 0] + 1) * dt, st[i, 3],
                                                 0.1 * ftimes[i, 3])
                r.cycles_to_10pct = max(float(crossing) - r.engage_time, 0.0) / p.period
        if record:
            r.trace_t = np.asarray(rec[0])
            r.trace_amp = np.array([a[i] for a in rec[1]])
            r.trace_x = np.array([x[i] for x in rec[2]])
        results.append(r)
    return results, dict(sim=float(np.sum(ist[:, 1]) * dt), startup_wall=wall1 - wall0,
                         step_wall=wall2 - wall1, step_cpu=cpu2 - cpu1)
