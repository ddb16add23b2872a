"""Sample-by-sample filters for the drivers: first-order low-pass, pure delay, box-car block
average.

Each works on scalars or on numpy vectors (e.g. the six cell forces of a sample). No rclpy here.
scipy.signal is imported only where it is used (Tustin design, batch filtering): it costs about
2 s of start-up on a loaded machine, and the drivers' hot paths do not need it.
"""
import collections
import math

import numpy as np


class FirstOrderLowPass:
    """Discrete first-order low-pass ``1 / (tau s + 1)`` at sample period ``dt``.

    method='exact' (default): the input sample is held over the interval that ends at it, which
    gives the exact sampled response ``y_k = a y_(k-1) + (1 - a) u_k`` with ``a = exp(-dt/tau)``; a
    unit step that starts with sample 0 gives ``y_k = 1 - exp(-(k + 1) dt / tau)`` (no added delay).
    method='bilinear': Tustin discretisation of the same transfer function (scipy.signal).

    ``initial``: output at rest before the first sample (the filter starts in steady state at it);
    ``None`` = start at the first sample's value (no start-up transient).
    """

    def __init__(self, dt, tau=None, cutoff_hz=None, method='exact', initial=None):
        if (tau is None) == (cutoff_hz is None):
            raise ValueError('give exactly one of tau (s) and cutoff_hz (Hz)')
        if tau is None:
            if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
                raise ValueError(f'cutoff_hz must be finite and > 0, got {cutoff_hz!r}')
            tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        if not (math.isfinite(tau) and tau > 0):
            raise ValueError(f'tau must be finite and > 0, got {tau!r}')
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        self.dt, self.tau, self.method = float(dt), float(tau), method
        if method == 'exact':
            pole = math.exp(-dt / tau)
            self.b = np.array([1.0 - pole, 0.0])
            self.a = np.array([1.0, -pole])
        elif method == 'bilinear':
            import scipy.signal
            num, den, _ = scipy.signal.cont2discrete(([1.0], [tau, 1.0]), dt, method='bilinear')
            self.b = np.asarray(num, dtype=float).ravel()
            self.a = np.asarray(den, dtype=float).ravel()
            self.b, self.a = self.b / self.a[0], self.a / self.a[0]
        else:
            raise ValueError(f"method must be 'exact' or 'bilinear', got {method!r}")
        self._initial = initial
        self.reset(initial)

    @property
    def pole(self):
        return -self.a[1]

    def reset(self, value=None):
        """Rest at ``value`` (None: at the next sample's value)."""
        self._u = self._y = None if value is None else np.asarray(value, dtype=float).copy()

    def step(self, u):
        """Filter one sample (scalar or array); returns the output (same shape)."""
        u = np.asarray(u, dtype=float)
        if self._y is None:
            self._u, self._y = u.copy(), u.copy()
        y = self.b[0] * u + self.b[1] * self._u - self.a[1] * self._y
        self._u, self._y = u.copy(), y
        return y if y.ndim else float(y)

    def process(self, samples):
        """Filter a sequence of samples along axis 0 (scipy.signal.lfilter), keeping the state."""
        samples = np.asarray(samples, dtype=float)
        if samples.shape[0] == 0:
            return samples.copy()
        if self._y is None:
            self._u, self._y = samples[0].copy(), samples[0].copy()
        # Direct form II transposed state for a first-order section: z = b1 u_prev - a1 y_prev
        zi = (self.b[1] * self._u - self.a[1] * self._y)[None, ...]
        import scipy.signal
        out, _ = scipy.signal.lfilter(self.b, self.a, samples, axis=0, zi=zi)
        self._u, self._y = samples[-1].copy(), out[-1].copy()
        return out


class DelayLine:
    """Pure delay of ``n`` samples: ``push(u_k)`` returns ``u_(k-n)`` (``initial`` before that)."""

    def __init__(self, n, initial=0.0):
        n = int(n)
        if n < 0:
            raise ValueError(f'delay must be >= 0 samples, got {n}')
        self.n = n
        self._initial = initial
        self.reset(initial)

    def reset(self, value=None):
        value = self._initial if value is None else value
        self._buffer = collections.deque([value] * self.n, maxlen=self.n + 1)

    def push(self, u):
        if self.n == 0:
            return u
        self._buffer.append(u)
        return self._buffer.popleft()


class BlockAverager:
    """Box-car average over consecutive blocks of ``n`` samples (anti-alias before decimation).

    ``push(u)`` returns the mean of the block when ``u`` completes it, else ``None``.
    """

    def __init__(self, n):
        n = int(n)
        if n < 1:
            raise ValueError(f'block length must be >= 1, got {n}')
        self.n = n
        self.reset()

    def reset(self):
        self._sum = None
        self.count = 0

    def push(self, u):
        if self._sum is None:
            self._sum = np.array(u, dtype=float)
        else:
            self._sum += u
        self.count += 1
        if self.count < self.n:
            return None
        mean = self._sum / self.n
        self.reset()
        return mean if mean.ndim else float(mean)
