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
