"""Joint position limits: a one-sided barrier towards each joint's lower and upper limit.

Each joint ``j`` contributes two 1-D clearances, ``s = q_j - q_min_j`` (normal ``+e_j``) and
``s = q_max_j - q_j`` (normal ``-e_j``): the joints are treated as 1-D "points" with the limits
as obstacles, so the task map and the Gaussian are those of
:class:`~hipbi_ros.core.experts.distance.DistanceExpert` (a barrier metric within ``r_w`` of the
limit, gated by the approach speed, a repulsion ``gain * exp(-s / length)`` and braking of the
approach). ``J`` is ``+-e_j^T``, ``Jdot qdot = 0``. Units are joint units: [rad], [rad/s].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hipbi_ros.core.exceptions import ShapeError
from hipbi_ros.core.experts.distance import Clearance, DistanceExpert
from hipbi_ros.core.models.panda import Q_MAX, Q_MIN
from hipbi_ros.core.types import Context, Kinematics, TaskMap


@dataclass
class JointLimitAvoidance(DistanceExpert):
    """Keep every joint inside ``[q_min, q_max]`` (defaults: the Panda's official limits).

    Attributes:
        q_min, q_max: (n,) limits [rad].
        weight 2; r_w: range of influence 0.4 rad; gain 10 rad/s^2 over length 0.05 rad;
            damping 5 1/s; sigma_v 0.1 rad/s, gate_eps 0.05: see :class:`DistanceExpert`.
    """

    q_min: np.ndarray = field(default_factory=lambda: Q_MIN.copy())
    q_max: np.ndarray = field(default_factory=lambda: Q_MAX.copy())
    weight: float = 2.0
    r_w: float = 0.4
    gain: float = 10.0
    length: float = 0.05
    damping: float = 5.0
    sigma_v: float = 0.1
    gate_eps: float = 0.05
    name: str = "joint_limits"

    def __post_init__(self):
        super().__post_init__()
        self.q_min = np.asarray(self.q_min, dtype=float)
        self.q_max = np.asarray(self.q_max, dtype=float)
        if self.q_min.shape != self.q_max.shape or self.q_min.ndim != 1:
            raise ShapeError(
                f"q_min, q_max: expected two (n,) arrays, got {self.q_min.shape} and "
                f"{self.q_max.shape}"
            )
        if np.any(self.q_min >= self.q_max):
            raise ShapeError("q_min, q_max: expected q_min < q_max for every joint")

    def clearance(self, p, pv, radii, ctx: Context) -> Clearance:
        # p: joint positions as 1-D points, (K, n, 1).
        q = p[..., 0]
        s = np.stack((q - self.q_min, self.q_max - q), axis=-1)  # (K, n, 2)
        normal = np.broadcast_to(np.array([1.0, -1.0])[:, None], s.shape + (1,))
        rel = np.broadcast_to(pv[:, :, None, :], s.shape + (1,))
        return Clearance(s, normal, rel, np.zeros_like(s))

    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        """Clearances to the limits, (K, 2n): ``[q_0 - q_min_0, q_max_0 - q_0, ...]``."""
        K, n = kin.q.shape
        if n != self.q_min.shape[0]:
            raise ShapeError(f"q: expected {self.q_min.shape[0]} joints, got shape {kin.q.shape}")
        joints = Kinematics(
            points=kin.q[:, :, None],
            point_vel=kin.qd[:, :, None],
            J=np.broadcast_to(np.eye(n)[None, :, None, :], (K, n, 1, n)),
            Jdot_qdot=np.zeros((K, n, 1)),
            q=kin.q,
            qd=kin.qd,
            radii=np.zeros(n),
        )
        return super().task_map(joints, ctx)
