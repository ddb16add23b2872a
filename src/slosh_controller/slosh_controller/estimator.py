"""Slosh force estimator: the paper's feed-forward switching (no rclpy).

The measured x force (platform on tank) is ``F_s = m_r xh'' - F_slosh`` (docs/architecture.md).
The applied acceleration command (the bridge's setpoint) goes through a model of the actuation
chain (pure delay + first-order drive low-pass, optionally the sensor's first-order low-pass),
times the rigid mass m_r; the measurement is subtracted:

    slosh_force = m_r * a_model - F_s

The chain is integrated exactly for a command that is held constant over each sample interval
(zero-order hold), with any delay, whole or fractional number of samples: over one step the
delayed input is the older held command for ``f dt`` and the newer one for ``(1 - f) dt``,
where ``delay = (D + f) dt``; each piece uses the ZOH discretisation of the chain for its length.

``InputChecks`` judges each wrench and setpoint before it reaches the estimate (gap, frame,
finiteness, range, age, frozen sensor, fresh setpoint, plausibility); ``PARAMETERS`` is the
estimator node's parameter table.
"""
from collections import deque, namedtuple
import math

import numpy as np
from scipy.signal import cont2discrete

from slosh_common import topics
from slosh_common.params import CASE, CONTROL_RATE, ParamSpec, table

MAX_STEPS = 1000          # most periods one call advances the model (a longer gap: a restart)
MAX_GAP_STEPS = 20        # periods the model is stepped across a gap in the wrench stream
Estimate = namedtuple('Estimate',
                      'measured_force rigid_force slosh_force modelled_acceleration valid')
WrenchVerdict = namedtuple('WrenchVerdict', 'steps reasons finite')


class EstimatorError(ValueError):
    pass


class ActuationModel:
    """delay -> 1/(s/wd + 1) [-> 1/(s/ws + 1)], stepped at dt with a held input."""

    def __init__(self, dt, drive_bandwidth_hz, delay_s, sensor_bandwidth_hz=0.0):
        for name, v in (('dt', dt), ('drive_bandwidth_hz', drive_bandwidth_hz)):
            if not (math.isfinite(v) and v > 0):
                raise EstimatorError(f'{name} must be positive and finite, got {v!r}')
        for name, v in (('delay_s', delay_s), ('sensor_bandwidth_hz', sensor_bandwidth_hz)):
            if not (math.isfinite(v) and v >= 0):
                raise EstimatorError(f'{name} must be >= 0 and finite, got {v!r}')
        self.dt = float(dt)
        self.delay_s = float(delay_s)
        wd = 2 * math.pi * drive_bandwidth_hz
        if sensor_bandwidth_hz > 0:
            ws = 2 * math.pi * sensor_bandwidth_hz
            a = np.array([[-wd, 0.0], [ws, -ws]])
            b = np.array([[wd], [0.0]])
            c = np.array([[0.0, 1.0]])
        else:
            a, b, c = np.array([[-wd]]), np.array([[wd]]), np.array([[1.0]])
        self._c = c
        whole = math.floor(self.delay_s / self.dt + 1e-9)
        frac = self.delay_s / self.dt - whole
        if frac < 1e-9:
            frac = 0.0
        self.delay_samples = whole
        self.delay_fraction = frac
        self._pieces = []   # (Ad, Bd, lag): advance by this piece with the input `lag` steps old
        if frac > 0:
            self._pieces.append(_zoh(a, b, c, frac * self.dt) + (whole + 1,))
        self._pieces.append(_zoh(a, b, c, (1 - frac) * self.dt) + (whole,))
        self._history = deque(maxlen=whole + 2)
        self.reset()

    def reset(self, acceleration=0.0):
        """At rest (or in steady state with a constant ``acceleration``)."""
        n = self._c.shape[1]
        self.x = np.full((n, 1), float(acceleration))
        self._history.clear()
        self._history.extend([float(acceleration)] * self._history.maxlen)

    def step(self, applied_acceleration):
        """``applied_acceleration`` was held over the last interval; returns the modelled
        acceleration at its end."""
        self._history.append(float(applied_acceleration))
        for ad, bd, lag in self._pieces:
            self.x = ad @ self.x + bd * self._history[-1 - lag]
        return float((self._c @ self.x)[0, 0])

    @property
    def output(self):
        return float((self._c @ self.x)[0, 0])


class SloshEstimator:
    """``acceleration_limit`` (m/s^2) and ``force_limit`` (N): inputs beyond them are bad input
    (like NaN), so every number of an estimate stays finite whatever comes in."""

    def __init__(self, m_r, dt, drive_bandwidth_hz, delay_s, sensor_bandwidth_hz=0.0,
                 acceleration_limit=1.0e3, force_limit=1.0e9):
        if not (math.isfinite(m_r) and 0 < m_r < 1.0e12):
            raise EstimatorError(f'm_r must be positive and finite, got {m_r!r}')
        for name, v in (('acceleration_limit', acceleration_limit), ('force_limit', force_limit)):
            if not (math.isfinite(v) and 0 < v < 1.0e200):
                raise EstimatorError(f'{name} must be positive and finite, got {v!r}')
        self.acceleration_limit = float(acceleration_limit)
        self.force_limit = float(force_limit)
        self.m_r = float(m_r)
        self.model = ActuationModel(dt, drive_bandwidth_hz, delay_s, sensor_bandwidth_hz)
        self._a_last = 0.0
        self.invalid_count = 0

    @classmethod
    def from_case(cls, case, dt, m_r=None, drive_bandwidth_hz=None, delay_s=None,
                  sensor_bandwidth_hz=0.0):
        """Nominal chain of a PlantCase (``case.rig``); each value can be overridden."""
        return cls(case.m_r if m_r is None else m_r, dt,
                   (case.rig.drive_bandwidth_hz if drive_bandwidth_hz is None
                    else drive_bandwidth_hz),
                   case.rig.drive_delay_s if delay_s is None else delay_s, sensor_bandwidth_hz)

    @property
    def dt(self):
        return self.model.dt

    def reset(self):
        self.model.reset()
        self._a_last = 0.0

    def step(self, measured_force, applied_acceleration, valid=True, steps=1):
        """One control period (``steps`` > 1: that many periods elapsed, e.g. lost samples; the
        held command is applied for each). Returns an ``Estimate``; never NaN: a bad input gives
        valid=False and finite numbers (the model keeps running on the last good command)."""
        a_ok = (_finite(applied_acceleration)
                and abs(applied_acceleration) <= self.acceleration_limit)
        if a_ok:
            self._a_last = float(applied_acceleration)
        for _ in range(max(1, min(int(steps) if _finite(steps) else 1, MAX_STEPS))):
            a_model = self.model.step(self._a_last)
        rigid = self.m_r * a_model
        if not math.isfinite(rigid):          # cannot happen with bounded input; never passes on
            self.model.reset()
            self._a_last, rigid, a_model = 0.0, 0.0, 0.0
            a_ok = False
        f_ok = _finite(measured_force) and abs(measured_force) <= self.force_limit
        ok = bool(valid) and a_ok and f_ok
        self.invalid_count = 0 if ok else self.invalid_count + 1
        if not f_ok:
            return Estimate(0.0, rigid, 0.0, a_model, False)
        f = float(measured_force)
        return Estimate(f, rigid, rigid - f, a_model, ok)


PARAMETERS = table(
    CONTROL_RATE, CASE,
    ParamSpec('m_r', 0.0, "kg, rigid mass of the estimator (0 = the case's m_r)", 0.0, 1.0e5,
              read_only=True),
    ParamSpec('drive_bandwidth_hz', 0.0, 'Hz, drive low-pass of the actuation model '
              '(0 = case.rig.drive_bandwidth_hz)', 0.0, 1000.0, read_only=True),
    ParamSpec('delay_s', -1.0, 's, delay of the actuation model (< 0 = case.rig.drive_delay_s)',
              -1.0, 1.0, read_only=True),
    ParamSpec('sensor_bandwidth_hz', 0.0, 'Hz, first-order low-pass of the force measurement in '
              'the model (0 = none)', 0.0, 1000.0, read_only=True),
    ParamSpec('max_age_s', 0.2, 's, a wrench older than this on arrival (or stamped further in '
              'the future) is stale (0 = no check; needs the rig clock = ROS clock)', 0.0, 10.0),
    ParamSpec('setpoint_timeout_s', 0.1, 's without a setpoint before the applied acceleration '
              'counts as unknown (estimate invalid)', 0.001, 10.0),
    ParamSpec('force_limit', 2.0e4, 'N, |Fx| above this is invalid', 1.0, 1.0e7),
    ParamSpec('slosh_force_limit', 0.0, 'N, |slosh estimate| above this is implausible and '
              'invalid (0 = case k * slosh_displacement_limit)', 0.0, 1.0e7, read_only=True),
    ParamSpec('slosh_displacement_limit', 0.25, 'm, first-mode displacement behind the automatic '
              'slosh_force_limit', 0.001, 10.0, read_only=True),
    ParamSpec('frozen_samples', 10, 'consecutive identical wrenches (all six components) that '
              'mark a frozen sensor (0 = no check)', 0, 100000),
    ParamSpec('wrench_frame_id', topics.LOAD_CELL_FRAME, 'expected frame_id of the wrench '
              '(empty = any)', read_only=True),
    ParamSpec('setpoint_frame_id', topics.HEXAPOD_FRAME, 'expected frame_id of the setpoint '
              '(empty = any)', read_only=True),
    ParamSpec('answer_order', False, 'with use_sim_time (lockstep simulation): hold a wrench '
              'that arrives before the setpoint answering the wrench before it, until that '
              'setpoint or the next wrench (off on the rig: a setpoint that comes later did not '
              'act on the samples)', read_only=True),
    ParamSpec('deadline_s', 0.0, 's after its sample time by which an estimate must be out '
              '(later: a deadline miss, counted; 0 = one period)', 0.0, 1.0, read_only=True),
    ParamSpec('diagnostics_period', 1.0, 's between /diagnostics messages', 0.05, 60.0,
              read_only=True),
)
RUNTIME = tuple(p.name for p in PARAMETERS if not p.read_only)


class InputChecks:
    """The estimator's checks of its inputs, on plain values (times in s, one clock).

    A wrench makes the estimate invalid, each with a reason, when it is
    - after a gap of more than MAX_GAP_STEPS periods in the stream;
    - in another frame than ``wrench_frame`` (empty: any);
    - non-finite (any component) or out of range (|Fx| > ``force_limit``);
    - stale: older than ``max_age`` on arrival, or stamped further than that in the future
      (0: no check);
    - frozen: ``frozen_samples`` consecutive wrenches identical in all six components (a live
      sensor's noise never repeats a block average bit for bit; 0: no check);
    - or no fresh setpoint (none for ``setpoint_timeout``) is known.
    Duplicate or older stamps are dropped. An estimate above ``slosh_limit`` is implausible.
    The thresholds are attributes and may change between calls.
    """

    def __init__(self, dt, force_limit=2.0e4, max_age=0.2, frozen_samples=10,
                 setpoint_timeout=0.1, slosh_limit=math.inf, wrench_frame=topics.LOAD_CELL_FRAME,
                 setpoint_frame=topics.HEXAPOD_FRAME):
        if not (_finite(dt) and dt > 0):
            raise EstimatorError(f'dt must be positive and finite, got {dt!r}')
        self.dt = float(dt)
        self.force_limit = force_limit
        self.max_age = max_age
        self.frozen_samples = frozen_samples
        self.setpoint_timeout = setpoint_timeout
        self.slosh_limit = slosh_limit
        self.wrench_frame = wrench_frame
        self.setpoint_frame = setpoint_frame
        self.last_stamp = None
        self.last_wrench = None
        self.same_count = 0
        self.frozen = False              # the sensor counts as frozen now
        self.setpoint_rx = None          # arrival time of the newest good setpoint
        self.acceleration = 0.0          # its acceleration
        self.counts = dict(wrenches=0, non_finite=0, out_of_range=0, stale=0, future=0,
                           frozen=0, wrong_frame=0, implausible=0, out_of_order=0, gaps=0,
                           no_setpoint=0, setpoints=0, bad_setpoints=0, late_setpoints=0)

    def setpoint(self, acceleration, frame_id, now, stamp=None):
        """An applied setpoint (``stamp``: its time, if known); True if taken (finite, in the
        expected frame). One stamped at or before the newest wrench is counted late: that
        wrench was estimated without it."""
        self.counts['setpoints'] += 1
        if not _finite(acceleration) or (self.setpoint_frame and frame_id != self.setpoint_frame):
            self.counts['bad_setpoints'] += 1
            return False
        if stamp is not None and self.last_stamp is not None and stamp <= self.last_stamp:
            self.counts['late_setpoints'] += 1
        self.acceleration = float(acceleration)
        self.setpoint_rx = now
        return True

    def wrench(self, stamp, frame_id, wrench, now):
        """A wrench (six components, force first) with sample time ``stamp`` arrived at ``now``.
        Returns None for a duplicate or older stamp (drop it), else a ``WrenchVerdict``: the
        periods elapsed since the previous wrench (1..MAX_GAP_STEPS), why it is invalid (empty:
        valid) and whether all six components are finite."""
        c = self.counts
        c['wrenches'] += 1
        wrench = tuple(wrench)
        reasons = []
        steps = 1
        if self.last_stamp is not None:
            if stamp <= self.last_stamp:
                c['out_of_order'] += 1
                return None
            steps = int(round((stamp - self.last_stamp) / self.dt))
            if steps > MAX_GAP_STEPS:
                c['gaps'] += 1
                reasons.append(f'gap of {stamp - self.last_stamp:.3f} s in the wrench stream')
            steps = min(max(steps, 1), MAX_GAP_STEPS)
        if self.wrench_frame and frame_id != self.wrench_frame:
            c['wrong_frame'] += 1
            reasons.append(f'wrench frame {frame_id!r}, expected {self.wrench_frame!r}')
        force = wrench[0]
        finite = all(_finite(v) for v in wrench)
        if not finite:
            c['non_finite'] += 1
            reasons.append('non-finite force')
        elif abs(force) > self.force_limit:
            c['out_of_range'] += 1
            reasons.append(f'|Fx| = {abs(force):.0f} N above {self.force_limit:g} N')
        if self.max_age > 0 and stamp - now > self.max_age:
            c['future'] += 1                # not taken as the stream's newest stamp
            reasons.append(f'wrench stamped {stamp - now:.3f} s in the future')
        else:
            self.last_stamp = stamp
            if self.max_age > 0 and now - stamp > self.max_age:
                c['stale'] += 1
                reasons.append(f'stale wrench: {now - stamp:.3f} s old (max_age_s '
                               f'{self.max_age:g})')
        self.frozen = False
        if self.frozen_samples > 0:
            self.same_count = self.same_count + 1 if wrench == self.last_wrench else 0
            if self.same_count >= self.frozen_samples:
                c['frozen'] += 1
                self.frozen = True
                reasons.append(f'frozen force sensor ({self.same_count + 1} identical wrenches)')
        self.last_wrench = wrench
        if not self.setpoint_fresh(now):
            c['no_setpoint'] += 1
            reasons.append('no fresh setpoint')
        return WrenchVerdict(steps, reasons, finite)

    def setpoint_fresh(self, now):
        return self.setpoint_rx is not None and now - self.setpoint_rx <= self.setpoint_timeout

    def implausible(self, slosh_force):
        """The reason if |slosh_force| is above ``slosh_limit`` ('' otherwise; counted)."""
        if abs(slosh_force) <= self.slosh_limit:
            return ''
        self.counts['implausible'] += 1
        return (f'|slosh force| {abs(slosh_force):.0f} N above {self.slosh_limit:.0f} N '
                '(actuation model and rig disagree?)')


class AnswerOrder:
    """Puts a wrench after the setpoint that causally precedes it, when the graph runs in lockstep.

    In simulated time the rig samples the block ending at ``w`` only after the setpoint answering
    the wrench before it (``source_sample_time`` = that wrench's stamp) reached the rig, and the
    bridge publishes that setpoint before it sends it: the setpoint exists before wrench ``w``
    does. Over UDP two senders' messages still reach the estimator in either order, so a wrench
    may arrive first. ``wrench`` then holds it, and ``setpoint`` releases it when the answer
    comes. Only while the chain answers (the answer to the wrench before the previous one was
    seen) is a wrench held: a graph that is starting, or a rig that runs on without answers,
    loses no time. A wrench whose answer never comes is released by the next wrench (in arrival
    order, so nothing is lost and nothing waits on a clock). Stamps in s, one clock; ``item`` is
    whatever the caller processes (the message).
    """

    def __init__(self, dt):
        if not (_finite(dt) and dt > 0):
            raise EstimatorError(f'dt must be positive and finite, got {dt!r}')
        self.tolerance = 0.5 * float(dt)
        self.answered = -math.inf        # newest source_sample_time seen
        self.previous = None             # stamp of the newest wrench let through or held
        self.before_previous = None      # stamp of the wrench before that
        self.held = None                 # (item, the stamp whose answer it waits for)
        self.counts = dict(held=0, released_by_setpoint=0, released_by_wrench=0)

    def _answered(self, stamp):
        return stamp is None or self.answered >= stamp - self.tolerance

    def setpoint(self, source_sample_time):
        """A setpoint answering the wrench stamped ``source_sample_time`` arrived (process it
        first); returns the held wrench it releases, or None."""
        if _finite(source_sample_time):
            self.answered = max(self.answered, float(source_sample_time))
        if self.held is not None and self._answered(self.held[1]):
            item, self.held = self.held[0], None
            self.counts['released_by_setpoint'] += 1
            return item
        return None

    def wrench(self, item, stamp):
        """A wrench stamped ``stamp`` arrived; returns the wrenches to process now, in order
        (a released older one first, then this one unless it is held)."""
        out = []
        if self.held is not None:
            out.append(self.held[0])
            self.held = None
            self.counts['released_by_wrench'] += 1
        if not _finite(stamp) or (self.previous is not None and stamp <= self.previous):
            out.append(item)                # a duplicate or older one: the checks drop it
            return out
        wait_for = self.previous
        locked = self.before_previous is not None and self._answered(self.before_previous)
        self.before_previous, self.previous = self.previous, stamp
        if locked and not self._answered(wait_for):
            self.held = (item, wait_for)
            self.counts['held'] += 1
        else:
            out.append(item)
        return out


def _zoh(a, b, c, h):
    ad, bd, _, _, _ = cont2discrete((a, b, c, np.zeros((1, 1))), h, method='zoh')
    return np.asarray(ad), np.asarray(bd)


def _finite(x):
    try:
        return math.isfinite(x)
    except TypeError:
        return False
