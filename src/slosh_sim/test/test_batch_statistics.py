"""Pooled statistics of batch runs (slosh_sim.batch.statistics) against numpy."""
import math

import numpy as np
import pytest

from slosh_sim.batch import RunResult, statistics


def runs(cycles, strokes, fluid='linear'):
    return [RunResult(fluid, {}, 0, True, cycles_to_10pct=c, max_stroke=s, limit_violations=0)
            for c, s in zip(cycles, strokes)]


def test_pooled_percentiles_over_fluids():
    rng = np.random.default_rng(4)
    c1, c2 = rng.uniform(1, 2, 20), rng.uniform(1, 2, 20)
    s1, s2 = rng.uniform(0.01, 0.03, 20), rng.uniform(0.01, 0.03, 20)
    st = statistics(runs(c1, s1) + runs(c2, s2, 'pendulum'))
    allc, alls = np.concatenate([c1, c2]), np.concatenate([s1, s2])
    assert st['runs'] == 40 and st['settled'] == 40 and st['engaged'] == 40
    assert st['cycles_p95'] == pytest.approx(np.percentile(allc, 95))
    assert st['cycles_p50'] == pytest.approx(np.median(allc))
    assert st['stroke_p95'] == pytest.approx(np.percentile(alls, 95))
    assert st['stroke_max'] == alls.max() and st['cycles_max'] == allc.max()


def test_unsettled_run_counts_and_shows():
    st = statistics(runs([1.0, math.inf], [0.01, 0.02]))
    assert st['settled'] == 1 and st['cycles_max'] == math.inf
    assert st['cycles_p95'] == math.inf          # numpy's percentile alone gives nan here
    assert statistics(runs([1.0, 2.0, math.inf], [0.0] * 3))['cycles_p50'] == 2.0


def test_no_runs_is_an_error():
    with pytest.raises(ValueError, match='no runs'):
        statistics([])
