"""Compare the metrics (to 1e-9) and the recorded /sim/truth (from the excitation start to the
scenario's end) of two runs:  ./bench compare RUN_A RUN_B  (exit 0: the same)."""
import math
import sys
from pathlib import Path

import numpy as np

from benchlib import evaluate
from benchlib.runs import bridge_limits


def figures(run_dir):
    s = evaluate.series(evaluate.read_run(Path(run_dir) / 'recording.mcap'))
    # a recording from before the x-coupled amplitude existed is judged by the energy one
    have_x = np.isfinite(s['truth_slosh_amplitude_x_coupled']).all()
    m = evaluate.metrics(s, bridge_limits(), metric='x_coupled' if have_x else 'energy')
    ev = {phase: t for t, phase, _ in s['events']}
    keep = (s['truth_t'] >= ev['excitation']) & (s['truth_t'] <= ev.get('done', math.inf))
    columns = [s['truth_t'][keep]]
    for k in sorted(s):
        if (k.startswith('truth_') and k not in ('truth_t', 'truth_log_t')
                and len(s[k]) == len(keep)):
            v = s[k][keep]
            # the rig's setpoint counter counts the start-up too: from the excitation start
            columns.append(v - v[0] if k == 'truth_setpoints_received' else v)
    truth = np.column_stack(columns)
    return m, truth


def main(a, b):
    for run in (a, b):
        if not (Path(run) / 'recording.mcap').is_file():
            print(f'compare: {run} is not a run directory (no recording.mcap in it)',
                  file=sys.stderr)
            return 2
    (ma, ta), (mb, tb) = figures(a), figures(b)
    worst, differ = 0.0, []
    for k in sorted(set(ma) | set(mb)):
        va, vb = ma.get(k), mb.get(k)
        if isinstance(va, float) and isinstance(vb, float):
            d = abs(va - vb) if not (math.isnan(va) and math.isnan(vb)) else 0.0
            worst = max(worst, d)
            if d > 1e-9:
                differ.append(f'{k}: {va!r} vs {vb!r}')
        elif va != vb:
            differ.append(f'{k}: {va!r} vs {vb!r}')
    same_truth = ta.shape == tb.shape and np.array_equal(ta, tb, equal_nan=True)
    print(f'metrics: {len(ma)} figures, largest difference {worst:.3g}'
          + (f'; differ: {differ}' if differ else ''))
    print(f'/sim/truth: {ta.shape[0]} vs {tb.shape[0]} samples from the excitation start, '
          + ('bit for bit the same' if same_truth else
             f'max difference {np.max(np.abs(ta - tb)) if ta.shape == tb.shape else "shape"}'))
    same = not differ and same_truth
    print(f'RESULT same={str(same).lower()} metrics_max_diff={worst:.3g} '
          f'truth_samples={ta.shape[0]}')
    return 0 if same else 1
