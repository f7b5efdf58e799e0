"""The blended reactive policy: experts pulled back through a robot model and blended.

``BlendedPolicy.action(q, qd, ctx, beta)`` is the paper's low level: the most likely action of
the weighted product of experts (Eq. 1) for temperatures ``beta``. RMPflow is this policy with
fixed weights; HiPBI's planner chooses ``beta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipbi_ros.core.blending import blend, stack_pullbacks
from hipbi_ros.core.exceptions import ConfigError, check_finite
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.types import Context, Pullback


@dataclass
class BlendedPolicy:
    """A robot model with its experts.

    Attributes:
        model: the robot.
        experts: the E experts, in the order of the temperatures.
        ridge: relative ridge of the solve.
    """

    model: RobotModel
    experts: list
    ridge: float = 1e-6

    def __post_init__(self):
        names = [e.name for e in self.experts]
        if len(set(names)) != len(names):
            raise ConfigError(f"experts: names must be unique, got {names}")
        if not names:
            raise ConfigError("experts: need at least one expert")

    @property
    def names(self) -> list:
        """Expert names, in the order of the temperatures."""
        return [e.name for e in self.experts]

    @property
    def num_experts(self) -> int:
        return len(self.experts)

    def pullbacks(self, q: np.ndarray, qd: np.ndarray, ctx: Context) -> Pullback:
        """Stacked pullbacks A (K, E, n, n), b (K, E, n) at the batch of states."""
        return self.pullbacks_at(self.model.kinematics(q, qd), ctx)

    def pullbacks_at(self, kin, ctx: Context) -> Pullback:
        """:meth:`pullbacks` from kinematics already evaluated (the rollouts reuse them)."""
        return stack_pullbacks([e.pullback(kin, ctx) for e in self.experts])

    def action(self, q, qd, ctx: Context, beta) -> np.ndarray:
        """Joint accelerations of the blended policy, (K, n), clipped to the model's limits.

        Args:
            q, qd: (K, n) or (n,) state.
            ctx: world context.
            beta: (E,) or (K, E) temperatures.
        """
        q, qd = self.model.check_state(q, qd)
        check_finite("q", q)
        check_finite("qd", qd)
        a = blend(self.pullbacks(q, qd, ctx), beta, self.ridge)
        return self.model.clip_acceleration(a)
