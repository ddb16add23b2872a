"""The process main of every bench node: init, spin one executor, clean up."""


def run_node(factory, args=None, start=None, close=None):
    """A node process's main: init, build the node, spin until Ctrl-C or shutdown, clean up.
    ``start(node)`` runs once the node is in the executor (lifecycle autostart), ``close(node)``
    before the node is destroyed (sockets, threads); both optional.

    The executor is rclpy's SingleThreadedExecutor. SLOSH_EXECUTOR=waitset selects
    slosh_common.executor.WaitSetExecutor (a third of the cost per message, docs/performance.md),
    which is not the default: in simulated time it makes a run invalid now and then (a setpoint
    reaching the estimator after the wrench it precedes: the transport does not order two
    senders' messages, and the stock executor's own slowness hides that).
    SLOSH_EXECUTOR=events: rclpy's EventsExecutor, for measuring only."""
    import gc
    import os
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from slosh_common.executor import WaitSetExecutor
    kind = os.environ.get('SLOSH_EXECUTOR', 'stock')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor as make_executor
    else:
        make_executor = WaitSetExecutor if kind == 'waitset' else SingleThreadedExecutor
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
