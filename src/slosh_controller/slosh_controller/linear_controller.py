"""Discrete state-space controller runner with bumpless engage / disengage (no rclpy).

    x+ = A x + B s u,   y = C x + D s u,   output = sat(g * y)

``s`` is the schedule's input gain (1 without one); two kinds, both with a window of
``schedule_window`` samples (about half a slosh period, so that a sine's largest |value| in it
is its amplitude):
- amplitude (``schedule_force`` F_ref, N): ``s = min(1, F_ref / max|u|)``, the linear law
  acts on a slosh force of at most F_ref;
- stroke (``schedule_stroke`` X_max, m, ``schedule_omega`` w, rad/s): a copy of the state
  runs on the unscaled input and gives the command y_u the linear law would give;
  ``s = min(1, X_a / X_u)`` (``stroke_scale``) with ``X_u = max|y_u| / w^2`` the platform
  motion that command would cause at the slosh frequency (a sine command of amplitude a moves
  the platform by a / w^2) and ``X_a = max(0, X_max - |c|)`` the stroke left about the centre
  c the platform oscillates about: ``c = x + a / w^2`` from the platform's position x and
  acceleration a (``position``, ``acceleration`` of ``step``; for x = c - (A / w^2) sin(w t),
  a = A sin(w t) it is exactly c), averaged over the last ``schedule_offset_window`` samples.
  The centre holds the offset from the excitation, the walk, the stroke loop, and the swing of
  a command switched on at its maximum (x is 0 while a jumps: the platform then swings between
  0 and 2 a / w^2).
At large slosh the command, and with it the stroke, stays at the reference while the slosh
decays at a constant rate (a stroke amplitude X removes about pi X of slosh amplitude per
cycle), instead of growing with the amplitude into the stroke envelope; below it the linear
design acts unchanged.

``g`` is a blend gain in [0, 1] that follows a raised-cosine ramp: 0 -> 1 on engage
(``engage_ramp_s``, may be 0), 1 -> 0 on disengage (``fade_s``). The output is therefore
continuous at engage and disengage; re-engaging during a fade continues from the current gain
and ramps back up (over ``engage_ramp_s``, or over ``fade_s`` when there is no engage ramp: a
jump of the gain to 1 would be a bump).

Split engage (``engage_split_s`` D > 0, with a ramp): the gain is ``g = g_ramp * (1 + g_D) / 2``,
``g_D`` the same raised-cosine ramp started D after the engage: half the command is switched in
at once, the other half D later. With D half a slosh period the platform's two switch-on
transients cancel at the slosh frequency (the ramp's spectrum times ``(1 + exp(-j w D)) / 2``
is 0 at ``w = pi / D``; an input shaper): a sine command switched on leaves the platform no
offset and no drift velocity, where a switch-on at once leaves up to a / w^2 of offset or
a / w of velocity, which the slow stroke loop turns into a swing to the envelope.

State on engage (``state_init``):
- ``'zero'`` (cold start): the state is set so that the output starts at 0 for the current
  input (x = 0 plus the minimum-norm correction of a feed-through D u); from there the
  controller's own dynamics ramp the command up. This is what the first design assumes. A
  controller whose state cannot cancel its feed-through (no states, C = 0) ramps its gain
  instead (over ``engage_ramp_s``, else ``fade_s``, else COLD_RAMP_S).
- ``'track'`` (warm start): the state keeps running on the input while disengaged, and only the
  gain ramp makes the output start at 0. A bad input while disengaged restarts the tracking
  (state, schedule window and held input to zero; it runs again from the next good input): a
  state that ran on stale data, or on the start-up's (the static load before a tare), is not
  what an engage should see, and the state at engage then depends only on the good stream
  since the last bad sample.

Bad input (non-finite, flagged invalid, or larger than ``input_limit``): the state is held, the
last output value is held (times the gain), decaying with ``hold_decay_s`` (each bad sample
multiplies it by ``exp(-dt / hold_decay_s)``), and an engage ramp pauses; after ``max_invalid``
consecutive bad samples the controller disengages (fades out from the held value). Why the hold
decays: the output is an acceleration, so a value held over a gap is a velocity ramp the platform
keeps after the gap (a 0.5 s gap at 9 mm of slosh held 0.12 m/s^2 and left 60 mm/s, which took
the platform to the stroke envelope). The output is never NaN: a non-finite result resets the
controller to 0 and flags a fault.

Exit brake (``exit_brake_s`` > 0, a platform velocity known, and given to each step that is to
brake): a fade-out also brakes the platform, ``b = -v / exit_brake_s`` blended in as the gain goes
(``(1 - gain) b``), then alone for a tail of ``EXIT_TAIL`` x ``exit_brake_s`` tapered to 0 by a
raised cosine. Why: the command is an acceleration, so cutting it at any phase of the damping motion
leaves that motion's velocity on the platform, and the stroke loop (omega0 / 10) takes it back only
after a swing of about ``v / (omega e)`` (40-45 mm at 1100 l after 67 mm of slosh). The price is a
slosh excitation of about ``v / omega0 / sqrt(1 + (omega0 exit_brake_s)^2)``. A re-engage during the
fade or the tail keeps the brake's weight where it was and lets the gain ramp take it out
(bumpless).
"""
import math

import numpy as np

DISENGAGED = 'disengaged'
ENGAGING = 'engaging'      # gain ramping up
ENGAGED = 'engaged'
FADING = 'fading'          # gain ramping down (disengage in progress)
STATE_INITS = ('zero', 'track')
EXIT_TAIL = 3.0            # exit brake: the tail after the fade lasts this many exit_brake_s
COLD_RAMP_S = 0.1          # s, gain ramp of a cold start that cannot start at 0 by its state


class LinearControllerError(ValueError):
    pass


class LinearController:
    def __init__(self, a, b, c, d, dt, output_limit=math.inf, engage_ramp_s=0.0, fade_s=0.2,
                 max_invalid=3, state_init='zero', input_limit=math.inf,
                 schedule_force=math.inf, schedule_window=1, schedule_stroke=math.inf,
                 schedule_omega=math.nan, schedule_offset_window=1, engage_split_s=0.0,
                 hold_decay_s=math.inf, exit_brake_s=0.0):
        a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (a, b, c, d))
        n = a.shape[0] if a.size else 0
        a = a.reshape(n, n)
        b = b.reshape(n, 1)
        c = c.reshape(1, n)
        d = d.reshape(1, 1)
        for name, m in zip('ABCD', (a, b, c, d)):
            if not np.all(np.isfinite(m)):
                raise LinearControllerError(f'{name} has non-finite entries')
        if not (math.isfinite(dt) and dt > 0):
            raise LinearControllerError(f'dt must be positive and finite, got {dt!r}')
        if not (output_limit > 0):
            raise LinearControllerError(f'output_limit must be positive, got {output_limit!r}')
        for name, v in (('engage_ramp_s', engage_ramp_s), ('fade_s', fade_s)):
            if not (math.isfinite(v) and v >= 0):
                raise LinearControllerError(f'{name} must be >= 0 and finite, got {v!r}')
        if state_init not in STATE_INITS:
            raise LinearControllerError(f'state_init must be one of {STATE_INITS}, '
                                        f'got {state_init!r}')
        if state_init == 'track' and not engage_ramp_s > 0:
            raise LinearControllerError("state_init 'track' needs engage_ramp_s > 0 (the running "
                                        "state's output would be switched in with a jump)")
        if not (input_limit > 0):
            raise LinearControllerError(f'input_limit must be positive, got {input_limit!r}')
        if not (schedule_force > 0):
            raise LinearControllerError(f'schedule_force must be positive, got {schedule_force!r}')
        if int(schedule_window) < 1:
            raise LinearControllerError(f'schedule_window must be >= 1, got {schedule_window!r}')
        if not (schedule_stroke > 0):
            raise LinearControllerError(f'schedule_stroke must be positive, got '
                                        f'{schedule_stroke!r}')
        if math.isfinite(schedule_stroke):
            if math.isfinite(schedule_force):
                raise LinearControllerError('schedule_force and schedule_stroke exclude each '
                                            'other (one schedule)')
            if not (math.isfinite(schedule_omega) and schedule_omega > 0):
                raise LinearControllerError(f'schedule_omega must be positive and finite with a '
                                            f'stroke schedule, got {schedule_omega!r}')
        if int(schedule_offset_window) < 1:
            raise LinearControllerError(f'schedule_offset_window must be >= 1, got '
                                        f'{schedule_offset_window!r}')
        if not (math.isfinite(engage_split_s) and engage_split_s >= 0):
            raise LinearControllerError(f'engage_split_s must be >= 0 and finite, got '
                                        f'{engage_split_s!r}')
        if engage_split_s > 0 and not engage_ramp_s > 0:
            raise LinearControllerError('engage_split_s needs engage_ramp_s > 0')
        if int(max_invalid) < 1:
            raise LinearControllerError(f'max_invalid must be >= 1, got {max_invalid!r}')
        if not (hold_decay_s > 0):
            raise LinearControllerError(f'hold_decay_s must be positive, got {hold_decay_s!r}')
        if not (math.isfinite(exit_brake_s) and exit_brake_s >= 0):
            raise LinearControllerError(f'exit_brake_s must be >= 0 and finite, got '
                                        f'{exit_brake_s!r}')
        self.a, self.b, self.c, self.d = a, b, c, d
        self.dt = float(dt)
        self.output_limit = float(output_limit)
        self.engage_ramp_s = float(engage_ramp_s)
        self.fade_s = float(fade_s)
        self.max_invalid = int(max_invalid)
        self.hold_factor = math.exp(-self.dt / float(hold_decay_s))   # per bad sample (inf: 1)
        self.exit_brake_s = float(exit_brake_s)
        self.state_init = state_init
        self.input_limit = float(input_limit)
        self.schedule_force = float(schedule_force)
        self.schedule_window = int(schedule_window)
        self.schedule_stroke = float(schedule_stroke)
        self.schedule_omega = float(schedule_omega)
        self.schedule_offset_window = int(schedule_offset_window)
        self.stroke_schedule = math.isfinite(self.schedule_stroke)
        self.engage_split_s = float(engage_split_s)
        self._split_steps = int(round(self.engage_split_s / self.dt))
        self._ramp_s = self.engage_ramp_s    # ramp in use (a re-engage during a fade: fade_s)
        with np.errstate(all='ignore'):
            self._c_pinv = np.linalg.pinv(c) if n else np.zeros((0, 1))
        if not np.all(np.isfinite(self._c_pinv)):      # a (denormal) tiny C: no correction
            self._c_pinv = np.zeros((n, 1))
        # can the state cancel the feed-through D u at a cold start? (not without states, or
        # when C is (numerically) zero): then the cold start ramps the gain instead
        self._can_cancel = float(self.d[0, 0]) == 0.0 or (
            bool(np.any(self._c_pinv != 0.0)) and float(np.linalg.norm(c)) >= 1e-100)
        self.reset()

    @classmethod
    def from_discretisation(cls, dz, schedule=None, **kw):
        """From a ``controller_file.Discretisation``; ``schedule``: a controller file's
        schedule (kind 'amplitude': ``{'force_ref_N', 'window_s'}``; kind 'stroke':
        ``{'stroke_m', 'omega_rad_s', 'window_s', 'offset_window_s'}``) or None."""
        if schedule:
            kw['schedule_window'] = _samples(schedule['window_s'], dz.dt)
            if schedule.get('kind', 'amplitude') == 'stroke':
                kw['schedule_stroke'] = float(schedule['stroke_m'])
                kw['schedule_omega'] = float(schedule['omega_rad_s'])
                kw['schedule_offset_window'] = _samples(schedule['offset_window_s'], dz.dt)
            else:
                kw['schedule_force'] = float(schedule['force_ref_N'])
        return cls(dz.a, dz.b, dz.c, dz.d, dz.dt, **kw)

    @property
    def order(self):
        return self.a.shape[0]

    # --- state machine -------------------------------------------------------------------------
    def reset(self):
        self.x = np.zeros((self.order, 1))
        self.x_u = np.zeros((self.order, 1))   # stroke schedule: the state on the unscaled input
        self.mode = DISENGAGED
        self.gain = 0.0
        self._phase = 0.0          # ramp phase in [0, 1]; gain = raised cosine of it
        self._split_phase = 1.0    # split engage: the second half's ramp phase
        self._split_count = 0      # samples since the engage (split engage)
        self.output = 0.0
        self.raw_output = 0.0      # C x + D u before gain and saturation
        self.saturated = False
        self.saturation_count = 0
        self.invalid_count = 0     # consecutive bad inputs
        self.invalid_total = 0
        self.fault = ''
        self.disengage_reason = ''
        self._u_last = 0.0
        self._init_pending = False
        self._window = np.zeros(self.schedule_window)    # |u| (|y_u|) of the last samples
        self._window_i = 0
        self.schedule_gain = 1.0
        self.position = 0.0              # newest centre of the platform motion (stroke schedule)
        self._positions = np.zeros(self.schedule_offset_window)
        self._positions_i = 0
        self.offset = 0.0                # its mean over the offset window
        self.predicted_stroke = 0.0      # X_u: what the unscaled command would move
        self.velocity = None             # newest platform velocity (m/s), for the exit brake
        self._velocity_fresh = False     # the velocity came with the latest step
        self._braking = False            # a fade with the exit brake is under way
        self._tail = 1.0                 # its tail's phase, 1 -> 0 once the gain is 0
        self.brake = 0.0                 # the exit brake's share of the output (m/s^2)

    def _restart_tracking(self):
        self.x = np.zeros((self.order, 1))
        self.x_u = np.zeros((self.order, 1))
        self._u_last = 0.0
        self._window[:] = 0.0
        self._window_i = 0
        self.schedule_gain = 1.0

    @property
    def engaged(self):
        """True while engaging or engaged (the command is, or is becoming, the controller's)."""
        return self.mode in (ENGAGING, ENGAGED)

    @property
    def active(self):
        """True while the output can be non-zero (engaging, engaged or fading)."""
        return self.mode != DISENGAGED

    def engage(self):
        if self.mode in (ENGAGING, ENGAGED):
            return
        self._ramp_s = self.engage_ramp_s
        if self.mode == DISENGAGED:
            if self.state_init == 'zero':
                self._init_state_for_output(0.0, self._u_last * self.schedule_gain)
                self._init_pending = True     # redone with the first input after engage
                if self._ramp_s <= 0.0 and not self._can_cancel:
                    self._ramp_s = self.fade_s if self.fade_s > 0 else COLD_RAMP_S
            self._phase = 0.0
            if self._split_steps > 0:
                self._split_phase, self._split_count = 0.0, 0
        elif self._ramp_s <= 0.0:             # fading: ramp back up at the fade's rate
            self._ramp_s = self.fade_s
        self.disengage_reason = ''
        self.fault = ''
        self.invalid_count = 0
        if self._ramp_s <= 0.0:
            self._phase = 1.0
        self.mode = ENGAGED if self._phase >= 1.0 else ENGAGING
        self.gain = self._gain()

    def disengage(self, reason='requested'):
        if self.mode == DISENGAGED:
            return
        self.disengage_reason = reason
        brake = self.exit_brake_s > 0 and self.velocity is not None
        if not self._braking and brake:
            self._braking, self._tail = True, 1.0
        if (self.fade_s <= 0.0 or self._phase <= 0.0) and not self._braking:
            self._to_disengaged()
            return
        self.mode = FADING

    def _to_disengaged(self):
        self.mode = DISENGAGED
        self._phase = 0.0
        self.gain = 0.0
        self._braking = False
        self.brake = 0.0
        self.output = 0.0

    def _init_state_for_output(self, y0, u):
        """Minimum-norm state with C x + D u = y0 (x = 0 when D = 0 and y0 = 0); False if
        there is none (no states, or it overflows: x = 0 then)."""
        if self.order == 0:
            self.x = np.zeros((0, 1))
            return False
        x = self._state_for_output(y0, u)
        self.x = x if x is not None else np.zeros((self.order, 1))
        return x is not None

    # --- one sample ----------------------------------------------------------------------------
    def step(self, u, valid=True, position=None, acceleration=0.0, velocity=None):
        """Advance one sample with input ``u`` (N); returns the output (m/s^2), always finite.
        ``position``, ``acceleration``: the newest platform position (m) and acceleration
        (m/s^2), for the stroke schedule (None or not finite: the last ones are kept);
        ``velocity`` (m/s): the newest platform velocity, for the exit brake (likewise)."""
        self._velocity_fresh = _finite(velocity)
        if self._velocity_fresh:
            self.velocity = float(velocity)
        good = (bool(valid) and isinstance(u, (int, float, np.floating)) and math.isfinite(u)
                and abs(u) <= self.input_limit)
        if good:
            self.invalid_count = 0
            u = float(u)
        else:
            self.invalid_count += 1
            self.invalid_total += 1
            if self.mode == DISENGAGED and self.state_init == 'track':
                self._restart_tracking()
            u = self._u_last
            if self.invalid_count >= self.max_invalid and self.engaged:
                self.disengage('invalid input')
        if math.isfinite(self.schedule_force):
            if good:
                self._window[self._window_i] = abs(u)
                self._window_i = (self._window_i + 1) % self.schedule_window
            peak = float(np.max(self._window))
            self.schedule_gain = min(1.0, self.schedule_force / peak) if peak > 0 else 1.0
        u_raw = u
        run_state = self.mode != DISENGAGED or self.state_init == 'track'
        if self.stroke_schedule:
            if not run_state:             # no linear law running: no command to predict
                y_u = 0.0
            else:
                if good and self._init_pending:     # a cold start of the unscaled copy
                    x_u = self._state_for_output(0.0, u)
                    self.x_u = x_u if x_u is not None else np.zeros((self.order, 1))
                y_u = (float((self.c @ self.x_u)[0, 0] + self.d[0, 0] * u) if self.order
                       else float(self.d[0, 0] * u))
            self._stroke_schedule(y_u, good, position, acceleration)
        u = u * self.schedule_gain
        if self.mode == DISENGAGED and not run_state:
            self._u_last = u_raw
            self.raw_output = 0.0
            self.output = 0.0
            self.saturated = False
            return 0.0
        if good and self._init_pending:
            self._init_pending = False
            if not self._init_state_for_output(0.0, u) and self.mode == ENGAGED \
                    and self._phase >= 1.0 and self.d[0, 0] != 0.0:
                # the state cannot offset D u (overflow): ramp the gain in instead
                self._ramp_s = self.fade_s if self.fade_s > 0 else COLD_RAMP_S
                self._phase, self.mode = 0.0, ENGAGING
        if good or self.mode == DISENGAGED:
            y = (float((self.c @ self.x)[0, 0] + self.d[0, 0] * u) if self.order
                 else float(self.d[0, 0] * u))
        else:
            y = self.raw_output * self.hold_factor   # the last output, decaying, over bad input
        # gain ramp; it does not ramp up on bad input (the output the gain would switch in is
        # not known then: ramping on a held value and jumping to the real one would be a bump)
        if self.mode == ENGAGING and good:
            self._phase = min(1.0, self._phase + self.dt / self._ramp_s)
            if self._phase >= 1.0:
                self.mode = ENGAGED
        elif self.mode == FADING:
            if self._phase > 0.0 and self.fade_s > 0.0:
                self._phase = max(0.0, self._phase - self.dt / self.fade_s)
            elif self._braking:
                self._tail = max(0.0, self._tail - self.dt / (EXIT_TAIL * self.exit_brake_s))
        if self._split_phase < 1.0 and good and self.mode in (ENGAGING, ENGAGED):
            self._split_count += 1
            if self._split_count > self._split_steps:
                self._split_phase = min(1.0, self._split_phase + self.dt / self.engage_ramp_s)
        gain = self._gain() if self.mode != DISENGAGED else 0.0
        out = gain * y
        if self._braking:
            if self.mode == ENGAGED:           # a re-engage has ramped the brake out
                self._braking, self.brake = False, 0.0
            else:
                # a step without a velocity brakes nothing: a stale one would push the
                # platform on after it stopped
                b = -self.velocity / self.exit_brake_s if self._velocity_fresh else 0.0
                b = max(-self.output_limit, min(self.output_limit, b))
                self.brake = (1.0 - gain) * _shape(self._tail) * b
                out += self.brake
        if not (math.isfinite(y) and math.isfinite(out)):
            self.fault = 'non-finite controller output'
            self.x = np.zeros((self.order, 1))
            self.x_u = np.zeros((self.order, 1))
            self.raw_output = 0.0
            self._to_disengaged()
            self.disengage_reason = self.fault
            return 0.0
        self.saturated = abs(out) > self.output_limit
        if self.saturated:
            self.saturation_count += 1
            out = math.copysign(self.output_limit, out)
        # state update (held while the input is bad)
        if good and self.order:
            self.x = self.a @ self.x + self.b * u
            if not np.all(np.isfinite(self.x)):
                self.x = np.zeros((self.order, 1))
                self.fault = 'non-finite controller state'
            if self.stroke_schedule:
                self.x_u = self.a @ self.x_u + self.b * u_raw
                if not np.all(np.isfinite(self.x_u)):
                    self.x_u = np.zeros((self.order, 1))
        self._u_last = u_raw
        self.raw_output = y
        self.gain = gain
        self.output = out
        if self.mode == FADING and self._phase <= 0.0 and (not self._braking
                                                            or self._tail <= 0.0):
            self._to_disengaged()
        return out

    def _state_for_output(self, y0, u):
        """The minimum-norm state with C x + D u = y0; None if it overflows."""
        with np.errstate(all='ignore'):
            x = self._c_pinv * (y0 - float(self.d[0, 0]) * u)
        return x if bool(np.all(np.isfinite(x))) else None

    def _gain(self):
        """The blend gain: the ramp's raised cosine, times the split engage's second half."""
        g = _shape(self._phase)
        if self._split_steps > 0:
            g = g * (0.5 + 0.5 * _shape(self._split_phase))
        return g

    def _stroke_schedule(self, y, good, position, acceleration):
        """The stroke schedule's input gain for this sample, from the unscaled linear law's
        output ``y`` (see the module docstring)."""
        if _finite(position) and _finite(acceleration):
            self.position = float(position) + float(acceleration) / self.schedule_omega ** 2
        self._positions[self._positions_i] = self.position
        self._positions_i = (self._positions_i + 1) % self.schedule_offset_window
        self.offset = float(np.mean(self._positions))
        if good:
            self._window[self._window_i] = abs(y) if math.isfinite(y) else 0.0
            self._window_i = (self._window_i + 1) % self.schedule_window
        peak = float(np.max(self._window))
        self.predicted_stroke = peak / self.schedule_omega ** 2
        self.schedule_gain = float(stroke_scale(peak, self.schedule_omega, self.schedule_stroke,
                                                self.offset))


def stroke_scale(peak_command, omega, stroke, offset):
    """The stroke schedule's input gain ``min(1, max(0, stroke - |offset|) / (peak_command /
    omega^2))`` (1 for no command, 0 for non-finite data); numpy arrays element-wise.
    ``peak_command``: largest |command| (m/s^2) of the linear law over the window; ``omega``:
    rad/s; ``stroke``: X_max (m); ``offset``: the platform's mean position (m)."""
    peak = np.abs(np.asarray(peak_command, dtype=float)) / (float(omega) ** 2)
    left = np.maximum(float(stroke) - np.abs(np.asarray(offset, dtype=float)), 0.0)
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.where(peak > 0, np.minimum(1.0, left / peak), 1.0)
    return np.where(np.isfinite(s) & np.isfinite(peak), s, 0.0)


def _finite(x):
    return x is not None and isinstance(x, (int, float, np.floating)) and math.isfinite(x)


def _samples(seconds, dt):
    """A window of ``seconds`` in samples of ``dt`` (at least 1)."""
    return max(1, int(round(float(seconds) / dt)))


def _shape(phase):
    """Raised cosine 0 -> 1: continuous with zero slope at both ends."""
    return 0.5 - 0.5 * math.cos(math.pi * min(1.0, max(0.0, phase)))
