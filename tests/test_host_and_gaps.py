"""The run-quality figures: CPU steal from a /proc/stat text (the kernel's documented column
order: user nice system idle iowait irq softirq steal guest guest_nice) and wrench gaps."""
import numpy as np
import pytest

from benchlib import evaluate
from benchlib.host import CpuSteal


def stat_line(user, idle, steal):
    return f'cpu  {user} 0 0 {idle} 0 0 0 {steal} 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n'


def test_steal_share_of_the_ticks_in_between(tmp_path):
    stat = tmp_path / 'stat'
    stat.write_text(stat_line(1000, 5000, 100))
    with CpuSteal(stat) as s:
        stat.write_text(stat_line(1600, 5200, 300))   # +600 user, +200 idle, +200 steal
    assert s.fraction == pytest.approx(200 / 1000)


def test_no_proc_stat_means_no_figure(tmp_path):
    with CpuSteal(tmp_path / 'missing') as s:
        pass
    assert s.fraction is None


def test_wrench_gaps_count_holes_of_at_least_100_ms():
    t = np.arange(0.0, 1.0, 0.005)
    t = np.concatenate([t, 1.0995 + np.arange(0, 0.5, 0.005), 1.7 + np.arange(0, 0.1, 0.005)])
    # holes: 1.0 - 0.995 -> 1.0995 is 0.1045 s (counted); 1.5945 -> 1.7 is 0.1055 s (counted)
    assert evaluate.wrench_gaps(t) == 2
    assert evaluate.wrench_gaps(np.arange(0.0, 2.0, 0.005)) == 0
    assert evaluate.wrench_gaps([]) == 0
