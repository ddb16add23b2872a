"""Discrete state-space controller runner with bumpless engage / disengage (no rclpy).

    x+ = A x + B s u,   y = C x + D s u,   output = sat(g * y)

``s`` is the amplitude schedule's input gain (1 without one): with ``schedule_force`` F_ref
(N) and ``schedule_window`` (samples, about half a slosh period), ``s = min(1, F_ref / e)``,
``e`` the largest |u| of the last window samples (for a sine of half-period window exactly its
amplitude). The linear law then acts on a slosh force of at most F_ref: at large slosh the
command, and with it the stroke, stays at what F_ref asks for while the slosh decays at a
constant rate (a fixed stroke amplitude removes a fixed amount of amplitude per cycle), instead
of the command growing with the amplitude into the stroke envelope; below F_ref it is the
linear design.

``g`` is a blend gain in [0, 1] that follows a raised-cosine ramp: 0 -> 1 on engage
(``engage_ramp_s``, may be 0), 1 -> 0 on disengage (``fade_s``). The output is therefore
continuous at engage and disengage; re-engaging during a fade continues from the current gain
and ramps back up (over ``engage_ramp_s``, or over ``fade_s`` when there is no engage ramp: a
jump of the gain to 1 would be a bump).

State on engage (``state_init``):
- ``'zero'`` (cold start): the state is set so that the output starts at 0 for the current
  input (x = 0 plus the minimum-norm correction of a feed-through D u); from there the
  controller's own dynamics ramp the command up. This is what the first design assumes. A
  controller whose state cannot cancel its feed-through (no states, C = 0) ramps its gain
  instead (over ``engage_ramp_s``, else ``fade_s``, else COLD_RAMP_S).
- ``'track'`` (warm start): the state keeps running on the input while disengaged, and only the
  gain ramp makes the output start at 0.

Bad input (non-finite, flagged invalid, or larger than ``input_limit``): the state is held, the
last output value is held (times the gain) and an engage ramp pauses; after ``max_invalid``
consecutive bad samples the controller disengages (fades out from the held value). The output is
never NaN: a non-finite result resets the controller to 0 and flags a fault.
"""
import math

import numpy as np

DISENGAGED = 'disengaged'
ENGAGING = 'engaging'      # gain ramping up
ENGAGED = 'engaged'
FADING = 'fading'          # gain ramping down (disengage in progress)
STATE_INITS = ('zero', 'track')
COLD_RAMP_S = 0.1          # s, gain ramp of a cold start that cannot start at 0 by its state


class LinearControllerError(ValueError):
    pass


class LinearController:
    def __init__(self, a, b, c, d, dt, output_limit=math.inf, engage_ramp_s=0.0, fade_s=0.2,
                 max_invalid=3, state_init='zero', input_limit=math.inf,
                 schedule_force=math.inf, schedule_window=1):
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
        if int(max_invalid) < 1:
            raise LinearControllerError(f'max_invalid must be >= 1, got {max_invalid!r}')
        self.a, self.b, self.c, self.d = a, b, c, d
        self.dt = float(dt)
        self.output_limit = float(output_limit)
        self.engage_ramp_s = float(engage_ramp_s)
        self.fade_s = float(fade_s)
        self.max_invalid = int(max_invalid)
        self.state_init = state_init
        self.input_limit = float(input_limit)
        self.schedule_force = float(schedule_force)
        self.schedule_window = int(schedule_window)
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
        amplitude schedule (``{'force_ref_N', 'window_s'}``) or None."""
        if schedule:
            kw['schedule_force'] = float(schedule['force_ref_N'])
            kw['schedule_window'] = max(1, int(round(float(schedule['window_s']) / dz.dt)))
        return cls(dz.a, dz.b, dz.c, dz.d, dz.dt, **kw)

    @property
    def order(self):
        return self.a.shape[0]

    # --- state machine -------------------------------------------------------------------------
    def reset(self):
        self.x = np.zeros((self.order, 1))
        self.mode = DISENGAGED
        self.gain = 0.0
        self._phase = 0.0          # ramp phase in [0, 1]; gain = raised cosine of it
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
        self._window = np.zeros(self.schedule_window)    # |u| of the last samples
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
        elif self._ramp_s <= 0.0:             # fading: ramp back up at the fade's rate
            self._ramp_s = self.fade_s
        self.disengage_reason = ''
        self.fault = ''
        self.invalid_count = 0
        if self._ramp_s <= 0.0:
            self._phase = 1.0
        self.mode = ENGAGED if self._phase >= 1.0 else ENGAGING
        self.gain = _shape(self._phase)

    def disengage(self, reason='requested'):
        if self.mode == DISENGAGED:
            return
        self.disengage_reason = reason
        if self.fade_s <= 0.0 or self._phase <= 0.0:
            self._to_disengaged()
            return
        self.mode = FADING

    def _to_disengaged(self):
        self.mode = DISENGAGED
        self._phase = 0.0
        self.gain = 0.0
        self.output = 0.0

    def _init_state_for_output(self, y0, u):
        """Minimum-norm state with C x + D u = y0 (x = 0 when D = 0 and y0 = 0); False if
        there is none (no states, or it overflows: x = 0 then)."""
        if self.order == 0:
            self.x = np.zeros((0, 1))
            return False
        with np.errstate(all='ignore'):
            x = self._c_pinv * (y0 - float(self.d[0, 0]) * u)
        ok = bool(np.all(np.isfinite(x)))
        self.x = x if ok else np.zeros((self.order, 1))
        return ok

    # --- one sample ----------------------------------------------------------------------------
    def step(self, u, valid=True):
        """Advance one sample with input ``u`` (N); returns the output (m/s^2), always finite."""
        good = (bool(valid) and isinstance(u, (int, float, np.floating)) and math.isfinite(u)
                and abs(u) <= self.input_limit)
        if good:
            self.invalid_count = 0
            u = float(u)
        else:
            self.invalid_count += 1
            self.invalid_total += 1
            u = self._u_last
            if self.invalid_count >= self.max_invalid and self.engaged:
                self.disengage('invalid input')
        if math.isfinite(self.schedule_force):
            if good:
                self._window[self._window_i] = abs(u)
                self._window_i = (self._window_i + 1) % self.schedule_window
            peak = float(np.max(self._window))
            self.schedule_gain = min(1.0, self.schedule_force / peak) if peak > 0 else 1.0
        u_raw, u = u, u * self.schedule_gain
        run_state = self.mode != DISENGAGED or self.state_init == 'track'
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
            y = self.raw_output          # hold the last output while the input is bad
        # gain ramp; it does not ramp up on bad input (the output the gain would switch in is
        # not known then: ramping on a held value and jumping to the real one would be a bump)
        if self.mode == ENGAGING and good:
            self._phase = min(1.0, self._phase + self.dt / self._ramp_s)
            if self._phase >= 1.0:
                self.mode = ENGAGED
        elif self.mode == FADING:
            self._phase = max(0.0, self._phase - self.dt / self.fade_s)
        gain = _shape(self._phase) if self.mode != DISENGAGED else 0.0
        out = gain * y
        if not (math.isfinite(y) and math.isfinite(out)):
            self.fault = 'non-finite controller output'
            self.x = np.zeros((self.order, 1))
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
        self._u_last = u_raw
        self.raw_output = y
        self.gain = gain
        self.output = out
        if self.mode == FADING and self._phase <= 0.0:
            self._to_disengaged()
        return out


def _shape(phase):
    """Raised cosine 0 -> 1: continuous with zero slope at both ends."""
    return 0.5 - 0.5 * math.cos(math.pi * min(1.0, max(0.0, phase)))
