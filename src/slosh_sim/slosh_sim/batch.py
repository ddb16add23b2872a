"""Closed-loop batch simulation without ROS: the rig core and the graph's runtime cores, for N
random uncertain plants and several fluid models; statistics of the damping.

One run is the graph of ``slosh_bringup/config/graph.yaml`` with every node replaced by its
core, stepped in the same order as the messages flow (event driven at the control rate):

    rig (1 kHz, ``rig.Rig``) --LCEL datagrams--> force sensor (``load_cell_pipeline``: block
    average, 6x6 wrench) --Fx--> estimator (``SloshEstimator``: m_r * actuation model(applied
    acceleration) - F_s) --> controller (``ControllerCore``, the controller node's core:
    engage at a force maximum, the controller file's discretisation) --> command bridge
    (``CommandShaper``: sum of sources, NL block, stroke-safe envelope) --HXSP, after
    ``loop_latency_s``--> rig drive; the stroke loop (``StrokeLoop``) answers every applied
    setpoint, its command enters the bridge's next step.

Parameters follow the nodes' defaults (the controller's from its parameter table, ``loop``
overrides a few; stroke loop omega0/10, zeta 1, limit 0.5 m/s^2; the bridge's limits from
``hexapod_driver.bridge_params``). The design side (estimator, stroke loop) uses the
nominal case; the rig simulates the drawn plant.

Scenario of a run: the slosh starts with ``initial_amplitude`` of first-mode displacement (at
rest otherwise); after ``settle_s`` the controller is armed to engage at the next force maximum;
``control_s`` of control follow. Metrics (as ``./bench demo`` defines them):

- ``cycles_to_10pct``: time from engage until the slosh amplitude (energy-equivalent, ground
  truth) stays below 10 % of its value at engage, in open-loop periods of the simulated plant
  (``slosh_model.metrics``: ``inf`` if it is still above at the end);
- ``max_stroke``: max |platform position| (true); ``peak_accel``: max |platform acceleration|;
- ``limit_violations``: setpoints outside the bridge limits (must be 0).

Random plants: k, m_r uniform in the case's relative half-ranges, drive delay uniform in its
delay range (``case.uncertainty``), nominal damping. CLI::

    python -m slosh_sim.batch --case 600L --controller first_600L -n 20 --fluids linear,pendulum
"""
import argparse
from collections import deque
from dataclasses import asdict, dataclass, field, replace
import json
import math
import sys
import time

import numpy as np

from hexapod_driver import wire
from hexapod_driver.bridge_params import LIMITS as BRIDGE_LIMITS, SOURCE_LAG_PERIODS
from hexapod_driver.command_shaper import (SOURCE_CONTROLLER, SOURCE_EXCITATION,
                                           SOURCE_STROKE_LOOP, CommandShaper, ShaperParameters)
from hexapod_driver.load_cell_pipeline import LoadCellPipeline, block_size_for
from hexapod_driver.load_cells import default_geometry
from slosh_controller import controller_file
from slosh_controller.controller_core import ControllerCore
from slosh_controller.engage_logic import MODE_AT_MAXIMUM
from slosh_controller.estimator import SloshEstimator
from slosh_model.metrics import cycles_to_fraction
from slosh_model.plant_case import load_case
from slosh_common.params import defaults
from slosh_controller.stroke_loop import PARAMETERS as STROKE_PARAMETERS, StrokeLoop
from slosh_sim.drive import DriveLimits
from slosh_sim.rig import Rig, RigConfig

STROKE_DEFAULTS = defaults(STROKE_PARAMETERS)
_STAMP_TOLERANCE = 1e-6   # s: stamps on the period grid compare to the microsecond
SETPOINT_LIMITS = DriveLimits(BRIDGE_LIMITS['stroke'], BRIDGE_LIMITS['velocity'],
                              BRIDGE_LIMITS['acceleration'])   # the bridge's defaults


@dataclass(frozen=True)
class LoopConfig:
    control_rate_hz: float = 200.0
    loop_latency_s: float = 0.003        # block complete -> setpoint at the rig (graph in
                                         # simulated time: valid 2.5 ms after the block end, the
                                         # bridge's step phase; the drive takes it at the next
                                         # tick)
    initial_amplitude: float = 0.06      # m, first-mode slosh displacement at start
    settle_s: float = 0.5                # s before the controller is armed
    control_s: float = 10.0              # s of control after engage
    engage_timeout_s: float = 3.0
    # controller node
    output_limit: float = 3.0
    engage_window_s: float = 0.1
    engage_min_force: float = 20.0
    engage_rise_threshold: float = 100.0
    fade_s: float = 0.3
    # stroke loop node
    stroke_ratio: float = 10.0
    stroke_zeta: float = 1.0
    stroke_limit: float = 0.5
    stroke_every: int = STROKE_DEFAULTS['publish_every']   # a command every this many periods
    # bridge: the stroke loop's and the excitation's commands act this many periods after their
    # stamps (the graph's rule, bridge_params.source_lag_periods)
    source_lag_periods: float = SOURCE_LAG_PERIODS
    # bridge
    setpoint_limits: DriveLimits = SETPOINT_LIMITS
    jerk_limit: float = BRIDGE_LIMITS['jerk']
    # force sensor: first-order low-pass on the cells (0 = off, the node's default)
    lowpass_cutoff_hz: float = 0.0


@dataclass
class RunResult:
    fluid_model: str
    plant: dict
    seed: int
    engaged: bool
    engage_time: float = math.nan           # s after start
    amplitude_at_engage: float = math.nan   # m
    cycles_to_10pct: float = math.inf
    max_stroke: float = 0.0                 # m
    peak_accel: float = 0.0                 # m/s^2
    period: float = math.nan                # s, open-loop period of the simulated plant
    final_amplitude: float = math.nan
    final_position: float = math.nan        # m, platform at the end (after the control time)
    limit_violations: int = 0
    shaper_limit_counts: dict = field(default_factory=dict)


def random_plants(case, n, rng):
    """n plants drawn uniformly from the case's uncertainty ranges (k, m_r, drive delay)."""
    unc = case.uncertainty
    k_half = float(unc.get('k', 0.0))
    m_half = float(unc.get('m_r', 0.0))
    d_lo, d_hi = unc.get('delay', (case.rig.drive_delay_s, case.rig.drive_delay_s))
    plants = []
    for _ in range(n):
        fk = rng.uniform(1 - k_half, 1 + k_half)
        fm = rng.uniform(1 - m_half, 1 + m_half)
        delay = rng.uniform(d_lo, d_hi)
        plants.append(({'k': fk, 'm_r': fm, 'drive_delay_s': delay},
                       case.scaled(k=fk, m_r=fm, drive_delay_s=delay)))
    return plants


def load_controller(name, dt):
    cf = controller_file.load(controller_file.find(name), expected_dt=dt)
    return cf


def simulate(case, plant, controller, fluid_model='linear', seed=0, loop=LoopConfig(),
             rig_config=None, record=False, excitation=None, engage_mode=MODE_AT_MAXIMUM):
    """One closed-loop run on ``plant`` (a PlantCase; the rig simulates it as is). ``case`` is
    the nominal design case, ``controller`` a ``controller_file.ControllerFile``.
    ``excitation``: None or a callable t -> (acceleration, its time) or None, the sequencer's
    latest command (``batch_vector.ExcitationSource``); ``engage_mode``: engage logic mode."""
    dt_ctl = 1.0 / loop.control_rate_hz
    cfg = rig_config or RigConfig()
    cfg = replace(cfg, fluid_model=fluid_model, seed=seed,
                  initial_amplitude=loop.initial_amplitude)
    geometry = default_geometry() if cfg.geometry_path is None else None
    rig = Rig(plant, cfg, truth=False, geometry=geometry)
    dt = cfg.dt
    block = block_size_for(1.0 / dt, loop.control_rate_hz)
    pipeline = LoadCellPipeline(rig.geometry, block, dt, lowpass_cutoff_hz=loop.lowpass_cutoff_hz)
    estimator = SloshEstimator.from_case(case, dt_ctl)
    core = ControllerCore(dict(
        control_rate_hz=loop.control_rate_hz, case=case.name, output_limit=loop.output_limit,
        engage_window_s=loop.engage_window_s, engage_min_force=loop.engage_min_force,
        engage_rise_threshold=loop.engage_rise_threshold, engage_timeout_s=loop.engage_timeout_s,
        fade_s=loop.fade_s))
    ok, message = core.install(controller)
    if not ok:
        raise ValueError(f'batch: {message}')
    stroke = StrokeLoop.for_case(case, loop.stroke_ratio, loop.stroke_zeta, loop.stroke_limit)
    lim = loop.setpoint_limits
    shaper = CommandShaper(ShaperParameters.from_rate(
        loop.control_rate_hz, stroke=lim.stroke, velocity=lim.velocity,
        acceleration=lim.acceleration, jerk=loop.jerk_limit))
    latency_steps = max(0, int(round(loop.loop_latency_s / dt)))

    result = RunResult(fluid_model, {}, seed, False, period=plant.period)
    pending = []                      # (rig step at which it arrives, x, v, a)
    applied_a = 0.0
    stroke_cmd = 0.0
    lag = loop.source_lag_periods * dt_ctl
    stroke_queue = deque()            # (step time from which it acts, stroke command)
    armed = False
    t_end = None
    times, amps = [], []
    trace = [] if record else None
    seq = 0
    step = 0
    max_steps = int(round((loop.settle_s + loop.engage_timeout_s + loop.control_s + 1.0) / dt))
    while step < max_steps:
        while pending and pending[0][0] <= step:
            _, x, v, a = pending.pop(0)
            rig.setpoint(x, v, a)
        s = rig.step()
        step += 1
        t = s.time
        times.append(t)
        amps.append(s.fluid.amplitude)
        result.max_stroke = max(result.max_stroke, abs(s.position))
        result.peak_accel = max(result.peak_accel, abs(s.acceleration))
        blk = pipeline.feed(wire.encode_load_cell(seq, t, s.cells))
        seq = wire.next_sequence(seq)
        if blk is None:
            continue
        # --- one control period, in the order the graph's messages flow ---
        est = estimator.step(float(blk.wrench[0]), applied_a)
        if not armed and t >= loop.settle_s:
            core.request(True, engage_mode)
            armed = True
        ctl_step = core.on_estimate(t, est.slosh_force, est.valid, t)
        if ctl_step.engaged_now:
            result.engaged = True
            result.engage_time = t
            result.amplitude_at_engage = s.fluid.amplitude
            t_end = t + loop.control_s
        command = ctl_step.command
        shaper.set_command(SOURCE_CONTROLLER, command, t)
        # the graph's timing: the stroke loop's command of every stroke_every-th period and the
        # sequencer's excitation act source_lag_periods after their stamps
        while stroke_queue and stroke_queue[0][0] <= t + _STAMP_TOLERANCE:
            stroke_cmd = stroke_queue.popleft()[1]
        shaper.set_command(SOURCE_STROKE_LOOP, stroke_cmd, t)
        held = excitation(t - lag + _STAMP_TOLERANCE) if excitation is not None else None
        if held is not None:
            shaper.set_command(SOURCE_EXCITATION, *held)
        out = shaper.step(t)
        applied_a = out.acceleration
        core.on_setpoint(out.position, out.acceleration, t)
        if round(t / dt_ctl) % loop.stroke_every == 0:
            stroke_queue.append((t + lag, stroke.command(out.position, out.velocity)))
        if (abs(out.position) > lim.stroke * (1 + 1e-9)
                or abs(out.velocity) > lim.velocity * (1 + 1e-9)
                or abs(out.acceleration) > lim.acceleration * (1 + 1e-9)):
            result.limit_violations += 1
        pending.append((step + latency_steps, out.position, out.velocity, out.acceleration))
        if record:
            trace.append((t, est.slosh_force, command, out.position, out.acceleration,
                          s.fluid.amplitude, s.position, core.state() == 'engaged'))
        if t_end is not None and t >= t_end:
            break
    result.final_amplitude = amps[-1]
    result.final_position = float(s.position)
    result.shaper_limit_counts = {str(k): v for k, v in shaper.limit_counts.items()}
    if result.engaged:
        result.cycles_to_10pct = cycles_to_fraction(times, amps, result.engage_time, plant.period,
                                                    reference=result.amplitude_at_engage)
    if record:
        result.trace = trace
    return result


def percentile(values, q):
    arr = np.asarray([v for v in values], dtype=float)
    if arr.size == 0:
        return math.nan
    # an unsettled run (inf) shows as inf wherever the percentile reaches it (np.percentile
    # itself gives nan there: it interpolates with inf - inf)
    big = np.finfo(float).max
    v = float(np.percentile(np.where(np.isposinf(arr), big, arr), q))
    return math.inf if v > 1e300 else v


def summarise(results):
    by_model = {}
    for r in results:
        by_model.setdefault(r.fluid_model, []).append(r)
    summary = {}
    for model, rs in by_model.items():
        cyc = [r.cycles_to_10pct for r in rs]
        stroke = [r.max_stroke for r in rs]
        summary[model] = {
            'runs': len(rs), 'engaged': sum(r.engaged for r in rs),
            'settled': sum(math.isfinite(c) for c in cyc),
            'cycles_to_10pct_p50': percentile(cyc, 50), 'cycles_to_10pct_p95': percentile(cyc, 95),
            'cycles_to_10pct_max': max(cyc),
            'max_stroke_p50': percentile(stroke, 50), 'max_stroke_p95': percentile(stroke, 95),
            'max_stroke_max': max(stroke),
            'peak_accel_max': max(r.peak_accel for r in rs),
            'limit_violations': sum(r.limit_violations for r in rs),
        }
    return summary


def statistics(results):
    """Pooled statistics of runs (any mix of fluids): median / p95 / max of cycles_to_10pct
    and of max_stroke, counts of engaged / settled runs and limit violations."""
    cyc = [r.cycles_to_10pct for r in results]
    stroke = [r.max_stroke for r in results]
    if not results:
        raise ValueError('statistics of no runs')
    return {'runs': len(results), 'engaged': sum(r.engaged for r in results),
            'settled': sum(math.isfinite(c) for c in cyc),
            'cycles_p50': percentile(cyc, 50), 'cycles_p95': percentile(cyc, 95),
            'cycles_max': max(cyc),
            'stroke_p50': percentile(stroke, 50), 'stroke_p95': percentile(stroke, 95),
            'stroke_max': max(stroke),
            'peak_accel_max': max(r.peak_accel for r in results),
            'limit_violations': sum(r.limit_violations for r in results)}


def run_batch(case_name='600L', controller='', n=10, fluids=('linear', 'pendulum'), seed=0,
              loop=LoopConfig(), rig_config=None, progress=None, record=False):
    """``n`` random plants of the case (drawn from ``seed``: the same plants and run seeds for
    every controller), each simulated with every fluid model. Returns
    ``(controller_file, results, summary by fluid)``; ``record`` keeps each run's trace."""
    case = load_case(case_name)
    cf = load_controller(controller or f'first_{case.name}', 1.0 / loop.control_rate_hz)
    if n < 1:
        raise ValueError(f'batch: need at least one plant, got n={n}')
    if not fluids:
        raise ValueError('batch: no fluid model given')
    rng = np.random.default_rng(seed)
    plants = random_plants(case, n, rng)
    results = []
    for i, (factors, plant) in enumerate(plants):
        run_seed = int(rng.integers(0, 2 ** 31 - 1))
        for fluid in fluids:
            r = simulate(case, plant, cf, fluid, run_seed, loop, rig_config, record=record)
            r.plant = dict(factors, k=plant.k, m_r=plant.m_r, omega0=plant.omega0)
            results.append(r)
            if progress:
                progress(i, r)
    return cf, results, summarise(results)


def _fmt(x, unit=''):
    return 'inf' if x == math.inf else f'{x:.3f}{unit}'


def main(argv=None):
    parser = argparse.ArgumentParser(prog='slosh_sim.batch', description=__doc__.split('\n')[0])
    parser.add_argument('--case', default='600L')
    parser.add_argument('--controller', default='', help='controller file name or path '
                        '(default first_<case>)')
    parser.add_argument('-n', type=int, default=10, help='number of random plants')
    parser.add_argument('--fluids', default='linear,pendulum')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--rate', type=float, default=200.0, help='control rate (Hz)')
    parser.add_argument('--amplitude', type=float, default=LoopConfig.initial_amplitude)
    parser.add_argument('--control-s', type=float, default=LoopConfig.control_s)
    parser.add_argument('--latency', type=float, default=LoopConfig.loop_latency_s)
    parser.add_argument('--json', help='write results and summary here')
    args = parser.parse_args(argv)
    loop = LoopConfig(control_rate_hz=args.rate, initial_amplitude=args.amplitude,
                      control_s=args.control_s, loop_latency_s=args.latency)
    fluids = tuple(f for f in args.fluids.split(',') if f)
    t0 = time.monotonic()

    def progress(i, r):
        print(f'plant {i:3d} {r.fluid_model:9s} k x{r.plant["k"] / load_case(args.case).k:.3f} '
              f'm_r x{r.plant["m_r"] / load_case(args.case).m_r:.3f} delay '
              f'{r.plant["drive_delay_s"] * 1e3:5.1f} ms: cycles {_fmt(r.cycles_to_10pct)} '
              f'stroke {r.max_stroke:.4f} m peak {r.peak_accel:.2f} m/s^2'
              f'{"" if r.engaged else " NOT ENGAGED"}', flush=True)

    cf, results, summary = run_batch(args.case, args.controller, args.n, fluids, args.seed, loop,
                                     progress=progress)
    print(f'controller {cf.name}, case {args.case}, {args.n} plants, {time.monotonic() - t0:.0f} s')
    for model, s in summary.items():
        print(f'{model:9s} cycles_to_10pct p50 {_fmt(s["cycles_to_10pct_p50"])} p95 '
              f'{_fmt(s["cycles_to_10pct_p95"])} max {_fmt(s["cycles_to_10pct_max"])} | max_stroke '
              f'p50 {s["max_stroke_p50"]:.4f} p95 {s["max_stroke_p95"]:.4f} m | settled '
              f'{s["settled"]}/{s["runs"]} | violations {s["limit_violations"]}')
    st = statistics(results)
    print(f'RESULT controller={cf.name} runs={st["runs"]} cycles_p50={_fmt(st["cycles_p50"])} '
          f'cycles_p95={_fmt(st["cycles_p95"])} cycles_max={_fmt(st["cycles_max"])} '
          f'stroke_p50={st["stroke_p50"]:.4f} stroke_p95={st["stroke_p95"]:.4f} '
          f'stroke_max={st["stroke_max"]:.4f} violations={st["limit_violations"]}')
    if args.json:
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v
        rows = [{k: clean(v) for k, v in asdict(r).items() if k != 'trace'} for r in results]
        doc = {'case': args.case, 'controller': cf.name, 'n': args.n, 'seed': args.seed,
               'loop': asdict(loop),
               'summary': {m: {k: clean(v) for k, v in s.items()} for m, s in summary.items()},
               'runs': rows}
        with open(args.json, 'w') as f:
            json.dump(doc, f, indent=1)
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
