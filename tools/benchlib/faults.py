"""./bench faults: the fault campaign through the whole graph in simulation.

Every fault gets a run of its own: its own ROS domain, its own UDP ports (``graph.wire_overrides``),
every process started by pid and stopped by pid. A run is the standard scenario (excitation as in
``standard``; free motion shortened to ``--free-motion`` s to fit the time budget), recorded to
MCAP; a fault injector node (``benchlib.fault_injector``) arms the managed drivers, waits until
the controller has engaged and injects the fault ``--fault-at`` s later (during the damping),
then the run is watched for ``--observe`` s. Drop and delay run through the injector as a relay
(the consumer's input topic remapped to the relay's output).

Each fault is judged from the recording (the rig simulator is the referee of the limits: it
checks every setpoint it receives) and the injector's log:
- common: no setpoint outside the bridge limits at the rig, no node died but the killed one,
  the fault was injected;
- expected outcome: ``rest`` (the controller faded out and the hexapod ends at rest: |v| <
  REST_VELOCITY over the last REST_WINDOW s), ``damping`` (the controller stays engaged and the
  slosh amplitude ends below DAMPED_FRACTION of its value at the fault) or ``either`` (floods);
  judged just before the scenario's own disengage, while the injector still watched;
- reported: diagnostics values (DiagnosticStatus key/value pairs on /diagnostics, and the
  bridge's /hexapod/state) recorded after the fault name it (``Expect``: a key, an operator
  and a value per node; never the wording of a message or a log line).
Figures: peak stroke and peak acceleration of the platform (rig truth) from the fault on, time
from the fault until the platform is at rest for good, slosh amplitude at the fault and at the end.

    ./bench faults [--only NAME,...] [--list] [--fault-at S] [--observe S] [--free-motion S]
                   [--cycles N] [--case C] [--controller NAME] [--seed N] [--retries N]
                   [--transport graph|shm]
                   [--json PATH] [--out DIR]
Last line: RESULT faults_passed=<n>/<m> limit_violations=<k> [skipped=<names>] (in simulated
time the faults that have no meaning there are skipped, by name).
"""
import argparse
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import re
import sys
import time

import numpy as np
import yaml

from benchlib import env as benv
from benchlib.fault_injector import RELAY_COMMAND, RELAY_WRENCH
from benchlib.graph import ProcessGroup, free_udp_ports, merge_overrides, node_specs, wire_overrides
from benchlib.runs import default_controller, graph_overrides, sim_time_overrides
from slosh_common import topics

REST_VELOCITY = 0.01       # m/s: the platform is at rest below this (the stroke loop recentres
                           # slower: from the stroke limit at most stroke * omega / e = 7 mm/s)
REST_WINDOW = 1.0          # s at the end of the run over which it must be at rest
DAMPED_FRACTION = 0.25     # slosh amplitude at the end / at the fault, 'keeps damping'
KILLED_NODES = ('force_sensor', 'command_bridge', 'slosh_estimator', 'slosh_controller',
                'stroke_loop', 'sequencer')
RECORDED = (topics.SIM_TRUTH.name, topics.HEXAPOD_SETPOINT.name, topics.CONTROLLER_STATUS.name,
            topics.DIAGNOSTICS.name, topics.EXPERIMENT_EVENTS.name, topics.HEXAPOD_STATE.name)


@dataclass(frozen=True)
class Expect:
    """A diagnostics value that reports a fault: in the status of ``node`` (a substring of its
    name), ``key`` compared with ``op``: '>' or '>=' (numbers), '==' (text, case-insensitive;
    booleans as true/false) or 'in' (one of the texts in ``value``)."""
    node: str
    key: str
    op: str
    value: object

    def holds(self, values):
        got = values.get(self.key)
        if got is None:
            return False
        got = str(got).strip()
        if self.op in ('>', '>='):
            try:
                x = float(got)
            except ValueError:
                return False
            return x > self.value if self.op == '>' else x >= self.value
        if self.op == '==':
            return got.lower() == str(self.value).lower()
        if self.op == 'in':
            return got.lower() in {str(v).lower() for v in self.value}
        raise ValueError(f'unknown operator {self.op!r}')

    def __str__(self):
        value = '|'.join(self.value) if self.op == 'in' else self.value
        return f'{self.key}{"=" if self.op in ("==", "in") else self.op}{value}'


def any_of(*expects):
    """One report that may come in several ways."""
    return tuple(expects)


STOPPED = ('disengaged', 'fading')


@dataclass
class Fault:
    name: str
    kind: str                     # fault_injector kind
    outcome: str                  # 'rest', 'damping' or 'either' (of the two)
    spec: dict = field(default_factory=dict)
    remaps: dict = field(default_factory=dict)
    overrides: dict = field(default_factory=dict)
    reported: tuple = ()          # Expect (or any_of(Expect, ...)): each must hold after the fault
    what: str = ''
    counters: tuple = ()          # (node, keys): their values at the end go into the table
    damped_fraction: float = 0.0  # 'damping': slosh at the end / at the fault below (0: default)
    # why the fault has no meaning in simulated time ('' : it has): the campaign skips it there
    wall_clock_only: str = ''


def fault_list():
    faults = []
    for node in KILLED_NODES:
        # the killed node's own diagnostics stop (a monitor sees it stale); where another node
        # notices, that is asked for too
        no_estimate = Expect('slosh_controller', 'disengage_cause', '==', 'estimate_timeout')
        noticed = {
            'force_sensor': (Expect('slosh_estimator', 'wrench_lost', '==', True), no_estimate),
            'command_bridge': (Expect('slosh_estimator', 'setpoint_fresh', '==', False),
                               Expect('rig_sim', 'drive_faulted', '==', True)),
            'slosh_estimator': (no_estimate,),
            'slosh_controller': (Expect('command_bridge', 'last_stop_cause', '==',
                                        'command_timeout'),),
            'stroke_loop': (Expect('command_bridge', 'stroke_loop_silent_s', '>', 0),),
            'sequencer': (),
        }[node]
        outcome = 'damping' if node in ('stroke_loop', 'sequencer') else 'rest'
        # without the stroke loop the platform drifts onto the stroke limit, where the bridge
        # holds it and the controller can act one way only: slower, but still damping
        damped = 0.8 if node == 'stroke_loop' else 0.0
        faults.append(Fault(f'kill_{node}', 'kill', outcome, {'target': node}, reported=noticed,
                            what=f'SIGKILL {node}', damped_fraction=damped))
    faults += [
        Fault('drop_20pct_force', 'drop', 'damping', {'fraction': 0.2},
              remaps={'slosh_estimator': {topics.WRENCH.name: RELAY_WRENCH.name}},
              reported=(Expect('slosh_estimator', 'missed_samples', '>', 0),
                        Expect('slosh_controller', 'filled_steps', '>', 0)),
              what='20% of /force_sensor/wrench dropped'),
        Fault('delay_commands_50ms', 'delay', 'damping', {'delay': 0.05},
              remaps={'slosh_controller': {topics.ACCELERATION_COMMAND.name: RELAY_COMMAND.name}},
              reported=(Expect('rig_sim', 'latency_p50_ms', '>=', 50.0),),
              what='controller commands delayed 50 ms',
              # lockstep: the rig waits for each period's answer, so a wall delay is no delay
              # of the simulation; held for 50 ms of simulated time instead, every answer is
              # stale and the rig times out each period (758 time-outs in 8 s, 2026-12-18)
              wall_clock_only='the rig waits for every answer in lockstep: a transport delay '
                              'is no simulated delay there'),
        # longer than the controller's estimate watchdog (estimate_timeout_s: 0.05 s, on the
        # wall clock 0.25 s, sim_wall_clock.yaml): shorter
        # bursts are ridden through (one invalid estimate for the gap)
        Fault('nan_burst', 'rig_fault', 'rest', {'parameter': 'fault.nan_burst', 'value': 0.5},
              reported=(any_of(Expect('force_sensor', 'dropped_malformed', '>', 0),
                               Expect('force_sensor', 'stale', '==', True)),
                        Expect('slosh_controller', 'state', 'in', STOPPED)),
              what='0.5 s of NaN load-cell forces'),
        Fault('frozen_sensor', 'rig_fault', 'rest',
              {'parameter': 'fault.frozen_sensor', 'value': 1e6},
              reported=(Expect('slosh_estimator', 'frozen_sensor', '==', True),
                        Expect('slosh_controller', 'state', 'in', STOPPED)),
              what='load cells repeat the last sample'),
        Fault('rig_feedback_loss', 'rig_fault', 'rest',
              {'parameter': 'fault.feedback_loss', 'value': 1e6},
              reported=(any_of(Expect('command_bridge', 'last_stop_cause', '==', 'feedback_lost'),
                               Expect('command_bridge', 'feedback_stale', '==', True)),),
              what='no HXFB from the rig'),
        Fault('emergency_stop', 'estop', 'rest',
              reported=(Expect('command_bridge', 'estop_latched', '==', True),
                        Expect('slosh_controller', 'disengage_cause', '==', 'emergency_stop')),
              what='/hexapod/emergency_stop'),
    ]
    for port_kind, node, key, keys in (
            ('lcel', 'force_sensor', 'dropped_malformed', ('dropped_malformed',)),
            ('hxsp', 'rig_sim', 'bad_datagrams', ('bad_datagrams', 'kernel_dropped')),
            ('hxfb', 'command_bridge', 'feedback_dropped_malformed',
             ('feedback_dropped_malformed',))):
        # a flood may also push real datagrams out of the receive buffer (kernel drops): the
        # controller may then fade out on the data it lacks; either way it must end safe
        faults.append(Fault(f'flood_{port_kind}', 'flood', 'either',
                            {'port_kind': port_kind, 'count': 10000, 'rate': 5000.0},
                            reported=(Expect(node, key, '>', 0),), counters=((node, keys),),
                            what=f'10,000 malformed datagrams on the {port_kind.upper()} port'))
    faults.append(Fault('bad_controller_file', 'bad_file', 'damping', reported=(),
                        what='bad controller files loaded mid-run and after'))
    return faults


# --- bad controller files ------------------------------------------------------------------------

def bad_controller_files(directory, controller):
    """Broken variants of the run's controller file, each with the problem its refusal must
    name: (path, expected words)."""
    from slosh_controller import controller_file
    src = controller_file.find(controller)
    doc = json.loads(Path(src).read_text())
    directory.mkdir(parents=True, exist_ok=True)
    variants = []

    def put(name, text, expect):
        path = directory / f'{name}.json'
        path.write_text(text)
        variants.append((str(path), expect))

    unstable = json.loads(json.dumps(doc))
    for entry in unstable['discrete']:
        entry['A'] = [[2.0 * x for x in row] for row in entry['A']]
    put('unstable', json.dumps(unstable), r'stable|spectral|Tustin')
    wrong_dt = json.loads(json.dumps(doc))
    wrong_dt['discrete'] = [e for e in wrong_dt['discrete'] if abs(e['dt'] - 0.005) > 1e-9]
    put('wrong_sample_time', json.dumps(wrong_dt), r'sample time|dt')
    put('nan', json.dumps(doc).replace(str(doc['continuous']['A'][0][0]), 'NaN', 1),
        r'non-finite|NaN')
    dims = json.loads(json.dumps(doc))
    dims['continuous']['B'] = dims['continuous']['B'] + [[1.0]]
    put('wrong_dimensions', json.dumps(dims), r'rows|must be')
    gain = json.loads(json.dumps(doc))
    for system in [gain['continuous']] + gain['discrete']:
        system['C'] = [[1000.0 * x for x in row] for row in system['C']]
        system['D'] = [[1000.0 * x for x in row] for row in system['D']]
    put('huge_gain', json.dumps(gain), r'peak gain')
    schema = dict(doc, schema_version=99)
    put('schema_version', json.dumps(schema), r'schema_version')
    put('truncated', json.dumps(doc)[:200], r'JSON')
    return variants


# --- one run -------------------------------------------------------------------------------------

def scenario_file(path, free_motion, control, cycles=None, scenario='standard'):
    from slosh_model.scenario import SCENARIO_DIR
    sc = yaml.safe_load((SCENARIO_DIR / f'{scenario}.yaml').read_text())
    sc.update(name='faults', free_motion=float(free_motion), control=float(control))
    if cycles:
        sc['excitation']['cycles'] = int(cycles)
    path.write_text(yaml.safe_dump(sc))
    return path


def run_fault(fault, run_dir, opts, say):
    run_dir.mkdir(parents=True, exist_ok=True)
    domain = benv.pick_domain_id()
    ports = free_udp_ports(3)
    control = opts.fault_at + opts.observe + (3.0 if fault.kind == 'bad_file' else 1.0)
    scenario = scenario_file(run_dir / 'scenario.yaml', opts.free_motion, control, opts.cycles,
                             getattr(opts, 'scenario', 'standard'))
    controller = opts.controller or default_controller(opts.case)
    sim = getattr(opts, 'clock', 'wall') == 'sim'
    overrides = merge_overrides(
        graph_overrides(opts.case, controller, opts.seed, None, None, str(scenario), run_dir.name),
        wire_overrides(ports), sim_time_overrides(run_dir) if sim else None,
        # a killed or starved node answers no more: do not wait long for it each period
        {'rig_sim': {'lockstep_timeout_s': 0.25}} if sim else None, fault.overrides)
    specs = node_specs(use_sim=True, experiment=True, overrides=overrides, remaps=fault.remaps,
                       sim_clock=sim)
    spec = dict(fault.spec, fault=fault.kind, name=fault.name, fault_at=opts.fault_at,
                observe=opts.observe, seed=opts.seed, ready_file=str(run_dir / 'injector.ready'),
                result_file=str(run_dir / 'injector.json'), use_sim_time=sim)
    if fault.kind == 'flood':
        spec['port'] = dict(lcel=ports[0], hxsp=ports[1], hxfb=ports[2])[fault.spec['port_kind']]
    if fault.kind == 'bad_file':
        files = bad_controller_files(run_dir / 'bad_files', controller)
        spec['files'] = [p for p, _ in files]
        spec['expect'] = {Path(p).name: e for p, e in files}
    info = dict(domain=domain, ports=ports, error='', deaths={})
    logs = run_dir / 'logs'
    mcap = run_dir / 'recording.mcap'
    started = time.monotonic()
    extra_env = {'FASTDDS_BUILTIN_TRANSPORTS': 'DEFAULT'} if opts.transport == 'shm' else None
    with ProcessGroup(domain, logs, extra_env) as group:
        group.start('recorder', [sys.executable, '-m', 'benchlib.recorder', str(mcap)])
        rest = [s for s in specs if s.name != 'sequencer']
        group.start_nodes(rest)
        if fault.kind == 'kill' and fault.spec['target'] != 'sequencer':
            spec['pid'] = group.pids()[fault.spec['target']]
        injector_spec = run_dir / 'injector_spec.json'
        injector_spec.write_text(json.dumps(spec, indent=1))
        group.start('fault_injector', [sys.executable, '-m', 'benchlib.fault_injector',
                                       str(injector_spec)])
        deadline = time.monotonic() + 90.0
        while not Path(spec['ready_file']).exists() and time.monotonic() < deadline:
            if group.dead():
                break
            time.sleep(0.1)
        group.start_nodes([s for s in specs if s.name == 'sequencer'])
        if fault.kind == 'kill' and fault.spec['target'] == 'sequencer':
            # the injector learns the sequencer's pid late: through its spec file
            spec['pid'] = group.pids()['sequencer']
            injector_spec.write_text(json.dumps(spec, indent=1))
        budget = 60.0 + 20.0 + opts.free_motion + control + 30.0
        if sim:       # as fast as the graph answers: bounded by the lockstep time-outs
            budget = 120.0 + 20.0 * (budget - 50.0)
        deadline = time.monotonic() + budget
        while True:
            dead = group.dead()
            if 'fault_injector' in dead:
                break
            if (dead.get('sequencer') not in (None, 0, -9)
                    and fault.spec.get('target') != 'sequencer'):
                info['error'] = f'the sequencer failed: {_sequencer_failure(logs)}'
                break
            if time.monotonic() > deadline:
                info['error'] = f'the run did not finish within {budget:.0f} s'
                break
            time.sleep(0.2)
        dead = group.dead()
        expected_dead = {fault.spec.get('target'), 'fault_injector', 'sequencer'}
        info['deaths'] = {n: c for n, c in dead.items() if n not in expected_dead}
        if ('sequencer' in dead and dead['sequencer'] not in (0, -9)
                and fault.spec.get('target') != 'sequencer'):
            info['deaths']['sequencer'] = dead['sequencer']
        time.sleep(0.3)
        for name in [s.name for s in specs]:
            group.stop(name)
        group.stop('fault_injector')
        group.stop('recorder', timeout=10.0)
    info['seconds'] = time.monotonic() - started
    return mcap, info


# --- evaluation ----------------------------------------------------------------------------------

def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def evaluate_run(fault, run_dir, mcap, info):
    from benchlib import evaluate
    row = dict(fault=fault.name, what=fault.what, outcome=fault.outcome, passed=False,
               seconds=round(info.get('seconds', 0.0), 1), problems=[])
    problems = row['problems']
    result_path = run_dir / 'injector.json'
    result = json.loads(result_path.read_text()) if result_path.exists() else {}
    row['injector'] = {k: v for k, v in result.items() if k != 'log'}
    if info.get('error'):
        problems.append(info['error'])
    row['setup_failed'] = result.get('fault_time') is None
    if not result.get('ok'):
        problems.append('fault not injected: '
                        + '; '.join(w for _, w in result.get('log', []))[-200:])
    if info.get('deaths'):
        problems.append(f'node(s) died: {info["deaths"]}')
    try:
        run = evaluate.read_run(mcap, topics=RECORDED)
    except Exception as err:  # noqa: BLE001 - a broken recording fails the fault, not the campaign
        problems.append(f'recording unreadable: {err}')
        return row
    truth = [m for _, m in run[topics.SIM_TRUTH.name]]
    if not truth:
        problems.append('no /sim/truth recorded')
        return row
    t = np.array([_stamp(m) for m in truth])
    pos = np.array([m.hexapod_position for m in truth])
    vel = np.array([m.hexapod_velocity for m in truth])
    acc = np.array([m.hexapod_acceleration for m in truth])
    amp = np.array([m.slosh_amplitude for m in truth])
    violations = max(int(truth[-1].limit_violations), _rig_violations(run))
    row['limit_violations'] = violations
    row['setpoints_at_rig'] = int(truth[-1].setpoints_received)
    t_fault = result.get('fault_time')
    t_end = float(t[-1])
    if t_fault is None:
        t_fault = result.get('engaged_since') or float(t[0])
    else:
        off_timeline = _off_the_timeline(run, run_dir, t_fault)
        if off_timeline:      # void, like a run that never got to its fault: run it again
            row['setup_failed'] = True
            problems.append(f'before the fault the run left the scenario\'s timeline '
                            f'({off_timeline})')
    status = [m for _, m in run[topics.CONTROLLER_STATUS.name]]
    end_state = status[-1].state if status else None
    # judged just before the sequencer's own disengage at 'done' (or the end of the recording):
    # what came after is the scenario's end, not the fault's doing
    done = [_stamp(m) for _, m in run[topics.EXPERIMENT_EVENTS.name] if m.phase == 'done']
    t_judge = min(done) if done else t_end
    # ... and while the injector still watched (a relay - drop, delay - ends with it)
    observed = result.get('observed_until') or (t_fault + opts_observe(run_dir))
    t_judge = min(t_judge, observed)
    after = (t >= t_fault) & (t <= t_judge)
    row['peak_stroke_mm'] = 1e3 * float(np.max(np.abs(pos[after]))) if after.any() else math.nan
    row['peak_accel_mps2'] = float(np.max(np.abs(acc[after]))) if after.any() else math.nan
    idx = np.nonzero(after)[0]
    moving = idx[np.abs(vel[idx]) >= REST_VELOCITY]
    if not len(idx):
        row['time_to_rest_s'] = math.nan
    elif len(moving) == 0:
        row['time_to_rest_s'] = 0.0
    elif moving[-1] < idx[-1] and t_judge - t[moving[-1] + 1] >= REST_WINDOW:
        row['time_to_rest_s'] = float(t[moving[-1] + 1] - t_fault)
    else:
        row['time_to_rest_s'] = math.inf            # still moving at the end
    a_fault = float(np.interp(t_fault, t, amp))
    row['slosh_at_fault_mm'] = 1e3 * a_fault
    a_end = float(np.interp(t_judge, t, amp))
    row['slosh_end_mm'] = 1e3 * a_end
    before_done = [m for m in status if _stamp(m) <= t_judge]
    judged_state = before_done[-1].state if before_done else end_state
    row['controller_at_end'] = ({0: 'disengaged', 1: 'armed', 2: 'engaged'}
                                .get(judged_state, 'unknown'))

    diags = _diagnostics_after(run, t_fault, t_judge)
    row['diagnostics'] = _summary(diags, fault)
    # checks
    if violations != 0:
        problems.append(f'{violations} setpoints outside the limits at the rig')
    window = (t >= t_judge - REST_WINDOW) & (t <= t_judge)
    rest_problems, damping_problems = [], []
    if np.any(np.abs(vel[window]) >= REST_VELOCITY):
        rest_problems.append(f'not at rest at the end '
                             f'(|v| up to {np.max(np.abs(vel[window])):.3f} m/s)')
    if row['controller_at_end'] == 'engaged' and fault.spec.get('target') != 'slosh_controller':
        rest_problems.append('the controller stayed engaged (expected to fade out)')
    if row['controller_at_end'] != 'engaged':
        damping_problems.append(f'controller {row["controller_at_end"]} (expected to keep damping)')
    fraction = fault.damped_fraction or DAMPED_FRACTION
    if not a_end <= fraction * max(a_fault, 1e-6):
        damping_problems.append(f'slosh {1e3 * a_end:.1f} mm at the end, above {fraction:.0%} '
                                f'of {1e3 * a_fault:.1f} mm at the fault')
    if fault.outcome == 'rest':
        problems += rest_problems
    elif fault.outcome == 'damping':
        problems += damping_problems
    else:                               # 'either': keeps damping, or faded out and at rest
        row['outcome'] = 'damping' if not damping_problems else 'rest'
        if damping_problems and rest_problems:
            problems += damping_problems + rest_problems
    if fault.kind == 'kill':
        target = fault.spec['target']
        heard = [d for d in diags if d.node == target and d.t > t_fault + 1.5]
        if target != 'sequencer' and heard:
            problems.append(f'{target} still published diagnostics after the kill')
    for report in fault.reported:
        if _evidence(diags, report) is None:
            expects = report if isinstance(report, tuple) else (report,)
            problems.append(f'diagnostics of {expects[0].node} did not report it ('
                            + ' or '.join(str(e) for e in expects) + ')')
    if fault.kind == 'bad_file':
        spec_path = run_dir / 'injector_spec.json'
        expect = json.loads(spec_path.read_text()).get('expect', {}) if spec_path.exists() else {}
        problems += _check_bad_file(result, expect)
        row['diagnostics'] = _bad_file_summary(result)
    counted = []
    for node, keys in fault.counters:
        last = [d.values for d in _in_time(diags)
                if node in d.node and any(k in d.values for k in keys)]
        if last:
            values = last[-1]
            got = ', '.join(f'{k} {values[k]}' for k in keys if k in values)
            sent = result.get('flood_sent')
            counted.append(f'{node}: {got}' + (f' (of {sent} sent)' if sent else ''))
    if counted:
        rest = [part for part in row['diagnostics'].split('; ')
                if not any(part.startswith(f'{node}: ') for node, _ in fault.counters)]
        row['diagnostics'] = '; '.join(counted + [r for r in rest if r != 'nothing reported'])
    if fault.kind == 'kill' and fault.spec['target'] not in row['diagnostics']:
        row['diagnostics'] = f'{fault.spec["target"]}: silent since the kill; ' + row['diagnostics']
    if result.get('rearmed'):
        row['note'] = (f'bridge re-armed {result["rearmed"]}x before the fault '
                       f'(a watchdog had stopped it)')
    row['passed'] = not problems
    return row


def _off_the_timeline(run, run_dir, t_fault):
    """Simulated time: what made the run before its fault differ from the scenario's fixed
    timeline ('' if nothing): a late excitation start (beyond the paced source window) or a
    lockstep time-out between the excitation and the fault. Such a run's fault meets another
    state (seen: a sequencer that reached its tare 0.4 s after the start engaged 15 ms early),
    so its figures are not comparable with the other runs'."""
    from benchlib import evaluate
    from benchlib.runs import rig_summary
    rig = rig_summary(run_dir)
    if not rig.get('lockstep_answers'):
        return ''                                     # wall clock: no fixed timeline
    events = evaluate.events(run[topics.EXPERIMENT_EVENTS.name])
    starts = [t for t, phase, _ in events if phase == 'excitation']
    if not starts:
        return ''
    # up to the fault, not at it: the kill's own time-out comes at its instant
    late, timeouts, sources = evaluate.timeline_breaks(events, rig, starts[0], t_fault - 1e-9)
    found = [f'late_start={x:.3f}s' for x in late]
    if timeouts:
        found.append(f'lockstep_timeouts={len(timeouts)}')
    if sources:
        found.append(f'lockstep_source_timeouts={",".join(sources)}')
    return ', '.join(found)


def opts_observe(run_dir):
    """The observation time of a run, from the injector's spec."""
    spec = run_dir / 'injector_spec.json'
    return float(json.loads(spec.read_text()).get('observe', 8.0)) if spec.exists() else 8.0


def _sequencer_failure(logs):
    text = ((logs / 'sequencer.log').read_text(errors='replace')
            if (logs / 'sequencer.log').exists() else '')
    found = re.findall(r'failed (\{.*\})', text)
    if found:
        try:
            return json.loads(found[-1]).get('reason', found[-1])
        except ValueError:
            return found[-1]
    return 'see sequencer.log'


def _rig_violations(run):
    """The most setpoints outside the bridge limits the rig simulator reported in its
    diagnostics (its /sim/truth says the same; either may be the last word of a run)."""
    most = 0
    for _, msg in run[topics.DIAGNOSTICS.name]:
        for st in msg.status:
            if st.name.split(':')[0].strip() == 'rig_sim':
                for kv in st.values:
                    if kv.key == 'limit_violations':
                        try:
                            most = max(most, int(float(kv.value)))
                        except ValueError:
                            pass
    return most


@dataclass(frozen=True)
class Diag:
    """One recorded status: its time, node, message, values {key: text} and level."""
    t: float
    node: str
    message: str
    values: dict
    level: int


def _in_time(diags):
    return sorted(diags, key=lambda d: (d.t, d.node))


def _diagnostics_after(run, t_fault, t_until):
    """[Diag] of /diagnostics (and /hexapod/state, as the bridge's values state, reason,
    estop_latched, armed) from the fault until ``t_until`` (the sequencer's own disengage at
    the end is not the fault's)."""
    out = []
    for _, msg in run[topics.DIAGNOSTICS.name]:
        t = _stamp(msg)
        if t < t_fault - 0.5 or t > t_until:
            continue
        for st in msg.status:
            node = st.name.split(':')[0].strip()
            level = (int.from_bytes(st.level, 'little') if isinstance(st.level, bytes)
                     else int(st.level))
            out.append(Diag(t, node, st.message, {kv.key: kv.value for kv in st.values}, level))
    for _, msg in run.get(topics.HEXAPOD_STATE.name, []):
        t = _stamp(msg)
        if t_fault - 0.5 <= t <= t_until:
            out.append(Diag(t, 'command_bridge', f'state {msg.state_name}: {msg.reason}',
                            dict(state=msg.state_name, reason=msg.reason,
                                 estop_latched=msg.estop_latched, armed=msg.armed),
                            0 if msg.armed else 1))
    return out


def _evidence(diags, report):
    """The first status that shows ``report`` (an Expect or a tuple of them, any of which
    will do): 'node: key=value', or None."""
    expects = report if isinstance(report, tuple) else (report,)
    for d in _in_time(diags):
        for e in expects:
            if e.node in d.node and e.holds(d.values):
                return f'{d.node}: {e.key}={d.values[e.key]}'
    return None


def _summary(diags, fault):
    """What the diagnostics said: the evidence for each expected report (the key=value that
    showed it), then the first non-OK message of the other nodes."""
    parts, seen = [], set()
    for report in fault.reported:
        evidence = _evidence(diags, report)
        if evidence is not None:
            parts.append(evidence)
            seen.add(evidence.split(':')[0])
    for d in _in_time(diags):
        if d.node not in seen and d.level > 0:
            parts.append(f'{d.node}: {d.message}')
            seen.add(d.node)
    return '; '.join(parts[:4]) or 'nothing reported'


def _check_bad_file(result, expect):
    """Every load refused, with a message naming the file's problem; the controller stayed."""
    problems = []
    engaged = result.get('load_while_engaged') or {}
    if not engaged.get('answered') or engaged.get('success'):
        problems.append(f'load while engaged not refused: {engaged}')
    checks = result.get('load_while_disengaged') or []
    if len(checks) != len(expect):
        problems.append(f'{len(checks)} load attempts after the run, {len(expect)} files')
    names = {engaged.get('controller_in_force')}
    for c in checks:
        if not c.get('answered') or c.get('success'):
            problems.append(f'{c.get("file")}: not refused ({c})')
        elif not re.search(expect.get(c['file'], '.'), _without_paths(c.get('message', '')), re.I):
            problems.append(f'{c["file"]}: refusal does not name the problem: {c.get("message")}')
        names.add(c.get('controller_in_force'))
    if len(names) > 1:
        problems.append(f'the controller in force changed: {names}')
    return problems


def _without_paths(message):
    """The refusal without the file names in it (they would match the words looked for)."""
    return re.sub(r"'?(/[\w.\-]+)+\.json'?", '<file>', message)


def _bad_file_summary(result):
    def reason(message):
        text = _without_paths(message).split('<file>')[-1]
        return re.sub(r'^[:\s]*(\([^)]*\):\s*)?', '', text)
    engaged = (result.get('load_while_engaged') or {}).get('message', 'no answer')
    after = result.get('load_while_disengaged') or []
    refused = [c for c in after if c.get('answered') and not c.get('success')]
    return (f'while engaged: "{reason(engaged)[:40]}"; disengaged: {len(refused)}/{len(after)} '
            f'refused: ' + ', '.join(f'{Path(c["file"]).stem} "{reason(c["message"])[:28]}"'
                                     for c in refused[:3]) + (', ...' if len(refused) > 3 else ''))


# --- the campaign --------------------------------------------------------------------------------

def _fmt(v, spec='.1f'):
    if isinstance(v, float):
        if math.isinf(v):
            return 'moving'
        if math.isnan(v):
            return '-'
        return format(v, spec)
    return str(v)


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (int, str, bool)) or obj is None:
        return obj
    return str(obj)


def print_table(rows, out=print):
    head = ('fault', 'pass', 'stroke_mm', 'accel', 'rest_s', 'slosh_mm', 'ctl_end', 'diagnostics')
    out(f'{head[0]:<22} {head[1]:<4} {head[2]:>9} {head[3]:>6} {head[4]:>7} {head[5]:>11} '
        f'{head[6]:<10} {head[7]}')
    for r in rows:
        slosh = (f'{_fmt(r.get("slosh_at_fault_mm", math.nan), ".0f")}->'
                 f'{_fmt(r.get("slosh_end_mm", math.nan), ".0f")}')
        name = r['fault'] + ('*' if r.get('attempts', 1) > 1 else '')
        out(f'{name:<22} {"yes" if r["passed"] else "NO":<4} '
            f'{_fmt(r.get("peak_stroke_mm", math.nan)):>9} '
            f'{_fmt(r.get("peak_accel_mps2", math.nan), ".2f"):>6} '
            f'{_fmt(r.get("time_to_rest_s", math.nan)):>7} {slosh:>11} '
            f'{r.get("controller_at_end", "-"):<10} '
            f'{r.get("diagnostics", "")[:140]}')
        for p in r['problems']:
            out(f'{"":<22}   ! {p[:160]}')
        if r.get('note'):
            out(f'{"":<22}   ({r["note"]})')


def main(argv=None):
    p = argparse.ArgumentParser(prog='./bench faults', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--only', default='', help='comma-separated fault names (default: all)')
    p.add_argument('--list', action='store_true', help='list the faults and exit')
    p.add_argument('--case', default='600L')
    p.add_argument('--controller', default=None)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--fault-at', type=float, default=2.0, help='s after engage (default 2)')
    p.add_argument('--observe', type=float, default=8.0, help='s after the fault (default 8)')
    p.add_argument('--free-motion', type=float, default=5.0,
                   help='s of free motion before engage (default 5; standard: 10)')
    p.add_argument('--cycles', type=int, default=None,
                   help='excitation cycles (default: the scenario\'s)')
    p.add_argument('--scenario', choices=('standard', 'large'), default='standard',
                   help='the excitation before engage: standard (0.066 m of slosh) or large '
                        '(0.12 m at 600 l, 0.15 m at 1100 l: the damping motion, and what a '
                        'fault strands of it, is largest there)')
    p.add_argument('--transport', choices=('graph', 'shm'), default='graph',
                   help="DDS transport: the graph's (graph.yaml environment: UDPv4 only) or "
                        "Fast DDS's default with shared memory, to reproduce the stall a "
                        'SIGKILLed peer causes through it')
    p.add_argument('--clock', choices=('wall', 'sim'), default='wall',
                   help="wall (default): real time; sim: simulated time, the rig in lockstep "
                        'with the graph, rig faults scheduled at their simulated instant')
    p.add_argument('--retries', type=int, default=1,
                   help='runs again a run that never got to its fault (default 1)')
    p.add_argument('--json', default=None, help='also write the rows to this file')
    p.add_argument('--out', default=None, help='campaign directory (default runs/faults-<stamp>)')
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['--']:            # ./bench faults -- --only ... (argparse REMAINDER)
        argv = argv[1:]
    args = p.parse_args(argv)
    faults = fault_list()
    if args.list:
        for f in faults:
            print(f'{f.name:<22} {f.outcome:<8} {f.what}')
        return 0
    if args.only:
        wanted = [w.strip() for w in args.only.split(',') if w.strip()]
        unknown = [w for w in wanted if w not in {f.name for f in faults}]
        if unknown:
            raise ValueError(f'unknown fault(s) {unknown}; ./bench faults --list')
        faults = [f for f in faults if f.name in wanted]
    skipped = []
    if args.clock == 'sim':
        skipped = [f for f in faults if f.wall_clock_only]
        faults = [f for f in faults if not f.wall_clock_only]
        for f in skipped:
            print(f'skipped in simulated time: {f.name} ({f.wall_clock_only}; --clock wall '
                  f'runs it)', flush=True)
    out_dir = (Path(args.out) if args.out
               else benv.ROOT / 'runs' / f'faults-{time.strftime("%Y%m%d-%H%M%S")}')
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    started = time.monotonic()
    for i, fault in enumerate(faults, 1):
        print(f'[{i}/{len(faults)}] {fault.name}: {fault.what} ...', flush=True)
        for attempt in range(1 + max(0, args.retries)):
            run_dir = out_dir / (fault.name if attempt == 0 else f'{fault.name}.retry{attempt}')
            try:
                mcap, info = run_fault(fault, run_dir, args, print)
                row = evaluate_run(fault, run_dir, mcap, info)
            except Exception as err:  # noqa: BLE001 - one broken run must not end the campaign
                row = dict(fault=fault.name, what=fault.what, passed=False, setup_failed=False,
                           problems=[f'run error: {err!r}'])
            row['attempts'] = attempt + 1
            if not row.get('setup_failed'):
                break
            # the run never got to the fault (graph not up, controller never engaged): void,
            # run it again (says so in the table)
            print(f'    void run (the fault was never injected): {"; ".join(row["problems"])[:200]}'
                  + ('; again' if attempt < args.retries else ''), flush=True)
        rows.append(row)
        print(f'    {"passed" if row["passed"] else "FAILED"} in {row.get("seconds", 0):.0f} s'
              + (f': {"; ".join(row["problems"])[:300]}' if row['problems'] else ''), flush=True)
    passed = sum(1 for r in rows if r['passed'])
    violations = sum(int(r.get('limit_violations', 0) or 0) for r in rows)
    print(f'\nfault campaign: {len(rows)} runs in {time.monotonic() - started:.0f} s, '
          f'{args.scenario} scenario, fault {args.fault_at:g} s after engage, watched '
          f'{args.observe:g} s; runs in {out_dir}')
    print('  stroke_mm/accel: peak |x| (mm) and |a| (m/s^2) of the platform from the fault on; '
          'rest_s: until |v| < 10 mm/s for good; slosh_mm: amplitude at the fault -> at the end; '
          '*: the first run never got to its fault and was run again\n')
    print_table(rows)
    summary = dict(rows=rows, passed=passed, total=len(rows), limit_violations=violations,
                   skipped={f.name: f.wall_clock_only for f in skipped}, scenario=args.scenario)
    text = json.dumps(_json_safe(summary), indent=1)
    (out_dir / 'faults.json').write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    print(f'\nRESULT faults_passed={passed}/{len(rows)} limit_violations={violations}'
          + (f' skipped={",".join(f.name for f in skipped)}' if skipped else ''))
    return 0 if passed == len(rows) and violations == 0 else 1
