"""Hexapod drive model of the rig simulator: setpoints (x, v, a) in, platform motion out.

The chain, per received setpoint:

1. **Time base and delay**: each setpoint is a sample of a consistent trajectory, valid at its own
   time stamp (the sender's ``time``, converted to the drive clock by the caller), and the drive
   runs it ``delay_s`` later (the rig's fixed transport delay,
   ``case.truth().rig.drive_delay_s``). So the arrival jitter of the stream does not shift the
   trajectory in time: at drive time t the trajectory is evaluated at t - delay from the newest
   setpoint whose stamp is not newer than that. Setpoints are ordered by their sequence number
   (duplicates and out-of-order ones are dropped and counted). A stamp that is implausible (more
   than ``future_tolerance_s`` after its arrival, or more than ``max_stamp_age_s`` before it) is
   replaced by the arrival time and counted; a setpoint without a stamp is valid from its arrival.
   Each setpoint is also compared with the previous one extrapolated to its stamp
   (``max_setpoint_jump``, ``setpoint_jumps`` above ``jump_tolerance``): a consistent stream
   gives jumps of the order of jerk * dt^3, a sender whose samples are not on its own time stamps
   shows here.
2. **Hold**: between setpoints the newest effective setpoint is extrapolated as the consistent
   trajectory it describes (acceleration held: ``x + v s + a s^2 / 2``, ``v + a s``), which is
   what the bridge's own integration does between its steps.
3. **Drive low-pass**: the reference trajectory is the first-order low-pass (``bandwidth_hz``) of
   that setpoint trajectory, applied to position, velocity and acceleration alike. Since the
   low-pass is linear and time invariant the filtered triple stays consistent
   (``d/dt x_ref = v_ref``), and the platform acceleration is the low-passed, delayed commanded
   acceleration: the nominal actuation chain of the design (``LP * delay``). The filter is
   discretised exactly for the held setpoint (one ``scipy.linalg.expm`` per distinct dt).
4. **Tracking law**: acceleration feed-forward (the reference's mean acceleration over the step)
   plus a stiff PD on the position/velocity error, critically damped at ``tracking_hz``:
   ``a = a_ff + 2 w (v_ref + v_corr - v)`` with ``v_corr = w/2 e`` (e = x_ref - x), i.e.
   ``Kp = w^2, Kd = 2 w`` for small errors. For large errors the position correction is capped
   at the speed from which half the acceleration limit can still stop it, ``sqrt(a_max |e|)``
   (the classic square-root law), so a saturated drive closes a jump without overshoot instead
   of ringing. With the platform on its reference the PD is idle; it pulls the platform back
   after the drive's own limits cut the motion.
5. **Hard limits** of the drive (stroke 0.10 m, velocity 0.5 m/s, acceleration 6 m/s^2 for the
   bench's hexapod): acceleration clipped, velocity capped, and a braking guard that brakes at full
   acceleration when the stopping distance reaches the end of travel (a hard stop at the stroke
   is the last resort). Every step in which a limit acted is counted in ``limit_steps``.
6. **Watchdog**: when no setpoint arrived for longer than ``brake_timeout_s`` (100 ms), the drive
   brakes its reference to rest at full acceleration and holds it
   (``faulted`` until the next setpoint). Before the first setpoint it holds its start position.

Pure and deterministic: the drive has its own clock ``time`` advanced by ``step(dt)``; arrival
times and stamps are inputs on that clock; no sockets, no wall clock.
"""
from collections import deque
from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import expm

from hexapod_driver.wire import SequenceTracker


@dataclass(frozen=True)
class DriveLimits:
    stroke: float = 0.10          # m, |x| end of travel
    velocity: float = 0.5         # m/s
    acceleration: float = 6.0     # m/s^2

    def __post_init__(self):
        for name in ('stroke', 'velocity', 'acceleration'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'drive limit {name} must be positive and finite, got {value!r}')


class DriveError(ValueError):
    """A setpoint or parameter the drive refuses; the message names the problem."""


_EPS_T = 1e-9    # s, tolerance on time comparisons (the drive clock is a float sum of dt)


class HexapodDrive:
    def __init__(self, delay_s=0.015, bandwidth_hz=10.0, limits=DriveLimits(), tracking_hz=25.0,
                 brake_timeout_s=0.1, position=0.0, future_tolerance_s=0.005,
                 max_stamp_age_s=0.1, jump_tolerance=1e-4):
        for name, value in (('delay_s', delay_s), ('brake_timeout_s', brake_timeout_s),
                            ('future_tolerance_s', future_tolerance_s),
                            ('max_stamp_age_s', max_stamp_age_s),
                            ('jump_tolerance', jump_tolerance)):
            if not (math.isfinite(value) and value >= 0):
                raise DriveError(f'{name} must be non-negative and finite, got {value!r}')
        for name, value in (('bandwidth_hz', bandwidth_hz), ('tracking_hz', tracking_hz)):
            if not (math.isfinite(value) and value > 0):
                raise DriveError(f'{name} must be positive and finite, got {value!r}')
        self.delay_s = float(delay_s)
        self.bandwidth_hz = float(bandwidth_hz)
        self.tau = 1.0 / (2.0 * math.pi * self.bandwidth_hz)
        self.limits = limits
        self.w_track = 2.0 * math.pi * tracking_hz
        self.brake_timeout_s = float(brake_timeout_s)
        self.future_tolerance_s = float(future_tolerance_s)
        self.max_stamp_age_s = float(max_stamp_age_s)
        self.jump_tolerance = float(jump_tolerance)
        self._phi = {}
        self.reset(position)

    # --- state ----------------------------------------------------------------------------------
    def reset(self, position=0.0):
        position = float(position)
        if not (math.isfinite(position) and abs(position) <= self.limits.stroke):
            raise DriveError(f'start position {position!r} m outside the stroke '
                             f'+-{self.limits.stroke}')
        self.time = 0.0
        self.position = position          # platform, m
        self.velocity = 0.0               # m/s
        self.acceleration = 0.0           # m/s^2, held over the last step
        self.reference = (position, 0.0, 0.0)   # low-passed x, v, a
        self._pending = deque()           # (effective time, x, v, a), increasing effective time
        self._active = (0.0, position, 0.0, 0.0)          # (effective time, x, v, a)
        self._newest = None               # the newest accepted setpoint (effective time, x, v, a)
        self.sequence = SequenceTracker()
        self.last_arrival = None          # drive time of the newest setpoint
        self.faulted = False
        self.brake_events = 0             # times the watchdog braked (setpoints stopped)
        self.limit_steps = 0
        self.limited = False              # a limit acted in the last step
        self.setpoints = 0                # accepted
        self.dropped_sequence = 0         # duplicates and out-of-order setpoints dropped
        self.stamp_future = 0             # stamps too far after the arrival: arrival used
        self.stamp_stale = 0              # stamps too far before the arrival: arrival used
        self.max_stamp_age = 0.0          # s, largest arrival - stamp of a used stamp
        self.setpoint_jumps = 0           # setpoints off the previous one's trajectory
        self.max_setpoint_jump = 0.0      # m, largest such position difference

    def command(self, position, velocity, acceleration, at=None, stamp=None, sequence=None):
        """A setpoint received at drive time ``at`` (default: now), valid at drive time ``stamp``
        (the sender's time stamp on the drive clock; None: the arrival), with the sender's
        ``sequence`` number (None: taken as the newest). Returns False if it was dropped as a
        duplicate or out of order."""
        values = (float(position), float(velocity), float(acceleration))
        if not all(math.isfinite(v) for v in values):
            raise DriveError(f'setpoint not finite: x={position!r} v={velocity!r} '
                             f'a={acceleration!r}')
        arrival = self.time if at is None else float(at)
        if not math.isfinite(arrival):
            raise DriveError(f'arrival time not finite: {at!r}')
        if sequence is not None and not self.sequence.accept(sequence):
            self.dropped_sequence += 1
            return False
        valid = arrival
        if stamp is not None:
            stamp = float(stamp)
            age = arrival - stamp
            if not math.isfinite(stamp) or age > self.max_stamp_age_s:
                self.stamp_stale += 1
            elif age < -self.future_tolerance_s:
                self.stamp_future += 1
            else:
                valid = stamp
                self.max_stamp_age = max(self.max_stamp_age, age)
        entry = (valid + self.delay_s,) + values
        self._check_jump(entry)
        # a setpoint newer (by sequence) than pending ones valid later than it supersedes them:
        # they could never be the newest valid setpoint (keeps the queue ordered in time)
        pending = self._pending
        while pending and pending[-1][0] >= entry[0]:
            pending.pop()
        pending.append(entry)
        self._newest = entry
        self.last_arrival = arrival
        self.setpoints += 1
        self.faulted = False
        return True

    def _check_jump(self, entry):
        previous = self._newest
        if previous is None:
            return
        s = entry[0] - previous[0]
        if s < 0.0:
            return
        _, x, v, a = previous
        jump = abs(entry[1] - (x + v * s + 0.5 * a * s * s))
        if jump > self.max_setpoint_jump:
            self.max_setpoint_jump = jump
        if jump > self.jump_tolerance:
            self.setpoint_jumps += 1

    def counters(self):
        """The drive's setpoint accounting (for diagnostics)."""
        return {'setpoints': self.setpoints, 'dropped_sequence': self.dropped_sequence,
                'stamp_future': self.stamp_future, 'stamp_stale': self.stamp_stale,
                'max_stamp_age_ms': self.max_stamp_age * 1e3,
                'setpoint_jumps': self.setpoint_jumps,
                'max_setpoint_jump_mm': self.max_setpoint_jump * 1e3,
                'brake_events': self.brake_events, 'limit_steps': self.limit_steps,
                'faulted': self.faulted}

    # --- stepping -------------------------------------------------------------------------------
    def _transition(self, dt):
        """Exact transition over dt of the three filters driven by the held-acceleration
        setpoint trajectory: state [x_f, v_f, a_f, x_in, v_in, a_in]. Returns the non-zero
        entries of the filter rows as floats (the step runs at 1 kHz: no small-array numpy)."""
        key = round(dt, 15)
        phi = self._phi.get(key)
        if phi is None:
            a = np.zeros((6, 6))
            for i in range(3):
                a[i, i] = -1.0 / self.tau
                a[i, i + 3] = 1.0 / self.tau
            a[3, 4] = 1.0
            a[4, 5] = 1.0
            m = expm(a * dt)
            phi = tuple(tuple(float(v) for v in m[i, i:]) for i in range(3))
            if len(self._phi) > 16:
                self._phi.clear()
            self._phi[key] = phi
        return phi

    def _setpoint_at(self, t):
        while self._pending and self._pending[0][0] <= t + _EPS_T:
            self._active = self._pending.popleft()
        t0, x, v, a = self._active
        s = t - t0 if t > t0 else 0.0
        return (x + v * s + 0.5 * a * s * s, v + a * s, a)

    def step(self, dt):
        """Advance the drive by dt; returns (x, v, a) of the platform, a held over the step."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise DriveError(f'dt must be positive and finite, got {dt!r}')
        t = self.time
        x_f, v_f, a_f = self.reference
        if (self.last_arrival is not None
                and t - self.last_arrival > self.brake_timeout_s + _EPS_T and not self.faulted):
            self.faulted = True
            self.brake_events += 1
        if self.faulted:
            ref_new = self._brake_reference(dt)
        else:
            x_in, v_in, a_in = self._setpoint_at(t)
            ((p00, _, _, p03, p04, p05), (p11, _, _, p14, p15),
             (p22, _, _, p25)) = self._transition(dt)
            ref_new = (p00 * x_f + p03 * x_in + p04 * v_in + p05 * a_in,
                       p11 * v_f + p14 * v_in + p15 * a_in,
                       p22 * a_f + p25 * a_in)
        self.reference = ref_new
        a_ff = (ref_new[1] - v_f) / dt
        w = self.w_track
        error = x_f - self.position
        v_corr = min(0.5 * w * abs(error), math.sqrt(self.limits.acceleration * abs(error)))
        a_cmd = a_ff + 2.0 * w * (v_f + math.copysign(v_corr, error) - self.velocity)
        self._move(a_cmd, dt)
        self.time = t + dt
        return self.position, self.velocity, self.acceleration

    def _brake_reference(self, dt):
        """Reference braked to rest at the full acceleration, then held."""
        x, v, _ = self.reference
        amax = self.limits.acceleration
        a = -math.copysign(min(amax, abs(v) / dt), v) if v != 0.0 else 0.0
        return (x + v * dt + 0.5 * a * dt * dt, v + a * dt, a)

    def _move(self, a_cmd, dt):
        lim = self.limits
        limited = False
        x, v = self.position, self.velocity
        a = a_cmd
        if abs(a) > lim.acceleration:
            a = math.copysign(lim.acceleration, a)
            limited = True
        v_new = v + a * dt
        if abs(v_new) > lim.velocity:
            a = (math.copysign(lim.velocity, v_new) - v) / dt
            a = max(-lim.acceleration, min(lim.acceleration, a))
            limited = True
            v_new = v + a * dt
        # braking guard: stop before the end of travel at the full acceleration
        if v_new != 0.0:
            direction = math.copysign(1.0, v_new)
            remaining = lim.stroke - direction * (x + v * dt + 0.5 * a * dt * dt)
            if (v_new * v_new / (2.0 * lim.acceleration) >= remaining
                    and direction * a > -lim.acceleration):
                a = -direction * lim.acceleration
                limited = True
                v_new = v + a * dt
        x_new = x + v * dt + 0.5 * a * dt * dt
        if abs(x_new) > lim.stroke:        # hard stop, the last resort
            x_new = math.copysign(lim.stroke, x_new)
            a = (0.0 - v) / dt
            v_new = 0.0
            limited = True
        self.position, self.velocity, self.acceleration = x_new, v_new, a
        self.limited = limited
        if limited:
            self.limit_steps += 1
