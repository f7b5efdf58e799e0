"""Curl expert of the planar worlds (paper, Sec. "Toy Environments").

A force normal to the goal direction, proportional to the goal attractor and so vanishing at
the goal: ``mu = sign * gain * R90 soft_norm(g - x)``. Its metric acts only along the normal
``n`` (rank one, ``w * n n^T``), scaled with the goal attractor's metric. The paper uses a pair
with opposite signs (``pi_curl_i = -pi_curl_j``) so that equal weights cancel out; HiPBI tilts
their temperatures to curl around obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipbi_ros.core.exceptions import ShapeError
from hipbi_ros.core.experts._shaping import soft_norm
from hipbi_ros.core.experts.base import Expert
from hipbi_ros.core.experts.goal import point_task_map
from hipbi_ros.core.geometry import norm_last
from hipbi_ros.core.types import Context, Kinematics, TaskGaussian, TaskMap

_R90 = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass
class Curl(Expert):
    """Planar curl around the goal direction.

    Attributes:
        sign: +1 (counter-clockwise normal) or -1 (clockwise).
        gain: forcing magnitude far from the goal [unit/s^2].
        softness: soft-normalisation sharpness [1/unit] (the goal attractor's).
        weight: metric along the normal.
        point: index of the robot point.
    """

    sign: float = 1.0
    gain: float = 1.0
    softness: float = 10.0
    weight: float = 1.0
    point: int = 0
    name: str = "curl"

    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        tm = point_task_map(kin, self.point)
        if tm.x.shape[-1] != 2:
            raise ShapeError(f"Curl: needs a planar (d=2) robot point, got d={tm.x.shape[-1]}")
        return tm

    def gaussian(self, tm: TaskMap, ctx: Context) -> TaskGaussian:
        s = soft_norm(ctx.goal - tm.x, self.softness)  # (K, 2), |s| <= 1
        normal = s @ _R90.T
        mu = self.sign * self.gain * normal
        z = norm_last(normal)[..., None]
        n = normal / np.maximum(z, 1e-12)
        # |s| is ~1 far away and falls to 0 at the goal: the metric fades out with it.
        lam = self.weight * z[..., None] * n[..., :, None] * n[..., None, :]
        return TaskGaussian(mu, lam, diagonal=False)
