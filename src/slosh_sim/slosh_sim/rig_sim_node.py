"""rig_sim: the simulated rig at the wire (drive, tank + fluid, six load cells, ground truth).

Thin shell: parameters, the /sim/truth and /diagnostics publishers; the physics is ``rig.Rig``,
the UDP real-time loop ``rig_server.RigServer`` (run in a dedicated thread).

Fault injection at run time through the parameter service (``set_parameters``):
``fault.nan_burst``, ``fault.frozen_sensor``, ``fault.feedback_loss`` = seconds of that fault
from the moment the parameter is set (0 ends it; see ``rig_server``). /diagnostics names the
active faults and the loop latency (p50/p99/max) of the last second.
"""
import gc
import threading
import time

from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from slosh_msgs.msg import AccelerationCommand, SimTruth

from slosh_common import qos, topics
from slosh_common.node_main import Hosted, run_nodes
from slosh_common.params import CASE, CONTROL_RATE, ParamSpec, declare_all, table
from slosh_common.stamps import to_seconds
from hexapod_driver.bridge_params import LIMITS as BRIDGE_LIMITS, SOURCE_LAG_PERIODS
from slosh_model.plant_case import load_case
from slosh_sim.drive import DriveLimits
from slosh_sim.fluid import FLUID_MODELS
from slosh_sim.rig import Rig, RigConfig
from slosh_sim.rig_server import FAULTS, MAX_FAULT_S, RigServer, ServerConfig, process_cpu_seconds


PARAMETERS = table(
    CASE, CONTROL_RATE,
    ParamSpec('rate_hz', 1000.0, 'Hz, rig loop and load-cell sample rate', 100.0, 5000.0),
    ParamSpec('fluid_model', 'pendulum', f'fluid model: one of {", ".join(FLUID_MODELS)}'),
    ParamSpec('seed', 0, 'seed of the load-cell offsets and noise', 0, 2 ** 31 - 1),
    ParamSpec('noise', 0.5, 'N, standard deviation of the white noise of each cell', 0.0, 100.0),
    ParamSpec('cell_offset', 2.0, 'N, standard deviation of the per-cell offsets (drawn once from '
              'the seed)', 0.0, 1000.0),
    ParamSpec('initial_amplitude', 0.0, 'm, first-mode slosh displacement at start', -0.3, 0.3),
    ParamSpec('structure_cg_height', 0.5, 'm, tank structure centre of mass above the load-cell '
              'frame', -2.0, 5.0),
    ParamSpec('tank_bottom_height', 0.0, 'm, tank inner bottom above the load-cell frame', -1.0,
              2.0),
    ParamSpec('geometry_file', '', 'load-cell geometry YAML; empty: hexapod_driver default'),
    ParamSpec('load_cell_address', '127.0.0.1', 'host the LCEL load-cell datagrams go to '
              '(force-sensor driver)'),
    ParamSpec('load_cell_port', 25001, 'UDP port of the force-sensor driver', 1, 65535),
    ParamSpec('setpoint_address', '127.0.0.1', 'local address the rig listens on for HXSP '
              'setpoints'),
    ParamSpec('setpoint_port', 25002, 'UDP port the rig listens on for HXSP setpoints', 1, 65535),
    ParamSpec('setpoint_peer', '127.0.0.1', 'only setpoints sent from this host are accepted'),
    ParamSpec('setpoint_peer_port', 0, 'only setpoints from this source port (0: any)', 0, 65535),
    ParamSpec('feedback_address', '127.0.0.1', 'host the HXFB feedback goes to (command bridge)'),
    ParamSpec('feedback_port', 25003, 'UDP port of the command bridge for HXFB', 1, 65535),
    ParamSpec('feedback_rate_hz', 1000.0, 'Hz, HXFB rate, at most rate_hz', 1.0, 5000.0),
    ParamSpec('truth_plant', '', "the simulated plant instead of the case's truth deviation: "
              "'k=1.15,m_r=0.9,zeta=1,delay=0.03' (k, m_r, zeta relative to the case's nominal, "
              'drive delay in s; what it does not name is nominal); empty: the case file\'s '
              'truth_deviation'),
    ParamSpec('truth_rate_hz', 100.0, 'Hz, /sim/truth publishing rate', 1.0, 1000.0),
    ParamSpec('setpoint_limits.stroke', BRIDGE_LIMITS['stroke'], 'm, bridge stroke limit; '
              'setpoints beyond it are counted as violations (default: the bridge\'s)', 1e-6,
              1.0),
    ParamSpec('setpoint_limits.velocity', BRIDGE_LIMITS['velocity'], 'm/s, bridge velocity limit '
              '(counted)', 1e-6, 10.0),
    ParamSpec('setpoint_limits.acceleration', BRIDGE_LIMITS['acceleration'], 'm/s^2, bridge '
              'acceleration limit (counted)', 1e-6, 100.0),
    ParamSpec('rig_limits.stroke', 0.10, "m, the simulated hexapod's own end of travel", 0.001,
              1.0),
    ParamSpec('rig_limits.velocity', 0.5, "m/s, the simulated hexapod's own limit", 0.001, 10.0),
    ParamSpec('rig_limits.acceleration', 6.0, "m/s^2, the simulated hexapod's own limit", 0.001,
              100.0),
    ParamSpec('brake_timeout', 0.1, 's without setpoints after which the drive brakes', 0.001,
              10.0),
    ParamSpec('max_setpoint_age', 0.1, 's: a setpoint arriving later than this after its send '
              'time runs from its arrival instead (counted as stamp_stale; the trajectory then '
              'jumps)', 0.001, 10.0),
    ParamSpec('clock', 'wall', "'wall': the rig runs in real time; 'sim': simulated time in "
              'lockstep with the graph (publishes /clock; the other nodes run with use_sim_time)'),
    ParamSpec('lockstep_timeout_s', 1.0, "s (wall) the rig waits in clock 'sim' for the setpoint "
              'answering a control period before it moves on (counted, the run is then invalid)',
              0.001, 600.0),
    ParamSpec('lockstep_source_window_periods', SOURCE_LAG_PERIODS - 4,
              "clock 'sim': control periods a stroke-loop or excitation command (or the bench "
              "recorder's progress) may trail the block the rig is about to sample; a source "
              "further behind holds the rig (none is in the answer's chain). Keep it a few "
              "periods below the bridge's source_lag_periods, so that a command the rig has seen "
              'reaches the bridge before the step that uses it. 0: those sources are not waited '
              'for', 0, 100),
    ParamSpec('clock_period_s', 0.01, "s of simulated time between /clock messages (clock 'sim'; "
              'a multiple of the rig period)', 0.001, 1.0),
    ParamSpec('noise_start_s', 0.0, 's of rig time before which the cells carry no noise (a quiet '
              'start: a tare or start-up whose instant depends on the host then sees the same '
              'samples)', 0.0, 1.0e6),
    ParamSpec('summary_file', '', 'file for the rig counters (JSON), written on shutdown; empty: '
              'none'),
    ParamSpec('latency_log', '', 'file for all loop latencies (JSON list of [arrival time, '
              'latency] in s), written on shutdown; empty: none'),
)
FAULT_PARAMETERS = {
    'fault.nan_burst': ('nan_burst', 's of NaN cell forces in the LCEL datagrams from the moment '
                        'this is set (0 ends it)'),
    'fault.frozen_sensor': ('frozen_sensor', 's of frozen load cells (the last cell forces '
                            'repeated) from the moment this is set (0 ends it)'),
    'fault.feedback_loss': ('feedback_loss', 's without HXFB feedback datagrams from the moment '
                            'this is set (0 ends it)'),
}
assert sorted(f for f, _ in FAULT_PARAMETERS.values()) == sorted(FAULTS)
FAULT_START = 'fault.start_time'
FAULT_SPECS = table(*(ParamSpec(name, 0.0, text, 0.0, MAX_FAULT_S)
                      for name, (_, text) in FAULT_PARAMETERS.items()),
                    ParamSpec(FAULT_START, 0.0, "clock 'sim': simulated time (s) from which the "
                              'faults set with it or after it act (0 or a time passed: from the '
                              'moment they are set)', 0.0, 2.0 ** 31))


def _stamp(seconds):
    sec = int(seconds // 1)
    return Time(sec=sec, nanosec=int(round((seconds - sec) * 1e9)) % 1000000000)


_PACED_SOURCES = {AccelerationCommand.SOURCE_STROKE_LOOP: 'stroke_loop',
                  AccelerationCommand.SOURCE_EXCITATION: 'excitation'}


class RigSim(Node):
    def __init__(self, **node_options):
        super().__init__('rig_sim', **node_options)
        p = declare_all(self, PARAMETERS)
        self.params = p
        case = load_case(p['case'])
        if p['fluid_model'] not in FLUID_MODELS:
            raise ValueError(f'fluid_model {p["fluid_model"]!r} unknown; known: '
                             f'{", ".join(FLUID_MODELS)}')
        rig_config = RigConfig(
            fluid_model=p['fluid_model'], dt=1.0 / p['rate_hz'], seed=p['seed'], noise=p['noise'],
            cell_offset=p['cell_offset'], noise_start_s=p['noise_start_s'],
            structure_cg_height=p['structure_cg_height'],
            tank_bottom_height=p['tank_bottom_height'], initial_amplitude=p['initial_amplitude'],
            limits=DriveLimits(p['rig_limits.stroke'], p['rig_limits.velocity'],
                               p['rig_limits.acceleration']),
            brake_timeout_s=p['brake_timeout'], geometry_path=p['geometry_file'] or None)
        self.rig = (Rig(case.perturbed(p['truth_plant']), rig_config, truth=False)
                    if p['truth_plant'] else Rig(case, rig_config))
        self.rig.drive.max_stamp_age_s = p['max_setpoint_age']   # not part of RigConfig
        if p['clock'] not in ('wall', 'sim'):
            raise ValueError(f"clock must be 'wall' or 'sim', got {p['clock']!r}")
        self.sim = p['clock'] == 'sim'
        period_ticks = int(round(p['rate_hz'] / p['control_rate_hz']))
        if self.sim and abs(period_ticks * p['control_rate_hz'] - p['rate_hz']) > 1e-6:
            raise ValueError(f'clock sim needs rate_hz ({p["rate_hz"]:g}) to be a multiple of '
                             f'control_rate_hz ({p["control_rate_hz"]:g})')
        server_config = ServerConfig(
            lockstep_period_ticks=period_ticks if self.sim else 0,
            lockstep_timeout_s=p['lockstep_timeout_s'],
            lockstep_source_window_ticks=int(p['lockstep_source_window_periods']) * period_ticks,
            load_cell_address=(p['load_cell_address'], p['load_cell_port']),
            setpoint_address=(p['setpoint_address'], p['setpoint_port']),
            setpoint_peer=p['setpoint_peer'], setpoint_peer_port=p['setpoint_peer_port'],
            feedback_address=(p['feedback_address'], p['feedback_port']),
            feedback_every=max(1, int(round(p['rate_hz'] / p['feedback_rate_hz']))),
            setpoint_limits=DriveLimits(p['setpoint_limits.stroke'], p['setpoint_limits.velocity'],
                                        p['setpoint_limits.acceleration']))
        self.server = RigServer(self.rig, server_config).open()
        declare_all(self, FAULT_SPECS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._latency_since = time.time()
        self.truth_pub = qos.publisher(self, topics.SIM_TRUTH)
        self.diag_pub = qos.publisher(self, topics.DIAGNOSTICS)
        if self.sim:
            self.clock_pub = qos.publisher(self, topics.CLOCK)
            self._clock_every = max(1, int(round(p['clock_period_s'] * p['rate_hz'])))
            self._truth_every = max(1, int(round(p['rate_hz'] / p['truth_rate_hz'])))
            self.server.on_tick = self._on_sim_tick
            self.server.on_wait = self._on_sim_wait
            self._clock_msg = None
            self._clock_pending = None    # (tick, time): the newest grid /clock not yet out
            self._clock_republished = 0.0
            if p['lockstep_source_window_periods'] > 0:
                qos.subscription(self, topics.ACCELERATION_COMMAND, self._on_source_command)
                # the bench's recorder (the recording then loses nothing) and the campaign's
                # fault injector (its fault lands at one instant), when they run
                for topic, name in ((topics.RECORDER_PROGRESS, 'recorder'),
                                    (topics.INJECTOR_PROGRESS, 'injector')):
                    qos.subscription(self, topic, lambda msg, name=name: (
                        self.server.source_command(name, to_seconds(msg.clock))))
            # the campaign's injector dropped a block's wrench: no answer will come for it
            qos.subscription(self, topics.INJECTOR_DROPPED, lambda msg: (
                self.server.waive_block(to_seconds(msg.clock))))
        else:
            self.create_timer(1.0 / p['truth_rate_hz'], self._publish_truth)
        self.create_timer(1.0, self._publish_diagnostics)
        self._cpu = (time.monotonic(), process_cpu_seconds(), 0.0)
        self.cpu_percent = 0.0
        self.loop_cpu_percent = 0.0
        gc.freeze()       # the set-up's objects out of the collector: shorter pauses in the loop
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self.server.run_lockstep if self.sim else
                                       self.server.run, args=(self.stop_event,),
                                       name='rig_loop', daemon=True)
        self.thread.start()
        plant = self.rig.plant
        self.get_logger().info(
            f'rig_sim: case {case.name} (truth: k={plant.k:.0f} N/m, m_s={plant.m_s:.1f} kg, '
            f'm_r={plant.m_r:.1f} kg, f1={plant.omega0 / 6.283185307:.3f} Hz, delay '
            f'{plant.rig.drive_delay_s * 1e3:.1f} ms), fluid {p["fluid_model"]}, '
            f'{p["rate_hz"]:.0f} Hz; LCEL -> {p["load_cell_address"]}:{p["load_cell_port"]}, '
            f'HXSP on {p["setpoint_address"]}:{p["setpoint_port"]}, HXFB -> '
            f'{p["feedback_address"]}:{p["feedback_port"]}')

    def _on_set_parameters(self, params):
        """Fault parameters act at once; everything else was fixed at start (read at start only)."""
        # the set_parameters service sets a request's parameters one call each, so a start set
        # in the same request as its fault comes in the call before: the stored value counts
        start = float(self.get_parameter(FAULT_START).value)
        for param in params:
            if param.name == FAULT_START:
                start = float(param.value)
                continue
            if param.name in FAULT_PARAMETERS:
                continue
            return SetParametersResult(successful=False, reason=(
                f'{param.name} is read at start only; the run-time parameters are '
                f'{", ".join(FAULT_PARAMETERS)}, {FAULT_START}'))
        for param in params:
            if param.name == FAULT_START:
                continue
            fault, _ = FAULT_PARAMETERS[param.name]
            try:
                self.server.set_fault(fault, param.value,
                                      start=start if self.sim and start > 0 else None)
            except ValueError as err:
                return SetParametersResult(successful=False, reason=str(err))
            if param.value > 0:
                self.get_logger().warning(f'fault injected: {fault} for {param.value:g} s')
            else:
                self.get_logger().info(f'fault ended: {fault}')
        return SetParametersResult(successful=True)

    def _on_source_command(self, msg):
        """Simulated time: the stroke loop's and the sequencer's progress (the controller's
        commands come back with the answer)."""
        name = _PACED_SOURCES.get(msg.source)
        if name is not None:
            self.server.source_command(name, msg.header.stamp.sec
                                       + msg.header.stamp.nanosec * 1e-9)

    def _on_sim_wait(self, waited):
        """Simulated time, the loop thread blocked: /clock again every 0.1 s (wall) of a wait,
        so that a node that lost the newest one (best effort) is not left behind for good."""
        if self._clock_msg is not None and waited - self._clock_republished >= 0.1:
            if not self.context.ok():
                return                  # shutting down (Ctrl-C ends the context first)
            self.clock_pub.publish(self._clock_msg)
            self._clock_republished = waited
        elif waited < self._clock_republished:
            self._clock_republished = 0.0

    def _on_sim_tick(self, t, sample):
        """Simulated time (the rig's loop thread): /clock and /sim/truth on the tick grid."""
        steps = self.rig.steps
        if steps % self._clock_every == 0:
            self._clock_pending = (steps, t)
        self._publish_clock()
        if steps % self._truth_every == 0:
            self._publish_truth((t, sample))

    def _publish_clock(self):
        """The newest /clock of the tick grid, unless the lockstep holds it (after a waived
        block, ``Lockstep.clock_limit``); a held one goes out once the limit passes it."""
        if self._clock_pending is None:
            return
        tick, t = self._clock_pending
        limit = self.server.lockstep.clock_limit()
        if limit is not None and tick > limit:
            return
        msg = Clock()
        msg.clock = _stamp(t)
        self.clock_pub.publish(msg)
        self._clock_msg = msg
        self._clock_pending = None
        self._clock_republished = 0.0

    def _publish_truth(self, snap=None):
        snap = snap or self.server.take_snapshot()     # None: no tick since the last one published
        if snap is None:
            return
        stamp, s = snap
        msg = SimTruth()
        msg.header.stamp = _stamp(stamp)
        msg.header.frame_id = topics.HEXAPOD_FRAME
        msg.fluid_model = self.params['fluid_model']
        f = s.fluid
        msg.slosh_displacement = float(f.displacement)
        msg.slosh_velocity = float(f.velocity)
        msg.slosh_amplitude = float(f.amplitude)
        msg.slosh_amplitude_x_coupled = float(f.amplitude_x_coupled)
        msg.wave_angle = float(f.wave_angle)
        msg.energy = float(f.energy)
        msg.hexapod_position = float(s.position)
        msg.hexapod_velocity = float(s.velocity)
        msg.hexapod_acceleration = float(s.acceleration)
        msg.force_x = float(s.wrench[0])
        msg.setpoints_received = int(self.server.setpoints_received) % 2 ** 32
        msg.limit_violations = int(self.server.limit_violations) % 2 ** 32
        self.truth_pub.publish(msg)

    def _publish_diagnostics(self):
        now, cpu = time.monotonic(), process_cpu_seconds()
        t0, cpu0, loop0 = self._cpu
        loop = self.server.thread_cpu_s
        if now > t0:
            self.cpu_percent = 100.0 * (cpu - cpu0) / (now - t0)
            self.loop_cpu_percent = 100.0 * (loop - loop0) / (now - t0)
        self._cpu = (now, cpu, loop)
        counters = self.server.counters()
        counters['cpu_percent'] = round(self.cpu_percent, 2)
        counters['loop_thread_cpu_percent'] = round(self.loop_cpu_percent, 2)
        wall = time.time()
        n, p50, p99, worst = self.server.latency_stats(self._latency_since)
        self._latency_since = wall
        counters.update(latency_count_1s=n, latency_p50_ms=round(p50 * 1e3, 3),
                        latency_p99_ms=round(p99 * 1e3, 3), latency_max_ms=round(worst * 1e3, 3))
        faults = self.server.active_faults()
        counters['active_faults'] = (', '.join(f'{k} ({v:.2f} s left)' for k, v in faults.items())
                                     or 'none')
        status = DiagnosticStatus()
        status.name = 'rig_sim'
        status.hardware_id = 'simulated_rig'
        problems = []
        if counters['limit_violations']:
            problems.append(f'{counters["limit_violations"]} setpoints outside the bridge limits')
        if counters['drive_faulted']:
            problems.append('setpoints stopped: drive braked')
        if faults:
            problems.append(f'fault injection active: {", ".join(faults)}')
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = '; '.join(problems) or 'running'
        status.values = [KeyValue(key=k, value=str(v)) for k, v in counters.items()]
        msg = DiagnosticArray()
        msg.header.stamp = (_stamp(self.server.sim_time) if self.sim
                            else self.get_clock().now().to_msg())
        msg.status = [status]
        self.diag_pub.publish(msg)

    def shutdown(self):
        self.stop_event.set()
        self.thread.join(timeout=2.0)
        self.server.close()
        # a fluid with a process behind it (OpenFOAM) ends it cleanly and draws its snapshots
        close_fluid = getattr(self.rig.fluid, 'close', None)
        if close_fluid is not None and not self.thread.is_alive():
            close_fluid()
        path = self.params['latency_log']
        if path:
            self.server.write_latency_log(path)
            print(f'[rig_sim] wrote {len(self.server.latencies)} loop latencies to {path}',
                  flush=True)
        c = self.server.counters()
        if self.params['summary_file']:
            import json
            with open(self.params['summary_file'], 'w') as f:
                json.dump({k: v for k, v in c.items()
                           if isinstance(v, (int, float, str, bool, list))},
                          f, indent=1)
        print(  # the context may be shut down already (SIGINT): no rosout logger here
            f'[rig_sim] stopped: {c["ticks"]} ticks, {c["setpoints_received"]} setpoints, '
            f'{c["limit_violations"]} limit violations, {c["overruns"]} overruns, '
            f'cpu {self.cpu_percent:.1f} % (loop thread {self.loop_cpu_percent:.1f} %)', flush=True)


HOSTED = Hosted(RigSim, close=lambda n: n.shutdown())


def main(args=None):
    run_nodes([HOSTED], args)


if __name__ == '__main__':
    main()
