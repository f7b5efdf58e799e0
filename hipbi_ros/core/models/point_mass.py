"""Planar point mass (double integrator) of the 2D box and maze worlds.

Units follow the paper's planar worlds: positions in pixels [px], time in world steps, so
velocities are [px/step] and accelerations [px/step^2]. The single robot point is the particle
itself (J = I, Jdot qdot = 0).
"""

from __future__ import annotations

import numpy as np

from hipbi_ros.core.exceptions import check_range
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.types import Kinematics


class PointMass(RobotModel):
    """2-D double integrator.

    Args:
        a_max: acceleration limit per axis [px/step^2].
        v_max: speed limit per axis [px/step].
        radius: radius of the particle [px] (0: a point).
    """

    def __init__(self, a_max: float = 2.0, v_max: float = 20.0, radius: float = 0.0):
        check_range("a_max", a_max, 0.0, low_open=True)
        check_range("v_max", v_max, 0.0, low_open=True)
        check_range("radius", radius, 0.0)
        self.dof = 2
        self.a_max = np.full(2, float(a_max))
        self.v_max = np.full(2, float(v_max))
        self.q_min = np.full(2, -np.inf)
        self.q_max = np.full(2, np.inf)
        self.radius = float(radius)
        self.joint_names = ("x", "y")
        self._radii = np.array([self.radius])

    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        K = q.shape[0]
        J = np.broadcast_to(np.eye(2), (K, 1, 2, 2))
        return Kinematics(q[:, None, :], qd[:, None, :], J, np.zeros((K, 1, 2)), q, qd, self._radii)
