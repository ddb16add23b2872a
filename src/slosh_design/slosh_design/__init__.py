"""Design toolchain of the slosh bench: design model, identification, LFT, weights, mu and
fixed-order synthesis, analysis, export (no rclpy)."""
