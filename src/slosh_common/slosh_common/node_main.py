"""The process main of every bench node: init, spin one executor, clean up; one node per
process (``run_node``, what each node's console script runs) or several (``run_nodes``, the
node container)."""
from dataclasses import dataclass
from typing import Callable, Optional


@dataclass(frozen=True)
class Hosted:
    """How a process hosts a node: ``factory(**node_options)`` builds it (the options go to
    rclpy's Node: ``cli_args`` and the like), ``start(node)`` runs once the node is in the
    executor (lifecycle autostart), ``close(node)`` before it is destroyed (sockets, threads)."""
    factory: Callable
    start: Optional[Callable] = None
    close: Optional[Callable] = None


def run_node(factory, args=None, start=None, close=None):
    """A node process's main: init, build the node, spin until Ctrl-C or shutdown, clean up."""
    run_nodes([Hosted(factory, start, close)], args)


def make_executor():
    """The executor: slosh_common.executor.WaitSetExecutor (half the graph's CPU of rclpy's
    SingleThreadedExecutor, docs/performance.md). SLOSH_EXECUTOR=stock selects rclpy's
    SingleThreadedExecutor, SLOSH_EXECUTOR=events rclpy's EventsExecutor (for measuring only)."""
    import os
    kind = os.environ.get('SLOSH_EXECUTOR', 'waitset')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == 'stock':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    from slosh_common.executor import WaitSetExecutor
    return WaitSetExecutor()


def run_nodes(hosted, args=None, node_options=None):
    """Init, build every node of ``hosted`` (``node_options[i]``: keyword arguments of the i-th
    factory), spin them in one executor until Ctrl-C or shutdown, close and destroy them in
    reverse order. A node that fails to build stops the process after the ones built are closed."""
    import gc
    import os
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=args)
    node_options = node_options or [{}] * len(hosted)
    built = []
    executor = None
    try:
        executor = make_executor()
        for h, options in zip(hosted, node_options):
            node = h.factory(**options)
            built.append((h, node))
            executor.add_node(node)
        for h, node in built:
            if h.start is not None:
                h.start(node)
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
        for h, node in reversed(built):
            if h.close is not None:
                h.close(node)
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
