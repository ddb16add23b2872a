"""Time-domain verification of a controller file over its case's uncertainty box.

Runs the graph's closed loop without ROS (``slosh_sim.batch_vector``, many runs at once) on:

- plants: the box corners (k, m_r at their relative ends, drive delay at its ends), the nominal
  plant and seeded random plants inside the box (uniform, as ``batch.random_plants``);
- fluids: linear, pendulum, two_mode, multimodal (``slosh_sim.fluid``);
- scenarios: ``standard`` (the tapered sine of ``scenarios/standard.yaml``, played by the
  sequencer at 100 Hz through the bridge) and ``large`` (the same profile scaled to
  ``LARGE_AMPLITUDE`` of slosh: 0.12 m at 600 l, 0.15 m at 1100 l);
- engage instants: ``phases`` immediate engages spread evenly over one nominal slosh period
  after a short free motion (the engage logic's timing is not exact on a real rig, so the
  controller must damp from any phase), or, with ``as_graph``, the graph's own schedule (the
  scenario's free motion, engage at the next force maximum, tare before the excitation).

Figures from the linear loop (``slosh_design`` models, not a second loop model):

- ``zeta_min``: the smallest damping ratio of the closed-loop slosh pole over a grid of the
  real parameters (k, m_r, delay; the design LFT sampled, ``u = K y``), the pole being the
  closed-loop pole nearest the open-loop slosh pole of that plant;
- ``higher_mode_decay_min``: ``analysis.higher_mode_decay`` (slowest decay of modes n >= 2).

Statistics over all runs: cycles to 10 % (p95, max; ``inf`` = not below 10 % by the end of the
control time), the largest platform stroke (whole run, excitation included) and the worst run.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import itertools
import math
import time

import numpy as np

LARGE_AMPLITUDE = {'600L': 0.12, '1100L': 0.15}     # m of slosh, the large-amplitude scenario
FLUIDS = ('linear', 'pendulum', 'two_mode', 'multimodal')
SCENARIOS = ('standard', 'large')

__all__ = ['LARGE_AMPLITUDE', 'FLUIDS', 'SCENARIOS', 'Plant', 'Run', 'VerifyResult',
           'box_plants', 'check_arguments', 'default_workers', 'parse_plant',
           'slosh_damping_over_box', 'verify']


@dataclass(frozen=True)
class Plant:
    label: str          # e.g. 'k=1.200,m_r=0.850,delay=0.040'
    k: float            # relative to the case's nominal
    m_r: float          # relative
    delay: float        # s, drive delay
    kind: str = 'random'    # 'corner', 'nominal', 'random', 'given'
    zeta: float = 1.0       # relative damping of every mode (the design box keeps it nominal)

    def case(self, case):
        return case.scaled(k=self.k, m_r=self.m_r, zeta=self.zeta, drive_delay_s=self.delay)


def _plant(k, m_r, delay, kind):
    return Plant(f'k={k:.3f},m_r={m_r:.3f},delay={delay:.3f}', float(k), float(m_r),
                 float(delay), kind)


def box_plants(case, n_random=8, seed=0):
    """The 8 corners of the (k, m_r, delay) box, the nominal plant, ``n_random`` seeded
    random plants inside it."""
    unc = case.uncertainty
    rk, rm = float(unc.get('k', 0.0)), float(unc.get('m_r', 0.0))
    d_lo, d_hi = unc.get('delay', (case.rig.drive_delay_s, case.rig.drive_delay_s))
    out = [_plant(k, m, d, 'corner') for k, m, d in
           itertools.product((1 - rk, 1 + rk), (1 - rm, 1 + rm), (d_lo, d_hi))]
    out.append(_plant(1.0, 1.0, case.rig.drive_delay_s, 'nominal'))
    rng = np.random.default_rng(seed)
    for _ in range(n_random):
        out.append(_plant(rng.uniform(1 - rk, 1 + rk), rng.uniform(1 - rm, 1 + rm),
                          rng.uniform(d_lo, d_hi), 'random'))
    return out


def parse_plant(text, case):
    """``k=1.15,m_r=0.9,delay=0.03`` (``PlantCase.plant_spec``: relative k, m_r, zeta,
    absolute drive delay; missing entries nominal): the plant ``./bench demo --plant`` runs."""
    try:
        v = case.plant_spec(text)
    except ValueError as err:
        raise ValueError(f'--plant: {err}') from None
    label = f'k={v["k"]:.3f},m_r={v["m_r"]:.3f},delay={v["delay"]:.3f}'
    if v['zeta'] != 1.0:
        label += f',zeta={v["zeta"]:.3f}'
    return Plant(label, v['k'], v['m_r'], v['delay'], 'given', v['zeta'])


def slosh_pole(guy, K, omega, steps=40):
    """The closed-loop slosh pole of ``u = K y`` around the SISO plant ``guy`` (y <- u): the
    open-loop pole nearest ``j omega`` followed along the root locus of ``u = lambda K y``,
    lambda 0 -> 1 (nearest pole at each step; with a controller that moves several poles near
    the slosh frequency, "the nearest to the open-loop pole" alone is ambiguous). Returns the
    pole, or None if the closed loop is unstable."""
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (guy.A, guy.B, guy.C, guy.D))
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (K.A, K.B, K.C, K.D))
    n, nk = A.shape[0], Ak.shape[0]

    def poles(lam):
        e = 1.0 / (1.0 - lam * float(D[0, 0] * Dk[0, 0]))
        # y = e (C x + lam D Ck xk), u = lam (Ck xk + Dk y)
        yx, yk = e * C, e * lam * float(D[0, 0]) * Ck
        ux, uk = lam * float(Dk[0, 0]) * yx, lam * (Ck + float(Dk[0, 0]) * yk)
        top = np.hstack((A + B @ ux, B @ uk))
        bottom = np.hstack((Bk @ yx, Ak + Bk @ yk)) if nk else np.zeros((0, n))
        return np.linalg.eigvals(np.vstack((top, bottom)) if nk else top)

    p0 = poles(0.0)
    p = p0[np.argmin(np.abs(p0 - 1j * omega))]
    for lam in np.linspace(0.0, 1.0, steps + 1)[1:]:
        pl = poles(lam)
        p = pl[np.argmin(np.abs(pl - p))]
    final = poles(1.0)
    if np.any(final.real >= 0):
        return None
    return p


def slosh_damping_over_box(case, K, points=(9, 5, 5)):
    """Smallest damping ratio of the closed-loop slosh pole (:func:`slosh_pole`) over a
    (k, m_r, delay) grid of the design LFT's real parameters (``points`` values each, ends
    included). Returns ``(zeta_min, values at the minimum)``; -inf if a grid point is
    unstable."""
    import control as ct
    from .lft_model import build_design_model
    dm = build_design_model(case)
    b = dm.blocks
    K = ct.ss(K)
    worst = (math.inf, None)
    for k, m_r, delay in itertools.product(np.linspace(b['k'].lo, b['k'].hi, points[0]),
                                           np.linspace(b['m_r'].lo, b['m_r'].hi, points[1]),
                                           np.linspace(b['delay'].lo, b['delay'].hi, points[2])):
        vals = {'k': float(k), 'm_r': float(m_r), 'delay': float(delay)}
        p = slosh_pole(dm.loop_plant(vals), K, math.sqrt(k / case.m_s))
        if p is None:
            return -math.inf, vals
        zeta = float(-p.real / abs(p))
        if zeta < worst[0]:
            worst = (zeta, vals)
    return worst


@dataclass
class Run:
    plant: Plant
    fluid: str
    scenario: str
    phase: float            # engage instant, fraction of the nominal period (nan: at maximum)
    result: object          # batch.RunResult

    @property
    def label(self):
        ph = 'max' if math.isnan(self.phase) else f'{self.phase:.3f}'
        return f'{self.plant.label},fluid={self.fluid},scenario={self.scenario},phase={ph}'


@dataclass
class VerifyResult:
    controller: str
    case: str
    runs: list
    speeds: dict        # fluid -> (simulated s per wall s, runs at once, per CPU s)
    zeta_min: float = math.nan
    zeta_at: dict = field(default_factory=dict)
    higher_mode_decay_min: float = math.nan
    higher_mode_at: dict = field(default_factory=dict)
    seconds: float = 0.0

    def statistics(self):
        from .analysis import run_statistics
        st = run_statistics([r.result.cycles_to_10pct for r in self.runs],
                            [r.result.max_stroke for r in self.runs])
        worst = max(self.runs, key=lambda r: (r.result.cycles_to_10pct, r.result.max_stroke))
        st['worst'] = worst.label
        st['engaged'] = sum(r.result.engaged for r in self.runs)
        # where the platform ends after the control time (the goal: back within 2 mm)
        st['return_max'] = max((abs(r.result.final_position) for r in self.runs
                                if r.result.engaged), default=math.nan)
        st['violations'] = sum(r.result.limit_violations for r in self.runs)
        return st

    def result_line(self):
        st = self.statistics()

        def f(x):
            return 'inf' if x == math.inf else f'{x:.3f}'
        return (f'RESULT controller={self.controller} runs={st["runs"]} '
                f'cycles_p95={f(st["cycles_p95"])} cycles_max={f(st["cycles_max"])} '
                f'stroke_max_m={st["stroke_max"]:.4f} return_max_m={st["return_max"]:.4f} '
                f'higher_mode_decay_min={self.higher_mode_decay_min:.4f} '
                f'zeta_min={self.zeta_min:.4f} worst={st["worst"]}')


def default_workers():
    """Threads for the batch: one per core this process may use, at most 2."""
    import os
    return max(1, min(2, len(os.sched_getaffinity(0))))


def scenario_excitation(case, name):
    """The scenario's excitation: ``standard`` as its file, ``large`` scaled to
    ``LARGE_AMPLITUDE`` (the profile is linear in its amplitude). Returns (Excitation,
    scenario)."""
    from slosh_model.scenario import load_scenario
    sc = load_scenario('standard' if name == 'large' else name, case)
    ex = sc.excitation
    if ex.kind != 'sine':
        raise ValueError(f'scenario {name!r}: verify needs a sine excitation')
    if name == 'large':
        target = LARGE_AMPLITUDE.get(case.name, 2 * ex.amplitude * ex.slosh_gain(case.omega0))
        ex = replace(ex, amplitude=target / ex.slosh_gain(case.omega0))
    return ex, sc


def check_arguments(plants, fluids, scenarios, phases, free_motion, control_s):
    """ValueError naming the first bad argument of :func:`verify` (before anything runs)."""
    from slosh_sim.fluid import FLUID_MODELS
    if not plants:
        raise ValueError('verify: no plant')
    if not fluids:
        raise ValueError('verify: no fluid model')
    unknown = [f for f in fluids if f not in FLUID_MODELS]
    if unknown:
        raise ValueError(f'verify: unknown fluid models {unknown}; have {sorted(FLUID_MODELS)}')
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad or not scenarios:
        raise ValueError(f'verify: scenarios {list(bad or scenarios)}; have {", ".join(SCENARIOS)}')
    if isinstance(phases, bool) or not isinstance(phases, int) or phases < 1:
        raise ValueError(f'verify: phases must be an integer >= 1, got {phases!r}')
    if not (isinstance(free_motion, (int, float)) and math.isfinite(free_motion)
            and free_motion >= 0):
        raise ValueError(f'verify: free motion must be a finite time >= 0 s, got {free_motion!r}')
    if not (isinstance(control_s, (int, float)) and math.isfinite(control_s) and control_s > 0):
        raise ValueError(f'verify: control time must be a finite time > 0 s, got {control_s!r}')


def verify(cf, case, plants, fluids=FLUIDS, scenarios=SCENARIOS, phases=4, free_motion=1.0,
           control_s=8.0, as_graph=False, seed=0, linear_checks=True, say=print,
           zeta_points=(5, 3, 3), metric='x_coupled', workers=None):
    """Every plant x fluid x scenario x engage instant through the vectorised batch
    simulation (one call: all runs at once, the fluids side by side). ``as_graph``: the graph's
    schedule
    (the scenario file's free motion and control time, engage at the force maximum, tare).
    ``metric``: the amplitude of the cycles (``slosh_model.metrics.AMPLITUDE_METRICS``, see
    ``batch_vector.simulate_many``; default the modes with a horizontal force, those an x-axis
    controller can act on). ``workers``: threads sharing the runs (default: one per core, at
    most 2).
    Returns a :class:`VerifyResult`."""
    from slosh_controller.engage_logic import MODE_AT_MAXIMUM, MODE_IMMEDIATE
    from slosh_sim import batch
    from slosh_sim.batch_vector import ExcitationSource, Schedule, simulate_many
    t0 = time.perf_counter()
    check_arguments(plants, fluids, scenarios, phases, free_motion, control_s)
    T = case.period
    tare = 500 if as_graph else 0
    start = tare * 1e-3 + 0.2
    runs_spec = []           # (plant, scenario, phase, arm time, excitation scale)
    sources = {}
    for name in scenarios:
        ex, sc = scenario_excitation(case, name)
        sources[name] = (ex, sc)
    base_ex = sources[scenarios[0]][0]
    source = ExcitationSource(replace(base_ex, amplitude=1.0), start=start)
    for name in scenarios:
        ex, sc = sources[name]
        if abs(ex.duration - base_ex.duration) > 1e-12 or ex.omega != base_ex.omega:
            raise ValueError('verify: the scenarios must share the excitation profile')
        for p in plants:
            if as_graph:
                runs_spec.append((p, name, math.nan, source.end + sc.free_motion, ex.amplitude))
            else:
                for j in range(phases):
                    arm = source.end + free_motion + j * T / phases
                    runs_spec.append((p, name, j / phases, arm, ex.amplitude))
    if as_graph:
        control_s = sources[scenarios[0]][1].control
    loop = batch.LoopConfig(control_s=control_s, initial_amplitude=0.0,
                            settle_s=max(s[3] for s in runs_spec))
    schedule = Schedule(initial_amplitude=0.0, arm_time=[s[3] for s in runs_spec],
                        engage_mode=MODE_AT_MAXIMUM if as_graph else MODE_IMMEDIATE,
                        excitation=source, excitation_scale=[s[4] for s in runs_spec],
                        tare_samples=tare)
    cases = {p: p.case(case) for p in plants}
    rng = np.random.default_rng(seed)
    seeds = [int(s) for s in rng.integers(0, 2 ** 31 - 1, len(runs_spec))]
    # every fluid's runs in one call: the loop's cost is per step, not per run
    spec_all = [(s, fluid) for fluid in fluids for s in runs_spec]
    w0 = time.perf_counter()
    res = simulate_many(case, [cases[s[0]] for s, _ in spec_all], cf, [f for _, f in spec_all],
                        seeds * len(fluids), loop, schedule=replace(
                            schedule, arm_time=list(schedule.arm_time) * len(fluids),
                            excitation_scale=list(schedule.excitation_scale) * len(fluids)),
                        metric=metric, workers=default_workers() if workers is None else workers)
    wall = time.perf_counter() - w0
    speeds = {'+'.join(fluids): (res[0].speed, len(res), res[0].cpu_speed)}
    say(f'  {len(res)} runs at once ({len(fluids)} fluids, {workers or default_workers()} '
        f'threads), {wall:.1f} s wall ({res[0].startup_s:.1f} s start-up): batch speed '
        f'{res[0].speed:.0f} simulated s per wall s ({res[0].cpu_speed:.0f} per CPU s)')
    runs = [Run(s[0], fluid, s[1], s[2], r) for (s, fluid), r in zip(spec_all, res)]
    out = VerifyResult(cf.name, case.name, runs, speeds)
    if linear_checks:
        from .analysis import higher_mode_decay
        K = cf.sys_c()
        out.zeta_min, out.zeta_at = slosh_damping_over_box(case, K, zeta_points)
        hm = higher_mode_decay(case, K)
        if hm is not None:
            out.higher_mode_decay_min = hm['closed_loop_slowest_decay_1_s']
            out.higher_mode_at = hm['at']
    out.seconds = time.perf_counter() - t0
    return out
