"""iCEM-MPC baseline (Pinneri et al. 2020): iCEM over joint-acceleration sequences.

Samples are action sequences (H, n) drawn with coloured noise (exponent 2 by default), clipped
to the acceleration limits, rolled out open loop through the model with the obstacles'
constant-velocity prediction and scored with the same task cost as HiPBI. The first action of
the best sequence is executed; the next cycle starts from the shifted solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core.exceptions import check_finite, check_range
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.planners.distributions import ColoredGaussian
from hipbi_ros.core.planners.icem import ICEM, ICEMConfig
from hipbi_ros.core.rollout import TaskCost, forecast, simulate
from hipbi_ros.core.types import Context


@dataclass(frozen=True)
class ICEMMPCConfig:
    """iCEM-MPC configuration.

    Attributes:
        horizon: look-ahead steps; dt: look-ahead step; substeps: integration steps per step.
        icem: iCEM hyper-parameters.
        std_init: initial std as a fraction of the acceleration limit.
        noise_exponent: coloured-noise exponent (0 white, 2 iCEM's default).
        seed: random seed.
    """

    horizon: int = 25
    dt: float = 1.0
    substeps: int = 1
    icem: ICEMConfig = field(default_factory=ICEMConfig)
    std_init: float = 0.5
    noise_exponent: float = 2.0
    seed: int = 0

    def __post_init__(self):
        check_range("horizon", self.horizon, 1)
        check_range("dt", self.dt, 0.0, low_open=True)
        check_range("std_init", self.std_init, 0.0, low_open=True)


class MPCPlan(NamedTuple):
    """Outcome of a cycle: ``action`` (n,) to execute now, ``sequence`` (H, n), ``cost``."""

    action: np.ndarray
    sequence: np.ndarray
    cost: float
    iteration_costs: np.ndarray
    evaluated: int


class ICEMMPCPlanner:
    """Model-predictive control with iCEM over action sequences."""

    def __init__(self, model: RobotModel, cost: TaskCost, config: ICEMMPCConfig):
        self.model = model
        self.cost = cost
        self.config = config
        self.dist = ColoredGaussian(
            config.horizon, model.dof, model.a_max, config.std_init * model.a_max,
            config.noise_exponent,
        )
        self._state = None
        self.icem = ICEM(self.dist, self._evaluate, config.icem, np.random.default_rng(config.seed))

    def reset(self, seed: Optional[int] = None):
        self.icem.reset()
        if seed is not None:
            self.icem.rng = np.random.default_rng(seed)

    def work_per_cycle(self) -> int:
        """Sample x look-ahead-step evaluations of one planning cycle (upper bound)."""
        return self.config.icem.sample_count() * self.config.horizon * self.config.substeps

    def _evaluate(self, samples):
        q, qd, ctx, fc = self._state
        N = samples.shape[0]
        cfg = self.config
        traj = simulate(
            self.model, np.repeat(q, N, 0), np.repeat(qd, N, 0), ctx,
            lambda k, qk, qdk, c: (samples[:, k], None), cfg.horizon, cfg.dt, cfg.substeps, fc,
        )
        return self.cost(traj)

    def command(self, q, qd, ctx: Context) -> MPCPlan:
        q, qd = self.model.check_state(q, qd)
        check_finite("q", q)
        check_finite("qd", qd)
        cfg = self.config
        self._state = (q[:1], qd[:1], ctx, forecast(ctx, cfg.horizon, cfg.dt, cfg.substeps))
        res = self.icem.optimize()
        return MPCPlan(res.best[0].copy(), res.best.copy(), res.best_cost, res.costs, res.evaluated)
