"""Floor (table-top) avoidance: keep robot points above the plane ``z = ctx.floor_height``.

Clearance ``s = p_z - floor_height - rho``; normal ``n = e_z``; ``sdot = pdot_z`` (the floor
does not move); no curvature term (a plane). The Gaussian is the shared barrier of
:mod:`hipbi_ros.core.experts.distance`. Without a floor (``ctx.floor_height`` None) the expert
has no rows and contributes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipbi_ros.core.experts.distance import Clearance, DistanceExpert
from hipbi_ros.core.types import Context


@dataclass
class FloorAvoidance(DistanceExpert):
    """Keep robot points above the floor plane; defaults tuned for the Panda [m, s].

    Attributes: see :class:`DistanceExpert`; ``weight`` 2, ``r_w`` 0.10 m, repulsion ``gain``
    5 m/s^2 decaying over ``length`` 0.03 m, ``damping`` 5 1/s, approach gate ``sigma_v``
    0.05 m/s with ``gate_eps`` 0.05 (so that a slow creep towards the floor is still resisted).
    """

    weight: float = 2.0
    r_w: float = 0.10
    gain: float = 5.0
    length: float = 0.03
    damping: float = 5.0
    sigma_v: float = 0.05
    gate_eps: float = 0.05
    name: str = "floor"

    def clearance(self, p, pv, radii, ctx: Context) -> Clearance:
        K, P, d = p.shape
        if ctx.floor_height is None:
            return Clearance(
                np.zeros((K, P, 0)), np.zeros((K, P, 0, d)), np.zeros((K, P, 0, d)),
                np.zeros((K, P, 0)),
            )
        s = (p[..., 2] - float(ctx.floor_height) - radii)[..., None]  # (K, P, 1)
        n = np.zeros((K, P, 1, d))
        n[..., 2] = 1.0
        return Clearance(s, n, pv[:, :, None, :], np.zeros_like(s))
