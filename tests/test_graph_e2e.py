"""End to end: the whole graph as separate processes (once more composed) with the rig
simulator, the standard scenario, evaluated from its recording. The damping must be the
controller's (the slosh barely decays while the liquid moves freely), and no setpoint may leave
the bridge's limits, as seen both in the recording and by the rig simulator, which checks every
setpoint it receives.

In simulated time (the rig in lockstep with the graph) the run is the same on any host, so the
performance checks hold without exceptions; the run must also be valid (no lockstep time-out,
no late command or setpoint, no fade-out on bad input). One run in real time stays for the
wall-clock path, the rehearsal for the rig: its figures belong to the host, so it is held to the
safety checks only."""
import pytest

from benchlib import compare, evaluate
from benchlib.runs import bridge_limits, default_controller, rig_summary, run_experiment

pytestmark = pytest.mark.e2e

PERIOD_S = 1.41           # Dodge, 600 l


def _run(tmp_path_factory, clock, composed=False):
    run_dir = tmp_path_factory.mktemp(f'e2e_standard_{clock}')
    mcap = run_experiment(run_dir, case='600L', scenario='standard', seed=3, quiet=True,
                          clock=clock, composed=composed)
    s = evaluate.series(evaluate.read_run(mcap))
    m = evaluate.metrics(s, bridge_limits())
    m['valid'], m['reasons'] = evaluate.validity(m, s, rig_summary(run_dir))
    m['run_dir'] = run_dir
    return m


@pytest.fixture(scope='module')
def sim_run(tmp_path_factory):
    return _run(tmp_path_factory, 'sim')


@pytest.fixture(scope='module')
def wall_run(tmp_path_factory):
    return _run(tmp_path_factory, 'wall')


def _safe(m):
    assert m['max_stroke_m'] <= bridge_limits()['stroke'] + 1e-9
    assert m['setpoints_outside_limits'] == 0
    assert m['rig_limit_violations'] == 0
    assert m['setpoints_received_by_rig'] > 1000


def test_simulated_time_run_is_valid(sim_run):
    assert sim_run['valid'], sim_run['reasons']


def test_the_same_run_composed_gives_the_same_figures_and_the_same_truth(sim_run,
                                                                         tmp_path_factory):
    """Simulated time: a run is a function of its inputs, not of the host's scheduling - nor of
    how the nodes are put into processes: again with the runtime nodes in one node container
    (graph.yaml's process group, one executor), bit for bit the same."""
    again = _run(tmp_path_factory, 'sim', composed=True)
    assert again['valid'], again['reasons']
    ma, ta = compare.figures(sim_run['run_dir'])
    mb, tb = compare.figures(again['run_dir'])
    assert ma.keys() == mb.keys()
    for key in ma:
        assert ma[key] == pytest.approx(mb[key], abs=1e-9, nan_ok=True), key
    assert ta.shape == tb.shape and (ta == tb).all()


def test_the_batch_simulator_gives_the_graphs_figure_on_the_same_plant(sim_run):
    """The vectorised batch on the graph's schedule (tare, the scenario's free motion, engage at
    the force maximum) and the graph in simulated time: the same cores, the same command timing,
    so the same damping to 0.05 cycles (the cell noise differs)."""
    from slosh_controller import controller_file
    from slosh_design.verify import parse_plant, verify
    from slosh_model.plant_case import load_case
    case = load_case('600L')
    dev = case.truth_deviation      # the graph simulates the case's truth
    spec = (f"k={1 + dev['k']},m_r={1 + dev['m_r']},zeta={1 + dev['zeta']},"
            f"delay={case.rig.drive_delay_s + dev['drive_delay_s']}")
    cf = controller_file.load(controller_file.find(default_controller('600L')), expected_dt=0.005)
    out = verify(cf, case, [parse_plant(spec, case)], fluids=('pendulum',),
                 scenarios=('standard',), as_graph=True, linear_checks=False,
                 say=lambda *a: None)
    batch = out.runs[0].result
    assert batch.cycles_to_10pct == pytest.approx(sim_run['cycles_to_10pct'], abs=0.05)
    assert batch.max_stroke == pytest.approx(sim_run['max_stroke_true_m'], rel=0.1)


def test_excitation_leaves_enough_slosh_and_it_barely_decays_by_itself(sim_run):
    assert sim_run['slosh_amplitude_at_engage_m'] >= 0.05
    assert sim_run['free_motion_decay'] < 0.10


def test_controller_damps_within_three_open_loop_periods(sim_run):
    assert sim_run['cycles_to_10pct'] <= 3.0
    assert sim_run['open_loop_period_s'] == pytest.approx(PERIOD_S, rel=0.08)


def test_stroke_stays_within_the_stroke_loop_target(sim_run):
    assert sim_run['max_stroke_m'] <= 0.040


def test_no_setpoint_left_its_limits_in_simulated_time(sim_run):
    _safe(sim_run)


def test_no_setpoint_left_its_limits_in_real_time(wall_run):
    # whatever the host does to the real-time loop, the limits are the bridge's
    _safe(wall_run)


def test_sim_truth_carries_the_x_coupled_amplitude_that_the_figure_follows(sim_run):
    """The figure follows /sim/truth's x-coupled amplitude (verify's metric); the default fluid
    has no mode without a horizontal force, so every-mode energy gives the same figure."""
    assert sim_run['amplitude_metric'] == 'x_coupled'
    assert sim_run['cycles_to_10pct_energy'] == sim_run['cycles_to_10pct']
