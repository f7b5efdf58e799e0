"""Pure numpy (+ pinocchio) core of HiPBI: experts, blending, Dirichlet, planners, models.

Nothing in this package imports rclpy or pybullet; nodes and benchmarks depend on it, never
the other way round.
"""
