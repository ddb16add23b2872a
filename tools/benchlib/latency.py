"""./bench latency: the loop latency of the graph (rig sample time -> setpoint back at the rig)
against a bare relay chain with the same number of hops, measured in the same run."""
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchlib import env as benv
from benchlib.graph import ProcessGroup, merge_overrides, node_specs, wire_overrides

# rig -> force_sensor -> slosh_estimator -> slosh_controller -> command_bridge -> rig
LOOP_HOPS = 5
WARMUP_S = 3.0


def _stats(values_s):
    v = np.asarray(values_s, float) * 1e3
    return {'n': int(v.size), 'p50_ms': float(np.percentile(v, 50)),
            'p99_ms': float(np.percentile(v, 99)), 'max_ms': float(v.max())}


def _load_latencies(path):
    data = json.loads(Path(path).read_text())
    if data and isinstance(data[0], (list, tuple)):
        t0 = data[0][0]
        return [lat for t, lat in data if t - t0 >= WARMUP_S]
    return data[int(len(data) * 0.1):]


def _answer_rate(path):
    """Answered samples per second in the rig's log ((time, latency) pairs): the setpoints that
    came back with a new sample time, after the warm-up; None for a log without times."""
    data = json.loads(Path(path).read_text())
    if not data or not isinstance(data[0], (list, tuple)):
        return None
    t = [row[0] for row in data if row[0] - data[0][0] >= WARMUP_S]
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else None


def graph_latency(rate, seconds, work, composed=False):
    log = work / f'graph_{int(rate)}.json'
    overrides = merge_overrides({'*': {'control_rate_hz': float(rate)},
                                 'rig_sim': {'latency_log': str(log)}}, wire_overrides())
    specs = node_specs(use_sim=True, experiment=False, overrides=overrides, composed=composed)
    with ProcessGroup(benv.pick_domain_id(), work / f'logs_{int(rate)}') as group:
        group.start_nodes(specs)
        # the drivers are managed nodes (autostart false): no setpoint reaches the rig until armed
        arm = group.start('arm', [sys.executable, '-c', 'from benchlib import rostools; '
                                  'raise SystemExit(rostools.arm())'])
        if arm.wait(timeout=60) != 0:
            raise RuntimeError(f'arming the drivers failed; logs in {work}')
        group.procs.pop('arm')
        time.sleep(seconds + WARMUP_S)
        dead = group.dead()
        if dead:
            raise RuntimeError(f'node(s) exited during the latency run: {dead}; logs in {work}')
        group.stop('rig_sim', timeout=10.0)   # writes the latency log
    if not log.exists():
        raise RuntimeError(f'rig_sim wrote no latency log ({log}); see {work}')
    latencies = _load_latencies(log)
    if not latencies:
        raise RuntimeError(f'rig_sim logged no loop latency at {rate:.0f} Hz (no setpoint came '
                           f'back); see {work}')
    return dict(_stats(latencies), rate_hz=_answer_rate(log))


def relay_latency(rate, seconds, work):
    log = work / f'relay_{int(rate)}.json'
    names = [f'/relay/hop{i}' for i in range(LOOP_HOPS + 1)]
    with ProcessGroup(benv.pick_domain_id(), work / f'relay_logs_{int(rate)}') as group:
        for i in range(LOOP_HOPS - 1):
            group.start(f'relay{i}', [sys.executable, '-m', 'benchlib.relay', 'relay', names[i],
                                      names[i + 1]])
        time.sleep(2.0)
        probe = group.start('probe', [sys.executable, '-m', 'benchlib.relay', 'probe', names[0],
                                      names[LOOP_HOPS - 1], str(rate), str(seconds + WARMUP_S),
                                      str(log)])
        probe.wait(timeout=seconds + WARMUP_S + 30)
    return _stats(_load_latencies(log))


def main(args):
    rates = [float(r) for r in args.rates.split(',')]
    work = Path(tempfile.mkdtemp(prefix='bench-latency-', dir=str(benv.ROOT / 'runs')
                                 if (benv.ROOT / 'runs').exists() else None))
    rows = []
    for rate in rates:
        g = graph_latency(rate, args.seconds, work, args.compose)
        b = relay_latency(rate, args.seconds, work)
        rows.append((rate, g, b))
        kept = (f', {g["rate_hz"]:.1f} setpoints/s answered' if g.get('rate_hz') else '')
        print(f'{rate:>6.0f} Hz  graph  p50 {g["p50_ms"]:6.2f}  p99 {g["p99_ms"]:6.2f}  '
              f'max {g["max_ms"]:6.2f} ms  (n={g["n"]}{kept}; '
              f'{"composed" if args.compose else "a process per node"})', flush=True)
        print(f'{"":>9} relay  p50 {b["p50_ms"]:6.2f}  p99 {b["p99_ms"]:6.2f}  '
              f'max {b["max_ms"]:6.2f} ms  (n={b["n"]}, {LOOP_HOPS} hops)', flush=True)
    worst_g = max(r[1]['p99_ms'] for r in rows)
    worst_b = max(r[2]['p99_ms'] for r in rows)
    per_rate = ' '.join(
        f'ratio_{r:.0f}={g["p99_ms"] / b["p99_ms"]:.2f} answered_{r:.0f}_hz='
        + (f'{g["rate_hz"]:.1f}' if g.get('rate_hz') else 'unknown') for r, g, b in rows)
    print(f'RESULT latency_p99_ms={worst_g:.2f} baseline_p99_ms={worst_b:.2f} '
          f'ratio={worst_g / worst_b:.2f} {per_rate}')
    return 0
