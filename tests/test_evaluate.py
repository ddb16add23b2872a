"""benchlib.evaluate's validity rules on hand-made runs (no graph)."""
from benchlib import evaluate


def _run(late_start):
    events = [(1.0, 'excitation', {'late_start': late_start}), (20.0, 'done', {})]
    return {'events': events, 'truth_t': []}


def test_a_late_start_within_the_lockstep_window_leaves_the_run_valid():
    """Simulated time: the rig waits for a paced source within its window, so a sequencer that
    started 10 ms late still sent every command in time; beyond the window, or on the wall
    clock (no lockstep), the late start is a reason."""
    lockstep = {'lockstep_answers': 1000, 'lockstep_source_window_s': 0.03}
    assert evaluate.validity({}, _run(0.010), lockstep) == (True, [])
    valid, reasons = evaluate.validity({}, _run(0.040), lockstep)
    assert not valid and reasons == ['late_start=0.040s']
    valid, reasons = evaluate.validity({}, _run(0.010), {})
    assert not valid and reasons == ['late_start=0.010s']


def _amplitudes(x_coupled):
    import numpy as np
    return {'truth_slosh_amplitude': np.array([0.10, 0.05]),
            'truth_slosh_amplitude_x_coupled': np.array(x_coupled, dtype=float)}


def test_the_amplitude_metric_picks_its_series_and_names_what_a_recording_lacks():
    """x_coupled (verify's default) follows the modes with a horizontal force; energy every
    mode; a recording made before /sim/truth had the field says so instead of giving nan."""
    import math
    import pytest
    s = _amplitudes([0.09, 0.03])
    assert evaluate.amplitude(s, 'x_coupled').tolist() == [0.09, 0.03]
    assert evaluate.amplitude(s, 'energy').tolist() == [0.10, 0.05]
    with pytest.raises(RuntimeError, match='no slosh_amplitude_x_coupled.*energy metric'):
        evaluate.amplitude(_amplitudes([math.nan, math.nan]), 'x_coupled')
    with pytest.raises(ValueError, match="'x_coupled' or 'energy', got 'first_mode'"):
        evaluate.amplitude(s, 'first_mode')


def test_the_result_line_names_the_metric_where_the_two_amplitudes_differ():
    import bench
    m = {'cycles_to_10pct': 1.4, 'max_stroke_m': 0.02, 'peak_accel_mps2': 0.7,
         'open_loop_period_s': 1.47, 'clock': 'sim', 'sim_speed': 1.0, 'wall_s': 50.0,
         'amplitude_metric': 'x_coupled', 'cycles_to_10pct_energy': 1.4}
    assert 'metric=' not in bench.result_line(m, True, [])
    m['cycles_to_10pct_energy'] = 2.1
    assert 'metric=x_coupled cycles_to_10pct_energy=2.100' in bench.result_line(m, True, [])
    m.update(amplitude_metric='energy', cycles_to_10pct_energy=1.4)
    assert 'metric=energy' in bench.result_line(m, True, [])


def _reports(*counts):
    """A node's /diagnostics series: (stamp, {'fault_disengages': n}), one report per second."""
    return {'slosh_controller': [(float(t), {'fault_disengages': str(n)})
                                 for t, n in enumerate(counts)]}


def test_a_counter_counts_from_the_report_before_the_start_to_the_first_after_the_end():
    """Reports come once per second: what grew between the last report before the start and
    the first report after the end may belong to the run, so it counts; what a later report
    shows (the bench tearing the graph down) does not."""
    run = {'events': [(1.5, 'excitation', {}), (3.5, 'done', {})], 'truth_t': [],
           'diagnostics': _reports(0, 0, 0, 0, 1, 2)}
    # growth 0 -> 1 first seen in the report at 4 s, the first at or after the end (3.5 s)
    assert evaluate.counter_during(run, 'slosh_controller', 'fault_disengages', 1.5, 3.5) \
        == (1, 4.0)
    assert evaluate.validity({}, run) == (False, ['controller_faded_out=1 (report at t=4.00 s)'])
    run['diagnostics'] = _reports(0, 0, 0, 0, 0, 2)     # only after the end: not the run's
    assert evaluate.validity({}, run) == (True, [])
    assert evaluate.counter_during(run, 'slosh_controller', 'fault_disengages', 1.5) == (2, 5.0)
