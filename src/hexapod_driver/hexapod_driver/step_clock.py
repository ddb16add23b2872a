"""The command bridge's time base: shaper step k is valid at the nominal time ``t0 + k dt``.

The shaper integrates with a fixed ``dt``, so its output is a consistent trajectory only on the
grid ``t0 + k dt``; every HXSP datagram and /hexapod/setpoint is stamped with its step's nominal
time (the rig's drive plays a setpoint at its stamp plus its own delay), and the bridge steps as
many times as the wall clock says, not once per message:

- **on a controller command** arriving at ``now``: all steps up to ``ceil((now - t0) / dt)`` are
  run, i.e. the newest step is valid at most one ``dt`` after ``now`` (never more than one step
  ahead) and uses the command that just arrived;
- **by the watchdog** (the bridge's I/O thread): step k is run at its *deadline*
  ``t0 + (k - 1 + watchdog_periods) dt`` if no command ran it before (the controller is late or
  absent), and a late wake-up runs every step whose deadline has passed, back to back;
- **bounded catch-up**: if more than ``max_catch_up`` steps are due at once (a stall of the
  process, e.g. > 100 ms), they are all still run (the shaper's state stays on the grid) but only
  the newest is sent: the others are marked ``send = False`` and counted (``skipped_steps``, one
  ``stall``), since a burst of stale setpoints would only arrive too late at the rig. The rig's
  drive has extrapolated the last setpoint it got (acceleration held), which is what the shaper
  did too, so the newest setpoint continues that trajectory instead of jumping back by v * stall
  (measured in the full graph: re-anchoring the grid after 0.1-0.4 s stalls gave setpoint jumps
  of up to 9.8 mm and drive-limited 6 m/s^2 spikes). Only a stall longer than ``max_silent``
  steps more (default 1 s: the rig has braked by itself long since) re-anchors the grid so that
  the next step is valid ``phase * dt`` after ``now`` (``re_anchors``; the caller stops);
- **phase**: while the shaper is exactly at rest the grid may be re-phased (``rephase``) so that
  controller commands arrive in the middle of their interval (``phase`` = 0.5: the step a command
  triggers is valid half a period after its arrival). A hold-still setpoint is consistent on any
  grid, so this changes nothing the rig sees except the timing; while moving the grid is fixed.

Stamps of successive steps strictly increase (re-anchoring only moves the grid forward); each
call returns every step it ran, ``send`` tells which ones go out. One
clock: the caller passes ``now`` (the bridge uses ROS time = CLOCK_REALTIME, the wire's clock).
Not thread-safe: the bridge calls it under its lock. No rclpy here.
"""
import math
from dataclasses import dataclass

_EPS = 1e-9          # in steps: rounding slack of (now - t0) / dt


@dataclass(frozen=True)
class Step:
    index: int       # k, counts from the anchor (0 = the state the grid was anchored with)
    stamp: float     # s, nominal time t0 + k dt at which the step's setpoint is valid
    late: bool       # run more than one period after its deadline (a deadline miss)
    send: bool = True  # False: run to keep the state on the grid, not sent (stale, after a stall)


class StepClock:
    def __init__(self, dt, watchdog_periods=1.5, max_catch_up=20, phase=0.5, max_silent=None):
        """``max_catch_up``: most steps sent at once; ``max_silent``: most steps run unsent after
        a stall before the grid is re-anchored (default: 1 s worth)."""
        for name, value in (('dt', dt), ('watchdog_periods', watchdog_periods), ('phase', phase)):
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f'step clock {name} must be a finite number, got {value!r}')
        if dt <= 0:
            raise ValueError(f'step clock dt must be > 0, got {dt!r}')
        if watchdog_periods < 1.0:
            raise ValueError(f'watchdog_periods must be >= 1 (a step is never run by the watchdog '
                             f'before its own nominal time minus one period), '
                             f'got {watchdog_periods!r}')
        if not 0.0 < phase < 1.0:
            raise ValueError(f'phase must be in (0, 1), got {phase!r}')
        if int(max_catch_up) != max_catch_up or max_catch_up < 1:
            raise ValueError(f'max_catch_up must be an integer >= 1, got {max_catch_up!r}')
        if max_silent is None:
            max_silent = math.ceil(1.0 / dt - 1e-9)
        if int(max_silent) != max_silent or max_silent < 0:
            raise ValueError(f'max_silent must be an integer >= 0, got {max_silent!r}')
        self.max_silent = int(max_silent)
        self.dt = float(dt)
        self.watchdog_periods = float(watchdog_periods)
        self.max_catch_up = int(max_catch_up)
        self.phase = float(phase)
        self.t0 = None           # s, time of step 0 of the present anchor
        self.k = 0               # index of the last step run
        self.last_stamp = None   # s, stamp of the last step run
        self.steps = 0
        self.command_steps = 0   # steps run on a command arrival
        self.watchdog_steps = 0  # steps run by the watchdog (no command in time)
        self.catch_up_steps = 0  # steps run in a batch beyond the first of a call
        self.late_steps = 0      # steps run more than one period after their deadline
        self.stalls = 0          # times more than max_catch_up steps were due at once
        self.skipped_steps = 0   # steps run but not sent (stale) after those stalls
        self.re_anchors = 0      # stalls beyond max_catch_up + max_silent: grid re-anchored
        self.gap_steps = 0       # steps of the grid jumped over by those re-anchors
        self.rephases = 0        # grid phase moved while at rest
        self.max_late = 0.0      # s, largest now - deadline of a step run

    # ---- the grid -------------------------------------------------------------------------
    @property
    def anchored(self):
        return self.t0 is not None

    def anchor(self, now):
        """Put the grid so that the next step (k + 1) is valid ``phase * dt`` after ``now``."""
        self.t0 = float(now) + self.phase * self.dt - (self.k + 1) * self.dt

    def stamp(self, k):
        return self.t0 + k * self.dt

    def deadline(self):
        """Time by which the watchdog runs the next step; None before the grid is anchored."""
        if self.t0 is None:
            return None
        return self.t0 + (self.k + self.watchdog_periods) * self.dt      # of step k + 1

    def rephase(self, now):
        """At rest only (the caller checks): re-anchor so that a command arriving at ``now`` is in
        the middle of its interval, if it is off by more than a quarter period and the stamps
        stay increasing (by at least half a period). Returns True if the grid moved."""
        if self.t0 is None:
            self.anchor(now)
            return True
        frac = ((now - self.t0) / self.dt) % 1.0          # 0 = on a grid point
        want = 1.0 - self.phase                           # where a command should arrive
        off = abs(frac - want)
        if min(off, 1.0 - off) <= 0.25:
            return False
        new_stamp = now + self.phase * self.dt
        if self.last_stamp is not None and new_stamp < self.last_stamp + 0.5 * self.dt:
            return False
        self.anchor(now)
        self.rephases += 1
        return True

    # ---- what is due ----------------------------------------------------------------------
    def on_command(self, now):
        """Steps to run because a command arrived at ``now``: up to ceil((now - t0) / dt)."""
        if self.t0 is None:
            self.anchor(now)
        target = math.ceil((now - self.t0) / self.dt - _EPS)
        return self._take(target, now, command=True)

    def on_watchdog(self, now):
        """Steps whose deadline t0 + (k - 1 + watchdog_periods) dt has passed at ``now``."""
        if self.t0 is None:
            self.anchor(now)
        target = math.floor((now - self.t0) / self.dt - self.watchdog_periods + 1.0 + _EPS)
        return self._take(target, now, command=False)

    def _take(self, target, now, command):
        n = target - self.k
        if n <= 0:
            return []
        first_sent = self.k + 1
        if n > self.max_catch_up + self.max_silent:
            self.stalls += 1
            self.re_anchors += 1
            self.gap_steps += n - 1
            self.anchor(now)
            target = first_sent = self.k + 1
            if self.last_stamp is not None and self.stamp(target) <= self.last_stamp:
                self.t0 = self.last_stamp + self.dt - target * self.dt      # (clock stepped back)
        elif n > self.max_catch_up:
            self.stalls += 1
            self.skipped_steps += n - 1
            first_sent = target
        out = []
        for k in range(self.k + 1, target + 1):
            deadline = self.t0 + (k - 1 + self.watchdog_periods) * self.dt
            late = now - deadline
            if late > self.max_late:
                self.max_late = late
            is_late = late > self.dt
            if is_late:
                self.late_steps += 1
            out.append(Step(k, self.stamp(k), is_late, k >= first_sent))
        self.k = target
        self.last_stamp = out[-1].stamp
        self.steps += len(out)
        self.catch_up_steps += len(out) - 1
        if command:
            self.command_steps += len(out)
        else:
            self.watchdog_steps += len(out)
        return out

    @property
    def deadline_misses(self):
        """Steps that did not go out in time: sent late (or not at all, after a stall: those are
        late too), or jumped over by a re-anchor."""
        return self.late_steps + self.gap_steps

    def counters(self):
        return dict(clock_steps=self.steps, command_steps=self.command_steps,
                    watchdog_steps=self.watchdog_steps, catch_up_steps=self.catch_up_steps,
                    late_steps=self.late_steps, stalls=self.stalls,
                    skipped_steps=self.skipped_steps,
                    re_anchors=self.re_anchors, gap_steps=self.gap_steps,
                    deadline_misses=self.deadline_misses, rephases=self.rephases,
                    max_late_s=self.max_late)
