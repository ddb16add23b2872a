"""Core of the hexapod command bridge: acceleration commands -> a consistent, limited setpoint.

Each ``step()`` (fixed ``dt``):

1. sums the latest finite acceleration command of every source (controller, stroke loop,
   excitation); commands older than ``source_timeout`` count as zero; non-finite commands are
   dropped and counted. The controller's command, which comes once per step, decays from the
   second step that got no newer one on (``exp(-dt / hold_decay)`` per step): held, an
   acceleration is a velocity ramp the platform keeps after the gap. The stroke loop's and the
   excitation's come slower and act a lag after their stamps; they are held as they are;
2. the paper's NL block: magnitude limit ``|a| <= acceleration`` and rate limit
   ``|a_k - a_(k-1)| <= jerk dt``;
3. the safety envelope: the acceleration is reduced (within the same magnitude and rate limits)
   so that from the resulting state a jerk-limited stop (the braking policy below) stays inside
   ``|x| <= stroke`` and ``|v| <= velocity`` all the way to rest;
4. exact integration for an acceleration held over the step:
   ``x += v dt + a dt^2 / 2``, ``v += a dt``.

Why it never leaves the limits: ``brake_acceleration`` is a deterministic feedback law (a
time-optimal, jerk-limited, deadbeat stop of velocity and acceleration, ignoring position). A state
is *safe* when following that law from it reaches rest without leaving the limits. If the present
state is safe, the law's own next acceleration leads to a safe state (its trajectory from there is
the tail of the same trajectory), and it respects the magnitude and rate limits, so a safe choice
always exists; the shaper picks the one closest to the NL block's output (bisection between the
two).
The initial state (at rest inside the stroke) is safe, so by induction every state is. Position
extremes inside a step (velocity crossing zero) are checked too.

Controlled stop (``controlled_stop()``): sources are ignored and the braking law is applied: the
hexapod decelerates within the acceleration and jerk limits to zero velocity without crossing the
stroke; with ``return_to_centre`` it then moves slowly (``return_velocity``,
``return_acceleration``) back to 0. ``resume()`` goes back to following the sources.

No rclpy here.
"""
import math
from dataclasses import dataclass, fields

from hexapod_driver.bridge_params import LIMITS

# Bits of HexapodSetpoint.limits_active
LIMIT_NONE = 0
LIMIT_ACCELERATION = 1
LIMIT_JERK = 2
LIMIT_VELOCITY = 4
LIMIT_STROKE = 8

SOURCE_CONTROLLER = 0
SOURCE_STROKE_LOOP = 1
SOURCE_EXCITATION = 2
SOURCES = (SOURCE_CONTROLLER, SOURCE_STROKE_LOOP, SOURCE_EXCITATION)

MODE_RUN = 'run'              # following the sources
MODE_STOPPING = 'stopping'    # controlled stop: braking to rest
MODE_STOPPED = 'stopped'      # at rest, sources ignored
MODE_RETURNING = 'returning'  # slowly back to the centre of travel

MAX_COMMAND = 1e6             # m/s^2; finite commands are clipped to this before summing
_REST_VELOCITY = 1e-9         # m/s; with |a| <= jerk*dt the remaining travel is < 1e-11 m
_POSITION_MARGIN = 1e-9       # m, kept inside the stroke by the envelope check (rounding)


@dataclass(frozen=True)
class ShaperParameters:
    dt: float = 0.005                   # s, fixed step (1 / control_rate_hz)
    stroke: float = LIMITS['stroke']    # m, |position| limit about the centre of travel
    velocity: float = LIMITS['velocity']            # m/s
    acceleration: float = LIMITS['acceleration']    # m/s^2 (magnitude limit of the NL block)
    jerk: float = LIMITS['jerk']        # m/s^3 (rate limit of the NL block)
    source_timeout: float = 0.5         # s; a source's latest command older than this counts as 0
    hold_decay: float = 0.05            # s; the controller's command decays so over missed steps
    return_velocity: float = 0.01       # m/s, peak speed of the slow return to centre
    return_acceleration: float = 0.05   # m/s^2, acceleration bound of the return to centre
    return_time_constant: float = 1.0   # s, position time constant of the return law

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                    or not math.isfinite(value)):
                raise ValueError(f'shaper parameter {f.name} must be a finite number, '
                                 f'got {value!r}')
            if value <= 0:
                raise ValueError(f'shaper parameter {f.name} must be > 0, got {value!r}')
        if self.return_velocity > self.velocity:
            raise ValueError(f'return_velocity {self.return_velocity} exceeds the velocity limit '
                             f'{self.velocity}')
        if self.return_acceleration > self.acceleration:
            raise ValueError(f'return_acceleration {self.return_acceleration} exceeds the '
                             f'acceleration limit {self.acceleration}')

    @property
    def max_delta(self):
        """Largest change of acceleration per step (m/s^2)."""
        return self.jerk * self.dt

    @classmethod
    def from_rate(cls, control_rate_hz, **kwargs):
        return cls(dt=1.0 / float(control_rate_hz), **kwargs)


@dataclass(frozen=True)
class ShaperOutput:
    position: float                 # m
    velocity: float                 # m/s
    acceleration: float             # m/s^2, applied over the step just taken
    requested_acceleration: float   # m/s^2, sum of the sources before limiting
    limits_active: int              # bit set of LIMIT_*
    mode: str


def brake_acceleration(v, a_prev, p):
    """The braking law: next acceleration towards rest (v = 0, a = 0), jerk and magnitude limited.

    R(a) = a + (a - D) + (a - 2D) + ... (down to the last value of a's sign, then 0) is the sum of
    accelerations of "apply a now, then ramp to 0 at the full rate D = jerk dt"; the law picks
    a* with v + dt R(a*) = 0 (closed form, R is piecewise linear between triangular numbers) and
    clips it to the reachable interval. On that curve it is deadbeat: a* - D, a* - 2D, ... follow.
    """
    d = p.max_delta
    a_lim = p.acceleration
    r = -v / p.dt                   # required sum of accelerations
    q = abs(r) / d
    if q > 0.0:
        n = math.ceil((math.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1    # T_n < q <= T_(n+1)
        if n < 0:
            n = 0
        a_star = math.copysign((abs(r) + d * n * (n + 1) / 2.0) / (n + 1), r)
    else:
        a_star = 0.0
    low = max(-a_lim, a_prev - d)
    high = min(a_lim, a_prev + d)
    if low > high:                  # a_prev outside the magnitude limit: move towards it
        low = high = max(-a_lim, min(a_lim, a_prev))
    return min(max(a_star, low), high)


def _integrate(x, v, a, dt):
    return x + v * dt + 0.5 * a * dt * dt, v + a * dt


def _step_violation(x, v, a, x1, v1, stroke, vmax):
    """LIMIT_* bit violated by the step (x, v) --a--> (x1, v1), 0 if none."""
    if abs(v1) > vmax:
        return LIMIT_VELOCITY
    if abs(x1) > stroke:
        return LIMIT_STROKE
    if a != 0.0 and (v > 0.0 > v1 or v < 0.0 < v1):
        if abs(x - v * v / (2.0 * a)) > stroke:      # extremum inside the step
            return LIMIT_STROKE
    return 0


class CommandShaper:
    """The bridge's state machine and limiter; see the module docstring."""

    def __init__(self, params=None, position=0.0):
        self.params = params or ShaperParameters()
        if not (math.isfinite(position) and abs(position) <= self.params.stroke):
            raise ValueError(f'initial position {position!r} is outside the stroke '
                             f'+-{self.params.stroke}')
        p = self.params
        # steps the braking law needs at most: ramp +-A -> -+A, cross +-V at A, ramp back, slack
        self._max_brake_steps = int(3 * p.acceleration / p.max_delta
                                    + 2 * p.velocity / (p.acceleration * p.dt)) + 20
        # keep the envelope's rounding margin (1e-9 m) inside the stroke
        self.x = max(-(p.stroke - _POSITION_MARGIN),
                     min(p.stroke - _POSITION_MARGIN, float(position)))
        self.v = 0.0
        self.a = 0.0
        self.mode = MODE_RUN
        self._commands = {}           # source -> (acceleration, time)
        self._held_steps = 0          # steps since the controller's command was last set
        self.dropped_non_finite = 0   # commands refused
        self.expired_commands = 0     # source commands that timed out
        self.envelope_fallbacks = 0   # states found unsafe (never expected); braking applied
        self.hard_clamps = 0          # outputs clamped as a last resort (never expected)
        self.steps = 0
        self.limit_counts = {LIMIT_ACCELERATION: 0, LIMIT_JERK: 0, LIMIT_VELOCITY: 0,
                             LIMIT_STROKE: 0}
        self.last = ShaperOutput(self.x, 0.0, 0.0, 0.0, LIMIT_NONE, self.mode)

    # ---- inputs ---------------------------------------------------------------------------
    def set_command(self, source, acceleration, time):
        """Latest command of ``source`` at ``time`` (s). Returns False (and counts) if refused."""
        try:
            acceleration = float(acceleration)
            time = float(time)
        except (TypeError, ValueError, OverflowError):
            self.dropped_non_finite += 1
            return False
        if not (math.isfinite(acceleration) and math.isfinite(time)):
            self.dropped_non_finite += 1
            return False
        self._commands[source] = (max(-MAX_COMMAND, min(MAX_COMMAND, acceleration)), time)
        if source == SOURCE_CONTROLLER:
            self._held_steps = 0
        return True

    def clear_commands(self):
        self._commands.clear()

    def requested(self, now):
        """Sum of the fresh source commands at ``now``."""
        total = 0.0
        for source, (acceleration, time) in list(self._commands.items()):
            if now - time > self.params.source_timeout:
                del self._commands[source]
                self.expired_commands += 1
                continue
            if source == SOURCE_CONTROLLER and self._held_steps > 2:
                # the step it came for, one more at full value (a command one period late), then
                # the decay
                acceleration *= math.exp(-(self._held_steps - 2) * self.params.dt
                                         / self.params.hold_decay)
            total += acceleration
        return total

    # ---- modes ----------------------------------------------------------------------------
    def controlled_stop(self, return_to_centre=False):
        """Brake to rest within the limits; then (optionally) return slowly to the centre."""
        self._return_after_stop = bool(return_to_centre)
        if (self.mode in (MODE_RUN, MODE_RETURNING)
                or (self.mode == MODE_STOPPED and return_to_centre)):
            self.mode = MODE_STOPPING

    def return_to_centre(self):
        """From a stop (or at once, after braking), move slowly back to position 0."""
        self.controlled_stop(return_to_centre=True)

    def resume(self):
        """Follow the sources again (commands received during the stop are discarded)."""
        self._commands.clear()
        self.mode = MODE_RUN

    def hold_at(self, position):
        """At rest at ``position`` (e.g. the measured position of the rig when the bridge takes
        over), sources ignored (MODE_STOPPED). Only from rest: raises ValueError while moving or
        for a position outside the stroke."""
        if not self.at_rest:
            raise ValueError(f'hold_at while moving (v={self.v!r} m/s, a={self.a!r} m/s^2)')
        p = self.params
        position = float(position)
        if not (math.isfinite(position) and abs(position) <= p.stroke - _POSITION_MARGIN):
            raise ValueError(f'hold position {position!r} m is outside the stroke +-{p.stroke}')
        self.x, self.v, self.a = position, 0.0, 0.0
        self._commands.clear()
        self._return_after_stop = False
        self.mode = MODE_STOPPED
        self.last = ShaperOutput(self.x, 0.0, 0.0, 0.0, LIMIT_NONE, self.mode)

    @property
    def at_rest(self):
        return abs(self.v) <= _REST_VELOCITY and abs(self.a) <= self.params.max_delta

    # ---- the envelope ---------------------------------------------------------------------
    def violation(self, x, v, a, margin=_POSITION_MARGIN):
        """0 if applying ``a`` from (x, v) and then braking stays inside the limits, else the
        LIMIT_VELOCITY / LIMIT_STROKE bit that would be crossed.

        Positions are checked against ``stroke - margin``. The braking law is simulated step by
        step while it is clipped (jerk or magnitude); once it is on its deadbeat curve the rest
        (a ramp to rest with |v| falling monotonically) is evaluated in closed form.
        """
        p = self.params
        stroke = p.stroke - margin
        vmax = p.velocity
        dt = p.dt
        d = p.max_delta
        a_lim = p.acceleration
        x1, v1 = _integrate(x, v, a, dt)
        bad = _step_violation(x, v, a, x1, v1, stroke, vmax)
        if bad:
            return bad
        x, v = x1, v1
        for _ in range(self._max_brake_steps):
            if abs(v) <= _REST_VELOCITY and abs(a) <= d:
                # at rest: the law zeroes v next step, travelling |v| dt / 2 (< 1e-11 m)
                return 0 if abs(x) + abs(v) * dt <= stroke else LIMIT_STROKE
            # the braking law, inlined (see brake_acceleration)
            r = -v / dt
            q = abs(r) / d
            n = math.ceil((math.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1
            if n < 0:
                n = 0
            a_star = math.copysign((abs(r) + d * n * (n + 1) / 2.0) / (n + 1), r)
            low = a - d if a - d > -a_lim else -a_lim
            high = a + d if a + d < a_lim else a_lim
            if low <= a_star <= high:
                # deadbeat ramp a*, a* - D, ..., a* - n D (signs of a*), then rest:
                # x_end = x + (n+1) v dt + dt^2 sum_j alpha_j (n - j + 1/2)
                m = abs(a_star)
                travel = (n + 1) * v * dt + math.copysign(
                    dt * dt * (m * (n + 1) ** 2 / 2.0 - d * n * (n + 1) * (2 * n + 1) / 12.0),
                    a_star)
                return 0 if abs(x + travel) <= stroke else LIMIT_STROKE
            a = low if a_star < low else high
            x1, v1 = _integrate(x, v, a, dt)
            bad = _step_violation(x, v, a, x1, v1, stroke, vmax)
            if bad:
                return bad
            x, v = x1, v1
        return LIMIT_STROKE             # did not come to rest in the bound: unsafe

    def _return_target(self):
        p = self.params
        v_des = -max(-p.return_velocity, min(p.return_velocity, self.x / p.return_time_constant))
        a_des = (v_des - self.v) / (0.25 * p.return_time_constant)
        return max(-p.return_acceleration, min(p.return_acceleration, a_des))

    # ---- the step -------------------------------------------------------------------------
    def step(self, now, decay=True):
        """Advance one ``dt``; ``now`` (s) ages the source commands. Returns a ShaperOutput.
        ``decay`` False: the step does not age the controller's held command (a step of a
        catch-up that is not sent: the rig extrapolated the last setpoint meanwhile, and the
        state must follow what it did)."""
        p = self.params
        d = p.max_delta
        if decay and SOURCE_CONTROLLER in self._commands:
            self._held_steps += 1            # one more step on the controller's latest command
        requested = self.requested(now)
        limits = LIMIT_NONE

        if self.mode == MODE_RUN:
            target = requested
            if abs(target) > p.acceleration:
                target = math.copysign(p.acceleration, target)
                limits |= LIMIT_ACCELERATION
        elif self.mode == MODE_RETURNING:
            target = self._return_target()
        else:
            target = brake_acceleration(self.v, self.a, p)

        low = max(-p.acceleration, self.a - d)
        high = min(p.acceleration, self.a + d)
        if low > high:
            low = high = max(-p.acceleration, min(p.acceleration, self.a))
        if target < low or target > high:
            target = min(max(target, low), high)
            if self.mode == MODE_RUN:
                limits |= LIMIT_JERK

        bad = self.violation(self.x, self.v, target)
        if bad:
            limits |= bad
            safe = brake_acceleration(self.v, self.a, p)
            # the braking law from a state that passed the strict check passes this relaxed one
            # (its trajectory is the tail of the one checked; the margin absorbs rounding)
            if self.violation(self.x, self.v, safe, margin=0.5 * _POSITION_MARGIN):
                self.envelope_fallbacks += 1      # cannot happen from a safe state
                applied = safe
            else:
                lo, hi = safe, target            # lo safe, hi unsafe
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    if self.violation(self.x, self.v, mid):
                        hi = mid
                    else:
                        lo = mid
                    if abs(hi - lo) <= 1e-4 * d:
                        break
                applied = lo
        else:
            applied = target

        x1, v1 = _integrate(self.x, self.v, applied, p.dt)
        if not (abs(x1) <= p.stroke and abs(v1) <= p.velocity and math.isfinite(x1 + v1 + applied)):
            self.hard_clamps += 1                 # last resort; consistency is lost for this step
            x1 = (max(-p.stroke, min(p.stroke, x1)) if math.isfinite(x1)
                  else max(-p.stroke, min(p.stroke, self.x)))
            v1 = max(-p.velocity, min(p.velocity, v1)) if math.isfinite(v1) else 0.0
            applied = applied if math.isfinite(applied) else 0.0
        self.x, self.v, self.a = x1, v1, applied
        self.steps += 1
        for bit in self.limit_counts:
            if limits & bit:
                self.limit_counts[bit] += 1

        if self.mode == MODE_STOPPING and self.at_rest:
            self.mode = (MODE_RETURNING if getattr(self, '_return_after_stop', False)
                         else MODE_STOPPED)
        elif self.mode == MODE_RETURNING and abs(self.x) < 1e-5 and abs(self.v) < 1e-5:
            self.mode = MODE_STOPPED
            self._return_after_stop = False

        self.last = ShaperOutput(self.x, self.v, self.a, requested, limits, self.mode)
        return self.last

    def counters(self):
        return dict(steps=self.steps, dropped_non_finite=self.dropped_non_finite,
                    expired_commands=self.expired_commands,
                    envelope_fallbacks=self.envelope_fallbacks,
                    hard_clamps=self.hard_clamps,
                    limit_acceleration=self.limit_counts[LIMIT_ACCELERATION],
                    limit_jerk=self.limit_counts[LIMIT_JERK],
                    limit_velocity=self.limit_counts[LIMIT_VELOCITY],
                    limit_stroke=self.limit_counts[LIMIT_STROKE])
