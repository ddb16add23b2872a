#!/usr/bin/env python3
"""Real-time factor of a fluid model at the rig simulator's rate.

Steps the model the way the rig simulator does (``step(dt, a)``, then ``force()`` and
``truth()``, every 1 ms) through a 1.5 s acceleration pulse, free sloshing and a resonant sine, and
prints simulated time / elapsed time, by the wall clock and by this process's CPU time (the
machine is shared: the wall figure includes waiting for a core).

    .venv/bin/python tools/bench_fluid.py                      # multimodal, 600L, 20 s
    .venv/bin/python tools/bench_fluid.py --fluid pendulum --case 1100L --seconds 10

Last line: ``RESULT realtime_factor=<wall> cpu_realtime_factor=<cpu> us_per_step=<wall us> ...``
"""
import argparse
import math
from pathlib import Path
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
for pkg in ('slosh_common', 'slosh_model', 'hexapod_driver', 'slosh_controller', 'slosh_sim'):
    sys.path.insert(0, str(ROOT / 'src' / pkg))

from slosh_model.plant_case import load_case  # noqa: E402
from slosh_sim.fluid import make_fluid_model  # noqa: E402


def excitation(t, omega, accel):
    """Pulse (0..1.5 s), free motion, then a sine at the first-mode frequency."""
    if t < 1.5:
        return accel
    if t < 8.0:
        return 0.0
    return 0.3 * accel * math.sin(omega * (t - 8.0))


def run(fluid, case_name, seconds, dt, accel):
    case = load_case(case_name).truth()
    model = make_fluid_model(fluid, case)
    model.reset(0.0, 0.0)
    n = int(round(seconds / dt))
    wall0, cpu0 = time.perf_counter(), time.process_time()
    fx_peak = 0.0
    for i in range(n):
        model.step(dt, excitation(i * dt, case.omega0, accel))
        fx, _, _ = model.force()
        truth = model.truth()
        fx_peak = max(fx_peak, abs(fx))
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    return n, wall, cpu, fx_peak, truth


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--fluid', default='multimodal', help='fluid model name (FLUID_MODELS)')
    parser.add_argument('--case', default='600L')
    parser.add_argument('--seconds', type=float, default=20.0, help='simulated time, s')
    parser.add_argument('--dt', type=float, default=1e-3, help='rig step, s')
    parser.add_argument('--accel', type=float, default=1.0, help='pulse acceleration, m/s^2')
    args = parser.parse_args(argv)
    if not (args.seconds > 0 and args.dt > 0):
        parser.error('--seconds and --dt must be positive')
    n, wall, cpu, fx_peak, truth = run(args.fluid, args.case, args.seconds, args.dt, args.accel)
    sim = n * args.dt
    print(f'{args.fluid} on {args.case}: {n} steps of {args.dt * 1e3:g} ms, '
          f'{sim:.1f} s simulated in {wall:.2f} s wall / {cpu:.2f} s CPU; '
          f'peak |Fx| {fx_peak:.0f} N, final amplitude {truth.amplitude * 1e3:.1f} mm')
    print(f'RESULT realtime_factor={sim / wall:.2f} cpu_realtime_factor={sim / cpu:.2f} '
          f'us_per_step={wall / n * 1e6:.1f} fluid={args.fluid} case={args.case}')


if __name__ == '__main__':
    main()
