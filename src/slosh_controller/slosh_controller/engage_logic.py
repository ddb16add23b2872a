"""The paper's timing logic: engage the controller when the slosh force passes an extremum
(a maximum of |F|), which minimises the stroke; or at once (no rclpy).

The force is smoothed and differentiated with a causal Savitzky-Golay filter (least-squares
quadratic over the last ``window_s``, evaluated at the newest sample; scipy's coefficients).
With r = sign(F_smooth) * dF/dt the rate of change of |F|:
- armed, the logic waits until |F| has been seen *rising* (r > ``rise_threshold``, a noise
  hysteresis in N/s) with |F| above ``min_force``;
- then it triggers at the sample nearest to the maximum: the first sample where r <= 0, or
  where the vertex of the fitted parabola is less than half a sample ahead.
A zero crossing of F restarts the rise detection. Arming after a maximum waits for the next one
(at most half a slosh period). ``timeout_s`` > 0: engage anyway after that long (reason says so).
"""
from collections import deque
import math

import numpy as np
from scipy.signal import savgol_coeffs

IDLE = 'idle'
ARMED = 'armed'
MODE_IMMEDIATE = 'immediate'
MODE_AT_MAXIMUM = 'at_maximum'


class EngageLogicError(ValueError):
    pass


class EngageLogic:
    def __init__(self, dt, window_s=0.1, min_force=0.0, rise_threshold=0.0, timeout_s=0.0):
        if not (math.isfinite(dt) and dt > 0):
            raise EngageLogicError(f'dt must be positive, got {dt!r}')
        n = max(3, int(round(window_s / dt)) + 1)
        if not (math.isfinite(window_s) and window_s > 0):
            raise EngageLogicError(f'window_s must be positive, got {window_s!r}')
        for name, v in (('min_force', min_force), ('rise_threshold', rise_threshold),
                        ('timeout_s', timeout_s)):
            if not (math.isfinite(v) and v >= 0):
                raise EngageLogicError(f'{name} must be >= 0 and finite, got {v!r}')
        self.dt = float(dt)
        self.window = n
        self.min_force = float(min_force)
        self.rise_threshold = float(rise_threshold)
        self.timeout_s = float(timeout_s)
        # coefficients for samples ordered oldest..newest, evaluated at the newest
        self._c_value = savgol_coeffs(n, 2, deriv=0, pos=n - 1, use='dot')
        self._c_slope = savgol_coeffs(n, 2, deriv=1, delta=self.dt, pos=n - 1, use='dot')
        self._c_curv = savgol_coeffs(n, 2, deriv=2, delta=self.dt, pos=n - 1, use='dot')
        self._buf = deque(maxlen=n)
        self.state = IDLE
        self.mode = None
        self.reason = ''
        self.value = 0.0         # smoothed F at the newest sample
        self.slope = 0.0         # dF/dt at the newest sample
        self.curvature = 0.0     # d2F/dt2 of the fitted parabola
        self._rising = False
        self._sign = 0.0
        self._armed_time = 0.0

    @property
    def ready(self):
        """Enough samples for the filter."""
        return len(self._buf) == self.window

    def arm(self, mode=MODE_AT_MAXIMUM):
        if mode not in (MODE_IMMEDIATE, MODE_AT_MAXIMUM):
            raise EngageLogicError(f'mode must be {MODE_IMMEDIATE!r} or {MODE_AT_MAXIMUM!r}, '
                                   f'got {mode!r}')
        self.state = ARMED
        self.mode = mode
        self.reason = ''
        self._rising = False
        self._armed_time = 0.0

    def cancel(self):
        self.state = IDLE
        self.mode = None

    def clear(self):
        """Forget the force history (after a gap in the data)."""
        self._buf.clear()
        self._rising = False

    def update(self, force, valid=True):
        """Feed one estimate (every sample, armed or not). True: engage now (the logic disarms)."""
        good = bool(valid) and _finite(force)
        if good:
            self._buf.append(float(force))
            if self.ready:
                w = np.fromiter(self._buf, float, self.window)
                self.value = float(self._c_value @ w)
                self.slope = float(self._c_slope @ w)
                self.curvature = float(self._c_curv @ w)
        if self.state != ARMED:
            return False
        if self.mode == MODE_IMMEDIATE:
            return self._fire('immediate')
        self._armed_time += self.dt
        if self.timeout_s > 0 and self._armed_time >= self.timeout_s - 1e-12:
            return self._fire(f'timeout after {self.timeout_s:g} s without a force maximum')
        if not (good and self.ready):
            return False
        sign = math.copysign(1.0, self.value) if self.value != 0 else 0.0
        if sign != self._sign:
            self._sign = sign
            self._rising = False
        rate = sign * self.slope                  # d|F|/dt
        curv = sign * self.curvature              # d2|F|/dt2, < 0 near a maximum
        big = abs(self.value) >= self.min_force
        # time until the fitted parabola's vertex; the sample nearest to it fires
        to_vertex = rate / -curv if curv < 0 else math.inf
        if self._rising and big and (rate <= 0.0 or to_vertex <= 0.5 * self.dt):
            return self._fire(f'force maximum {self.value:.6g} N')
        if rate > self.rise_threshold and big:
            self._rising = True
        return False

    def _fire(self, reason):
        self.reason = reason
        self.state = IDLE
        self.mode = None
        return True


def _finite(x):
    try:
        return math.isfinite(x)
    except TypeError:
        return False
