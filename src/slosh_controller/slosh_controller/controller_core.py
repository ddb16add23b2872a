"""The slosh controller's logic without ROS: the node (``controller_node``) and the batch
simulator (``slosh_sim.batch``) both run this class, the node converting messages to plain
values and back.

What it does on top of the controller file runner (``linear_controller``) and the engage timing
(``engage_logic``):
- loads a controller file atomically (``controller_file.load`` checks schema, dimensions,
  stability and the node's sample time; here also the peak gain against ``max_gain``), refused
  while engaged, armed or fading;
- keeps the newest platform position (``on_setpoint``, the bridge's applied setpoint) for a
  file's stroke schedule; a setpoint that does not answer the previous estimate yet is
  counted (``stale_positions``), the older position is used;
- steps the controller once per estimate; estimates lost in between (a gap of 2..MAX_FILL
  periods between stamps) are filled by interpolating the input, so the discrete dynamics stay
  in time; duplicate or older stamps are dropped;
- a watchdog: no estimate for ``estimate_timeout_s`` while active -> the controller is stepped
  with bad input for the elapsed periods (held, then faded out);
- engage requests (now, or at a slosh-force maximum; optionally scheduled: armed from a given
  sample time on), disengage (fade-out), emergency stop and a bridge that is not armed any
  more, each ending in a bumpless fade-out with its reason.

Times are plain seconds: ``stamp`` is an estimate's sample time, ``now`` the caller's clock.
What the node should log is queued in ``log`` as (level, text), level 'info' or 'warning'.
"""
from dataclasses import dataclass
import math

from slosh_common.params import CASE, CONTROL_RATE, HOLD_DECAY, ParamSpec, defaults, table
from slosh_controller import controller_file
from slosh_controller.controller_file import ControllerFileError
from slosh_controller.engage_logic import MODE_AT_MAXIMUM, MODE_IMMEDIATE, EngageLogic
from slosh_controller.linear_controller import LinearController, LinearControllerError

MAX_FILL = 10            # most missing estimates filled by interpolation (more: a gap)
ENGAGED, ARMED, FADING, DISENGAGED = 'engaged', 'armed', 'fading', 'disengaged'
_STAMP_TOLERANCE = 1e-6   # s: stamps are microsecond-exact on the sample grid

PARAMETERS = table(
    CONTROL_RATE, CASE,
    ParamSpec('controller', '', 'controller file at start: a shipped name '
              '(slosh_controller/controllers/<name>.json) or a path; empty = first_<case>',
              read_only=True),
    ParamSpec('output_limit', 3.0, 'm/s^2, saturation of the controller command', 0.001, 100.0,
              read_only=True),
    ParamSpec('input_limit', 1.0e5, 'N, |slosh force| above this is bad input (held, then '
              'disengaged)', 1.0, 1.0e9, read_only=True),
    ParamSpec('max_gain', 0.1, '(m/s^2)/N, a controller file whose discretisation has a larger '
              'peak gain is refused (0 = no check)', 0.0, 1.0e6, read_only=True),
    ParamSpec('engage_ramp_s', 0.0, 's, raised-cosine gain ramp on engage (0: the cold-started '
              'controller ramps up by itself)', 0.0, 10.0, read_only=True),
    ParamSpec('fade_s', 0.3, 's, raised-cosine fade-out on disengage', 0.0, 10.0, read_only=True),
    HOLD_DECAY,
    ParamSpec('exit_brake_s', 0.3, 's, a fade-out also brakes the platform velocity with this time '
              'constant, then a tail of 3 x it (the damping motion\'s velocity at the cut would '
              'swing the platform against the slow stroke loop; 0 = off)', 0.0, 10.0,
              read_only=True),
    ParamSpec('max_invalid', 3, 'consecutive invalid estimates before the controller disengages '
              '(held meanwhile)', 1, 10000, read_only=True),
    ParamSpec('state_init', 'zero', "state on engage: 'zero' (cold start, output starts at 0) "
              "or 'track' (state runs while disengaged; needs engage_ramp_s > 0)",
              read_only=True),
    ParamSpec('engage_window_s', 0.1, 's, quadratic-fit window of the force-maximum detection',
              0.01, 2.0, read_only=True),
    ParamSpec('engage_min_force', 20.0, 'N, |slosh force| below this is no maximum', 0.0, 1.0e6,
              read_only=True),
    ParamSpec('engage_rise_threshold', 100.0, 'N/s, rate of |F| that counts as rising (noise '
              'hysteresis)', 0.0, 1.0e7, read_only=True),
    ParamSpec('engage_timeout_s', 3.0, 's, engage anyway when no maximum came (0 = wait '
              'forever)', 0.0, 600.0, read_only=True),
    ParamSpec('estimate_timeout_s', 0.05, 's without an estimate while active before the '
              'watchdog holds and fades the command', 0.001, 10.0, read_only=True),
    ParamSpec('deadline_s', 0.0, 's after its sample time by which a command must be out '
              '(later: a deadline miss, counted; 0 = one period)', 0.0, 1.0, read_only=True),
    ParamSpec('status_rate_hz', 5.0, 'Hz, periodic /controller/status', 0.1, 100.0,
              read_only=True),
    ParamSpec('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
              read_only=True),
)


class ControllerCoreError(ValueError):
    pass


@dataclass(frozen=True)
class Step:
    """What one estimate did: the command to publish (finite), and whether the controller
    engaged with it."""
    command: float
    engaged_now: bool = False


class ControllerCore:
    """``params``: {name: value} of ``PARAMETERS`` (missing names take their defaults)."""

    def __init__(self, params=None):
        p = defaults(PARAMETERS)
        p.update(params or {})
        if p['state_init'] not in ('zero', 'track'):
            raise ControllerCoreError(f"state_init must be 'zero' or 'track', got "
                                      f"{p['state_init']!r}")
        if p['state_init'] == 'track' and p['engage_ramp_s'] <= 0:
            raise ControllerCoreError("state_init 'track' needs engage_ramp_s > 0")
        self.params = p
        self.case_name = p['case']
        self.dt = 1.0 / p['control_rate_hz']
        self.estimate_timeout = p['estimate_timeout_s']
        self.logic = EngageLogic(self.dt, window_s=p['engage_window_s'],
                                 min_force=p['engage_min_force'],
                                 rise_threshold=p['engage_rise_threshold'],
                                 timeout_s=p['engage_timeout_s'])
        self.cf = None
        self.ctl = None
        self.load_message = ''
        self.load_warned = False     # the controller in force was loaded with a warning
        self.engaged_since = 0.0
        self.scheduled = None     # (mode, not_before): an engage armed from a sample time on
        self.last_estimate_rx = None
        self.last_estimate_stamp = None    # sample time of the newest estimate
        self.last_input = None             # newest good input (for filling lost estimates)
        self.last_step_time = None         # caller time of the newest controller step
        self.watchdog_active = False       # the watchdog stepped since the newest estimate
        self.counts = dict(estimates=0, invalid_estimates=0, out_of_order=0, commands=0,
                           filled_steps=0, watchdog_steps=0, watchdog_events=0, engages=0,
                           disengages=0, fault_disengages=0, emergency_stops=0, loads=0,
                           refused_loads=0, stale_positions=0)
        self.position = None               # newest platform (position m, acceleration m/s^2)
        self.position_source = None        # and the sample time of the estimate behind it
        self.velocity = None               # newest platform velocity (m/s), for the exit brake
        self.last_disengage_reason = ''
        self.last_refusal = ''
        self.hexapod_armed = None          # latest bridge state: None (unknown), True, False
        self.hexapod_state = 'unknown'     # its name and why it is not armed
        self.hexapod_reason = ''
        self.log = []

    # --- state ---------------------------------------------------------------------------------
    def state(self):
        """'engaged', 'armed' (waiting for the engage moment) or 'disengaged'."""
        if self.ctl is not None and self.ctl.engaged:
            return ENGAGED
        if self.logic.state == 'armed' or self.scheduled is not None:
            return ARMED
        return DISENGAGED

    def busy(self):
        return (self.logic.state == 'armed' or self.scheduled is not None
                or (self.ctl is not None and self.ctl.active))

    def _cancel_engage(self):
        self.logic.cancel()
        self.scheduled = None

    def _say(self, level, text):
        self.log.append((level, text))

    def take_log(self):
        out, self.log = self.log, []
        return out

    # --- controller files ----------------------------------------------------------------------
    def load(self, name):
        """Find, load and check a controller file; the controller in force is replaced only if
        every check passes. Returns (ok, message)."""
        if self.busy():
            return self._refuse(name, 'the controller is engaged, armed or fading; disengage '
                                'first')
        try:
            path = controller_file.find(name)
            cf = controller_file.load(path, expected_dt=self.dt)
        except ControllerFileError as err:
            return self._refuse(name, err)
        return self.install(cf, name)

    def install(self, cf, name=None):
        """Put a loaded ``ControllerFile`` in force after the peak-gain check. (ok, message)."""
        name = cf.name if name is None else name
        if self.busy():
            return self._refuse(name, 'the controller is engaged, armed or fading; disengage '
                                'first')
        p = self.params
        try:
            dz = cf.discrete(self.dt)
            peak = dz.peak_gain()
            if p['max_gain'] > 0 and not peak <= p['max_gain']:
                raise ControllerFileError(
                    f'{cf.path}: peak gain {peak:.4g} (m/s^2)/N of the {1 / self.dt:g} Hz '
                    f'discretisation is above max_gain {p["max_gain"]:g} (units? a broken '
                    'design?)')
            start = cf.engage or {}       # a file's own start overrides the parameters
            ctl = LinearController.from_discretisation(
                dz, schedule=cf.schedule, output_limit=p['output_limit'],
                engage_ramp_s=start.get('ramp_s', p['engage_ramp_s']),
                fade_s=p['fade_s'], max_invalid=p['max_invalid'],
                state_init=start.get('state_init', p['state_init']),
                engage_split_s=start.get('split_s', 0.0),
                input_limit=p['input_limit'], hold_decay_s=p['hold_decay_s'],
                exit_brake_s=p['exit_brake_s'])
        except (ControllerFileError, LinearControllerError) as err:
            return self._refuse(name, err)
        self.cf, self.ctl = cf, ctl
        self.counts['loads'] += 1
        warnings = []
        if cf.case_name != self.case_name:
            warnings.append(f'designed for case {cf.case_name}, the run is {self.case_name}')
        higher_modes = cf.higher_mode_warning()
        if higher_modes:
            warnings.append(higher_modes)
        self.load_warned = bool(warnings)
        note = ''.join(f' (warning: {w})' for w in warnings)
        self.load_message = (f'loaded {cf.name} ({cf.structure}, order {cf.order}, dt '
                             f'{self.dt * 1000:g} ms, peak gain {peak:.3g} (m/s^2)/N) from '
                             f'{cf.path}{note}')
        return True, self.load_message

    def _refuse(self, name, why):
        self.counts['refused_loads'] += 1
        self.last_refusal = f'refused {name!r}: {why}'
        return False, self.last_refusal

    # --- the loop ------------------------------------------------------------------------------
    def on_setpoint(self, position, acceleration, source_stamp=None, velocity=None):
        """The bridge's applied setpoint: ``position`` (m), ``acceleration`` (m/s^2), the
        sample time of the estimate it answers and ``velocity`` (m/s); the stroke schedule's
        platform state and the exit brake's velocity from the next step on."""
        if _finite(position) and _finite(acceleration):
            self.position = (float(position), float(acceleration))
            self.position_source = source_stamp
        if _finite(velocity):
            self.velocity = float(velocity)

    def on_estimate(self, stamp, force, valid, now):
        """One estimate (sample time ``stamp``) arrived at ``now``. Returns a ``Step``, or None
        for a duplicate or older stamp (dropped)."""
        if self.last_estimate_stamp is not None and stamp <= self.last_estimate_stamp:
            self.counts['out_of_order'] += 1
            return None
        self.counts['estimates'] += 1
        self.last_estimate_rx = now
        valid = bool(valid) and _finite(force)
        if not valid:
            self.counts['invalid_estimates'] += 1
        force = float(force) if valid else math.nan
        engaged_now = False
        # estimates lost in between (and no watchdog steps): interpolate the input
        if (valid and self.last_input is not None and self.last_estimate_stamp is not None
                and not self.watchdog_active):
            missing = int(round((stamp - self.last_estimate_stamp) / self.dt)) - 1
            if 1 <= missing <= MAX_FILL:
                for i in range(1, missing + 1):
                    u = self.last_input + (force - self.last_input) * i / (missing + 1)
                    _, fired = self._advance(u, True, now)
                    engaged_now = engaged_now or fired
                    self.counts['filled_steps'] += 1
        previous = self.last_estimate_stamp
        self.last_estimate_stamp = stamp
        self.last_input = force if valid else None
        self.watchdog_active = False
        if self.scheduled is not None and stamp >= self.scheduled[1] - _STAMP_TOLERANCE:
            self.logic.arm(self.scheduled[0])
            self.scheduled = None
        if (self.position is not None and self.ctl is not None and self.ctl.stroke_schedule
                and self.ctl.active and previous is not None and self.position_source is not None
                and self.position_source < previous - _STAMP_TOLERANCE):
            self.counts['stale_positions'] += 1
        out, fired = self._advance(force, valid, stamp)
        self.last_step_time = now
        self.counts['commands'] += 1
        return Step(_finite_or_zero(out), engaged_now or fired)

    def _advance(self, force, valid, when):
        """One controller period: engage logic, controller step. (command, engaged now).
        ``when``: the engage instant if it engages (the estimate's sample time, so that the
        record does not depend on when the message was handled)."""
        fired = False
        if self.logic.update(force, valid) and self.ctl is not None:
            self.ctl.engage()
            self.engaged_since = when
            self.counts['engages'] += 1
            self.last_disengage_reason = ''
            self._say('info', f'engaged ({self.logic.reason})')
            fired = True
        was_engaged = self.ctl is not None and self.ctl.engaged
        out = (self.ctl.step(force, valid, *(self.position or (None, None)),
                             velocity=self.velocity)
               if self.ctl is not None else 0.0)
        if was_engaged and not self.ctl.engaged:
            self._note_disengage(self.ctl.disengage_reason)
        return out, fired

    def _note_disengage(self, reason):
        self.counts['disengages'] += 1
        if reason != 'requested':
            self.counts['fault_disengages'] += 1
        self.last_disengage_reason = reason
        self._say('warning', f'disengaging (fade-out): {reason}')

    def watchdog(self, now):
        """Called every so often. While active and without an estimate for
        ``estimate_timeout_s``: steps the controller with bad input for the periods elapsed
        and returns (command, its stamp: ``now``, the time of computation, for there is no new
        sample behind it); else None. Its steps brake with the newest platform velocity (the
        bridge goes on sending setpoints)."""
        if self.ctl is None or not self.ctl.active:
            return None
        if (self.last_estimate_rx is not None
                and now - self.last_estimate_rx <= self.estimate_timeout):
            return None
        if self.last_step_time is not None and now <= self.last_step_time:
            return None                               # no time has passed: nothing new to say
        if not self.watchdog_active:
            self.counts['watchdog_events'] += 1
            self.watchdog_active = True
            self._say('warning', f'no estimate for {self.estimate_timeout:g} s: holding, then '
                      'fading out')
        last = self.last_step_time if self.last_step_time is not None else now - self.dt
        steps = max(1, min(int(round((now - last) / self.dt)),
                           self.params['max_invalid']
                           + int(math.ceil(self.params['fade_s'] / self.dt)) + 1))
        was_engaged = self.ctl.engaged
        out = 0.0
        for _ in range(steps):
            out = self.ctl.step(math.nan, False, velocity=self.velocity)
            self.counts['watchdog_steps'] += 1
            if not self.ctl.active:
                break
        if was_engaged and not self.ctl.engaged:
            self._note_disengage(f'no estimate for {now - (self.last_estimate_rx or now):.3f} s '
                                 '(estimator or force data lost)')
        self.last_step_time = now
        self.counts['commands'] += 1
        return _finite_or_zero(out), now

    def watchdog_stepping(self):
        """The watchdog is holding or fading out the controller (no estimates)."""
        return self.watchdog_active and self.ctl is not None and self.ctl.active

    # --- requests and safety -------------------------------------------------------------------
    def emergency_stop(self):
        self.counts['emergency_stops'] += 1
        self._cancel_engage()
        if self.ctl is not None and self.ctl.active:
            was_engaged = self.ctl.engaged
            self.ctl.disengage('emergency stop')
            if was_engaged:
                self._note_disengage('emergency stop')
        self.last_disengage_reason = 'emergency stop'
        self._say('warning', 'emergency stop: controller disengaging')

    def hexapod(self, armed, state_name, reason=''):
        """The bridge's state. Not armed while active: cancel an armed engage, fade out."""
        before = self.hexapod_armed
        self.hexapod_armed = bool(armed)
        self.hexapod_state = state_name
        self.hexapod_reason = reason
        if armed or self.ctl is None or not self.ctl.active:
            return
        why = f'hexapod {state_name}: {reason or "not armed"}'
        self._cancel_engage()
        if self.ctl.engaged:
            self.ctl.disengage(why)
            self._note_disengage(why)
        elif (before is None or before) and self.last_disengage_reason in ('', 'requested'):
            # fading already: a fault's cause stays the cause (the bridge stopping during the
            # fade-out, e.g. on the command time-out after the estimates were lost, follows it)
            self.last_disengage_reason = why

    def not_armed(self):
        """Why the bridge is not armed ('' when armed or unknown)."""
        if self.hexapod_armed is None or self.hexapod_armed:
            return ''
        return f'{self.hexapod_state}: {self.hexapod_reason or "not armed"}'

    def request(self, engage, mode=MODE_AT_MAXIMUM, not_before=0.0):
        """An engage (``mode`` MODE_IMMEDIATE or MODE_AT_MAXIMUM) or disengage request.
        ``not_before`` > 0 (s, the estimates' clock): the engage logic is armed by the first
        estimate stamped at or after it, so the engage instant does not depend on when the
        request arrived. Returns (success, message)."""
        if engage and self.not_armed():
            message = f'refused: the hexapod is not armed ({self.not_armed()})'
            self._say('warning', message)
            return False, message
        if not engage:
            self._cancel_engage()
            if self.ctl is not None and self.ctl.active and self.ctl.engaged:
                self.ctl.disengage('requested')
                self._note_disengage('requested')
            return True, 'disengaging (fade-out)'
        if self.ctl is None:
            return False, f'no controller loaded ({self.load_message})'
        if self.ctl.engaged:
            return True, 'already engaged'
        if mode not in (MODE_IMMEDIATE, MODE_AT_MAXIMUM):
            return False, f'unknown mode {mode}'
        if not (isinstance(not_before, (int, float)) and math.isfinite(not_before)
                and not_before >= 0):
            return False, f'refused: not_before must be a time >= 0, got {not_before!r}'
        what = ('at the next estimate' if mode == MODE_IMMEDIATE
                else 'at the next force maximum')
        if not_before > 0 and (self.last_estimate_stamp is None
                               or not_before > self.last_estimate_stamp):
            self.logic.cancel()
            self.scheduled = (mode, float(not_before))
            return True, f'armed from t={not_before:.6f} s: engaging {what} after it'
        self.scheduled = None
        self.logic.arm(mode)
        return True, ('engaging at the next estimate' if mode == MODE_IMMEDIATE
                      else 'armed: engaging at the next force maximum')

    # --- diagnostics ---------------------------------------------------------------------------
    def diagnostics(self, now, timing):
        """(level 'ok' | 'warn' | 'error', message, {key: value}); ``timing`` is a
        ``LoopMonitor.snapshot``. ``disengage_reason`` and ``disengage_cause`` name why the
        controller last disengaged (cause: a short key, see ``disengage_cause``)."""
        ctl = self.ctl
        age = now - self.last_estimate_rx if self.last_estimate_rx is not None else math.inf
        state = self.state()
        if state == DISENGAGED and ctl is not None and ctl.active:
            state = FADING
        reason = self.last_disengage_reason
        if ctl is None:
            level, message = 'error', f'no controller: {self.load_message}'
        elif ctl.fault:
            level, message = 'error', f'fault: {ctl.fault}'
        elif state in (DISENGAGED, FADING) and reason and reason != 'requested':
            level, message = 'warn', f'{state}: {reason}'
        elif ctl.active and age > self.estimate_timeout:
            level, message = 'warn', f'{state}: no estimates for {age:.2f} s'
        elif ctl.saturated:
            level, message = 'warn', f'{state}: command saturated'
        else:
            level, message = 'ok', state
        values = dict(state=state, mode=ctl.mode if ctl else 'none',
                      controller=self.cf.name if self.cf else '', case=self.case_name,
                      controller_case=self.cf.case_name if self.cf else '',
                      dt=self.dt, estimate_age_s=age, last_command=ctl.output if ctl else 0.0,
                      gain=ctl.gain if ctl else 0.0,
                      schedule_gain=ctl.schedule_gain if ctl else 1.0,
                      saturation_count=ctl.saturation_count if ctl else 0,
                      invalid_input_total=ctl.invalid_total if ctl else 0,
                      last_disengage_reason=reason or 'none',
                      disengage_cause=disengage_cause(reason),
                      watchdog_active=self.watchdog_active,
                      last_refusal=self.last_refusal or 'none',
                      hexapod_state=self.hexapod_state,
                      engage_reason=self.logic.reason,
                      estimate_rate_hz=timing['rate_hz'],
                      max_age_window_s=timing['max_age_window_s'],
                      deadline_s=timing['deadline_s'], deadline_misses=timing['deadline_misses'],
                      missed_estimates=timing['missed_samples'], overruns=timing['overruns'],
                      max_busy_window_s=timing['max_busy_window_s'], **self.counts)
        return level, message, values


def disengage_cause(reason):
    """A short key for a disengage reason, for diagnostics and the fault campaign: 'none',
    'requested', 'emergency_stop' (on /hexapod/emergency_stop, or the bridge reporting its
    emergency stop state), 'hexapod_not_armed', 'estimate_timeout', 'invalid_input', 'fault' or
    'other'."""
    if not reason:
        return 'none'
    if reason == 'requested':
        return 'requested'
    if reason == 'emergency stop':
        return 'emergency_stop'
    if reason.startswith('hexapod '):    # the bridge's state: 'hexapod <state>: <why>'
        state = reason[len('hexapod '):].split(':')[0]
        return 'emergency_stop' if state == 'emergency_stop' else 'hexapod_not_armed'
    if reason.startswith('no estimate for '):
        return 'estimate_timeout'
    if reason.startswith('invalid input'):
        return 'invalid_input'
    if 'fault' in reason or 'non-finite' in reason:
        return 'fault'
    return 'other'


def _finite(x):
    try:
        return math.isfinite(x)
    except TypeError:
        return False


def _finite_or_zero(x):
    return float(x) if _finite(x) else 0.0
