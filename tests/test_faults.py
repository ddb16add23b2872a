"""The fault campaign end to end, two of its faults (the full campaign is ./bench faults): a
frozen load-cell stream (the estimator must flag it, the controller fade out, the platform end
at rest) and a crashed estimator (the controller's watchdog fades out), the latter once more in
simulated time (the kill at its instant; the fade-out reaching the bridge). Each runs the whole
graph with the rig simulator in its own domain and ports; the rig simulator checks every
setpoint it receives against the bridge limits."""
import json

import pytest

from benchlib import faults

pytestmark = pytest.mark.e2e


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp('faults')
    code = faults.main(['--only', 'frozen_sensor,kill_slosh_estimator', '--out', str(out),
                        '--cycles', '3', '--free-motion', '2', '--fault-at', '1.5',
                        '--observe', '5'])
    summary = json.loads((out / 'faults.json').read_text())
    return code, {r['fault']: r for r in summary['rows']}, summary


@pytest.fixture(scope='module')
def sim_campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp('faults_sim')
    code = faults.main(['--only', 'kill_slosh_estimator,drop_20pct_force', '--clock', 'sim',
                        '--out', str(out), '--cycles', '3', '--free-motion', '2',
                        '--fault-at', '1.5', '--observe', '5'])
    summary = json.loads((out / 'faults.json').read_text())
    rows = {r['fault']: r for r in summary['rows']}
    return code, rows['kill_slosh_estimator'], out / 'kill_slosh_estimator', rows, out


def test_in_simulated_time_the_kill_lands_at_the_fault_instant(sim_campaign):
    """The rig holds at the fault instant until the kill is in: fault_at after the engage,
    rounded up to the 10 ms /clock grid, whatever the wall clock did."""
    code, row = sim_campaign[:2]
    assert code == 0 and row['passed'], row['problems']
    injector = json.loads((sim_campaign[2] / 'injector.json').read_text())
    due = injector['engaged_since'] + 1.5
    assert 0.0 <= injector['fault_time'] - due < 0.01 + 1e-9
    assert injector['fault_time'] * 100.0 == pytest.approx(round(injector['fault_time'] * 100.0),
                                                           abs=1e-6)


def test_without_estimates_the_controllers_fade_out_reaches_the_bridge(sim_campaign):
    """The controller's watchdog commands (no new sample behind them) are taken by the bridge,
    not dropped as repeats of the last estimate's stamp, one per control period while the
    watchdog fades out (its 50 Hz timer alone would give at most a quarter of them)."""
    from benchlib import evaluate
    _, row, run_dir = sim_campaign[:3]
    run = evaluate.read_run(run_dir / 'recording.mcap', topics=['/diagnostics'])
    bridge = evaluate.diagnostics_series(run['/diagnostics'])['command_bridge']
    computed = int(bridge[-1][1]['computed_commands'])
    assert computed > 0.3 * 200 + 1           # fade_s of them at 200 Hz, at least
    assert row['controller_at_end'] == 'disengaged'


def test_no_setpoint_outside_the_limits_at_the_rig(campaign):
    _, rows, summary = campaign
    assert summary['limit_violations'] == 0
    assert all(r['setpoints_at_rig'] > 1000 for r in rows.values())


@pytest.mark.parametrize('name', ['frozen_sensor', 'kill_slosh_estimator'])
def test_fault_passed_and_was_reported(campaign, name):
    _, rows, _ = campaign
    row = rows[name]
    assert row['passed'], row['problems']
    assert row['controller_at_end'] == 'disengaged'
    assert row['time_to_rest_s'] is not None and row['time_to_rest_s'] < 5.0


def test_frozen_sensor_named_by_the_estimator(campaign):
    _, rows, _ = campaign
    assert 'frozen' in rows['frozen_sensor']['diagnostics']


def test_bad_controller_files_are_refused_with_the_problem_named(tmp_path):
    """No graph needed: the campaign's broken files, each refused by the file loader (the
    node adds the peak-gain check, covered by the campaign)."""
    import re
    from slosh_controller import controller_file
    for path, expect in faults.bad_controller_files(tmp_path, 'first_600L'):
        if 'huge_gain' in path:
            continue
        with pytest.raises(controller_file.ControllerFileError) as err:
            controller_file.load(path, expected_dt=0.005)
        assert re.search(expect, str(err.value), re.I), (path, str(err.value))


def test_reports_are_judged_from_diagnostics_values_not_wording():
    """Every expected report is a key/value check; a message saying the same in words is not
    evidence, the value is."""
    for fault in faults.fault_list():
        for report in fault.reported:
            for expect in (report if isinstance(report, tuple) else (report,)):
                assert isinstance(expect, faults.Expect), (fault.name, expect)
    frozen = next(f for f in faults.fault_list() if f.name == 'frozen_sensor')
    worded = [faults.Diag(1.0, 'slosh_estimator', 'invalid: frozen force sensor',
                          {'frozen_sensor': 'False'}, 1)]
    keyed = [faults.Diag(1.0, 'slosh_estimator', 'estimating', {'frozen_sensor': 'True'}, 0),
             faults.Diag(1.2, 'slosh_controller', 'ok', {'state': 'fading'}, 0)]
    assert all(faults._evidence(worded, r) is None for r in frozen.reported)
    assert all(faults._evidence(keyed, r) is not None for r in frozen.reported)
    assert faults._summary(keyed, frozen).startswith('slosh_estimator: frozen_sensor=True')
    latency = faults.Expect('rig_sim', 'latency_p50_ms', '>=', 50.0)
    assert latency.holds({'latency_p50_ms': '50.0'})
    assert not latency.holds({'latency_p50_ms': '49.9'})
    assert not latency.holds({'latency_p50_ms': 'n/a'}) and not latency.holds({})



def test_a_wall_clock_only_fault_is_skipped_in_simulated_time_and_named(tmp_path, capsys):
    """The command delay has no simulated-time meaning (the rig waits for every answer in
    lockstep): --clock sim leaves it out, says why, and the RESULT line names it."""
    assert faults.main(['--only', 'delay_commands_50ms', '--clock', 'sim',
                        '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'skipped in simulated time: delay_commands_50ms (the rig waits' in out
    assert 'RESULT faults_passed=0/0 limit_violations=0 skipped=delay_commands_50ms' in out
    summary = json.loads((tmp_path / 'faults.json').read_text())
    assert list(summary['skipped']) == ['delay_commands_50ms']


def test_the_large_scenario_excites_to_the_issue_amplitudes(tmp_path):
    """--scenario large: the campaign's excitation is the large scenario's (0.12 m of slosh at
    600 l, 0.15 m at 1100 l), with the campaign's own free motion and control time."""
    import yaml
    path = faults.scenario_file(tmp_path / 'scenario.yaml', 3.0, 11.0, scenario='large')
    sc = yaml.safe_load(path.read_text())
    assert sc['excitation']['target_slosh_amplitude'] == {'600L': 0.12, '1100L': 0.15}
    assert (sc['free_motion'], sc['control'], sc['name']) == (3.0, 11.0, 'faults')
    standard = yaml.safe_load(faults.scenario_file(tmp_path / 's.yaml', 3.0, 11.0).read_text())
    assert standard['excitation']['target_slosh_amplitude'] == 0.066


def test_a_run_that_left_the_timeline_before_its_fault_is_void(tmp_path):
    """Simulated time: a late start beyond the paced window, or a lockstep time-out between
    the excitation and the fault, makes the run's fault meet another state; a time-out at or
    after the fault (the kill's own) does not, nor anything on the wall clock."""
    import types
    from slosh_common import topics

    def event(t, phase, **detail):
        stamp = types.SimpleNamespace(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
        return (t, types.SimpleNamespace(header=types.SimpleNamespace(stamp=stamp),
                                         phase=phase, detail=json.dumps(detail)))

    def rig(**counters):
        (tmp_path / 'rig_summary.json').write_text(json.dumps(dict(
            lockstep_answers=5000, lockstep_source_window_s=0.03, **counters)))

    run = {topics.EXPERIMENT_EVENTS.name: [event(21.0, 'excitation', late_start=0.87)]}
    rig(lockstep_timeout_times_s=[], lockstep_source_timeouts_at=[[21.02, 'excitation']])
    assert faults._off_the_timeline(run, tmp_path, 35.0) == \
        'late_start=0.870s, lockstep_source_timeouts=excitation'
    run = {topics.EXPERIMENT_EVENTS.name: [event(21.0, 'excitation', late_start=0.01)]}
    rig(lockstep_timeout_times_s=[12.0, 35.005], lockstep_source_timeouts_at=[])
    assert faults._off_the_timeline(run, tmp_path, 35.0) == ''
    rig(lockstep_timeout_times_s=[30.0], lockstep_source_timeouts_at=[])
    assert faults._off_the_timeline(run, tmp_path, 35.0) == 'lockstep_timeouts=1'
    (tmp_path / 'rig_summary.json').write_text(json.dumps({}))       # the wall clock
    assert faults._off_the_timeline(run, tmp_path, 35.0) == ''


def test_in_simulated_time_a_dropped_wrench_is_waived_not_waited_for(sim_campaign):
    """The injector tells the rig which blocks' wrenches it dropped: each is taken as answered
    (none will be), so no lockstep time-out falls between the fault and the end of the
    observation, and the run is not paced by the wall clock there (254 time-outs before)."""
    row = sim_campaign[3]['drop_20pct_force']
    assert row['passed'], row['problems']
    run_dir = sim_campaign[4] / 'drop_20pct_force'
    injector = json.loads((run_dir / 'injector.json').read_text())
    rig = json.loads((run_dir / 'rig_summary.json').read_text())
    assert injector['dropped'] > 50
    # the mechanism at work: about one waived block per drop (not exactly: the injector counts
    # until it writes its result, the rig until it stops, and a drop after the run reaches a
    # rig that no longer waits; 172 of 176 and 173 of 172 seen); what matters is below
    assert rig['lockstep_waived'] >= 0.9 * injector['dropped']
    window = [t for t in rig['lockstep_timeout_times_s']
              if injector['fault_time'] <= t < injector['observed_until'] - 0.05]
    assert window == []
