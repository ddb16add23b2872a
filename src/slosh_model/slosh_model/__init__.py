"""Plant cases with Dodge's formulas, experiment scenarios and the run metrics (no rclpy)"""
