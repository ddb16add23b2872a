"""One experiment run through the whole graph: start every node and the recorder, play the
scenario with the sequencer, stop everything by pid. Shared by ./bench demo and the tests."""
import json
import sys
import time

import yaml

from benchlib import env as benv
from benchlib.graph import ProcessGroup, config_path, merge_overrides, node_specs, wire_overrides
from benchlib.host import CpuSteal


def default_controller(case):
    """The best shipped controller file for the case: mu, else fixed-order, else the first design."""
    from slosh_controller import controller_file
    for prefix in ('mu', 'fixed', 'first'):
        name = f'{prefix}_{case}'
        try:
            controller_file.find(name)
            return name
        except Exception:
            continue
    raise RuntimeError(f'no shipped controller file for case {case}')


def bridge_limits():
    """The command bridge's limits: its parameter table's defaults, with what its installed
    config file sets."""
    from hexapod_driver.bridge_params import PARAMETERS
    p = {s.name: s.default for s in PARAMETERS}
    doc = yaml.safe_load(config_path('hexapod_driver', 'command_bridge.yaml').read_text()) or {}
    for body in doc.values():
        p.update((body or {}).get('ros__parameters') or {})
    return {'stroke': p['stroke_limit'], 'velocity': p['velocity_limit'],
            'acceleration': p['acceleration_limit']}


def graph_overrides(case='600L', controller=None, seed=1, fluid=None, rate=None, scenario='standard',
                    run_id=''):
    o = {'*': {'case': case}}
    if rate:
        o['*']['control_rate_hz'] = float(rate)
    o['slosh_controller'] = {'controller': controller or default_controller(case)}
    o['rig_sim'] = {'seed': int(seed)}
    if fluid:
        o['rig_sim']['fluid_model'] = fluid
    o['sequencer'] = {'scenario': scenario, 'run_id': run_id}
    return o


def run_experiment(run_dir, case='600L', scenario='standard', controller=None, seed=1, fluid=None,
                   rate=None, quiet=False, extra_overrides=None):
    """Run the scenario; returns the path of the MCAP recording. Raises RuntimeError naming what
    went wrong (a node that died, a sequencer that failed, a time-out)."""
    from slosh_model.scenario import load_scenario
    from slosh_model.plant_case import load_case
    sc = load_scenario(scenario, load_case(case))
    budget = sc.excitation.duration + sc.free_motion + sc.control + 60.0
    run_dir.mkdir(parents=True, exist_ok=True)
    domain = benv.pick_domain_id()
    mcap_path = run_dir / 'recording.mcap'
    overrides = merge_overrides(graph_overrides(case, controller, seed, fluid, rate, scenario,
                                                run_dir.name), wire_overrides(), extra_overrides)
    specs = node_specs(use_sim=True, experiment=True, overrides=overrides)
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    logs = run_dir / 'logs'
    with CpuSteal() as steal, ProcessGroup(domain, logs) as group:
        group.start('recorder', [sys.executable, '-m', 'benchlib.recorder', str(mcap_path)])
        rest = [s for s in specs if s.name != 'sequencer']
        group.start_nodes(rest)
        say(f'graph up (ROS_DOMAIN_ID={domain}): {", ".join(s.name for s in rest)}; logs in {logs}')
        group.start_nodes([s for s in specs if s.name == 'sequencer'])
        say(f'scenario {sc.name}: excitation {sc.excitation.duration:.1f} s, free motion '
            f'{sc.free_motion:.0f} s, engage {sc.engage_mode}, control {sc.control:.0f} s')
        deadline = time.monotonic() + budget
        while True:
            dead = group.dead()
            if 'sequencer' in dead:
                break
            others = {n: c for n, c in dead.items() if n != 'sequencer'}
            if others:
                raise RuntimeError(f'node(s) exited during the run: {others}; see {logs}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the scenario did not finish within {budget:.0f} s; see {logs}')
            time.sleep(0.2)
        code = dead['sequencer']
        time.sleep(0.5)   # the last messages reach the recorder
        for name in [s.name for s in rest]:
            group.stop(name)
        group.stop('recorder', timeout=10.0)
        if code != 0:
            raise RuntimeError(f'the sequencer failed (exit {code}); see {logs / "sequencer.log"}')
    (run_dir / 'host.json').write_text(json.dumps({'cpu_steal_fraction': steal.fraction}) + '\n')
    return mcap_path
