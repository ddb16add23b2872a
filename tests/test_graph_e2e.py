"""End to end: the whole graph as separate processes with the rig simulator, the standard
scenario, evaluated from its recording. The damping must be the controller's (the slosh barely
decays while the liquid moves freely), and no setpoint may leave the bridge's limits, as seen
both in the recording and by the rig simulator, which checks every setpoint it receives."""
import pytest

from benchlib import evaluate
from benchlib.runs import bridge_limits, run_experiment

pytestmark = pytest.mark.e2e

# A run is starved by the host when the hypervisor took a good share of the CPU meanwhile
# (measured from /proc/stat): at 25-40 % steal on this 2-core VM the graph missed samples and
# commands by tens of ms (the design covers a drive delay up to 40 ms, not that jitter), and
# the damping and stroke figures then say more about the host than about the controller. Such a
# run is repeated; if every try is starved, the performance tests are skipped, naming the
# figures. The safety tests hold in every try, starved or not. (Gaps without steal are the
# graph's own fault and fail the performance tests.)
STARVED_STEAL = 0.15      # CPU steal share of the run
TRIES = 3


def starved(m):
    steal = m.get('host_cpu_steal')
    return steal is not None and steal >= STARVED_STEAL


@pytest.fixture(scope='module')
def standard_run(tmp_path_factory):
    runs = []
    for i in range(TRIES):
        run_dir = tmp_path_factory.mktemp(f'e2e_standard{i}')
        mcap = run_experiment(run_dir, case='600L', scenario='standard', seed=3, quiet=True)
        s = evaluate.series(evaluate.read_run(mcap))
        m = evaluate.metrics(s, bridge_limits())
        m['host_cpu_steal'] = evaluate.host_steal(run_dir)
        runs.append((m, s))
        if not starved(m):
            break
    m, s = min(runs, key=lambda r: r[0]['host_cpu_steal'] or 0.0)
    return m, s, [r[0] for r in runs]


def skip_if_starved(m):
    if starved(m):
        pytest.skip(f'the host starved every try of the graph (the least starved: '
                    f'{100 * m["host_cpu_steal"]:.0f} % CPU steal, {m["wrench_gaps"]} wrench gaps '
                    f'>= 0.1 s; '
                    f'cycles_to_10pct {m["cycles_to_10pct"]:.2f}, stroke '
                    f'{m["max_stroke_m"]:.4f} m): damping not measurable on this machine now')


def test_excitation_leaves_enough_slosh_and_it_barely_decays_by_itself(standard_run):
    m, _, _ = standard_run
    skip_if_starved(m)
    assert m['slosh_amplitude_at_engage_m'] >= 0.05
    assert m['free_motion_decay'] < 0.10


def test_controller_damps_within_three_open_loop_periods(standard_run):
    m, _, _ = standard_run
    skip_if_starved(m)
    assert m['cycles_to_10pct'] <= 3.0
    assert m['open_loop_period_s'] == pytest.approx(1.41, rel=0.08)   # Dodge, 600 l


def test_no_setpoint_left_its_limits(standard_run):
    # in every try, starved or not: the limits are the bridge's, whatever the host does
    _, _, tries = standard_run
    stroke_envelope = bridge_limits()['stroke']
    for m in tries:
        assert m['max_stroke_m'] <= stroke_envelope + 1e-9
        assert m['setpoints_outside_limits'] == 0
        assert m['rig_limit_violations'] == 0
        assert m['setpoints_received_by_rig'] > 1000


def test_stroke_stays_within_the_stroke_loop_target(standard_run):
    m, _, _ = standard_run
    skip_if_starved(m)
    assert m['max_stroke_m'] <= 0.040
