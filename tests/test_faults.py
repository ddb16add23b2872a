"""The fault campaign end to end, two of its faults (the full campaign is ./bench faults): a
frozen load-cell stream (the estimator must flag it, the controller fade out, the platform end
at rest) and a crashed estimator (the controller's watchdog fades out). Each runs the whole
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


def test_in_simulated_time_a_delayed_command_waits_for_one_stamped_the_delay_later():
    """The delay fault in simulated time counts the commands' stamps, not the wall clock: at
    200 Hz a 50 ms delay holds each command until the one ten periods later arrives; once the
    fault is over the held ones go out in order before the new one."""
    import collections
    import threading
    import types
    from benchlib.fault_injector import Injector

    def command(k):
        ns = 5_000_000 * k                                 # 200 Hz stamps
        return types.SimpleNamespace(k=k, header=types.SimpleNamespace(
            stamp=types.SimpleNamespace(sec=ns // 10**9, nanosec=ns % 10**9)))

    sent = []
    fake = types.SimpleNamespace(_queue=collections.deque(), _cv=threading.Condition(),
                                 relayed=0, relay_pub=types.SimpleNamespace(
                                     publish=lambda m: sent.append(m.k)))
    for k in range(15):
        Injector._release_by_stamp(fake, command(k), 0.05)
    assert sent == [0, 1, 2, 3, 4]                          # 10 held: 5 .. 14
    Injector._release_by_stamp(fake, command(15), 0.0)      # the fault is over
    assert sent == list(range(16)) and not fake._queue and fake.relayed == 16
