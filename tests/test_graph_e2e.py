"""End to end: the whole graph as separate processes with the rig simulator, the standard
scenario, evaluated from its recording. The damping must be the controller's (the slosh barely
decays while the liquid moves freely), and no setpoint may leave the bridge's limits, as seen
both in the recording and by the rig simulator, which checks every setpoint it receives."""
import pytest

from benchlib import evaluate
from benchlib.runs import bridge_limits, run_experiment

pytestmark = pytest.mark.e2e

# A run is starved by the host when the hypervisor took a good share of the CPU meanwhile
# (measured from /proc/stat): at 25-40 % steal on this 2-core VM a wrench can arrive 0.2 s late,
# the estimate goes invalid and the controller fades out, as it must; the damping figures of
# that run then say more about the host than about the controller. A starved run that misses a
# performance check is repeated; if every try is starved and misses, the performance tests are
# skipped, naming the figures. A run that misses without steal fails them (that is the graph's
# own fault), and the safety tests hold in every try, starved or not.
STARVED_STEAL = 0.15      # CPU steal share of the run
TRIES = 3
PERIOD_S = 1.41           # Dodge, 600 l

PERFORMANCE = {
    'excitation': lambda m: (m['slosh_amplitude_at_engage_m'] >= 0.05
                             and m['free_motion_decay'] < 0.10),
    'damping': lambda m: (m['cycles_to_10pct'] <= 3.0
                          and abs(m['open_loop_period_s'] / PERIOD_S - 1) <= 0.08),
    'stroke': lambda m: m['max_stroke_m'] <= 0.040,
}


def starved(m):
    steal = m.get('host_cpu_steal')
    return steal is not None and steal >= STARVED_STEAL


def misses(m):
    return [name for name, ok in PERFORMANCE.items() if not ok(m)]


@pytest.fixture(scope='module')
def standard_run(tmp_path_factory):
    tries = []
    for i in range(TRIES):
        run_dir = tmp_path_factory.mktemp(f'e2e_standard{i}')
        mcap = run_experiment(run_dir, case='600L', scenario='standard', seed=3, quiet=True)
        m = evaluate.metrics(evaluate.series(evaluate.read_run(mcap)), bridge_limits())
        m['host_cpu_steal'] = evaluate.host_steal(run_dir)
        tries.append(m)
        if not (misses(m) and starved(m)):
            break
    return tries[-1], tries


def skip_if_starved(m, check):
    if not PERFORMANCE[check](m) and starved(m):
        pytest.skip(f'{check}: the host starved every try of the graph (last: '
                    f'{100 * m["host_cpu_steal"]:.0f} % CPU steal, {m["wrench_gaps"]} wrench gaps '
                    f'>= 0.1 s; cycles_to_10pct {m["cycles_to_10pct"]:.2f}, stroke '
                    f'{m["max_stroke_m"]:.4f} m): not measurable on this machine now')


def test_excitation_leaves_enough_slosh_and_it_barely_decays_by_itself(standard_run):
    m, _ = standard_run
    skip_if_starved(m, 'excitation')
    assert m['slosh_amplitude_at_engage_m'] >= 0.05
    assert m['free_motion_decay'] < 0.10


def test_controller_damps_within_three_open_loop_periods(standard_run):
    m, _ = standard_run
    skip_if_starved(m, 'damping')
    assert m['cycles_to_10pct'] <= 3.0
    assert m['open_loop_period_s'] == pytest.approx(PERIOD_S, rel=0.08)


def test_no_setpoint_left_its_limits(standard_run):
    # in every try, starved or not: the limits are the bridge's, whatever the host does
    _, tries = standard_run
    stroke_envelope = bridge_limits()['stroke']
    for m in tries:
        assert m['max_stroke_m'] <= stroke_envelope + 1e-9
        assert m['setpoints_outside_limits'] == 0
        assert m['rig_limit_violations'] == 0
        assert m['setpoints_received_by_rig'] > 1000


def test_stroke_stays_within_the_stroke_loop_target(standard_run):
    m, _ = standard_run
    skip_if_starved(m, 'stroke')
    assert m['max_stroke_m'] <= 0.040
