"""HiPBI's high level: iCEM over the temperatures ``beta ~ Dir(alpha)`` (paper, Sec. IV).

Each sample ``beta`` (or a piecewise-constant schedule of S weight vectors; S = 1 is the
paper's variant, weights constant over the look-ahead) is rolled out over the horizon with the
blended reactive policy and the obstacles' constant-velocity prediction, scored by the task
cost (``lambda_pi = 0`` as in the paper), and the Dirichlet is refit to the ``elites`` best with
Minka's method. The planner returns the temperatures to hand to the low-level controller: the
best sample (``execute="best"``, as iCEM executes its best sequence) or the refit mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core.blending import check_beta
from hipbi_ros.core.exceptions import ConfigError, check_choice, check_finite, check_range
from hipbi_ros.core.planners.distributions import DirichletSchedule
from hipbi_ros.core.planners.icem import ICEM, ICEMConfig
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.rollout import PolicyRollout, TaskCost, pair_clearance
from hipbi_ros.core.types import Context


@dataclass(frozen=True)
class HiPBIConfig:
    """HiPBI planner configuration.

    Attributes:
        horizon: look-ahead steps (paper: 25 / 50 / 75).
        dt: look-ahead step [s, or world steps in the planar worlds].
        substeps: integration steps per look-ahead step.
        segments: weight vectors over the horizon (1 = paper).
        icem: iCEM hyper-parameters.
        alpha0: initial concentration (E,); None = ``alpha_scale * ones(E)`` (uniform prior).
        alpha_scale: see alpha0.
        s_min, s_max: Dirichlet precision floor and cap.
        warm_precision: precision cap when warm-starting the next cycle.
        prior_mix: share of the prior mixed into each warm start (see DirichletSchedule).
        execute: "best" (best sample) or "mean" (Dirichlet mean) goes to the controller.
        seed: random seed.
        replan_every: control ticks between planning cycles when an episode runner drives
            the planner (the controller reacts at every tick in between).
        beta_floor: least temperature of every expert. Samples are used as
            ``beta_floor + (1 - E beta_floor) beta``: still on the simplex, and no expert is
            ever switched off. The paper relies on ``beta > 0`` for that; in floating point
            Dirichlet draws reach 1e-12, and a planner whose constant-velocity prediction
            misses an obstacle's reversal would otherwise turn its avoidance off.
        threads: threads of the compiled Panda rollout (1 = the planner's own thread; the
            controller runs on another core in the live stack). Plans do not depend on it.
    """

    horizon: int = 25
    dt: float = 1.0
    substeps: int = 1
    segments: int = 1
    icem: ICEMConfig = field(default_factory=ICEMConfig)
    alpha0: Optional[tuple] = None
    alpha_scale: float = 1.0
    s_min: float = 2.0
    s_max: float = 500.0
    warm_precision: float = 50.0
    prior_mix: float = 0.0
    execute: str = "best"
    seed: int = 0
    replan_every: int = 1
    beta_floor: float = 0.0
    threads: int = 1

    def __post_init__(self):
        check_range("horizon", self.horizon, 1)
        check_range("dt", self.dt, 0.0, low_open=True)
        check_range("substeps", self.substeps, 1)
        check_range("segments", self.segments, 1, self.horizon)
        check_range("alpha_scale", self.alpha_scale, 0.0, low_open=True)
        check_choice("execute", self.execute, ("best", "mean"))
        check_range("replan_every", self.replan_every, 1)
        check_range("beta_floor", self.beta_floor, 0.0, 0.5)
        check_range("threads", self.threads, 1)


class HiPBIPlan(NamedTuple):
    """A planning cycle's outcome.

    Attributes:
        beta: temperatures for the controller now, (E,) (first segment of the schedule,
            with the floor applied).
        schedule: (S, E) temperatures over the horizon (floor applied).
        alpha: (S, E) refit Dirichlet concentration.
        cost: best cost found.
        iteration_costs: best cost per iCEM iteration.
        evaluated: rollouts scored.
    """

    beta: np.ndarray
    schedule: np.ndarray
    alpha: np.ndarray
    cost: float
    iteration_costs: np.ndarray
    evaluated: int


class HiPBIPlanner:
    """Plan temperatures for a :class:`BlendedPolicy` (see module docstring)."""

    def __init__(self, policy: BlendedPolicy, cost: TaskCost, config: HiPBIConfig):
        self.policy = policy
        self.cost = cost
        self.config = config
        E = policy.num_experts
        alpha0 = (
            np.full(E, config.alpha_scale)
            if config.alpha0 is None
            else np.asarray(config.alpha0, dtype=float)
        )
        if alpha0.shape != (E,):
            raise ConfigError(f"alpha0: expected {E} values (one per expert), got {alpha0.shape}")
        self.dist = DirichletSchedule(
            alpha0, config.segments, config.s_min, config.s_max, config.warm_precision,
            config.prior_mix,
        )
        if config.beta_floor * E >= 1.0:
            raise ConfigError(
                f"beta_floor: expected < 1/E = {1.0 / E:.3g} for {E} experts, got {config.beta_floor}"
            )
        self.rollout = PolicyRollout(policy, config.horizon, config.dt, config.substeps,
                                     config.threads)
        self.icem = ICEM(self.dist, self._evaluate, config.icem, np.random.default_rng(config.seed))

    def effective(self, beta: np.ndarray) -> np.ndarray:
        """Temperatures as used by the controller: ``floor + (1 - E floor) beta`` (..., E)."""
        f = self.config.beta_floor
        return f + (1.0 - beta.shape[-1] * f) * beta

    @property
    def names(self) -> list:
        return self.policy.names

    def reset(self, seed: Optional[int] = None):
        """Back to the prior; reseed if ``seed`` is given."""
        self.icem.reset()
        if seed is not None:
            self.icem.rng = np.random.default_rng(seed)

    def work_per_cycle(self) -> int:
        """Sample x look-ahead-step evaluations of one planning cycle (upper bound)."""
        return self.config.icem.sample_count() * self.config.horizon * self.config.substeps

    def _evaluate(self, samples: np.ndarray) -> np.ndarray:
        N = samples.shape[0]
        eff = self.effective(samples)
        check_beta(eff.reshape(-1, eff.shape[-1]), eff.shape[-1], N * self.config.segments)
        traj = self.rollout(eff, want_logdet=getattr(self.cost, "lambda_pi", 0.0) != 0)
        if isinstance(self.cost, TaskCost):
            # A rollout piece without a compiled pair clearance scores with the reference.
            return self.cost(traj, clearance=self.rollout.clearance,
                             self_clearance=getattr(self.rollout, "self_clearance",
                                                    pair_clearance),
                             band=getattr(self.rollout, "band_collisions", None))
        return self.cost(traj)

    def command(self, q, qd, ctx: Context) -> HiPBIPlan:
        """Plan from the state (q, qd) (n,) or (1, n) in world ``ctx``."""
        q, qd = self.policy.model.check_state(q, qd)
        check_finite("q", q)
        check_finite("qd", qd)
        self.rollout.reset(q[:1], qd[:1], ctx)
        res = self.icem.optimize()
        schedule = res.best if self.config.execute == "best" else self.dist.mean_sample()
        schedule = self.effective(schedule)
        return HiPBIPlan(
            beta=schedule[0].copy(),
            schedule=schedule.copy(),
            alpha=self.dist.alpha.copy(),
            cost=res.best_cost,
            iteration_costs=res.costs,
            evaluated=res.evaluated,
        )
