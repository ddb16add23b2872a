"""./bench COMMAND: the bench's command line (see README.md).

  demo [--case C] [--scenario S] [--controller NAME|PATH] [--fluid M] [--seed N] [--json PATH]
       [--clock sim|wall]      the standard scenario (default: simulated time, lockstep)
  test [pytest args]          the suite (unit, property and end-to-end tests)
  up [--case C] [--controller NAME]   start the graph in simulation and leave it running
  down                        stop what `up` started
  topics | echo TOPIC | hz TOPIC      inspect the running graph (ros2cli is not on PyPI)
  latency                     loop latency at 200 and 500 Hz against a bare relay chain
  cpu [--rate HZ] [--seconds N]   CPU of each node of the armed graph against bare relay twins
  faults [...]                fault campaign through the whole graph (./bench faults --help)
  design ...                  the robust design toolchain (./bench design --help)
  cfd-check [...]             the OpenFOAM fluid against Dodge, the design and multimodal models
"""
import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time

from benchlib import env as benv
from benchlib.graph import ProcessGroup, merge_overrides, node_specs, wire_overrides
from benchlib.runs import (CLOCKS, bridge_limits, default_controller, graph_overrides, rig_summary,
                           run_experiment)

ROOT = benv.ROOT
UP_STATE = ROOT / 'runs' / 'up' / 'state.json'


def cmd_demo(args):
    from benchlib import evaluate
    stamp = time.strftime('%Y%m%d-%H%M%S')
    run_dir = ROOT / 'runs' / stamp
    wall0 = time.monotonic()
    args.controller = args.controller or default_controller(args.case)
    extra = None
    if args.plant:
        from slosh_model.plant_case import load_case
        load_case(args.case).perturbed(args.plant)       # a bad spec fails here, by name
        extra = {'rig_sim': {'truth_plant': args.plant}}
    mcap_path = run_experiment(run_dir, case=args.case, scenario=args.scenario,
                               controller=args.controller, seed=args.seed, fluid=args.fluid,
                               rate=args.rate, clock=args.clock, extra_overrides=extra,
                               composed=args.compose)
    s = evaluate.series(evaluate.read_run(mcap_path))
    m = evaluate.metrics(s, bridge_limits(), metric=args.metric)
    rig = rig_summary(run_dir)
    valid, reasons = evaluate.validity(m, s, rig)
    m.update(case=args.case, scenario=args.scenario, controller=args.controller, seed=args.seed,
             fluid_model=args.fluid or 'default', plant=args.plant or 'case truth',
             clock=args.clock, valid=valid,
             invalid_reasons=', '.join(reasons))
    # wall-clock figures of this host: beside the run's figures, not in its metrics.json (which
    # must be the same for the same inputs in simulated time); host.json has them
    host = dict(run_dir=str(run_dir), host_cpu_steal=evaluate.host_steal(run_dir),
                wall_s=time.monotonic() - wall0)
    if args.clock == 'sim':
        host.update(sim_speed=evaluate.sim_speed(s),
                    **{k: rig.get(k) for k in ('lockstep_timeouts', 'lockstep_longest_wait_s',
                                               'lockstep_total_wait_s', 'lockstep_waits',
                                               'lockstep_stale', 'lockstep_duplicates')})
        host_file = run_dir / 'host.json'
        old = json.loads(host_file.read_text()) if host_file.exists() else {}
        (run_dir / 'host.json').write_text(json.dumps(evaluate.json_safe({**old, **host}),
                                                      indent=2) + '\n')
    else:
        m.update(host)
    evaluate.plot(s, run_dir / 'test_figure.png',
                  f'{args.case}, {args.scenario}, controller {args.controller}')
    figures = ['test_figure.png']
    if (args.fluid or '').startswith('multimodal'):
        # the rig's free surface: the multimodal model is deterministic, replayed on the
        # recorded tank acceleration (snapshots, wall wave beside the force)
        from slosh_model.plant_case import load_case
        from slosh_sim.fluid_multimodal_plots import replay_surface_report
        import numpy as np
        t, first = np.unique(s['truth_t'], return_index=True)   # a repeated stamp now and then
        try:
            replay_surface_report(load_case(args.case).truth(), t - t[0],
                                  s['truth_hexapod_acceleration'][first],
                                  run_dir / 'free_surface.png',
                                  title=f'{args.case}, {args.scenario}, controller '
                                        f'{args.controller}: multimodal free surface')
            figures.append('free_surface.png')
        except Exception as err:  # noqa: BLE001 - the picture must not cost the run's metrics
            print(f'free-surface picture not drawn: {err}')
    (run_dir / 'metrics.json').write_text(json.dumps(evaluate.json_safe(m), indent=2) + '\n')
    if args.json:
        Path(args.json).write_text(json.dumps(evaluate.json_safe(m), indent=2) + '\n')
    shown = {**m, **host}
    width = max(len(k) for k in shown)
    print()
    for k, v in shown.items():
        print(f'  {k:<{width}}  {v:.4g}' if isinstance(v, float) else f'  {k:<{width}}  {v}')
    print(f'\nrun directory: {run_dir} (metrics.json, {", ".join(figures)}, recording.mcap)')
    print(result_line({**m, **host}, valid, reasons))
    return 0 if valid else 2


def _figure(value, fmt, missing):
    """A RESULT figure: formatted, or a word that says why there is none (never a bare nan)."""
    if isinstance(value, (int, float)) and math.isfinite(value):
        return format(value, fmt)
    return missing


def result_line(m, valid, reasons):
    line = (f'RESULT cycles_to_10pct={_figure(m["cycles_to_10pct"], ".3f", "not_reached")} '
            f'max_stroke_m={_figure(m["max_stroke_m"], ".4f", "none")} '
            f'peak_accel_mps2={_figure(m["peak_accel_mps2"], ".3f", "none")} '
            f'open_loop_period_s={_figure(m["open_loop_period_s"], ".4f", "not_measured")} '
            f'valid={"true" if valid else "false"}')
    if m.get('amplitude_metric') == 'energy' or (
            math.isfinite(m.get('cycles_to_10pct_energy', math.nan))
            and abs(m['cycles_to_10pct_energy'] - m['cycles_to_10pct']) > 5e-4):
        # on a fluid with modes that move no liquid along x the two amplitudes differ: say which
        line += (f' metric={m["amplitude_metric"]} cycles_to_10pct_energy='
                 f'{_figure(m["cycles_to_10pct_energy"], ".3f", "not_reached")}')
    if not valid:
        line += f' reason={";".join(reasons)}'
    if m.get('clock') == 'sim':
        line += f' sim_speed={_figure(m.get("sim_speed"), ".2f", "unknown")}'
        line += f' wall_s={_figure(m.get("wall_s"), ".0f", "unknown")}'
    else:
        line += ' clock=wall'
    return line


# --- up / down / inspection ----------------------------------------------------------------------

def cmd_up(args):
    if UP_STATE.exists():
        raise SystemExit(f'a graph is already up ({UP_STATE}); ./bench down first')
    args.controller = args.controller or default_controller(args.case)
    domain = benv.pick_domain_id()
    group = ProcessGroup(domain, UP_STATE.parent / 'logs')
    specs = node_specs(use_sim=True, experiment=False, overrides=merge_overrides(graph_overrides(
        args.case, args.controller, args.seed, args.fluid, args.rate), wire_overrides()),
        composed=args.compose)
    group.start_nodes(specs)
    UP_STATE.write_text(json.dumps({'domain_id': domain, 'pids': group.pids()}, indent=2))
    print(f'graph up in ROS_DOMAIN_ID={domain}: {", ".join(group.pids())}')
    print('inspect: ./bench topics | ./bench echo /slosh/estimate '
          '| ./bench hz /force_sensor/wrench')
    print('arm:     ./bench arm   engage: ./bench engage [--now]   e-stop: ./bench estop   '
          'stop: ./bench down')
    return 0


def cmd_down(_args):
    import signal
    if not UP_STATE.exists():
        print('nothing is up')
        return 0
    state = json.loads(UP_STATE.read_text())
    for name, pid in state['pids'].items():
        try:
            os.killpg(pid, signal.SIGINT)
        except ProcessLookupError:
            continue
    deadline = time.monotonic() + 5.0
    for name, pid in state['pids'].items():
        while time.monotonic() < deadline and _alive(pid):
            time.sleep(0.1)
        if _alive(pid):
            os.killpg(pid, signal.SIGKILL)
    UP_STATE.unlink()
    print('stopped', ', '.join(state['pids']))
    return 0


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:   # a zombie child of nobody: reaped by init soon
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split()[2] != 'Z'
    except OSError:
        return False


def _up_domain():
    if not UP_STATE.exists():
        raise SystemExit('no graph is up: ./bench up first')
    return json.loads(UP_STATE.read_text())['domain_id']


def cmd_inspect(args):
    from benchlib import rostools
    benv.apply_to_this_process(_up_domain())
    if args.command == 'topics':
        return rostools.topics_list()
    if args.command == 'echo':
        return rostools.echo(args.topic, args.count)
    if args.command == 'hz':
        return rostools.hz(args.topic, args.window)
    if args.command == 'engage':
        return rostools.engage(not args.off, args.now)
    if args.command == 'arm':
        return rostools.arm(not args.off)
    if args.command == 'estop':
        return rostools.emergency_stop(reset=args.reset)


# --- test ---------------------------------------------------------------------------------------

def one_blas_thread(env):
    """One OpenBLAS / OpenMP thread in ``env`` unless set already (see cmd_design)."""
    for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS'):
        env.setdefault(var, '1')


def cmd_test(args):
    env = benv.ros_env(benv.pick_domain_id())
    one_blas_thread(env)     # the design tests' matrices are small too
    cmd = [sys.executable, '-m', 'pytest', '-q'] + args.pytest_args
    return subprocess.call(cmd, env=env, cwd=str(ROOT))


# --- latency ------------------------------------------------------------------------------------

def cmd_latency(args):
    from benchlib import latency
    return latency.main(args)


def cmd_cpu(args):
    from benchlib import cpu
    return cpu.main(args)


def cmd_compare(args):
    from benchlib import compare
    return compare.main(args.run_a, args.run_b)


def cmd_faults(args):
    from benchlib import faults
    return faults.main(args.fault_args)


def cmd_design(args):
    # one BLAS thread: the design's matrices are small (9x9 mu problems, H-infinity plants of
    # ~50 states), where OpenBLAS threads only spin against each other and against whatever
    # else runs on the machine (docs/history.md). Set before numpy, scipy and slycot load their
    # (three separate) OpenBLAS copies.
    one_blas_thread(os.environ)
    try:
        from slosh_design import cli
    except ImportError as err:
        raise RuntimeError(f'the design command line is not available yet ({err})') from None
    return cli.main(args.design_args)


def cmd_cfd_check(args):
    one_blas_thread(os.environ)
    from slosh_sim import fluid_openfoam
    return fluid_openfoam.main(args.cfd_args)


def main(argv=None):
    p = argparse.ArgumentParser(prog='./bench', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest='command', required=True)

    def compose_option(q):
        q.add_argument('--compose', action='store_true',
                       help="run each of graph.yaml's process_groups as one process (one "
                            'executor; less CPU, no process isolation)')

    def graph_options(q):
        q.add_argument('--case', default='600L', help='plant case (default 600L)')
        q.add_argument('--controller', default=None,
                       help='controller file: shipped name (mu_600L, fixed_600L, first_600L) '
                            'or path')
        q.add_argument('--fluid', default=None, help='fluid model of the rig simulator')
        q.add_argument('--seed', type=int, default=1, help='seed of the simulated noise')
        q.add_argument('--rate', type=float, default=None,
                       help='control rate in Hz (default: bench.yaml)')
        compose_option(q)

    q = sub.add_parser('demo', help='the standard scenario through the whole graph')
    graph_options(q)
    q.add_argument('--scenario', default='standard',
                   help='scenario name or path (default standard)')
    q.add_argument('--json', default=None, help='also write the metrics to this file')
    q.add_argument('--plant', default=None,
                   help="the simulated plant, e.g. k=1.15,m_r=0.9,delay=0.03 (k, m_r, zeta "
                        "relative to the case's nominal, delay in s; the same spec as "
                        "'./bench design verify --plant'); default: the case file's truth")
    q.add_argument('--clock', default='sim', choices=CLOCKS,
                   help='sim (default): simulated time, the rig in lockstep with the graph, the '
                        'same figures on any host; wall: real time (the rehearsal for the rig)')
    q.add_argument('--metric', default='x_coupled', choices=('x_coupled', 'energy'),
                   help="slosh amplitude of cycles_to_10pct: 'x_coupled' (default, as "
                        "'./bench design verify': the modes with a horizontal force) or "
                        "'energy' (every mode); they differ only on the multimodal fluid")
    q.set_defaults(func=cmd_demo)

    q = sub.add_parser('up', help='start the graph in simulation and leave it running')
    graph_options(q)
    q.set_defaults(func=cmd_up)
    sub.add_parser('down', help='stop the graph that up started').set_defaults(func=cmd_down)
    sub.add_parser('topics', help='list topics of the running graph').set_defaults(func=cmd_inspect)
    q = sub.add_parser('echo', help='print messages of a topic')
    q.add_argument('topic')
    q.add_argument('--count', type=int, default=0, help='stop after N messages (0: until Ctrl-C)')
    q.set_defaults(func=cmd_inspect)
    q = sub.add_parser('hz', help='message rate of a topic')
    q.add_argument('topic')
    q.add_argument('--window', type=float, default=2.0, help='s per printed rate')
    q.set_defaults(func=cmd_inspect)
    q = sub.add_parser('engage',
                       help='engage the controller of the running graph (at a force maximum)')
    q.add_argument('--now', action='store_true', help='engage immediately')
    q.add_argument('--off', action='store_true', help='disengage')
    q.set_defaults(func=cmd_inspect)

    q = sub.add_parser('arm', help='arm the drivers of the running graph (lifecycle activate)')
    q.add_argument('--off', action='store_true', help='disarm: controlled stop')
    q.set_defaults(func=cmd_inspect)
    q = sub.add_parser('estop', help='latch the emergency stop of the running graph')
    q.add_argument('--reset', action='store_true', help='release it (only at rest)')
    q.set_defaults(func=cmd_inspect)

    q = sub.add_parser('test', help='run the test suite')
    q.add_argument('pytest_args', nargs=argparse.REMAINDER)
    q.set_defaults(func=cmd_test)

    q = sub.add_parser('latency', help='loop latency against a bare relay chain')
    q.add_argument('--seconds', type=float, default=30.0, help='s per rate (default 30)')
    q.add_argument('--rates', default='200,500', help='control rates in Hz (default 200,500)')
    compose_option(q)
    q.set_defaults(func=cmd_latency)

    q = sub.add_parser('cpu', help='CPU of each node against a bare relay twin with its traffic')
    q.add_argument('--rate', type=float, default=None,
                   help='control rate in Hz (default: bench.yaml)')
    q.add_argument('--seconds', type=float, default=20.0,
                   help='s of each measuring window (default 20)')
    q.add_argument('--case', default='600L', help='plant case (default 600L)')
    q.add_argument('--controller', default=None, help='controller file (default: the case\'s)')
    q.add_argument('--executor', choices=('waitset', 'stock', 'events'), default=None,
                   help='executor of the graph\'s nodes (SLOSH_EXECUTOR; default: node_main\'s)')
    compose_option(q)
    q.add_argument('--executors', action='store_true',
                   help='instead: one relay hop through run_node with each executor')
    q.add_argument('--record', action='store_true',
                   help='also measure the recorder (every topic to MCAP) on the graph')
    q.add_argument('--profile', action='store_true',
                   help='also run py-spy on every node after the window and summarise it')
    q.add_argument('--profile-seconds', type=float, default=15.0,
                   help='s of profiling (default 15)')
    q.set_defaults(func=cmd_cpu)

    q = sub.add_parser('compare', help='two runs: metrics to 1e-9, /sim/truth bit for bit')
    q.add_argument('run_a')
    q.add_argument('run_b')
    q.set_defaults(func=cmd_compare)
    q = sub.add_parser('faults', help='fault campaign through the whole graph', add_help=False)
    q.add_argument('fault_args', nargs=argparse.REMAINDER)
    q.set_defaults(func=cmd_faults)

    q = sub.add_parser('design', help='robust design toolchain', add_help=False)
    q.add_argument('design_args', nargs=argparse.REMAINDER)
    q.set_defaults(func=cmd_design)

    q = sub.add_parser('cfd-check', help='OpenFOAM fluid checks (needs ./bench setup --cfd)',
                       add_help=False)
    q.add_argument('cfd_args', nargs=argparse.REMAINDER)
    q.set_defaults(func=cmd_cfd_check)

    argv = sys.argv[1:] if argv is None else argv
    passthrough = {'faults': cmd_faults, 'design': cmd_design, 'test': cmd_test,
                   'cfd-check': cmd_cfd_check}
    if argv and argv[0] in passthrough:
        # their own command lines parse the rest (argparse's REMAINDER drops leading options)
        args = argparse.Namespace(command=argv[0], fault_args=argv[1:], design_args=argv[1:],
                                  pytest_args=argv[1:], cfd_args=argv[1:],
                                  func=passthrough[argv[0]])
    else:
        args = p.parse_args(argv)
    try:
        return args.func(args) or 0
    except (RuntimeError, ValueError, FileNotFoundError) as err:
        print(f'bench {args.command}: {err}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
