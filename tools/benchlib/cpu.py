"""./bench cpu: what each node of the armed graph costs, against a bare rclpy relay twin with the
same message traffic, measured in the same run.

1. the graph starts armed at the given rate (no excitation, controller not engaged); a census
   process reads the graph (which node publishes / subscribes what), counts every topic's rate
   per publishing node and keeps one serialized message of each;
2. each node's CPU share comes from /proc/<pid>/stat (utime + stime, all threads) over N s,
   with the host's CPU steal over the same window;
3. the graph stops; each node gets a twin: a plain rclpy node (rclpy.spin, stock executor) with
   the node's subscriptions and publishers (same topics, types and QoS from slosh_common.topics)
   that publishes the captured message at the node's measured rate, either from the callback of
   the input that drives it (every k-th message, as an event-driven node does) or from a timer;
   the twins run together as a graph of their own and are measured the same way.
A twin does no UDP (the force sensor's 1 kHz datagrams, the bridge's setpoints and feedback):
that is part of what the node costs over the floor.

    python -m benchlib.cpu census OUT.json SECONDS NODE[,NODE..]   (in the graph's domain)
    python -m benchlib.cpu twin SPEC.json NODE
    python -m benchlib.cpu relay-node IN OUT       (a relay through slosh_common's run_node)
"""
from __future__ import annotations

import json
import os
import re
import signal
from pathlib import Path
import subprocess
import sys
import tempfile
import time

CENSUS_S = 4.0
WARMUP_S = 4.0
TWIN_PREFIX = 'twin_'
# AccelerationCommand.source -> the node that publishes it
COMMAND_SOURCES = {0: 'slosh_controller', 1: 'stroke_loop', 2: 'sequencer'}
RUNTIME_NODES = ('force_sensor', 'command_bridge', 'slosh_estimator', 'slosh_controller',
                 'stroke_loop', 'sequencer')
MAX_DECIMATION = 4       # a twin relays an output from an input if every k-th message fits
RATE_TOLERANCE = 0.1     # relative
MIN_RELAY_HZ = 20.0      # slower outputs (diagnostics, status) come from timers, as in the nodes
CENSUS_DEPTH = 1000      # the census must not drop what the graph delivers


# --- /proc -------------------------------------------------------------------------------------

TICK = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100


def _stat_seconds(path):
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(')') + 2:].split()   # the name may hold spaces and parentheses
    return (int(fields[11]) + int(fields[12])) / TICK   # fields 14, 15 of proc(5)


def cpu_seconds(pid):
    """utime + stime of the process (all its threads) in s, None if it is gone."""
    return _stat_seconds(f'/proc/{pid}/stat')


def thread_seconds(pid):
    """{'main': s, 'dds': s, 'other': s}: CPU of the main thread, of Fast DDS's threads (named
    dds.*: receive, events, discovery) and of the rest (the node's own threads, BLAS)."""
    out = {'main': 0.0, 'dds': 0.0, 'other': 0.0}
    try:
        tids = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return out
    for tid in tids:
        sec = _stat_seconds(f'/proc/{pid}/task/{tid}/stat')
        try:
            with open(f'/proc/{pid}/task/{tid}/comm') as f:
                comm = f.read().strip()
        except OSError:
            continue
        if sec is None:
            continue
        kind = 'main' if tid == str(pid) else 'dds' if comm.startswith('dds.') else 'other'
        out[kind] += sec
    return out


def measure(pids, seconds, threads=None):
    """{name: % of one core} over ``seconds`` and the host's steal fraction over that window;
    with a dict ``threads``, also {name: {'main'|'dds'|'other': %}} into it."""
    from benchlib.host import CpuSteal
    with CpuSteal() as steal:
        t0 = time.monotonic()
        start = {n: cpu_seconds(p) for n, p in pids.items()}
        start_t = {n: thread_seconds(p) for n, p in pids.items()}
        time.sleep(seconds)
        end = {n: cpu_seconds(p) for n, p in pids.items()}
        end_t = {n: thread_seconds(p) for n, p in pids.items()}
        wall = time.monotonic() - t0
    out = {}
    for n in pids:
        if start[n] is None or end[n] is None:
            raise RuntimeError(f'{n} (pid {pids[n]}) exited during the CPU window')
        out[n] = 100.0 * (end[n] - start[n]) / wall
        if threads is not None:
            # a thread that ended in the window drops out of 'end': clamp at 0
            threads[n] = {k: max(0.0, 100.0 * (end_t[n][k] - start_t[n][k]) / wall)
                          for k in start_t[n]}
    return out, steal.fraction


# --- census: the graph's topics per node, rates, one sample each --------------------------------

def census(out, seconds, node_names):
    import rclpy
    from rclpy.serialization import deserialize_message
    from slosh_common import qos, topics
    from slosh_msgs.msg import AccelerationCommand

    rclpy.init()
    node = rclpy.create_node('bench_cpu_census')
    known = {t.name: t for t in topics.ALL_TOPICS}
    table = {}
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:   # discovery: wait until every node shows its endpoints
        rclpy.spin_once(node, timeout_sec=0.2)
        present = {n for n, _ in node.get_node_names_and_namespaces()}
        if set(node_names) <= present:
            pubs = node.get_publisher_names_and_types_by_node
            subs = node.get_subscriber_names_and_types_by_node
            table = {n: {'pubs': sorted(t for t, _ in pubs(n, '/') if t in known),
                         'subs': sorted(t for t, _ in subs(n, '/') if t in known)}
                     for n in node_names}
            if all(v['pubs'] or v['subs'] for v in table.values()):
                break
    missing = [n for n in node_names
               if not table.get(n, {}).get('pubs') and not table.get(n, {}).get('subs')]
    if missing:
        raise SystemExit(f'census: no endpoints seen for {missing}')

    stamps, samples = {}, {}

    def on_message(data, info, name):
        key = (name, None)
        if name == topics.ACCELERATION_COMMAND.name:
            key = (name, COMMAND_SOURCES.get(deserialize_message(data, AccelerationCommand).source))
        samples[key] = data
        stamps.setdefault(key, []).append(info['source_timestamp'])

    subs = []
    for name in sorted({t for v in table.values() for t in v['pubs']}):
        topic = known[name]
        profile = qos.qos_profile(topic.qos)
        profile.depth = CENSUS_DEPTH
        subs.append(node.create_subscription(qos.message_class(topic.type), name,
                                             lambda d, i, n=name: on_message(d, i, n), profile,
                                             raw=True))
    # rates from the publishers' send stamps inside the window: what the census takes late
    # (a loaded machine) still counts, transient-local history from before does not
    t0 = time.time_ns() + int(1e9)
    t1 = t0 + int(seconds * 1e9)
    while time.time_ns() < t1 + int(1e9):
        rclpy.spin_once(node, timeout_sec=0.05)
    wall = (t1 - t0) * 1e-9
    counts = {k: sum(1 for t in v if t0 <= t < t1) for k, v in stamps.items()}
    node_rates, node_samples = {n: {} for n in node_names}, {n: {} for n in node_names}
    for n, v in table.items():
        for name in v['pubs']:
            publishers = [m for m in node_names if name in table[m]['pubs']]
            if name == topics.ACCELERATION_COMMAND.name:
                count, sample = counts.get((name, n), 0), samples.get((name, n))
            else:
                count = counts.get((name, None), 0) / len(publishers)
                sample = samples.get((name, None))
            node_rates[n][name] = count / wall
            if sample is not None:
                node_samples[n][name] = bytes(sample).hex()
    topic_rates = {}
    for (name, _), c in counts.items():
        topic_rates[name] = topic_rates.get(name, 0.0) + c / wall
    Path(out).write_text(json.dumps({'table': table, 'node_rates': node_rates,
                                     'topic_rates': topic_rates, 'samples': node_samples},
                                    indent=1))
    node.destroy_node()
    rclpy.try_shutdown()


# --- twins --------------------------------------------------------------------------------------

def twin_specs(graph):
    """From a census: {node: {'subs': [topic], 'pubs': [{'topic', 'rate_hz', 'sample', 'trigger',
    'every'}]}}; trigger None means a timer at rate_hz."""
    specs = {}
    for n, v in graph['table'].items():
        inputs = {t: graph['topic_rates'].get(t, 0.0) for t in v['subs']}
        pubs = []
        for t in v['pubs']:
            rate = graph['node_rates'][n].get(t, 0.0)
            trigger, every = None, 0
            if rate >= MIN_RELAY_HZ:
                for src, r_in in sorted(inputs.items(), key=lambda kv: -kv[1]):
                    k = round(r_in / rate)
                    if 1 <= k <= MAX_DECIMATION and abs(r_in / k - rate) <= RATE_TOLERANCE * rate:
                        trigger, every = src, k
                        break
            pubs.append({'topic': t, 'rate_hz': rate, 'sample': graph['samples'][n].get(t),
                         'trigger': trigger, 'every': every})
        specs[n] = {'subs': list(v['subs']), 'pubs': pubs}
    return specs


def twin(spec_file, name):
    """A bare rclpy node with the traffic of node ``name`` (see the module docstring)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.serialization import deserialize_message
    from slosh_common import qos, topics

    spec = json.loads(Path(spec_file).read_text())[name]
    known = {t.name: t for t in topics.ALL_TOPICS}
    rclpy.init()
    node = rclpy.create_node(TWIN_PREFIX + name)
    relays = {}
    for p in spec['pubs']:
        topic = known[p['topic']]
        cls = qos.message_class(topic.type)
        pub = node.create_publisher(cls, topic.name, qos.qos_profile(topic.qos))
        if not p['rate_hz'] or p['sample'] is None:
            continue
        msg = deserialize_message(bytes.fromhex(p['sample']), cls)
        if p['trigger']:
            relays.setdefault(p['trigger'], []).append([pub, msg, p['every'], 0])
        else:
            node.create_timer(1.0 / p['rate_hz'], lambda pub=pub, msg=msg: pub.publish(msg))
    for t in spec['subs']:
        topic = known[t]
        outs = relays.get(t, [])

        def on_message(_msg, outs=outs):
            for out in outs:
                out[3] += 1
                if out[3] >= out[2]:
                    out[3] = 0
                    out[0].publish(out[1])

        node.create_subscription(qos.message_class(topic.type), t, on_message,
                                 qos.qos_profile(topic.qos))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()


# --- executors: one relay hop through run_node with each executor ----------------------------

def relay_node(topic_in, topic_out):
    """A relay (WrenchStamped, sensor QoS) with a 1 Hz timer, run by run_node: SLOSH_EXECUTOR
    picks the executor."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from slosh_common.node_main import run_node

    class Relay(Node):
        def __init__(self):
            super().__init__('executor_relay')
            pub = self.create_publisher(WrenchStamped, topic_out, qos_profile_sensor_data)
            self.create_subscription(WrenchStamped, topic_in, pub.publish, qos_profile_sensor_data)
            self.create_timer(1.0, lambda: None)

    run_node(Relay)


def compare_executors(rate, seconds, kinds=('stock', 'waitset', 'events')):
    """{kind: dict(cpu_pct, p50_ms, p99_ms, n, steal, sigterm_s)} of one relay hop."""
    import signal
    import numpy as np
    from benchlib import env as benv
    from benchlib.graph import ProcessGroup
    (benv.ROOT / 'runs').mkdir(exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix='executors-', dir=str(benv.ROOT / 'runs')))
    out = {}
    for kind in kinds:
        log = work / f'{kind}.json'
        with ProcessGroup(benv.pick_domain_id(), work / kind, {'SLOSH_EXECUTOR': kind}) as group:
            relay = group.start('relay', [sys.executable, '-m', 'benchlib.cpu', 'relay-node',
                                          '/exec/in', '/exec/out'])
            time.sleep(3.0)
            probe = group.start('probe', [sys.executable, '-m', 'benchlib.relay', 'probe',
                                          '/exec/in', '/exec/out', str(rate), str(seconds + 4),
                                          str(log)])
            time.sleep(3.0)
            cpu, steal = measure({'relay': relay.pid}, seconds)
            probe.wait(timeout=seconds + 60)
            t = time.monotonic()
            os.killpg(relay.pid, signal.SIGTERM)
            try:
                relay.wait(10.0)
                sigterm = time.monotonic() - t
            except subprocess.TimeoutExpired:
                sigterm = None   # ignored; the group's stop kills it
        lat = np.asarray(json.loads(log.read_text()) if log.exists() else [], float) * 1e3
        lat = lat[len(lat) // 10:]
        out[kind] = dict(cpu_pct=cpu['relay'], steal=steal, n=int(lat.size),
                         p50_ms=float(np.percentile(lat, 50)) if lat.size else None,
                         p99_ms=float(np.percentile(lat, 99)) if lat.size else None,
                         sigterm_s=sigterm)
    return out


def print_executors(res, rate, seconds):
    print(f'one relay hop through run_node at {rate:.0f} Hz, {seconds:.0f} s each '
          f'(% of one core; latency probe -> relay -> probe)')
    for kind, r in res.items():
        lat = (f'p50 {r["p50_ms"]:.2f} p99 {r["p99_ms"]:.2f} ms (n={r["n"]})' if r['n']
               else 'no message came back')
        term = 'ignored' if r['sigterm_s'] is None else f'{r["sigterm_s"]:.2f} s'
        print(f'  {kind:<8} cpu {r["cpu_pct"]:5.1f} %  {lat}  SIGTERM exit: {term}  '
              f'steal {_pct(r["steal"])}')


# --- the command ----------------------------------------------------------------------------------

def _run_census(group, path, names, seconds=CENSUS_S):
    proc = group.start('census', [sys.executable, '-m', 'benchlib.cpu', 'census', str(path),
                                  str(seconds), ','.join(names)])
    try:
        rc = proc.wait(timeout=seconds + 40)
    except subprocess.TimeoutExpired:
        rc = None
    group.stop('census')
    group.procs.pop('census')
    if rc != 0 or not path.exists():
        raise RuntimeError(f'the census failed (rc {rc}); see {group.log_dir}/census.log')
    return json.loads(path.read_text())


def _arm(group, work, tries=3):
    # discovery of the lifecycle services can take longer than arm()'s wait on a loaded machine
    for _ in range(tries):
        arm = group.start('arm', [sys.executable, '-c', 'from benchlib import rostools; '
                                  'raise SystemExit(rostools.arm())'])
        rc = arm.wait(timeout=90)
        group.procs.pop('arm')
        if rc == 0:
            return
    raise RuntimeError(f'arming the drivers failed; logs in {work}')


RECORDER_VARIANTS = {
    # the recorder's own process spun by rclpy's executor without frozen start-up objects, and
    # as it runs (its messages come from a timer's poll either way, so this is the executor's
    # and the collector's share of what is left)
    'stock': ['SLOSH_EXECUTOR=stock', 'SLOSH_GC_FREEZE=0'],
    'default': ['SLOSH_EXECUTOR=waitset', 'SLOSH_GC_FREEZE=1'],
}


def record(group, pids, seconds, work, profile_seconds=0):
    """The recorder (every topic to MCAP) on the running graph, once with rclpy's executor and
    once as it runs, one after the other: its CPU over ``seconds``, what the graph's
    nodes cost meanwhile (each subscriber adds a send per message), then py-spy on the second
    for ``profile_seconds`` if > 0."""
    out = {}
    for variant, env in RECORDER_VARIANTS.items():
        mcap = work / f'recording_{variant}.mcap'
        name = f'recorder_{variant}'
        # `env` execs the recorder in place: the pid is the recorder's
        proc = group.start(name, ['env'] + env + [sys.executable, '-m', 'benchlib.recorder',
                                                  str(mcap)])
        time.sleep(WARMUP_S)
        threads = {}
        cpu, steal = measure({**pids, 'recorder': proc.pid}, seconds, threads)
        if profile_seconds > 0 and variant == 'default':
            profile({'recorder': proc.pid}, profile_seconds, work)
        group.stop(name, timeout=15.0)
        group.procs.pop(name)
        log = (group.log_dir / f'{name}.log').read_text(errors='replace')
        out[variant] = dict(cpu=cpu, steal=steal, threads=threads['recorder'],
                            bytes=mcap.stat().st_size if mcap.exists() else 0,
                            summary=log.strip().splitlines()[-1] if log.strip() else '')
    return out


def record_in_container(specs, seconds, work, extra_env=None):
    """The composed graph again, now with the recorder hosted in its container (as rosbag2's
    recorder can be composed: the messages never leave the process): each process's CPU over
    ``seconds``. The recorder's cost is the container's CPU above the run without it."""
    from benchlib.graph import ContainerSpec, ExtraNode, ProcessGroup
    from benchlib import env as benv
    mcap = work / 'recording_in_container.mcap'
    container = [s for s in specs if isinstance(s, ContainerSpec)][0]
    container.extras.append(ExtraNode('benchlib.recorder', 'bench_recorder',
                                      {'output': str(mcap)}))
    with ProcessGroup(benv.pick_domain_id(), work / 'graph_recording', extra_env) as group:
        group.start_nodes(specs)
        _arm(group, work)
        time.sleep(WARMUP_S)
        threads = {}
        cpu, steal = measure({s.name: group.procs[s.name].pid for s in specs}, seconds, threads)
        dead = group.dead()
        if dead:
            raise RuntimeError(f'node(s) exited during the recording run: {dead}; logs in {work}')
        group.stop(container.name, timeout=15.0)
    log = (group.log_dir / f'{container.name}.log').read_text(errors='replace')
    summary = [line for line in log.splitlines() if line.startswith('recorded ')]
    return dict(cpu=cpu, steal=steal, threads=threads.get(container.name, {}),
                container=container.name, bytes=mcap.stat().st_size if mcap.exists() else 0,
                summary=summary[-1] if summary else '')


def profile(pids, seconds, out_dir, rate_hz=50):
    """py-spy (native frames, all threads) on every pid at once; {name: collapsed-stack file}."""
    spy = Path(sys.executable).with_name('py-spy')
    if not spy.exists():
        raise RuntimeError('py-spy is not installed (requirements/bench.in): pip install py-spy')
    procs, files = {}, {}
    for n, pid in pids.items():
        files[n] = Path(out_dir) / f'{n}.collapsed'
        procs[n] = subprocess.Popen([str(spy), 'record', '--pid', str(pid), '--duration',
                                     str(int(seconds)), '--rate', str(rate_hz), '--native',
                                     '--threads', '--format', 'raw', '-o', str(files[n])],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    # py-spy falls behind on a loaded machine; Ctrl-C makes it write what it has
    deadline = time.monotonic() + 3 * seconds + 30
    for n, p in procs.items():
        try:
            p.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            print(f'py-spy on {n} was late; stopped it (its samples are kept)', flush=True)
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return {n: f for n, f in files.items() if f.exists() and f.stat().st_size}


def main(args):
    if args.executors:
        rate = float(args.rate or _shared_rate())
        print_executors(compare_executors(rate, args.seconds), rate, args.seconds)
        return 0
    from benchlib import env as benv
    from benchlib.graph import (ProcessGroup, merge_overrides, node_names, node_specs,
                                wire_overrides)
    from benchlib.runs import graph_overrides
    rate = float(args.rate) if args.rate else None
    (benv.ROOT / 'runs').mkdir(exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix='cpu-' + time.strftime('%Y%m%d-%H%M%S-'),
                                 dir=str(benv.ROOT / 'runs')))
    overrides = merge_overrides(graph_overrides(args.case, args.controller, rate=rate),
                                wire_overrides())
    specs = node_specs(use_sim=True, experiment=False, overrides=overrides,
                       composed=args.compose)
    names = node_names(specs)                     # nodes: census, twins
    groups = {s.name: node_names([s]) for s in specs}   # process -> its nodes
    extra = {'SLOSH_EXECUTOR': args.executor} if args.executor else None
    with ProcessGroup(benv.pick_domain_id(), work / 'graph', extra) as group:
        group.start_nodes(specs)
        _arm(group, work)
        time.sleep(WARMUP_S)
        graph = _run_census(group, work / 'graph_census.json', names)
        time.sleep(1.0)
        pids = {n: group.procs[n].pid for n in groups}
        graph_threads, twin_threads = {}, {}
        graph_cpu, graph_steal = measure(pids, args.seconds, graph_threads)
        recording = (record(group, pids, args.seconds, work,
                            args.profile_seconds if args.profile else 0) if args.record else None)
        profiles = profile(pids, args.profile_seconds, work) if args.profile else {}
        dead = group.dead()
        if dead:
            raise RuntimeError(f'node(s) exited during the run: {dead}; logs in {work}')
    if args.record and args.compose:
        recording['in_container'] = record_in_container(
            node_specs(use_sim=True, experiment=False, overrides=overrides, composed=True),
            args.seconds, work, extra)
    rate = rate or _shared_rate()
    specs_twin = twin_specs(graph)
    spec_file = work / 'twins.json'
    spec_file.write_text(json.dumps(specs_twin, indent=1))
    with ProcessGroup(benv.pick_domain_id(), work / 'twins') as group:
        for n in names:
            group.start(TWIN_PREFIX + n, [sys.executable, '-m', 'benchlib.cpu', 'twin',
                                          str(spec_file), n])
        time.sleep(WARMUP_S)
        pids = {n: group.procs[TWIN_PREFIX + n].pid for n in names}
        twin_cpu, twin_steal = measure(pids, args.seconds, twin_threads)
        twins = _run_census(group, work / 'twin_census.json', [TWIN_PREFIX + n for n in names])
        dead = group.dead()
        if dead:
            raise RuntimeError(f'twin(s) exited during the run: {dead}; logs in {work}')
    # per process of the graph: a container against the sum of its nodes' twins
    msgs = {p: sum(_traffic(graph, n) for n in members) for p, members in groups.items()}
    msgs_twin = {p: sum(_traffic(twins, TWIN_PREFIX + n) for n in members)
                 for p, members in groups.items()}
    twin_cpu = {p: sum(twin_cpu[n] for n in members) for p, members in groups.items()}
    twin_threads = {p: {k: sum(twin_threads.get(n, {}).get(k, 0.0) for n in members)
                        for k in ('main', 'dds', 'other')} for p, members in groups.items()}
    report = dict(rate_hz=rate, graph_threads=graph_threads, relay_threads=twin_threads,
                  groups=groups,
                  graph_msgs=msgs, relay_msgs=msgs_twin, seconds=args.seconds,
                  executor=args.executor or 'default', graph_cpu=graph_cpu, relay_cpu=twin_cpu,
                  graph_steal=graph_steal, relay_steal=twin_steal,
                  graph_topic_rates=graph['topic_rates'], relay_topic_rates=twins['topic_rates'],
                  twins=specs_twin, recording=recording, work=str(work))
    (work / 'cpu.json').write_text(json.dumps(report, indent=1))
    print_report(report)
    if args.record and args.profile and (work / 'recorder.collapsed').exists():
        profiles['recorder'] = work / 'recorder.collapsed'
    for n, f in profiles.items():
        print(f'\n{n}: py-spy {f}')
        print_profile(summarize_profile(f))
        for frame, count in top_frames(f, 6):
            print(f'    {count:6d}  {frame}')
    return 0


def _traffic(census_data, name):
    """Messages per second a node sends and receives (its topics' rates from a census)."""
    table = census_data['table'].get(name, {'pubs': [], 'subs': []})
    sent = sum(census_data['node_rates'].get(name, {}).values())
    received = sum(census_data['topic_rates'].get(t, 0.0) for t in table['subs'])
    return sent + received


def _shared_rate():
    import yaml
    from benchlib.graph import config_path
    from slosh_common.params import CONTROL_RATE
    data = yaml.safe_load(config_path('slosh_bringup', 'bench.yaml').read_text())
    # the shared file holds only deviations from the nodes' defaults
    shared = (data.get('/**') or {}).get('ros__parameters') or {}
    return float(shared.get(CONTROL_RATE.name, CONTROL_RATE.default))


def _pct(x):
    return 'n/a' if x is None else f'{100 * x:.0f} %'


def _runtime(process, r):
    """Whether a process of the report hosts runtime nodes only (a container: all of them)."""
    return all(n in RUNTIME_NODES for n in r.get('groups', {}).get(process, [process]))


def print_report(r):
    print(f'CPU at {r["rate_hz"]:.0f} Hz over {r["seconds"]:.0f} s, armed, not engaged, node '
          f'executor {r.get("executor", "default")} '
          f'(% of one core, /proc/<pid>/stat); host steal: graph window {_pct(r["graph_steal"])}, '
          f'relay window {_pct(r["relay_steal"])}')
    print(f'{"node":<18}{"cpu_pct":>9}{"relay_cpu_pct":>15}{"ratio":>8}'
          f'{"msgs/s":>9}{"relay msgs/s":>14}{"us/msg":>8}{"relay us/msg":>14}')
    total_g = total_r = 0.0
    for n, g in r['graph_cpu'].items():
        b = r['relay_cpu'][n]
        tag = '   (simulator, not in the total)' if not _runtime(n, r) else ''
        if len(r.get('groups', {}).get(n, [n])) > 1:
            tag = f'   (one process: {", ".join(r["groups"][n])}; against their twins)'
        mg, mb = r['graph_msgs'][n], r['relay_msgs'][n]
        per = lambda cpu, m: 1e4 * cpu / m if m > 0 else float('nan')   # noqa: E731
        print(f'{n:<18}{g:>9.1f}{b:>15.1f}{g / b if b > 0 else float("inf"):>8.2f}'
              f'{mg:>9.0f}{mb:>14.0f}{per(g, mg):>8.0f}{per(b, mb):>14.0f}{tag}')
        if _runtime(n, r):
            total_g += g
            total_r += b
    print(f'{"runtime nodes":<18}{total_g:>9.1f}{total_r:>15.1f}{total_g / total_r:>8.2f}')
    print('topic rates (Hz)   graph  relay twins')
    short = []
    for t in sorted(r['graph_topic_rates']):
        g, b = r['graph_topic_rates'][t], r['relay_topic_rates'].get(t, 0.0)
        print(f'  {t:<30}{g:>7.1f}{b:>7.1f}')
        if g >= MIN_RELAY_HZ and abs(b - g) > RATE_TOLERANCE * g:
            short.append(t)
    if short:
        print(f'WARNING: the twins did not carry the graph\'s traffic on {", ".join(short)} '
              '(a loaded machine?): compare us/msg, not cpu_pct')
    if r.get('graph_threads'):
        print('by thread (% of one core): main / Fast DDS (dds.*) / other threads')
        for n in r['graph_cpu']:
            g, b = r['graph_threads'][n], r['relay_threads'].get(n, {})
            print(f'  {n:<18} graph {g["main"]:5.1f} / {g["dds"]:5.1f} / {g["other"]:5.1f}   '
                  f'twin {b.get("main", 0):5.1f} / {b.get("dds", 0):5.1f} / '
                  f'{b.get("other", 0):5.1f}')
    rec = r.get('recording') or {}
    msgs = sum(r['graph_topic_rates'].values())
    for variant, v in rec.items():
        if variant == 'in_container':
            with_rec, without = v['cpu'][v['container']], r['graph_cpu'][v['container']]
            print(f'recorder hosted in {v["container"]} (a second run of the composed graph): '
                  f'{v["container"]} {with_rec:.1f} % against {without:.1f} % without it, the '
                  f'recorder {with_rec - without:.1f} % of one core '
                  f'({1e4 * (with_rec - without) / msgs:.0f} us/msg at {msgs:.0f} msgs/s; steal '
                  f'{_pct(v["steal"])}); {v["bytes"] / 1e6:.1f} MB')
            print(f'RESULT recorder_cpu_pct={with_rec - without:.1f} hosted=true')
            continue
        others = sum(x for n, x in v['cpu'].items() if n != 'recorder' and _runtime(n, r))
        th, c = v.get('threads', {}), v['cpu']['recorder']
        print(f'recorder ({variant}: {" ".join(RECORDER_VARIANTS.get(variant, []))}), every topic '
              f'to MCAP: {c:.1f} % of one core ({1e4 * c / msgs:.0f} us/msg at {msgs:.0f} msgs/s; '
              f'main {th.get("main", 0):.1f}, Fast DDS {th.get("dds", 0):.1f}; steal '
              f'{_pct(v["steal"])}); runtime nodes meanwhile {others:.1f} %; '
              f'{v["bytes"] / 1e6:.1f} MB')
        if variant == 'default':
            print(f'RESULT recorder_cpu_pct={c:.1f} hosted=false')
    print(f'RESULT graph_cpu_pct={total_g:.1f} relay_cpu_pct={total_r:.1f} '
          f'ratio={total_g / total_r:.2f} rate_hz={r["rate_hz"]:.0f}')


# --- profile summary ------------------------------------------------------------------------------

NODE_CODE = ('hexapod_driver/', 'slosh_controller/', 'slosh_sim/', 'slosh_common/',
             'slosh_model/', 'benchlib/')
CONVERSION = ('rosidl_generator_py', 'rosidl_typesupport', 'rosidl_generator_c', 'libfastcdr',
              'librosidl_runtime')
MIDDLEWARE = ('libfastrtps', 'libfastdds', 'librmw', 'librcl.', 'librcutils', 'libtracetools')
RCLPY = ('rclpy/', 'slosh_common/node_main.py', 'slosh_common/executor.py')
CATEGORIES = ('node', 'rclpy', 'conversion', 'middleware', 'other')


BLOCKING = re.compile(r'\.wait\(|recvfrom\(|\.recv\(|select\(|time\.sleep\(|\.poll\(')
_lines = {}


def _source_line(frame):
    """The source text of a py-spy Python frame 'func (pkg/module.py:LINE)', '' if not found."""
    m = re.search(r'\(([^()]+\.py):(\d+)\)$', frame)
    if not m:
        return ''
    rel, line = m.group(1), int(m.group(2))
    if rel not in _lines:
        from benchlib import env as benv
        roots = [benv.ROOT / 'tools'] + sorted(benv.INSTALL.glob('*/lib/python3*/site-packages'))
        roots += sorted((benv.VENV / 'lib').glob('python3*/site-packages'))
        _lines[rel] = next((r / rel for r in roots if (r / rel).is_file()), None)
    path = _lines[rel]
    if path is None:
        return ''
    try:
        text = path.read_text().splitlines()
        return text[line - 1] if line <= len(text) else ''
    except OSError:
        return ''


def _blocked(frames):
    """True if the innermost Python frame is at a blocking call (a wait set's wait, a socket
    receive, select, sleep): py-spy with native frames samples those as busy."""
    for f in reversed(frames):
        if re.search(r'\.py:\d+\)$', f):
            return bool(BLOCKING.search(_source_line(f)))
    return False


def _category(frames):
    """Where one sampled stack (root first) spends its time: the innermost frame that says so.
    'conversion': message <-> Python and CDR; 'middleware': rcl / rmw / Fast DDS called from
    Python (publish, take, wait-set set-up); 'rclpy': rclpy's Python (executor, publisher
    wrappers) and the bench's executor; 'node': the node's own Python (numpy included);
    'other': the interpreter, threading, libc at the root."""
    if _blocked(frames):
        return 'idle'
    for f in reversed(frames):
        if any(c in f for c in CONVERSION):
            return 'conversion'
        if any(c in f for c in MIDDLEWARE):
            return 'middleware'
        if any(c in f for c in RCLPY):
            return 'rclpy'
        if any(c in f for c in NODE_CODE):
            return 'node'
    return 'other'


def summarize_profile(path):
    """{thread: {category: samples}} from a py-spy raw (collapsed) file."""
    out = {}
    for line in Path(path).read_text().splitlines():
        stack, _, count = line.rpartition(' ')
        if not stack:
            continue
        frames = stack.split(';')
        thread = 'main'
        if frames[0].startswith('thread'):   # 'thread (tid): name'
            thread = frames[0].split(': ', 1)[-1]
            frames = frames[1:]
        cat = _category(frames)
        t = out.setdefault(thread, {})
        t[cat] = t.get(cat, 0) + int(count)
    return out


def top_frames(path, n=15):
    """The n lines of the node's own code with the most busy samples (inclusive)."""
    counts = {}
    for line in Path(path).read_text().splitlines():
        stack, _, count = line.rpartition(' ')
        frames = stack.split(';')
        if not stack or _blocked(frames):
            continue
        seen = set()
        for f in frames:
            if (any(c in f for c in NODE_CODE) and not any(c in f for c in RCLPY)
                    and not f.startswith(('main (', '<module>')) and f not in seen):
                seen.add(f)
                counts[f] = counts.get(f, 0) + int(count)
    return sorted(counts.items(), key=lambda kv: -kv[1])[:n]


def print_profile(summary):
    for thread, cats in summary.items():
        total = sum(v for c, v in cats.items() if c != 'idle')
        if not total:
            continue
        parts = ', '.join(f'{c} {100 * cats.get(c, 0) / total:.0f} %' for c in CATEGORIES)
        print(f'  {thread}: {total} busy samples ({cats.get("idle", 0)} blocked left out): {parts}')


if __name__ == '__main__':
    if sys.argv[1] == 'census':
        census(sys.argv[2], float(sys.argv[3]), sys.argv[4].split(','))
    elif sys.argv[1] == 'twin':
        twin(sys.argv[2], sys.argv[3])
    elif sys.argv[1] == 'relay-node':
        relay_node(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(__doc__)
