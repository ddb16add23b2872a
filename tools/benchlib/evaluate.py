"""Metrics and the test figure of one run, read back from its MCAP recording (the recording is
the single source: what was not recorded is not evaluated)."""
import json
import math

import numpy as np

from slosh_model.metrics import period_from_crossings, settling_time

WANTED = ('/sim/truth', '/hexapod/setpoint', '/experiment/events', '/controller/status',
          '/force_sensor/wrench', '/slosh/estimate', '/diagnostics')


def _stamp(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def read_run(mcap_path, topics=WANTED):
    """{topic: list of (log_time_s, decoded message)} for the wanted topics."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = {t: [] for t in topics}
    with open(mcap_path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=list(topics)):
            out[channel.topic].append((message.log_time * 1e-9, decoded))
    return out


def series(run):
    """Arrays per signal, times in s (message stamps)."""
    s = {}
    truth = [m for _, m in run['/sim/truth']]
    s['truth_t'] = np.array([_stamp(m.header) for m in truth])
    for f in ('slosh_amplitude', 'slosh_displacement', 'hexapod_position', 'hexapod_acceleration',
              'energy', 'wave_angle', 'force_x'):
        s['truth_' + f] = np.array([getattr(m, f) for m in truth])
    # a recording made before the message had the field decodes without it (its own schema)
    s['truth_slosh_amplitude_x_coupled'] = np.array(
        [getattr(m, 'slosh_amplitude_x_coupled', math.nan) for m in truth])
    s['limit_violations'] = int(truth[-1].limit_violations) if truth else -1
    s['setpoints_received'] = int(truth[-1].setpoints_received) if truth else 0
    s['truth_setpoints_received'] = np.array([m.setpoints_received for m in truth], dtype=float)
    sp = [m for _, m in run['/hexapod/setpoint']]
    s['sp_t'] = np.array([_stamp(m.header) for m in sp])
    for f in ('position', 'velocity', 'acceleration'):
        s['sp_' + f] = np.array([getattr(m, f) for m in sp])
    w = [m for _, m in run['/force_sensor/wrench']]
    s['wrench_t'] = np.array([_stamp(m.header) for m in w])
    s['wrench_fx'] = np.array([m.wrench.force.x for m in w])
    est = [m for _, m in run['/slosh/estimate']]
    s['est_t'] = np.array([_stamp(m.header) for m in est])
    s['est_slosh'] = np.array([m.slosh_force for m in est])
    st = [(t, m) for t, m in run['/controller/status']]
    s['status_t'] = np.array([_stamp(m.header) for _, m in st])
    s['status_state'] = np.array([m.state for _, m in st])
    s['events'] = events(run['/experiment/events'])
    s['diagnostics'] = diagnostics_series(run.get('/diagnostics', []))
    truth_log = np.array([t for t, _ in run['/sim/truth']])
    s['truth_log_t'] = truth_log
    return s


def diagnostics_series(messages):
    """{node: [(stamp, {key: value text}), ...]} of the /diagnostics statuses of each node (the
    node is the status name up to its colon), in stamp order."""
    out = {}
    for _, msg in messages:
        for status in msg.status:
            node = status.name.split(':')[0].strip()
            out.setdefault(node, []).append((_stamp(msg.header),
                                             {kv.key: kv.value for kv in status.values}))
    for series in out.values():
        series.sort(key=lambda item: item[0])
    return out


def events(messages):
    """[(stamp, phase, detail dict)] of recorded /experiment/events messages."""
    return [(_stamp(m.header), m.phase, json.loads(m.detail or '{}')) for _, m in messages]


def timeline_breaks(events, rig, t0, t1):
    """What took a run off the scenario's timeline within [t0, t1]: (the excitation's late
    starts beyond what the rig tolerates, the lockstep time-outs' times, the names of the paced
    sources that timed out). In simulated time the rig waits for a paced source that trails by
    less than its window, and the excitation's commands carry the stamps of the schedule from
    start_time, so a sequencer that started within the window sent every command in time
    (late_commands says if not); beyond it, or on the wall clock, a late start is the run's
    fault."""
    tolerated = rig.get('lockstep_source_window_s', 0.0) if rig.get('lockstep_answers') else 0.0
    late = [d['late_start'] for _, phase, d in events
            if phase == 'excitation' and d.get('late_start', 0.0) > tolerated]
    timeouts = [t for t in rig.get('lockstep_timeout_times_s', []) if t0 <= t <= t1]
    sources = [name for t, name in rig.get('lockstep_source_timeouts_at', []) if t0 <= t <= t1]
    return late, timeouts, sources


def counter_during(s, node, key, t0, t1=math.inf):
    """(growth, stamp) of the diagnostics counter ``key`` of ``node`` over [t0, t1], bounded
    conservatively by the reports: from its last report at or before ``t0`` to its first report
    at or after ``t1`` (else its last); ``stamp``: the first report that shows the growth (where
    to look), None without growth. The sequencer's end hold makes a report after ``t1``."""
    series = s.get('diagnostics', {}).get(node, [])
    if not series:
        return 0, None
    before = [v for stamp, v in series if stamp <= t0]
    start = _number(before[-1].get(key)) if before else 0.0
    after = [(stamp, v) for stamp, v in series if stamp >= t1]
    window = [(stamp, v) for stamp, v in series if t0 < stamp < t1] + after[:1]
    if not window:
        return 0, None
    growth = int(_number(window[-1][1].get(key)) - start)
    first = next((stamp for stamp, v in window if _number(v.get(key)) > start), None)
    return growth, (first if growth else None)


def experiment_start(s):
    for t, phase, _ in s['events']:
        if phase == 'excitation':
            return t
    return s['truth_t'][0] if len(s['truth_t']) else 0.0


def sim_speed(s):
    """Simulated seconds per wall second from the excitation start to the end of the run (the
    truth stream's stamps against the times the recorder got it); None without a recording."""
    t, log = s['truth_t'], s.get('truth_log_t')
    if log is None or len(t) < 2:
        return None
    run = t >= experiment_start(s)
    if run.sum() < 2 or log[run][-1] <= log[run][0]:
        return None
    return float((t[run][-1] - t[run][0]) / (log[run][-1] - log[run][0]))


def _number(text, default=0.0):
    try:
        return float(text)
    except (TypeError, ValueError):
        return default


def validity(m, s, rig=None):
    """(valid, reasons): is the run's figure the controller's? Not if the wrench stream has
    gaps, the rig stalled or (simulated time) its lockstep timed out, a command or a setpoint
    reached its consumer after the step that needed it, the controller faded out on bad input
    or the excitation did not start on time. ``rig``: the rig simulator's summary (counters)."""
    reasons = []
    if m.get('wrench_gaps'):
        reasons.append(f'wrench_gaps={m["wrench_gaps"]}')
    rig = rig or {}
    t0 = experiment_start(s)       # what happened before (arming, tare) leaves nothing behind
    t_end = max([t for t, phase, _ in s['events'] if phase == 'done'] or [math.inf])
    late, timeouts, source_timeouts = timeline_breaks(s['events'], rig, t0, t_end)
    if timeouts:
        reasons.append(f'lockstep_timeouts={len(timeouts)}')
    if source_timeouts:
        reasons.append(f'lockstep_source_timeouts={len(source_timeouts)}')
    if rig.get('overruns') and rig.get('lockstep_answers') is None:
        reasons.append(f'rig_overruns={rig["overruns"]}')
    for node, key, name in (('command_bridge', 'late_commands', 'late_commands'),
                            ('command_bridge', 'stalls', 'bridge_stalls'),
                            ('slosh_estimator', 'late_setpoints', 'late_setpoints'),
                            ('slosh_controller', 'fault_disengages', 'controller_faded_out')):
        n, seen = counter_during(s, node, key, t0, t_end)
        if n:
            reasons.append(f'{name}={n}' + (_late_sources(s, t0, t_end)
                                             if key == 'late_commands' else '')
                           + f' (report at t={seen:.2f} s)')
    reasons += [f'late_start={x:.3f}s' for x in late]
    return not reasons, reasons


def _late_sources(s, t0, t1):
    """`` (excitation=1)``: which command sources were late in [t0, t1] (where to look)."""
    late = []
    for source in ('controller', 'stroke_loop', 'excitation'):
        n, _ = counter_during(s, 'command_bridge', f'late_commands_{source}', t0, t1)
        if n:
            late.append(f'{source}={n}')
    return f' ({", ".join(late)})' if late else ''


GAP_S = 0.1    # s: where the estimator calls a wrench gap (MAX_GAP_STEPS = 20 periods of 5 ms)


def wrench_gaps(stamps, gap_s=GAP_S):
    """Gaps of at least ``gap_s`` between consecutive wrench stamps of the recording: samples
    the graph did not deliver (a starved host, or a node that hogs the CPU)."""
    stamps = np.asarray(stamps, dtype=float)
    return int(np.sum(np.diff(stamps) >= gap_s)) if len(stamps) > 1 else 0


def host_steal(run_dir):
    """The CPU steal share of the run (``host.json`` written by ``runs.run_experiment``), or
    None."""
    from pathlib import Path
    try:
        return json.loads((Path(run_dir) / 'host.json').read_text()).get('cpu_steal_fraction')
    except (OSError, ValueError):
        return None


def until(s, t_end):
    """The series up to ``t_end`` (the scenario's end: what the graph does while the bench tears
    it down is not the run's)."""
    out = dict(s)
    for prefix, stamps in (('truth_', 'truth_t'), ('sp_', 'sp_t'), ('wrench_', 'wrench_t'),
                           ('est_', 'est_t')):
        keep = s[stamps] <= t_end
        for key, value in s.items():
            if key.startswith(prefix) and isinstance(value, np.ndarray) and len(value) == len(keep):
                out[key] = value[keep]
    keep = s['truth_t'] <= t_end
    if len(s['truth_t']):
        out['setpoints_received'] = (int(s['truth_setpoints_received'][keep][-1]) if keep.any()
                                     else 0)
    return out


def amplitude(s, metric):
    """The slosh amplitude series cycles_to_10pct follows (``slosh_model.metrics
    .AMPLITUDE_METRICS``, the same names as ``design verify --metric``): ``'x_coupled'``, the
    modes with a horizontal force (what verify judges by default), or ``'energy'``, every mode.
    The two differ only on a fluid with other modes (multimodal)."""
    if metric == 'energy':
        return s['truth_slosh_amplitude']
    if metric == 'x_coupled':
        amp = s['truth_slosh_amplitude_x_coupled']
        if amp.size and not np.isfinite(amp).all():
            raise RuntimeError('the recording\'s /sim/truth has no slosh_amplitude_x_coupled '
                               '(recorded before the field existed): evaluate it with the '
                               'energy metric')
        return amp
    raise ValueError(f"amplitude metric must be 'x_coupled' or 'energy', got {metric!r}")


def metrics(s, limits=None, metric='x_coupled'):
    """The run's figures. limits: dict stroke/velocity/acceleration of the bridge, for checks;
    metric: the amplitude of the slosh figures (:func:`amplitude`)."""
    ev = {phase: (t, d) for t, phase, d in s['events']}
    if 'failed' in ev:
        raise RuntimeError(f'the experiment failed: {ev["failed"][1].get("reason")}')
    for needed in ('free_motion', 'control'):
        if needed not in ev:
            raise RuntimeError(f'the recording has no {needed!r} event: the run did not get there')
    if 'done' in ev:
        s = until(s, ev['done'][0])
    t, amp, disp = s['truth_t'], amplitude(s, metric), s['truth_slosh_displacement']
    t_free = ev['free_motion'][0]
    t_engage = float(ev['control'][1].get('engaged_since') or ev['control'][0])
    free = (t >= t_free + 0.5) & (t <= t_engage)
    period = period_from_crossings(t[free], disp[free])
    a_free_start = float(np.interp(t_free + 0.5, t, amp))
    a_engage = float(np.interp(t_engage, t, amp))
    settling = settling_time(t, amp, t_engage)    # inf when still above 10 % at the end
    control = t >= t_engage
    # counts and times from the excitation start (not from the first recorded sample: how long
    # the start-up took is the host's, not the run's)
    t_start = ev['excitation'][0] if 'excitation' in ev else t[0]
    run = s['sp_t'] >= t_start
    after = t >= t_start
    received = (s['setpoints_received'] - s['truth_setpoints_received'][after][0]
                if after.any() else s['setpoints_received'])
    m = {
        'open_loop_period_s': period,
        'slosh_amplitude_after_excitation_m': a_free_start,
        'slosh_amplitude_at_engage_m': a_engage,
        'free_motion_decay': 1.0 - a_engage / a_free_start if a_free_start > 0 else float('nan'),
        'cycles_to_10pct': settling.time / period,
        'amplitude_metric': metric,
        # every mode's energy (the figure of runs before the metric was chosen)
        'cycles_to_10pct_energy': (settling_time(t, s['truth_slosh_amplitude'], t_engage).time
                                   / period),
        'time_to_10pct_s': settling.time,
        'settled_to_10pct': settling.settled,
        'residual_amplitude_m': float(amp[control][-1]) if control.any() else float('nan'),
        'max_stroke_m': (float(np.max(np.abs(s['sp_position']))) if len(s['sp_position'])
                         else float('nan')),
        'max_stroke_true_m': float(np.max(np.abs(s['truth_hexapod_position']))),
        'peak_accel_mps2': (float(np.max(np.abs(s['sp_acceleration'])))
                            if len(s['sp_acceleration']) else float('nan')),
        'peak_velocity_mps': (float(np.max(np.abs(s['sp_velocity']))) if len(s['sp_velocity'])
                              else float('nan')),
        'rig_limit_violations': s['limit_violations'],
        'setpoints_received_by_rig': int(received),
        'setpoints_published': int(np.sum(run)),
        't_engage_s': t_engage - t_start,
        # from the excitation start: a gap while the graph starts leaves nothing in the run
        'wrench_gaps': wrench_gaps(s['wrench_t'][s['wrench_t'] >= t_start]),
    }
    if limits:
        tol = 1e-9
        m['setpoints_outside_limits'] = int(np.sum(
            (np.abs(s['sp_position']) > limits['stroke'] + tol)
            | (np.abs(s['sp_velocity']) > limits['velocity'] + tol)
            | (np.abs(s['sp_acceleration']) > limits['acceleration'] + tol)
            | ~np.isfinite(s['sp_position']) | ~np.isfinite(s['sp_acceleration'])))
    return m


def plot(s, path, title=''):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t0 = s['truth_t'][0]
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    ax[0].plot(s['wrench_t'] - t0, s['wrench_fx'], lw=0.6, label='measured F_s (x)')
    ax[0].plot(s['est_t'] - t0, s['est_slosh'], lw=0.8, label='slosh force estimate')
    ax[0].set_ylabel('force [N]')
    ax[1].plot(s['sp_t'] - t0, s['sp_position'] * 1e3, lw=0.8, label='setpoint')
    ax[1].plot(s['truth_t'] - t0, s['truth_hexapod_position'] * 1e3, lw=0.8, ls='--',
               label='platform (truth)')
    ax[1].set_ylabel('hexapod x [mm]')
    ax[2].plot(s['truth_t'] - t0, s['truth_slosh_displacement'] * 1e3, lw=0.6,
               label='slosh displacement')
    ax[2].plot(s['truth_t'] - t0, s['truth_slosh_amplitude'] * 1e3, lw=1.2,
               label='amplitude (energy)')
    ax_c = s['truth_slosh_amplitude_x_coupled']
    if np.isfinite(ax_c).all() and np.any(np.abs(ax_c - s['truth_slosh_amplitude']) > 1e-6):
        ax[2].plot(s['truth_t'] - t0, ax_c * 1e3, lw=1.2, label='amplitude (x-coupled modes)')
    ax[2].set_ylabel('slosh [mm]')
    ax[3].step(s['status_t'] - t0, s['status_state'], where='post')
    ax[3].set_yticks([0, 1, 2], ['off', 'armed', 'on'])
    ax[3].set_ylabel('controller')
    ax[3].set_xlabel('time [s]')
    for t, phase, _ in s['events']:
        for a in ax:
            a.axvline(t - t0, color='grey', lw=0.5, ls=':')
        ax[0].annotate(phase, (t - t0, 1.0), xycoords=('data', 'axes fraction'), fontsize=7,
                       rotation=90, va='top')
    for a in ax[:3]:
        a.legend(loc='upper right', fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def json_safe(d):
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
