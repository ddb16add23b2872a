"""The process main of every bench node: init, spin one executor, clean up."""


def run_node(factory, args=None, start=None, close=None):
    """A node process's main: init, build the node, spin until Ctrl-C or shutdown, clean up.
    ``start(node)`` runs once the node is in the executor (lifecycle autostart), ``close(node)``
    before the node is destroyed (sockets, threads); both optional.

    The stock SingleThreadedExecutor: it serves lifecycle services and guard conditions
    (docs/history.md says why not the EventsExecutor)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    rclpy.init(args=args)
    node = None
    executor = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if start is not None:
            start(node)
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
