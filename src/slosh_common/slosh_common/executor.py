"""A single-threaded executor that keeps rclpy's semantics at a fraction of its cost per callback.

rclpy's SingleThreadedExecutor rebuilds its wait set from every entity of every node (a
lifecycle node has about 20: lifecycle, parameter and type-description services, QoS event
handlers) for each callback it runs, wraps the callback in a Task and a coroutine, and triggers
its own guard condition twice, which wakes the next wait at once. ``WaitSetExecutor`` builds the
list of entities once (again whenever a node adds or removes one: rclpy wakes the executor
then), reuses one wait set, and calls ready timers, subscriptions and guard conditions directly,
in the stock order (per node: timers, subscriptions, guard conditions). Everything else that is
ready - services (lifecycle, parameters), clients and their futures, waitables such as QoS
events (looked at ten times a second), tasks, coroutine callbacks - is handed to the stock
machinery, so it behaves as before. Shutdown (SIGINT / SIGTERM through rclpy's signal guard
condition, context shutdown) ends spin() as the stock executor does.
"""
import inspect
import time

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor, timeout_sec_to_nsec
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.event_handler import EventHandler
from rclpy.subscription import Subscription

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly
# QoS event handlers (incompatible QoS or type, matched: about two per publisher and
# subscription, each a few Python calls per wait) are waited on once per EVENT_POLL_S; an event
# stays pending until taken, so it is handled at the next such wait
EVENT_POLL_S = 0.1


def _direct(entity):
    """True if the entity's callback may be called here (a plain function, not a coroutine)."""
    callback = entity.callback
    return callback is not None and not inspect.iscoroutinefunction(callback)


class _Plan:
    """What one wait covers: the handles, in the order of the stock executor, and a wait set."""

    def __init__(self, executor):
        self.timers, self.subs, self.guards = [], [], []   # (entity, handle) for direct calls
        self.slow_subs, self.slow_timers, self.slow_guards = [], [], []
        self.services, self.clients, self.waitables, self.events = [], [], [], []
        for node in executor.get_nodes():
            for tmr in node.timers:
                (self.timers if _direct(tmr) else self.slow_timers).append(tmr)
            for sub in node.subscriptions:
                (self.subs if _direct(sub) else self.slow_subs).append(sub)
            for gc in node.guards:
                (self.guards if _direct(gc) else self.slow_guards).append(gc)
            self.services.extend(node.services)
            self.clients.extend(node.clients)
            for w in node.waitables:
                (self.events if isinstance(w, EventHandler) else self.waitables).append(w)
        self.own = [executor._guard, executor._sigint_gc]
        self.own_guard = executor._guard.handle.pointer
        n_events = 0
        counts = [len(self.subs) + len(self.slow_subs),
                  len(self.guards) + len(self.slow_guards) + len(self.own),
                  len(self.timers) + len(self.slow_timers), len(self.clients), len(self.services)]
        for w in self.waitables + self.events:
            n = w.get_num_entities()
            counts[0] += n.num_subscriptions
            counts[1] += n.num_guard_conditions
            counts[2] += n.num_timers
            counts[3] += n.num_clients
            counts[4] += n.num_services
            n_events += n.num_events
        self.wait_set = _rclpy.WaitSet(*counts, n_events, executor.context.handle)
        self.sub_handles = [s.handle for s in self.subs + self.slow_subs]
        self.timer_handles = [t.handle for t in self.timers + self.slow_timers]
        self.guard_handles = [g.handle for g in self.guards + self.slow_guards + self.own]
        self.client_handles = [c.handle for c in self.clients]
        self.service_handles = [s.handle for s in self.services]
        self.slow_pointers = ({e.handle.pointer for e in self.slow_subs + self.slow_timers
                               + self.slow_guards},
                              {c.handle.pointer for c in self.clients},
                              {s.handle.pointer for s in self.services})

    def fill(self, with_events):
        ws = self.wait_set
        ws.clear_entities()
        for h in self.sub_handles:
            ws.add_subscription(h)
        for h in self.client_handles:
            ws.add_client(h)
        for h in self.service_handles:
            ws.add_service(h)
        for h in self.timer_handles:
            ws.add_timer(h)
        for h in self.guard_handles:
            ws.add_guard_condition(h)
        for w in self.waitables:
            w.add_to_wait_set(ws)
        if with_events:
            for w in self.events:
                w.add_to_wait_set(ws)


class WaitSetExecutor(SingleThreadedExecutor):
    """SingleThreadedExecutor with a reused wait set and direct calls (see the module docstring)."""

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._plan = None
        self._stale = True
        self._next_event_poll = 0.0
        self._pending = False

    def wake(self):
        # rclpy calls this when a node gains or loses an entity, a task is created, a future
        # is done or the context shuts down: look at the nodes again
        self._stale = True
        super().wake()

    def spin_once(self, timeout_sec=None):
        if self._is_shutdown:
            return
        if self._tasks:
            with self._tasks_lock:     # what the stock path would drop at its next wait
                self._tasks = [t for t in self._tasks if not t[0].done()]
        if self._stale or self._plan is None or self._tasks:
            # a new node or entity, or tasks (futures, coroutines) to run: the stock path first
            self._stale = False
            self._stock()
            self._plan = _Plan(self)
        plan = self._plan
        if self._pending:
            # subscriptions left undrained when a callback changed the entities: they may not
            # be reported ready again, so take from them before waiting
            self._pending = False
            self._dispatch(plan, [], plan.subs, [])
            return
        now = time.monotonic()
        with_events = now >= self._next_event_poll
        if with_events:
            self._next_event_poll = now + EVENT_POLL_S
        plan.fill(with_events)
        timeout_ns = timeout_sec_to_nsec(timeout_sec)
        if not with_events and plan.events:
            # wake for the next look at the events (spin_once may return without work)
            poll_ns = max(0, int((self._next_event_poll - now) * 1e9))
            timeout_ns = poll_ns if timeout_ns < 0 else min(timeout_ns, poll_ns)
        plan.wait_set.wait(timeout_ns)
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        ws = plan.wait_set
        timers_ready = ws.get_ready_entities('timer')
        subs_ready = ws.get_ready_entities('subscription')
        guards_ready = ws.get_ready_entities('guard_condition')
        self._dispatch(plan, timers_ready,
                       [sub for sub in plan.subs if sub.handle.pointer in subs_ready], guards_ready)
        entities, clients, services = plan.slow_pointers
        for gc in plan.slow_guards:
            if gc.handle.pointer in guards_ready:
                gc._executor_triggered = True   # the stock path re-triggers and handles it
        if (self._stale or any(p in entities for p in timers_ready + subs_ready + guards_ready)
                or (clients and any(p in clients for p in ws.get_ready_entities('client')))
                or (services and any(p in services for p in ws.get_ready_entities('service')))
                or any(w.is_ready(ws) for w in plan.waitables)
                or (with_events and any(w.is_ready(ws) for w in plan.events))):
            # the stock executor takes what is ready for it (its own wait, timeout 0); its
            # handlers trigger its guard condition, which brings us back here until done
            self._stale = False
            self._stock()
            self._plan = None

    def _stock(self):
        """The stock executor's turn (its own wait, timeout 0), through to the end of what that
        wait found ready: a list left half done would be resumed at a later turn and take
        messages reported ready long before, out of order with the direct calls."""
        super().spin_once(0.0)
        pending = self._cb_iter
        while (pending is not None and pending is self._cb_iter and pending.gi_frame is not None
               and not self._is_shutdown):
            super().spin_once(0.0)

    def _dispatch(self, plan, timers_ready, ready, guards_ready):
        """Call the ready direct callbacks (``ready``: the subscriptions); stop when one changed
        the nodes' entities (timers stay ready, guard conditions are re-triggered, the
        subscriptions not yet drained are taken from first at the next spin_once)."""
        for tmr in plan.timers:
            handle = tmr.handle
            if handle.pointer in timers_ready and handle.is_timer_ready():
                handle.call_timer()
                tmr.callback()
                if self._stale:
                    self._pending = True
                    return self._retrigger(plan.guards, guards_ready)
        # one message per subscription and round, in creation order, rounds until a round took
        # nothing: the wait does not report a reader ready again while samples remain (one take
        # per wait loses messages; docs/performance.md). The first round takes from the
        # subscriptions the wait reported, every later one from all of them: a message that
        # arrived during a callback is taken in creation order, as a new wait of the stock
        # executor would (a node may subscribe to a cause before its effect: the estimator's
        # setpoint arrives before the wrench sampled after it, and must be taken first)
        while ready:
            took = False
            for sub in ready:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    continue
                took = True
                if sub._callback_type is _MESSAGE_ONLY:
                    sub.callback(taken[0])
                else:
                    sub.callback(*taken)
                if self._stale:
                    self._pending = True
                    return self._retrigger(plan.guards, guards_ready)
            ready = plan.subs if took else None
        for i, gc in enumerate(plan.guards):
            if gc.handle.pointer in guards_ready:
                gc._executor_triggered = False
                gc.callback()
                if self._stale:
                    return self._retrigger(plan.guards[i + 1:], guards_ready)

    @staticmethod
    def _retrigger(guards, guards_ready):
        for gc in guards:
            if gc.handle.pointer in guards_ready:
                gc.trigger()
