"""One experiment run through the whole graph: start every node and the recorder, play the
scenario with the sequencer, stop everything by pid. Shared by ./bench demo and the tests."""
import json
import sys
import time

import yaml

from benchlib import env as benv
from benchlib.graph import (ContainerSpec, ExtraNode, ProcessGroup, config_path, merge_overrides,
                            node_specs, wire_overrides)
from benchlib.host import CpuSteal


def default_controller(case):
    """The best shipped controller file for the case: mu, else fixed-order, else the first
    design."""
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


def graph_overrides(case='600L', controller=None, seed=1, fluid=None, rate=None,
                    scenario='standard', run_id=''):
    o = {'*': {'case': case}}
    if rate:
        o['*']['control_rate_hz'] = float(rate)
    o['slosh_controller'] = {'controller': controller or default_controller(case)}
    o['rig_sim'] = {'seed': int(seed)}
    if fluid:
        o['rig_sim']['fluid_model'] = fluid
    o['sequencer'] = {'scenario': scenario, 'run_id': run_id}
    return o


# Simulated time: the run starts at a fixed simulated instant, so that its course does not
# depend on how long the start-up (arming, tare: service calls, wall-clock time) took; the load
# cells are quiet before NOISE_START_S (a tare at any instant before it sees the same samples)
SIM_EPOCH_S = 1.0          # s, simulated time of the rig's tick 0
# (the fault campaign starts its sequencer once the injector has armed the graph: at 15 s a
# slow start-up reached the tare 1.4 s after the noise and 0.4 s after the start)
SIM_START_S = 20.0         # s of rig time: the excitation starts
SIM_NOISE_START_S = 19.0    # s of rig time: the cell noise starts
LOCKSTEP_TIMEOUT_S = 2.0   # s (wall) the rig waits for the loop's answer before it moves on
CLOCKS = ('sim', 'wall')


def sim_time_overrides(run_dir):
    """Parameters of a run in simulated time: every node on /clock (use_sim_time), the rig in
    lockstep, the start at a fixed simulated instant."""
    return {'*': {'use_sim_time': True},
            'rig_sim': {'use_sim_time': False, 'clock': 'sim',
                        'lockstep_timeout_s': LOCKSTEP_TIMEOUT_S,
                        'noise_start_s': SIM_NOISE_START_S,
                        'summary_file': str(run_dir / 'rig_summary.json')},
            'sequencer': {'start_time': SIM_EPOCH_S + SIM_START_S}}


def cfd_environment(fluid, sc, run_dir, clock):
    """The OpenFOAM fluid's run options for a graph run (it reads them from the environment):
    its run directory inside the run's, the simulated duration for the progress line's
    expected end, and free-surface snapshots at the end of the excitation, at the engage
    instant, one second after it and at the end (simulated time: the rig's time from its first
    tick, so the instants are known beforehand)."""
    if fluid != 'openfoam':
        return None
    start = SIM_START_S if clock == 'sim' else 0.0
    t_free = start + sc.excitation.duration
    t_engage = t_free + sc.free_motion
    t_end = t_engage + sc.control + 1.0
    env = {'SLOSH_CFD_RUNS': str(run_dir / 'cfd'), 'SLOSH_CFD_DURATION': f'{t_end:.3f}'}
    if clock == 'sim':
        env['SLOSH_CFD_SNAPSHOTS'] = ','.join(
            f'{t:.3f}' for t in (t_free, t_engage, t_engage + 1.0, t_end - 1.0))
    return env


def rig_summary(run_dir):
    """The rig simulator's counters written at its shutdown (``rig_summary.json``), or {}."""
    try:
        return json.loads((run_dir / 'rig_summary.json').read_text())
    except (OSError, ValueError):
        return {}


def run_experiment(run_dir, case='600L', scenario='standard', controller=None, seed=1, fluid=None,
                   rate=None, quiet=False, extra_overrides=None, clock='sim', composed=False):
    """Run the scenario (``clock`` 'sim': simulated time, lockstep; 'wall': real time;
    ``composed``: graph.yaml's process groups as one process each); returns
    the path of the MCAP recording. Raises RuntimeError naming what went wrong (a node that
    died, a sequencer that failed, a time-out)."""
    from slosh_model.scenario import load_scenario
    from slosh_model.plant_case import load_case
    if clock not in CLOCKS:
        raise ValueError(f'clock must be one of {", ".join(CLOCKS)}, got {clock!r}')
    sc = load_scenario(scenario, load_case(case))
    budget = sc.excitation.duration + sc.free_motion + sc.control + 60.0
    if clock == 'sim':   # as slow as the fluid model makes it; the lockstep time-outs bound it
        budget = 120.0 + 20.0 * (budget - 60.0 + SIM_START_S)
    run_dir.mkdir(parents=True, exist_ok=True)
    domain = benv.pick_domain_id()
    mcap_path = run_dir / 'recording.mcap'
    overrides = merge_overrides(graph_overrides(case, controller, seed, fluid, rate, scenario,
                                                run_dir.name), wire_overrides(),
                                sim_time_overrides(run_dir) if clock == 'sim' else None,
                                extra_overrides)
    specs = node_specs(use_sim=True, experiment=True, overrides=overrides, composed=composed,
                       sim_clock=clock == 'sim')
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    logs = run_dir / 'logs'
    with CpuSteal() as steal, ProcessGroup(domain, logs, cfd_environment(
            fluid, sc, run_dir, clock)) as group:
        containers = [s for s in specs if isinstance(s, ContainerSpec)]
        if containers:     # composed: the recorder beside the nodes, as rosbag2's can be
            containers[0].extras.append(ExtraNode('benchlib.recorder', 'bench_recorder',
                                                  {'output': str(mcap_path)}))
        else:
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
            # the CFD solver ends after its exchange and the rig draws the free surface
            group.stop(name, timeout=60.0 if fluid == 'openfoam' and name == 'rig_sim' else 5.0)
        if 'recorder' in group.procs:
            group.stop('recorder', timeout=10.0)
        if code != 0:
            raise RuntimeError(f'the sequencer failed (exit {code}); see {logs / "sequencer.log"}')
    (run_dir / 'host.json').write_text(json.dumps({'cpu_steal_fraction': steal.fraction}) + '\n')
    return mcap_path
