"""The lockstep handshake of the rig simulator in simulated time. No rclpy, no sockets, no clock
of its own: the rig server feeds it the tick it is at, the answers it receives and the wall time.

The loop the graph closes: the force-sensor driver averages blocks of ``period_ticks`` load-cell
samples (aligned on the LCEL sequence number: a block ends with the sample of sequence
``k * period_ticks - 1``, i.e. at rig tick ``k * period_ticks``) and its wrench carries the sample
time of the block's last sample; estimator and controller pass that stamp on, and the command
bridge's setpoint that consumed the controller's command carries it as ``source_sample_time``.
That setpoint *answers* the block. The simulator advances one control period (``period_ticks``
ticks) only when the block before it has been answered:

- ``due(tick)``: may tick ``tick + 1`` run? Always while unlocked (before the first answer, and
  after a time-out: the simulator then runs on the wall clock, see below); locked, only while
  ``tick`` is before the awaited block end.
- ``answer(block_tick)``: a setpoint arrived carrying the sample time of the block that ended at
  rig tick ``block_tick``. The awaited block: accepted, the next block is awaited. An older block
  (``stale``) or one answered already (``duplicate``) is ignored and counted; a block the
  simulator has not reached (``future``, a foreign clock) too. Unlocked, any new block end locks.
- ``waiting(wall)`` / ``timed_out(wall)``: the wall-clock time-out of a wait. A time-out is
  counted (``timeouts``, ``longest_wait_s``) and unlocks: the simulator moves on paced by the wall
  clock, never silently (the counters are in the run's metrics and make it invalid), and locks
  again at the next answer.

Paced sources (``window_ticks`` > 0): commands that do not travel with the answer (the stroke
loop's, computed from setpoints; the sequencer's excitation, from its timer) act at the bridge
a fixed lag after their stamps. Their senders are not in the answer's chain and can fall behind
on a busy host. ``source(name, stamp_tick)`` reports a source's newest stamp (the rig sees the
same command topic); once seen, a source is *paced*: locked, the block ending at ``e`` runs only
when every paced source has reached ``e - window_ticks``. The window is less than the bridge's
lag, so a command the rig has seen reaches the bridge before the step that uses it. A paced
source silent for the wall-clock time-out is dropped (counted, with its tick: ``source_timeouts``;
a sequencer that ended its run goes this way) and re-admitted by its next command.

Waived blocks (``waive(block_tick)``): the bench's fault injector, when it drops a block's
wrench on its way to the estimator, says so; nothing will answer that block, so the notice
stands in for its answer (counted, ``waived``) and the simulator goes on without a time-out.
Until a setpoint answers a later block, ``clock_limit`` holds the /clock the node publishes at
the newest answered block end plus one period: a later clock would reach the bridge's
deadline for the waived block's step, and whether the bridge then ran that step on its own or
with the next block's command would depend on which came first. Paced sources that stamp from
that clock are expected only as far as it (``lagging``).

The simulated clock is the tick count: it never runs backwards (``clock`` is monotonic by
construction, ``tick`` only increases).
"""
import math


class Lockstep:
    def __init__(self, period_ticks, timeout_s=1.0, window_ticks=0):
        if int(period_ticks) != period_ticks or period_ticks < 1:
            raise ValueError(f'period_ticks must be an integer >= 1, got {period_ticks!r}')
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f'lockstep timeout must be positive and finite, got {timeout_s!r}')
        if int(window_ticks) != window_ticks or window_ticks < 0:
            raise ValueError(f'window_ticks must be an integer >= 0, got {window_ticks!r}')
        self.period = int(period_ticks)
        self.window = int(window_ticks)
        self.sources = {}            # paced source -> its newest stamp (rig ticks)
        self.source_timeouts = 0
        self.source_timeout_ticks = []   # (rig tick, source) of each dropped source
        self.source_waits = 0        # waits blocked by a source, not by the answer
        self.timeout_s = float(timeout_s)
        self.locked = False
        self.awaited = None          # rig tick of the block end whose answer is awaited
        self.last_answered = None    # rig tick of the newest answered block end
        self.last_real = None        # ... answered by a setpoint, not waived
        self.waived = 0
        self.tick = 0                # the newest tick run
        self._wait_since = None      # wall time the present wait began
        self.answers = 0
        self.stale = 0
        self.duplicates = 0
        self.future = 0
        self.off_grid = 0
        self.timeouts = 0
        self.waits = 0               # waits that had to block (the answer was not there yet)
        self.longest_wait_s = 0.0
        self.total_wait_s = 0.0
        self.unlocked_ticks = 0      # ticks run unlocked after the first lock (after time-outs)
        self.timeout_ticks = []      # the rig tick of each time-out (the first 1000)

    # ---- the grid ---------------------------------------------------------------------------
    def block_end_after(self, tick):
        """The first block end strictly after ``tick``."""
        return (tick // self.period + 1) * self.period

    # ---- what the simulator asks --------------------------------------------------------------
    def due(self, tick=None):
        """May the next tick run?"""
        tick = self.tick if tick is None else tick
        if not self.locked:
            return True
        return tick < self.awaited and not self.lagging(tick)

    def lagging(self, tick=None):
        """The paced sources behind the block that tick ``tick + 1`` belongs to."""
        if not self.window or not self.sources:
            return []
        end = self.block_end_after(self.tick if tick is None else tick)
        held = self.clock_limit()
        if held is not None:           # the sources see the held clock, not the tick
            end = min(end, held + self.period)
        need = end - self.window
        return [name for name, newest in self.sources.items() if newest < need]

    def clock_limit(self):
        """The newest tick whose /clock may go out, None for any: while a waived block is
        the newest answered one, the newest block end a setpoint answered plus one period."""
        if (not self.locked or self.last_real is None or self.last_answered is None
                or self.last_real >= self.last_answered):
            return None
        return self.last_real + self.period

    def source(self, name, stamp_tick):
        """A paced source's command stamped at rig tick ``stamp_tick`` (fractional allowed)."""
        if not self.window:
            return
        newest = self.sources.get(name)
        if newest is None or stamp_tick > newest:
            self.sources[name] = stamp_tick

    def ticked(self, tick):
        """Tick ``tick`` ran (ticks increase by one)."""
        if tick <= self.tick and tick != 0:
            raise ValueError(f'rig tick {tick} does not follow {self.tick}: the clock must not '
                             'run backwards')
        self.tick = tick
        if not self.locked and self.last_answered is not None:
            self.unlocked_ticks += 1

    def waive(self, block_tick, wall=None):
        """Block ``block_tick`` will not be answered (its wrench was dropped): taken as its
        answer, counted. Returns what ``answer`` returns, or 'unlocked' (ignored: unlocked,
        the simulator does not wait for answers)."""
        if not self.locked:
            return 'unlocked'
        return self.answer(block_tick, wall, waived=True)

    def answer(self, block_tick, wall=None, waived=False):
        """A setpoint answering the block that ended at ``block_tick``. Returns 'accepted',
        'stale', 'duplicate', 'future' or 'off_grid'."""
        if block_tick % self.period:
            self.off_grid += 1
            return 'off_grid'
        if block_tick > self.tick:
            self.future += 1
            return 'future'
        if block_tick in (self.last_answered, self.last_real):
            # (the newest block a setpoint answered, repeated after a waived one: the bridge's
            # catch-up step before the one that answers the next block)
            self.duplicates += 1
            return 'duplicate'
        if self.last_answered is not None and block_tick < self.last_answered:
            self.stale += 1
            return 'stale'
        if self.locked and block_tick != self.awaited:
            self.stale += 1      # older than the awaited block (newer ones are 'future')
            return 'stale'
        self._end_wait(wall)
        if waived:
            self.waived += 1
        else:
            self.answers += 1
            self.last_real = block_tick
        self.last_answered = block_tick
        # locked: the next block; unlocked (first answer, after a time-out): the next block end
        # the simulator has not answered yet, at or after the present tick
        next_end = -(-self.tick // self.period) * self.period
        self.awaited = (block_tick + self.period if self.locked
                        else max(block_tick + self.period, next_end))
        self.locked = True
        return 'accepted'

    def waiting(self, wall):
        """The simulator found itself blocked (not ``due``) at wall time ``wall``; returns the
        wall time by which it must give up (``timed_out``)."""
        if self._wait_since is None:
            self._wait_since = wall
            self.waits += 1
            if self.locked and self.tick < self.awaited:
                self.source_waits += 1
        return self._wait_since + self.timeout_s

    def waited(self, wall):
        """s (wall) the present wait has lasted (0 when not waiting)."""
        return 0.0 if self._wait_since is None else max(0.0, wall - self._wait_since)

    def timed_out(self, wall):
        """True (and counted) if the present wait has lasted the time-out: the lagging paced
        sources are dropped if they are what blocks, else the lockstep unlocks."""
        if not self.locked or self._wait_since is None or wall - self._wait_since < self.timeout_s:
            return False
        self._end_wait(wall)
        lagging = self.lagging() if self.tick < self.awaited else []
        if lagging:
            for name in lagging:
                del self.sources[name]
                self.source_timeouts += 1
                if len(self.source_timeout_ticks) < 1000:
                    self.source_timeout_ticks.append((self.tick, name))
            return True
        self.timeouts += 1
        if len(self.timeout_ticks) < 1000:
            self.timeout_ticks.append(self.tick)
        self.locked = False
        return True

    def _end_wait(self, wall):
        if self._wait_since is not None and wall is not None:
            waited = max(0.0, wall - self._wait_since)
            self.longest_wait_s = max(self.longest_wait_s, waited)
            self.total_wait_s += waited
        self._wait_since = None

    def counters(self):
        return dict(lockstep_locked=self.locked, lockstep_answers=self.answers,
                    lockstep_timeouts=self.timeouts, lockstep_longest_wait_s=self.longest_wait_s,
                    lockstep_total_wait_s=self.total_wait_s, lockstep_waits=self.waits,
                    lockstep_waived=self.waived,
                    lockstep_stale=self.stale, lockstep_duplicates=self.duplicates,
                    lockstep_future=self.future, lockstep_off_grid=self.off_grid,
                    lockstep_unlocked_ticks=self.unlocked_ticks,
                    lockstep_source_waits=self.source_waits,
                    lockstep_source_timeouts=self.source_timeouts,
                    lockstep_paced_sources=sorted(map(str, self.sources)))
