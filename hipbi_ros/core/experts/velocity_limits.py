"""Joint velocity limits: a soft speed limit in joint space, inactive well below the limit.

This is :class:`~hipbi_ros.core.experts.damping.Damping` with no plain damping (``gain = 0``,
``weight = 0``), so only its limit term acts: above ``ratio * v_max`` the forcing term
decelerates the excess, ``mu_j = -limit_gain * sign(qd_j) * (|qd_j| - ratio v_max_j)``, with a
metric ``limit_weight * frac_j^2`` growing with the fraction of the band used. The model's
integrator still clips at ``v_max`` exactly; this expert makes the arm slow down before that.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from hipbi_ros.core.experts.damping import Damping
from hipbi_ros.core.models.panda import DQ_MAX


@dataclass
class VelocityLimits(Damping):
    """Soft joint speed limit (defaults: the Panda's official ``dq_max`` [rad/s]).

    Attributes:
        v_max: per-joint speed limit, (n,) [rad/s].
        ratio: the limit term starts at ``ratio * v_max``.
        limit_gain: deceleration gain on the excess [1/s].
        limit_weight: metric at the limit.
    """

    gain: float = 0.0
    weight: float = 0.0
    v_max: Optional[np.ndarray] = field(default_factory=lambda: DQ_MAX.copy())
    ratio: float = 0.7
    limit_gain: float = 20.0
    limit_weight: float = 10.0
    name: str = "velocity_limits"

    def __post_init__(self):
        if self.v_max is None:
            self.v_max = DQ_MAX.copy()
