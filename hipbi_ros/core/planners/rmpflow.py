"""RMPflow baseline (Cheng et al. 2018): the same experts as HiPBI with fixed weights."""

from __future__ import annotations

from typing import Optional

import numpy as np

from hipbi_ros.core.blending import check_beta
from hipbi_ros.core.policy import BlendedPolicy


class RMPflow:
    """Fixed temperatures for a :class:`BlendedPolicy`.

    Args:
        policy: the blended policy.
        weights: (E,) fixed non-negative weights; all ones (plain RMP sum) by default.
    """

    def __init__(self, policy: BlendedPolicy, weights: Optional[np.ndarray] = None):
        self.policy = policy
        E = policy.num_experts
        w = np.ones(E) if weights is None else np.asarray(weights, dtype=float)
        self.weights = check_beta(w, E, 1, name="weights")[0].copy()

    def action(self, q, qd, ctx) -> np.ndarray:
        """Joint acceleration, (K, n)."""
        return self.policy.action(q, qd, ctx, self.weights)
