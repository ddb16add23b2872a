"""The experiment's timeline from the excitation start on, as a function of time alone (no rclpy).

The sequencer node asks ``due(now)`` on every timer call and carries out what it returns. Every
action belongs to a slot of a fixed grid (``t0 + j / rate_hz``) and carries the slot's time, not
the time the timer happened to fire: a timer that fires late (a busy host, a simulated clock
that jumped) catches up with the same actions and the same stamps, so the commands the bridge
sees do not depend on the host.

- excitation: one command per slot, ``a(t - t0)`` of the scenario's excitation;
- from the end of the excitation on, a zero command per slot until ``done`` (the excitation
  source stays alive, so the bridge, and in simulated time the rig, can tell a silent sequencer
  from one that has nothing to add);
- the engage request goes out ``engage_lead_s`` ahead of the engage instant with
  ``not_before`` = that instant: the controller arms at its first estimate stamped at or after
  it, so the engage instant does not depend on how long the request took;
- ``done`` at the first slot at or after ``engaged_since + control`` (``engaged(since)``, from
  the controller's status), or a failure when the controller has not engaged
  ``engage_timeout_s`` after the engage instant;
- after ``done``, zero commands for ``end_hold_s`` more, then ``end``: the graph (in simulated
  time, the rig's clock with it) runs on past the end of the run, so that every node's periodic
  counters report once after it; without the hold the clock stops at ``done`` and the counters
  of the run's last report period are never seen.
"""
from dataclasses import dataclass, field
import math

_SLOT_TOLERANCE = 1e-9   # s: a time this close to a slot is on it


class ScheduleError(ValueError):
    pass


@dataclass
class Action:
    kind: str                 # 'event', 'command', 'engage', 'disengage', 'fail', 'end'
    t: float                  # s, the slot's time (the stamp of what goes out)
    phase: str = ''           # event: the phase entered
    detail: dict = field(default_factory=dict)
    acceleration: float = 0.0   # command: m/s^2
    not_before: float = 0.0     # engage: s
    mode: str = ''              # engage: 'at_force_maximum' or 'immediate'


class ExperimentSchedule:
    def __init__(self, scenario, rate_hz, t0, engage_lead_s=0.5, engage_timeout_s=5.0,
                 end_hold_s=0.0):
        for name, v in (('rate_hz', rate_hz), ('t0', t0), ('engage_lead_s', engage_lead_s),
                        ('engage_timeout_s', engage_timeout_s), ('end_hold_s', end_hold_s)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ScheduleError(f'{name} must be a finite number >= 0, got {v!r}')
        if rate_hz <= 0:
            raise ScheduleError(f'rate_hz must be positive, got {rate_hz!r}')
        self.scenario = scenario
        self.rate = float(rate_hz)
        self.t0 = float(t0)
        ex = scenario.excitation
        self.j_free = self._slot_at_or_after(ex.duration)
        self.t_engage = self.slot_time(self.j_free) + scenario.free_motion
        self.j_request = self._slot_at_or_after(self.t_engage - self.t0 - engage_lead_s)
        self.j_request = max(self.j_request, self.j_free)
        self.j_engage_deadline = self._slot_at_or_after(
            self.t_engage - self.t0 + engage_timeout_s)
        self.engage_timeout_s = engage_timeout_s
        self.hold_slots = self._slot_at_or_after(end_hold_s)
        self.j_done = None        # known once the controller reports its engage instant
        self.engaged_since = None
        self.next_slot = 0
        self.finished = False

    def slot_time(self, j):
        return self.t0 + j / self.rate

    def _slot_at_or_after(self, elapsed):
        return max(0, int(math.ceil(elapsed * self.rate - _SLOT_TOLERANCE * self.rate)))

    def engaged(self, since):
        """The controller reports it engaged at sample time ``since``; returns the 'control'
        event (or None if already known)."""
        if self.engaged_since is not None:
            return None
        if not math.isfinite(since):
            raise ScheduleError(f'engaged_since must be finite, got {since!r}')
        self.engaged_since = float(since)
        self.j_done = max(self._slot_at_or_after(since + self.scenario.control - self.t0),
                          self.next_slot)
        return Action('event', self.slot_time(max(self.next_slot - 1, 0)), 'control',
                      dict(engaged_since=self.engaged_since, duration=self.scenario.control))

    def due(self, now):
        """The actions of every slot up to ``now`` not yet carried out, in order."""
        out = []
        while not self.finished and self.slot_time(self.next_slot) <= now + _SLOT_TOLERANCE:
            out.extend(self._slot(self.next_slot))
            self.next_slot += 1
        return out

    def _slot(self, j):
        t, sc = self.slot_time(j), self.scenario
        ex = sc.excitation
        actions = []
        if j == 0:
            actions.append(Action('event', t, 'excitation', dict(
                scenario=sc.name, kind=ex.kind, duration=ex.duration, amplitude=ex.amplitude,
                omega=ex.omega)))
        if j < self.j_free:
            actions.append(Action('command', t, acceleration=float(ex.acceleration(t - self.t0))))
            return actions
        if j == self.j_free:
            actions.append(Action('event', t, 'free_motion', dict(duration=sc.free_motion)))
        if j == self.j_request:
            mode = sc.engage_mode
            actions.append(Action('engage', t, not_before=self.t_engage, mode=mode))
            actions.append(Action('event', t, 'engage_requested',
                                  dict(mode=mode, not_before=self.t_engage)))
        if self.j_done is not None and j >= self.j_done:
            actions.append(Action('command', t, acceleration=0.0))
            if j == self.j_done:
                actions.append(Action('disengage', t))
                actions.append(Action('event', t, 'done'))
            if j >= self.j_done + self.hold_slots:
                actions.append(Action('end', t))
                self.finished = True
            return actions
        actions.append(Action('command', t, acceleration=0.0))
        if self.engaged_since is None and j >= self.j_engage_deadline:
            actions.append(Action('fail', t, detail=dict(reason=(
                f'controller did not engage within {self.engage_timeout_s:g} s of the engage '
                f'instant t={self.t_engage:.3f} s'))))
            self.finished = True
        return actions
