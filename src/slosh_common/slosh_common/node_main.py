"""The process main of every bench node: init, spin one executor, clean up."""


def run_node(factory, args=None, start=None, close=None):
    """A node process's main: init, build the node, spin until Ctrl-C or shutdown, clean up.
    ``start(node)`` runs once the node is in the executor (lifecycle autostart), ``close(node)``
    before the node is destroyed (sockets, threads); both optional.

    The executor is slosh_common.executor.WaitSetExecutor (one reused wait set, direct calls for
    timers, subscriptions and guard conditions; rclpy's own path for services): it serves
    lifecycle services and guard conditions at a third of the stock executor's cost per message
    (docs/performance.md). SLOSH_EXECUTOR=stock|events selects rclpy's executors to compare."""
    import gc
    import os
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from slosh_common.executor import WaitSetExecutor
    # SLOSH_EXECUTOR=stock selects rclpy's own executor (for measuring against it)
    kind = os.environ.get('SLOSH_EXECUTOR', 'waitset')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor as make_executor
    else:
        make_executor = SingleThreadedExecutor if kind == 'stock' else WaitSetExecutor
    rclpy.init(args=args)
    node = None
    executor = None
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        if start is not None:
            start(node)
        # what start-up built (rclpy, numpy, scipy, python-control: ~10^5 objects) lives as long
        # as the process: out of the collector's sight, a full collection no longer walks it
        # (SLOSH_GC_FREEZE=0: not, for measuring against it)
        if os.environ.get('SLOSH_GC_FREEZE', '1') != '0':
            gc.collect()
            gc.freeze()
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if close is not None:
                close(node)
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
