"""loop_monitor: counts on hand-made timelines (every figure follows from the timeline)."""
import math

import pytest

from slosh_controller.loop_monitor import LoopMonitor, LoopMonitorError

DT = 0.005


def test_regular_stream_has_no_misses_and_its_rate():
    mon = LoopMonitor(DT)
    for k in range(201):                       # 1 s of samples, each done 2 ms after its stamp
        mon.record(100.0 + k * DT, 100.0 + k * DT + 0.002, busy_s=0.0005)
    snap = mon.snapshot(101.002)
    assert snap['inputs'] == 201
    assert snap['rate_hz'] == pytest.approx(200.0)   # 200 intervals in 1 s after the first
    assert (snap['deadline_misses'] == snap['gaps'] == snap['missed_samples']
            == snap['overruns'] == 0)
    assert snap['last_age_s'] == pytest.approx(0.002) and snap['max_age_s'] == pytest.approx(0.002)
    assert snap['input_age_s'] == pytest.approx(0.002)


def test_late_inputs_gaps_and_overruns_are_counted():
    mon = LoopMonitor(DT)
    stamps = [0.0, 0.005, 0.010, 0.025, 0.030, 0.0305]   # 0.010 -> 0.025: two samples missing
    ages = [0.001, 0.006, 0.001, 0.001, 0.020, 0.001]     # two late (> one period)
    busy = [0.0, 0.0, 0.007, 0.0, 0.0, 0.0]               # one handler overran its period
    for s, a, b in zip(stamps, ages, busy):
        mon.record(s, s + a, b)
    snap = mon.snapshot(0.05)
    assert snap['deadline_misses'] == 2
    assert snap['gaps'] == 1 and snap['missed_samples'] == 2
    assert snap['overruns'] == 1
    assert snap['max_age_window_s'] == pytest.approx(0.020)
    assert snap['max_busy_window_s'] == pytest.approx(0.007)
    # the window restarts; the run totals stay
    again = mon.snapshot(0.06)
    assert again['max_age_window_s'] == 0.0 and again['rate_hz'] == 0.0
    assert again['deadline_misses'] == 2 and again['max_age_s'] == pytest.approx(0.020)


def test_configurable_deadline_and_bad_times():
    mon = LoopMonitor(DT, deadline=0.05)
    mon.record(1.0, 1.04)
    mon.record(1.005, 1.06)
    mon.record(float('nan'), 1.07)             # counted as an input, not timed
    mon.record(1.010, float('inf'))
    snap = mon.snapshot(1.1)
    assert snap['inputs'] == 4 and snap['deadline_misses'] == 1
    assert math.isinf(LoopMonitor(DT).input_age(5.0))
    for kw in (dict(period=0.0), dict(period=DT, deadline=-1.0), dict(period=DT, gap_factor=1.0),
               dict(period=float('nan'))):
        with pytest.raises(LoopMonitorError):
            LoopMonitor(**kw)
