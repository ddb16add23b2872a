"""Core of the command bridge: acceleration commands, rig feedback and the wall clock -> stamped,
limited setpoints, behind an explicit safety state machine. No rclpy here; the node calls every
method under its lock and sends what ``command`` and ``watchdog`` return.

Time base (``StepClock``): shaper step k is valid at t0 + k dt. After a stall (more than
``max_catch_up`` steps due) the missed steps are run but only the newest is sent (sequence
numbers count sent setpoints); after one longer than ``max_stall`` the grid is re-anchored and an
armed bridge makes a controlled stop (the rig has braked by itself by then).

- ``command(source, a, now, stamp, frame_id)``: validates and stores the latest command of its
  source; a *controller* command also runs every step due at ``now`` (at most one step ahead) and
  its ``stamp`` (sample time of the force data behind it) becomes the ``source_sample_time`` of
  the newest of them (only that one advances it: ``fresh``; the older ones catch up with steps
  the command came too late for, and an answer on the first of two setpoints would let a
  consumer that waits for the answer, the estimator in lockstep, go on before the second one
  came). A controller command without a new
  sample behind it (``new_sample`` False: the controller's estimate watchdog holding or fading
  out) acts from the next step, runs no step and leaves ``source_sample_time`` alone;
- ``watchdog(now)``: the steps whose deadline passed without a controller command; they repeat
  the latest controller stamp (``fresh`` False);
- every step uses the latest command of every source; each returns a ``Setpoint`` stamped with
  its nominal time and its own sequence number (+1 per step, wrapping at 2^32).

States (``STATE_*``, the numbers of slosh_msgs/HexapodState):

    UNCONFIGURED --configure--> WAITING_FOR_RIG --valid feedback at rest--> HOLDING
    HOLDING --arm (checks)--> ARMED --disarm / watchdog--> STOPPING --at rest--> HOLDING
    HOLDING / STOPPING --return_to_centre--> (STOPPING ->) RETURNING --at centre--> HOLDING
    any --emergency_stop--> EMERGENCY_STOP (braking, then at rest) --reset, at rest--> HOLDING
    WAITING_FOR_RIG / HOLDING --cleanup--> UNCONFIGURED;  any --finalize--> FINALIZED

- Nothing is sent before the rig's feedback showed it at rest inside the stroke: the bridge takes
  that measured position over (``hold_at``), so its first setpoint is where the platform is.
- Disarmed (HOLDING) the bridge streams hold-still setpoints (x constant, v = a = 0): a real
  rig's controller in external-setpoint mode expects a continuous stream (its own watchdog faults
  and brakes when the stream stops), and holding actively is safer than letting it time out.
  Sources are ignored; controller commands still drive the step timing (and its phase).
- Every stop (disarm, emergency stop, watchdog) is the shaper's controlled stop: the braking law
  decelerates within the acceleration and jerk limits to v = 0 without crossing the stroke. The
  bridge does not move back to the centre by itself: only ``return_to_centre`` does that (slowly).
- Arming (``arm``) needs: configured, rig feedback fresh, consistent and not FAULT, the bridge and
  the rig at rest, no latched emergency stop, and controller commands arriving (within
  ``command_timeout``: armed without them the command watchdog would stop at once). Each refusal
  names the reason.
- Watchdogs while armed (``check_watchdogs``, from the I/O thread after it drained the socket):
  no controller command for ``command_timeout`` -> controlled stop; no valid rig feedback for
  ``feedback_timeout`` -> controlled stop. Rig feedback inconsistent with the setpoint
  (``feedback``: |measured - expected| > ``feedback_tolerance`` for ``feedback_mismatch_samples``
  samples in a row, expected = the setpoint trajectory ``feedback_lag`` before the setpoint the rig
  says it received last; checked at most once per control period, on the newest feedback) or a
  rig FAULT status -> controlled stop. A watchdog stop disarms: the
  node then takes its lifecycle to INACTIVE (``take_disarm_request``); re-arming is explicit.
- Emergency stop: latched; arming is refused while latched; ``reset_emergency_stop`` clears it
  only at rest.
- Validation: commands that are non-finite, larger than ``max_command``, of an unknown source,
  in another frame, with an unusable, stale (older than ``max_command_age``), future, duplicate
  or out-of-order stamp (per source) are dropped and counted; so are feedback datagrams with
  implausible values. Nothing of it reaches a setpoint.
"""
import math
from collections import deque
from dataclasses import dataclass, fields

from hexapod_driver import wire
from hexapod_driver.command_shaper import (MODE_RETURNING, MODE_RUN, MODE_STOPPED, MODE_STOPPING,
                                           SOURCE_CONTROLLER, SOURCE_STROKE_LOOP, SOURCES,
                                           CommandShaper)
from hexapod_driver.step_clock import StepClock

MAX_STAMP = 2.0 ** 31     # s; stamps must fit builtin_interfaces/Time
_STAMP_TOLERANCE = 1e-6   # s: a command stamped on the step grid acts in that step (rounding)

(STATE_UNCONFIGURED, STATE_WAITING_FOR_RIG, STATE_HOLDING, STATE_ARMED, STATE_STOPPING,
 STATE_RETURNING, STATE_EMERGENCY_STOP, STATE_FINALIZED) = range(8)
STATE_NAMES = ('unconfigured', 'waiting_for_rig', 'holding', 'armed', 'stopping', 'returning',
               'emergency_stop', 'finalized')
MOVING_STATES = (STATE_ARMED, STATE_STOPPING, STATE_RETURNING)


def stamp_valid(seconds):
    """A usable time stamp: a finite float in (0, 2^31)."""
    try:
        seconds = float(seconds)
    except (TypeError, ValueError, OverflowError):
        return False
    return math.isfinite(seconds) and 0.0 < seconds < MAX_STAMP


@dataclass(frozen=True)
class SafetyParameters:
    command_timeout: float = 0.1          # s without a controller command while armed -> stop
    feedback_timeout: float = 0.1         # s without valid rig feedback while armed -> stop
    feedback_tolerance: float = 0.01      # m, |measured - expected| platform position
    feedback_lag: float = 0.035           # s, the platform trails the setpoint by
                                          # (delay + low-pass)
    feedback_mismatch_samples: int = 20   # consecutive mismatching checks (one per period) -> stop
    rest_velocity: float = 0.005          # m/s, |measured velocity| of a rig at rest
    max_command: float = 50.0             # m/s^2, commands of larger magnitude are dropped
    max_command_age: float = 0.5          # s, commands whose stamp is older are dropped (stale)
    max_command_lead: float = 0.1         # s, commands stamped further in the future are dropped
    max_feedback_position: float = 1.0    # m, feedback beyond these is implausible: dropped
    max_feedback_velocity: float = 10.0   # m/s
    max_feedback_acceleration: float = 200.0   # m/s^2

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                    or not math.isfinite(value)):
                raise ValueError(f'safety parameter {f.name} must be a finite number, '
                                 f'got {value!r}')
            if value <= 0:
                raise ValueError(f'safety parameter {f.name} must be > 0, got {value!r}')
        if int(self.feedback_mismatch_samples) != self.feedback_mismatch_samples:
            raise ValueError(f'feedback_mismatch_samples must be an integer, got '
                             f'{self.feedback_mismatch_samples!r}')


@dataclass(frozen=True)
class Setpoint:
    sequence: int                   # HXSP sequence number
    stamp: float                    # s, nominal time t0 + k dt at which it is valid
    position: float                 # m
    velocity: float                 # m/s
    acceleration: float             # m/s^2, held over the step that ends at ``stamp``
    requested_acceleration: float   # m/s^2, sum of the sources before limiting
    limits_active: int              # LIMIT_* bits
    source_sample_time: float       # s, sample time behind the latest consumed controller command
    fresh: bool                     # this step consumed a new controller command
    late: bool                      # sent more than a period after its deadline
    mode: str                       # shaper mode after the step


@dataclass(frozen=True)
class Change:
    time: float
    old: int
    new: int
    reason: str


class BridgeCore:
    def __init__(self, params, safety=None, watchdog_periods=1.5, max_catch_up=None, phase=0.5,
                 frame_id=None, max_stall=1.0, source_lag=None, simulated_time=False):
        """``max_catch_up``: most steps sent at once (default: 0.1 s worth); ``max_stall`` (s):
        after a longer stall the grid is re-anchored (and an armed bridge stops); ``frame_id``:
        the frame commands must carry (None: not checked); ``source_lag``: {source: s}, a
        stamped command acts from the first step stamped ``lag`` after it (default 0).

        ``simulated_time`` (the rig simulator in lockstep, one clock for all): the command and
        feedback watchdogs run at every step, at its stamp, and age the newest command and
        feedback by their own stamps, so a watchdog trips at the same step in every run. On
        the wall clock the caller checks them whenever it wakes (``check_watchdogs``), against
        the arrival times: a rig's clock may be off, the arrival is not."""
        self.simulated_time = bool(simulated_time)
        self.params = params
        self.safety = safety or SafetyParameters()
        self.frame_id = frame_id
        self.shaper = CommandShaper(params)
        if max_catch_up is None:
            max_catch_up = max(1, math.ceil(0.1 / params.dt - 1e-9))
        self.clock_args = (params.dt, watchdog_periods, int(max_catch_up), phase,
                           max(0, math.ceil(max_stall / params.dt - 1e-9) - int(max_catch_up)))
        self.clock = StepClock(*self.clock_args)
        self.sequence = 0
        self.source_sample_time = 0.0
        self._pending_stamp = None     # controller stamp not yet consumed by a step
        self._last_stamp = {}          # source (or (source, "computed")) -> newest accepted stamp
        self.history = deque(maxlen=max(16, math.ceil(2.0 / params.dt)))   # recent Setpoints
        # safety state
        self.configured = False
        self.finalized = False
        self.synced = False            # the shaper holds the rig's measured position
        self.armed = False
        self.estop = False
        self.state = STATE_UNCONFIGURED
        self.reason = 'start'
        self.changes = []              # Change records not yet taken by the node
        self._disarm_request = None    # reason: the node should take its lifecycle to INACTIVE
        self.last_controller_rx = None
        self.last_source_rx = {}           # source -> arrival time of its latest accepted command
        self._armed_at = None
        self.max_command_gap = 0.0     # s, longest gap between controller commands while armed
        self.last_feedback = None
        self.last_feedback_rx = None
        self.feedback_error = math.nan
        self.max_feedback_error = 0.0
        self._mismatch = 0
        self._last_check = -math.inf
        self._check_interval = 0.999 * params.dt
        self.rig_fault = False
        self.last = None               # the last Setpoint
        # counters
        self.fresh_steps = 0
        self.drops = dict(source=0, frame=0, range=0, stamp=0, stale=0, future=0, sequence=0,
                          unconfigured=0)
        self.feedback_drops = dict(range=0)
        self.feedback_accepted = 0
        self.feedback_unknown_sequence = 0
        self.ignored_commands = 0      # accepted while not armed (no effect on the motion)
        self.computed_commands = 0     # controller commands without a new sample (its watchdog)
        self.controlled_stops = 0
        self.watchdog_stops = 0
        self.estops = 0
        self.last_problem = ''         # the latest input dropped, or arming refused
        self.source_lag = dict(source_lag or {})   # source -> s after its stamp a command acts
        self._queued = {}              # source -> deque of (effective time, value, stamp)
        self.late_commands = {}        # source -> commands that arrived after their step
        self.max_command_lateness = 0.0   # s, how long after their step they came
        self.last_stop_reason = ''     # the latest watchdog stop
        self.last_stop_cause = ''      # ... as a key: command_timeout, feedback_lost, rig_fault,
                                       # feedback_inconsistent, stall

    # ---- state ----------------------------------------------------------------------------
    def _derive(self):
        if self.finalized:
            return STATE_FINALIZED
        if not self.configured:
            return STATE_UNCONFIGURED
        if self.estop:
            return STATE_EMERGENCY_STOP
        if not self.synced:
            return STATE_WAITING_FOR_RIG
        mode = self.shaper.mode
        if mode == MODE_STOPPING:
            return STATE_STOPPING
        if mode == MODE_RETURNING:
            return STATE_RETURNING
        if self.armed:
            return STATE_ARMED
        return STATE_HOLDING

    def _update(self, now, reason):
        new = self._derive()
        if new != self.state:
            self.changes.append(Change(now, self.state, new, reason))
            self.state = new
            self.reason = reason

    def take_changes(self):
        out, self.changes = self.changes, []
        return out

    def take_disarm_request(self):
        """The reason of a stop the core made by itself while armed (watchdog, emergency stop),
        once; None if there is none. The node answers it by deactivating its lifecycle."""
        out, self._disarm_request = self._disarm_request, None
        return out

    @property
    def state_name(self):
        return STATE_NAMES[self.state]

    @property
    def at_rest(self):
        return self.shaper.at_rest and self.shaper.mode in (MODE_STOPPED, MODE_RUN)

    @property
    def idle(self):
        """Exactly at rest and not pushed (the last step requested nothing): the only state in
        which the time grid may be re-phased (a hold-still setpoint is consistent on any grid)."""
        s = self.shaper
        return s.v == 0.0 and s.a == 0.0 and s.last.requested_acceleration == 0.0

    def _rig_at_rest(self):
        fb = self.last_feedback
        return fb is not None and abs(fb.velocity) <= self.safety.rest_velocity

    # ---- lifecycle --------------------------------------------------------------------------
    def configure(self, now):
        if self.finalized:
            return False, 'finalized'
        self.configured = True
        self.synced = False
        self.armed = False
        self.last_feedback = self.last_feedback_rx = None
        self.clock = StepClock(*self.clock_args)
        self._update(now, 'configured: waiting for rig feedback at rest')
        return True, 'configured'

    def cleanup(self, now):
        if self.state in MOVING_STATES or (self.state == STATE_EMERGENCY_STOP and not self.at_rest):
            return False, f'cannot clean up while {self.state_name}: stop first'
        self.configured = self.synced = self.armed = False
        self._update(now, 'cleaned up')
        return True, 'cleaned up'

    def finalize(self, now):
        self.armed = False
        self.finalized = True
        self._update(now, 'shut down')

    def arm_check(self, now):
        """(ok, problem): could ``arm`` succeed now? Changes nothing."""
        s = self.safety
        fb = self.last_feedback
        problem = None
        if self.finalized or not self.configured:
            problem = 'not configured'
        elif self.estop:
            problem = f'emergency stop latched ({self.reason}): reset it first'
        elif self.armed:
            return True, 'already armed'
        elif not self.synced:
            problem = 'no valid rig feedback at rest yet'
        elif not self.at_rest or self.shaper.mode != MODE_STOPPED:
            problem = f'not at rest ({self.state_name})'
        elif (fb is None or self.last_feedback_rx is None
              or now - self.last_feedback_rx > s.feedback_timeout):
            age = math.inf if self.last_feedback_rx is None else now - self.last_feedback_rx
            problem = f'rig feedback stale ({age:.3f} s)'
        elif fb.status == wire.STATUS_FAULT:
            problem = 'rig reports FAULT'
        elif self.last_controller_rx is None or now - self.last_controller_rx > s.command_timeout:
            problem = ('no controller commands (the loop is not running; the command watchdog '
                       'would stop at once)')
        elif not self._rig_at_rest():
            problem = f'rig not at rest (v = {fb.velocity:.4g} m/s)'
        elif self._mismatch or self.feedback_error > s.feedback_tolerance:
            problem = (f'rig feedback inconsistent with the setpoint (error '
                       f'{self.feedback_error:.4g} m > {s.feedback_tolerance:g} m)')
        return problem is None, problem or 'ok'

    def arm(self, now):
        """Follow the sources from now on. Returns (ok, message naming the refusal)."""
        if self.armed:
            return True, 'already armed'
        ok, problem = self.arm_check(now)
        if not ok:
            self.last_problem = f'arming refused: {problem}'
            return False, f'arming refused: {problem}'
        self.shaper.resume()
        self.armed = True
        self.last_controller_rx = now            # the command watchdog starts now
        self._armed_at = now
        self._disarm_request = None
        self._update(now, 'armed')
        return True, f'armed at x = {self.shaper.x:.4f} m'

    def disarm(self, now, reason='disarmed'):
        """Controlled stop and disarm (idempotent)."""
        was = self.armed
        self.armed = False
        if self.shaper.mode in (MODE_RUN, MODE_RETURNING):
            self.shaper.controlled_stop()
            self.controlled_stops += 1
        self._update(now, reason)
        return True, (reason if was else f'{reason} (was not armed)')

    def _fault(self, now, reason, cause):
        """A watchdog: controlled stop, disarmed; asks the node to deactivate."""
        if not self.armed:
            return
        self.watchdog_stops += 1
        self.last_stop_reason = reason
        self.last_stop_cause = cause
        self._disarm_request = reason
        self.disarm(now, reason)

    def emergency_stop(self, now, reason='emergency stop'):
        """Latch the emergency stop; controlled stop. Returns (ok, message)."""
        if self.estop:
            return True, f'emergency stop already latched ({self.reason})'
        self.estop = True
        self.estops += 1
        if self.armed:
            self._disarm_request = reason
        self.armed = False
        if self.shaper.mode in (MODE_RUN, MODE_RETURNING):
            self.shaper.controlled_stop()
            self.controlled_stops += 1
        elif self.shaper.mode == MODE_STOPPING:
            self.shaper.controlled_stop()        # keep braking, no return to centre afterwards
        self._update(now, reason)
        return True, f'{reason}: latched, braking to rest'

    def reset_emergency_stop(self, now):
        if not self.estop:
            return True, 'no emergency stop latched'
        if not self.at_rest or self.shaper.mode not in (MODE_STOPPED,):
            return False, f'still moving (v = {self.shaper.v:.4g} m/s): reset only at rest'
        if self.last_feedback is not None and not self._rig_at_rest():
            return False, f'rig still moving (v = {self.last_feedback.velocity:.4g} m/s)'
        self.estop = False
        self._update(now, 'emergency stop reset')
        return True, 'emergency stop reset; arm again to move'

    def return_to_centre(self, now):
        if not (self.configured and self.synced):
            return False, f'cannot return to centre while {self.state_name}'
        if self.estop:
            return False, 'emergency stop latched: reset it first'
        if self.armed:
            return False, 'armed: disarm first (the sources own the motion)'
        if self.shaper.mode == MODE_RETURNING:
            return True, 'already returning to centre'
        x = self.shaper.x
        self.shaper.return_to_centre()
        self._update(now, 'return to centre requested')
        return True, (f'returning to centre from x = {x:.4f} m at '
                      f'<= {self.params.return_velocity} m/s')

    # ---- inputs ---------------------------------------------------------------------------
    def _drop(self, kind, message):
        self.drops[kind] += 1
        self.last_problem = message
        return []

    def stroke_loop_silent(self, now):
        """Seconds since the stroke loop's last command while armed and following the sources
        for longer than the shaper's source timeout (its command counts as zero then: only the
        stroke-safe envelope keeps the travel), else None."""
        if not self.armed:
            return None
        last = self.last_source_rx.get(SOURCE_STROKE_LOOP)
        since = self._armed_at if last is None or last < self._armed_at else last
        if now - since <= self.shaper.params.source_timeout:
            return None
        return now - since

    def command(self, source, acceleration, now, stamp=None, frame_id=None, new_sample=True):
        """A command received at ``now``; returns the Setpoints to send (maybe none).
        ``new_sample`` False: a controller command computed without a new force sample (the
        controller's estimate watchdog), stamped with its computation time. It keeps the
        command watchdog fed and acts from the next step, but runs no step and is not a sample
        time (its stamps are ordered among themselves: the samples behind the others are
        older than its computation)."""
        s = self.safety
        if source not in SOURCES:
            return self._drop('source', f'command of unknown source {source!r}')
        new_sample = new_sample or source != SOURCE_CONTROLLER   # the flag is the controller's
        if self.frame_id is not None and frame_id is not None and frame_id != self.frame_id:
            return self._drop('frame', f'command in frame {frame_id!r}, not {self.frame_id!r}')
        try:
            value = float(acceleration)
        except (TypeError, ValueError, OverflowError):
            value = math.nan
        if math.isfinite(value) and abs(value) > s.max_command:
            return self._drop('range', f'command {value:.6g} m/s^2 beyond {s.max_command:g}')
        if stamp is not None:
            if not stamp_valid(stamp):
                return self._drop('stamp', f'command stamp {stamp!r} unusable')
            stamp = float(stamp)
            if now - stamp > s.max_command_age:
                return self._drop('stale', f'command {now - stamp:.3f} s old (source {source})')
            if stamp - now > s.max_command_lead:
                return self._drop('future', f'command stamped {stamp - now:.3f} s in the future')
            key = source if new_sample else (source, 'computed')
            last = self._last_stamp.get(key)
            if last is not None and stamp <= last:
                return self._drop('sequence', f'command stamp {stamp!r} not after {last!r} '
                                              f'(source {source}: duplicate or out of order)')
        if not math.isfinite(value):
            self.shaper.set_command(source, value, now)     # refused and counted by the shaper
            self.last_problem = f'non-finite command {acceleration!r} (source {source})'
            return []
        if stamp is not None:
            self._last_stamp[key] = stamp
        if stamp is not None and new_sample:
            self._queue_command(source, value, stamp)
        else:
            self.shaper.set_command(source, value, now)     # acts from the next step
            self.computed_commands += not new_sample
        self.last_source_rx[source] = now
        if not self.armed:
            self.ignored_commands += 1
        if source != SOURCE_CONTROLLER:
            return []
        if self.armed and self.last_controller_rx is not None:
            self.max_command_gap = max(self.max_command_gap, now - self.last_controller_rx)
        if self.simulated_time and stamp is not None:     # by its stamp, never backwards
            self.last_controller_rx = (stamp if self.last_controller_rx is None
                                       else max(self.last_controller_rx, stamp))
        else:
            self.last_controller_rx = now
        if not new_sample:
            return []        # the step clock's deadlines run the steps, as without commands
        if stamp is not None:
            self._pending_stamp = stamp
        if not (self.configured and self.synced) or self.finalized or not math.isfinite(now):
            return []
        # the steps due: by the later of arrival and stamp (a clock that reached the receiver
        # after the data, as simulated time may, does not hold the step back)
        due = now if stamp is None else max(now, stamp)
        if self.idle:
            self.clock.rephase(due)
        anchors = self.clock.re_anchors
        return self._run_all(self.clock.on_command(due), now, anchors, answer_last=True)

    def _queue_command(self, source, value, stamp):
        """A stamped command acts from the first step stamped at or after ``stamp + lag`` of
        its source (controller: 0), whatever the order in which the sources' commands arrive;
        one arriving after that step ran is late: counted, it acts from the next step."""
        effective = stamp + self.source_lag.get(source, 0.0) - _STAMP_TOLERANCE
        last = self.clock.last_stamp
        if last is not None and last >= effective:
            self.late_commands[source] = self.late_commands.get(source, 0) + 1
            self.max_command_lateness = max(self.max_command_lateness, last - effective)
            effective = -math.inf
        queue = self._queued.setdefault(source, deque())
        queue.append((effective, value, stamp))

    def _apply_queued(self, step_stamp):
        """Before the step stamped ``step_stamp``: each source's newest queued command due."""
        for source, queue in self._queued.items():
            latest = None
            while queue and queue[0][0] <= step_stamp:
                latest = queue.popleft()
            if latest is not None:
                self.shaper.set_command(source, latest[1], latest[2])

    def feedback(self, fb, now):
        """A decoded HXFB datagram (peer, format and sequence checked by the caller) received at
        ``now``. Returns False if refused as implausible."""
        s = self.safety
        if (abs(fb.position) > s.max_feedback_position or abs(fb.velocity) > s.max_feedback_velocity
                or abs(fb.acceleration) > s.max_feedback_acceleration):
            self.feedback_drops['range'] += 1
            self.last_problem = (f'implausible feedback x={fb.position!r} v={fb.velocity!r} '
                                 f'a={fb.acceleration!r}')
            return False
        self.feedback_accepted += 1
        self.last_feedback = fb
        self.last_feedback_rx = (fb.time if self.simulated_time and math.isfinite(fb.time)
                                 else now)
        self.rig_fault = fb.status == wire.STATUS_FAULT
        if not self.configured or self.finalized:
            return True
        if not self.synced:
            stroke = self.params.stroke
            if abs(fb.velocity) > s.rest_velocity:
                self.reason = f'waiting: rig moving (v = {fb.velocity:.4g} m/s)'
            elif abs(fb.position) >= stroke:
                self.reason = (f'waiting: rig at x = {fb.position:.4f} m, '
                               f'outside the stroke +-{stroke}')
            elif not self.shaper.at_rest:
                self.reason = 'waiting: bridge state not at rest'
            else:
                self.shaper.hold_at(fb.position)
                self.synced = True
                self.clock = StepClock(*self.clock_args)
                self.clock.anchor(now)
                self._update(now, f'rig at rest at x = {fb.position:.4f} m: holding')
            return True
        if self.rig_fault:
            self._fault(now, 'rig reports FAULT', 'rig_fault')
        if now - self._last_check < self._check_interval:
            return True                       # consistency: at most once per control period
        self._last_check = now
        expected = self._expected_position(fb.setpoint_sequence)
        if expected is None:
            self.feedback_unknown_sequence += 1
        else:
            err = abs(fb.position - expected)
            self.feedback_error = err
            self.max_feedback_error = max(self.max_feedback_error, err)
            self._mismatch = self._mismatch + 1 if err > s.feedback_tolerance else 0
            if self._mismatch >= s.feedback_mismatch_samples:
                self._fault(now, f'rig feedback inconsistent: x = {fb.position:.4f} m, expected '
                                 f'{expected:.4f} m ({self._mismatch} samples off by > '
                                 f'{s.feedback_tolerance:g} m)', 'feedback_inconsistent')
        return True

    def _expected_position(self, sequence):
        """Setpoint trajectory ``feedback_lag`` before the stamp of the setpoint ``sequence``."""
        h = self.history
        if not h:
            return None
        i = (sequence - h[0].sequence) % wire.SEQUENCE_MODULUS
        if i >= len(h):
            return None
        t = h[i].stamp - self.safety.feedback_lag
        while i > 0 and h[i].stamp > t:
            i -= 1
        sp = h[i]
        if sp.stamp > t:
            return None                       # before the history
        s = t - sp.stamp
        a = h[i + 1].acceleration if i + 1 < len(h) else sp.acceleration
        return sp.position + sp.velocity * s + 0.5 * a * s * s

    def check_watchdogs(self, now):
        """Command and feedback watchdogs (call after draining the feedback socket)."""
        if not self.armed:
            return
        s = self.safety
        if self.last_controller_rx is None or now - self.last_controller_rx > s.command_timeout:
            age = math.inf if self.last_controller_rx is None else now - self.last_controller_rx
            self._fault(now, f'no controller command for {age:.3f} s', 'command_timeout')
        elif self.last_feedback_rx is None or now - self.last_feedback_rx > s.feedback_timeout:
            age = math.inf if self.last_feedback_rx is None else now - self.last_feedback_rx
            self._fault(now, f'rig feedback lost ({age:.3f} s)', 'feedback_lost')

    # ---- stepping ---------------------------------------------------------------------------
    def watchdog(self, now):
        """Steps whose deadline passed at ``now`` (no controller command ran them)."""
        if not (self.configured and self.synced) or self.finalized or not math.isfinite(now):
            return []
        anchors = self.clock.re_anchors
        return self._run_all(self.clock.on_watchdog(now), now, anchors)

    def deadline(self):
        """When ``watchdog`` must be called next; None: nothing to send (not synced)."""
        if not (self.configured and self.synced) or self.finalized:
            return None
        return self.clock.deadline()

    def _run_all(self, steps, now, anchors, answer_last=False):
        """Run the steps; return those to send (after a stall only the newest is sent).
        ``anchors``: the clock's re-anchor count before it planned them. ``answer_last``: only
        the newest step may consume the pending controller stamp (a command's steps)."""
        steps = list(steps)
        out = [sp for sp in (self._run(step, now, consume=not answer_last or i == len(steps) - 1)
                             for i, step in enumerate(steps)) if sp is not None]
        if self.clock.re_anchors != anchors:
            stall_s = (self.clock.max_catch_up + self.clock.max_silent) * self.params.dt
            self._fault(now, f'stall: the bridge did not run for more than '
                             f'{stall_s:.2f} s '
                             f'(the rig has braked by itself); time grid re-anchored', 'stall')
        return out

    def _run(self, step, now, consume=True):
        if self.simulated_time:
            self.check_watchdogs(step.stamp)
        self._apply_queued(step.stamp)
        # a silent step (after a stall), or one before the newest a command runs, leaves it
        fresh = consume and step.send and self._pending_stamp is not None
        if fresh:
            self.source_sample_time = self._pending_stamp
            self._pending_stamp = None
            self.fresh_steps += 1
        mode = self.shaper.mode
        out = self.shaper.step(step.stamp, decay=step.send)
        if out.mode != mode:
            self._update(now, {MODE_STOPPED: 'at rest',
                               MODE_RETURNING: 'at rest: returning to centre'}
                         .get(out.mode, f'{mode} -> {out.mode}') if mode == MODE_STOPPING
                         else 'at the centre' if mode == MODE_RETURNING
                         else f'{mode} -> {out.mode}')
        if not step.send:
            return None                   # stale after a stall: the state advances, nothing is sent
        self.sequence = wire.next_sequence(self.sequence)
        self.last = Setpoint(self.sequence, step.stamp, out.position, out.velocity,
                             out.acceleration,
                             out.requested_acceleration, out.limits_active, self.source_sample_time,
                             fresh, step.late, out.mode)
        self.history.append(self.last)
        return self.last

    # ---- reporting --------------------------------------------------------------------------
    @property
    def dropped_commands(self):
        return sum(self.drops.values()) + self.shaper.dropped_non_finite

    @property
    def limit_hits(self):
        return sum(self.shaper.limit_counts.values())

    def counters(self):
        c = dict(state=self.state_name, armed=self.armed, estop_latched=self.estop,
                 reason=self.reason, sequence=self.sequence, fresh_steps=self.fresh_steps,
                 dropped_commands=self.dropped_commands, ignored_commands=self.ignored_commands,
                 computed_commands=self.computed_commands,
                 controlled_stops=self.controlled_stops, watchdog_stops=self.watchdog_stops,
                 emergency_stops=self.estops, feedback_accepted=self.feedback_accepted,
                 feedback_dropped_range=self.feedback_drops['range'],
                 feedback_unknown_sequence=self.feedback_unknown_sequence,
                 feedback_error_m=self.feedback_error, max_feedback_error_m=self.max_feedback_error,
                 max_command_gap_s=self.max_command_gap,
                 limit_hits=self.limit_hits, last_problem=self.last_problem or 'none',
                 last_stop_reason=self.last_stop_reason or 'none',
                 last_stop_cause=self.last_stop_cause or 'none')
        c.update({f'dropped_{k}': v for k, v in self.drops.items()})
        c.update({f'late_commands_{name}': self.late_commands.get(source, 0)
                  for source, name in zip(SOURCES, ('controller', 'stroke_loop', 'excitation'))})
        c['late_commands'] = sum(self.late_commands.values())
        c['max_command_lateness_s'] = self.max_command_lateness
        c.update(self.clock.counters())
        c.update(self.shaper.counters())
        return c
