"""Goal attractor: the soft-normalised, damped attractor of RMPflow (Cheng et al. 2018, App. D).

Task map: the position of one robot point (end effector), ``x = p(q)`` in R^d.
Forcing term: ``mu = -gain * soft_norm(x - g) - damping * (xd - gd)``.
Metric: ``(w_far + (w_near - w_far) exp(-|x - g|^2 / (2 sigma^2))) I`` - stiffer near the goal
so the attractor wins over the other experts for the last stretch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipbi_ros.core.experts._shaping import soft_norm
from hipbi_ros.core.experts.base import Expert
from hipbi_ros.core.types import Context, Kinematics, TaskGaussian, TaskMap


def point_task_map(kin: Kinematics, point: int) -> TaskMap:
    """Task map of one robot point's position: x (K, d), J (K, d, n)."""
    return TaskMap(
        kin.points[:, point], kin.point_vel[:, point], kin.J[:, point], kin.Jdot_qdot[:, point]
    )


@dataclass
class GoalAttractor(Expert):
    """Attract robot point ``point`` to ``ctx.goal``.

    Attributes:
        gain: forcing magnitude far from the goal [unit/s^2].
        damping: velocity damping [1/s].
        softness: soft-normalisation sharpness ``c`` [1/unit]; linear zone ~ 1/c.
        w_far: metric far away; w_near: metric at the goal; sigma: metric length scale [unit].
        point: index of the attracted robot point.
    """

    gain: float = 1.0
    damping: float = 1.0
    softness: float = 10.0
    w_far: float = 1.0
    w_near: float = 10.0
    sigma: float = 0.1
    point: int = 0
    name: str = "goal"

    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        return point_task_map(kin, self.point)

    def metric_scale(self, e: np.ndarray) -> np.ndarray:
        """Scalar metric for goal error ``e`` (K, d); (K,)."""
        r2 = np.sum(e * e, axis=-1)
        return self.w_far + (self.w_near - self.w_far) * np.exp(-r2 / (2 * self.sigma**2))

    def gaussian(self, tm: TaskMap, ctx: Context) -> TaskGaussian:
        e = tm.x - ctx.goal
        mu = -self.gain * soft_norm(e, self.softness) - self.damping * (tm.xd - ctx.goal_velocity)
        d = e.shape[-1]
        w = np.repeat(self.metric_scale(e)[:, None], d, axis=1)
        return TaskGaussian(mu, w, diagonal=True)
