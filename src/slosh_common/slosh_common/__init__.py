"""What every bench node shares: the topic table and QoS kinds (plain data), and the
rclpy helpers for parameters, diagnostics, stamps, UDP sockets and the process main."""
