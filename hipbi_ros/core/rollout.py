"""Batched rollouts over the look-ahead horizon and the task cost that scores them.

A rollout integrates a population of K states for ``horizon`` look-ahead steps of ``dt`` (each
split into ``substeps`` integration steps), with the world predicted by the constant-velocity
model (:meth:`Context.predict`). One vectorised call per integration step serves the whole
population. The cost is the paper's task cost ``J_C = sum_k c_k`` (goal distance and
collision), averaged over the horizon, plus a terminal goal term.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from hipbi_ros.core.exceptions import check_range
from hipbi_ros.core.geometry import min_clearance
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.types import Context


class Trajectory(NamedTuple):
    """Result of a rollout.

    Attributes:
        points: robot points at every look-ahead step, (K, H, P, d).
        q, qd: joint state at every look-ahead step, (K, H, n).
        radii: robot point radii, (P,).
        contexts: the predicted world at each look-ahead step, H entries.
        logdet: ``log det A`` of the blended precision at each step, (K, H) (0 if not asked).
    """

    points: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    radii: np.ndarray
    contexts: list
    logdet: np.ndarray


def predicted_contexts(ctx: Context, horizon: int, dt: float) -> list:
    """Contexts at the end of each look-ahead step: ``ctx.predict((k + 1) dt)``."""
    return [ctx.predict((k + 1) * dt) for k in range(horizon)]


def simulate(
    model: RobotModel,
    q0: np.ndarray,
    qd0: np.ndarray,
    ctx: Context,
    action_fn: Callable,
    horizon: int,
    dt: float,
    substeps: int = 1,
) -> Trajectory:
    """Roll a batch forward.

    Args:
        model: robot model (limits enforced at every integration step).
        q0, qd0: (K, n) start states.
        ctx: world now.
        action_fn: ``action_fn(k, q, qd, ctx_k) -> (a (K, n), logdet (K,) or None)``, called
            at each integration step with the look-ahead step index ``k``.
        horizon: number of look-ahead steps H (>= 1).
        dt: look-ahead step [s or world steps].
        substeps: integration steps per look-ahead step.
    """
    check_range("horizon", horizon, 1)
    check_range("substeps", substeps, 1)
    K, n = q0.shape
    h = dt / substeps
    q, qd = q0.copy(), qd0.copy()
    qs = np.empty((K, horizon, n))
    qds = np.empty((K, horizon, n))
    logdet = np.zeros((K, horizon))
    ctxs = []
    for k in range(horizon):
        for j in range(substeps):
            ctx_now = ctx.predict(k * dt + j * h)
            a, ld = action_fn(k, q, qd, ctx_now)
            if ld is not None:
                logdet[:, k] += ld / substeps
            q, qd, _ = model.integrate(q, qd, a, h)
        qs[:, k] = q
        qds[:, k] = qd
        ctxs.append(ctx.predict((k + 1) * dt))
    kin = model.kinematics(qs.reshape(K * horizon, n), qds.reshape(K * horizon, n))
    P, d = kin.points.shape[1:]
    points = kin.points.reshape(K, horizon, P, d)
    return Trajectory(points, qs, qds, kin.radii, ctxs, logdet)


@dataclass(frozen=True)
class TaskCost:
    """The task cost of a rollout (paper, ``J_C``; ``lambda_pi = 0`` by default as in the paper).

    Attributes:
        goal_weight: weight of the mean goal distance over the horizon [1/unit].
        terminal_weight: weight of the goal distance at the last step [1/unit].
        collision_weight: cost of each look-ahead step spent in collision (clearance < margin).
        margin: clearance below which a step counts as a collision [unit].
        point: robot point whose distance to the goal is measured.
        lambda_pi: weight of ``log pi(a | beta, s)`` (HiPBI only; see the planner).
    """

    goal_weight: float = 1.0
    terminal_weight: float = 1.0
    collision_weight: float = 1000.0
    margin: float = 0.0
    point: int = 0
    lambda_pi: float = 0.0

    def __call__(self, traj: Trajectory) -> np.ndarray:
        """Cost of each rollout, (K,)."""
        K, H = traj.points.shape[:2]
        dist = np.empty((K, H))
        clear = np.empty((K, H))
        for k, c in enumerate(traj.contexts):
            p = traj.points[:, k]
            dist[:, k] = np.linalg.norm(p[:, self.point] - c.goal, axis=-1)
            clear[:, k] = min_clearance(p, traj.radii, c)
        cost = self.goal_weight * dist.mean(axis=1) + self.terminal_weight * dist[:, -1]
        cost = cost + self.collision_weight * np.mean(clear < self.margin, axis=1)
        if self.lambda_pi:
            # log pi(a*|beta, s) at the mode = 0.5 log det A - (n/2) log(2 pi).
            cost = cost - self.lambda_pi * 0.5 * traj.logdet.sum(axis=1)
        return cost
