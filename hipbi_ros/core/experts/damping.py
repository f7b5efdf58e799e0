"""Velocity damping and speed limit in joint space.

Task map: identity ``x = q``. Forcing term: ``mu = -gain * qd - limit_gain * excess``, where the
excess is the part of each ``|qd_j|`` above ``ratio * v_max_j`` (signed). Metric: ``weight`` plus a
term growing as ``|qd_j|`` nears ``v_max_j``, diagonal. With ``v_max`` None it is plain damping.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from hipbi_ros.core.experts.base import Expert
from hipbi_ros.core.types import Context, Kinematics, Pullback, TaskGaussian, TaskMap


def identity_task_map(kin: Kinematics) -> TaskMap:
    """``x = q``: J = I, Jdot qdot = 0; (K, n)."""
    K, n = kin.q.shape
    J = np.broadcast_to(np.eye(n), (K, n, n))
    return TaskMap(kin.q, kin.qd, J, np.zeros_like(kin.q))


@dataclass
class Damping(Expert):
    """Joint-space damping with an optional soft speed limit.

    Attributes:
        gain: damping [1/s].
        weight: base metric.
        v_max: per-joint speed limit, (n,) [unit/s] or None.
        ratio: the limit term starts at ``ratio * v_max``.
        limit_gain: deceleration gain on the excess [1/s].
        limit_weight: extra metric at the limit.
    """

    gain: float = 1.0
    weight: float = 1.0
    v_max: Optional[np.ndarray] = None
    ratio: float = 0.8
    limit_gain: float = 10.0
    limit_weight: float = 10.0
    name: str = "damping"

    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        return identity_task_map(kin)

    def pullback(self, kin: Kinematics, ctx: Context) -> Pullback:
        """``(diag(w), w mu)``: the identity task map's pull-back written out (the dense
        ``J^T W J`` with ``J = I`` gives exactly these values).

        Returns:
            Pullback with A (K, n, n), b (K, n).
        """
        K, n = kin.q.shape
        g = self.gaussian(TaskMap(kin.q, kin.qd, None, None), ctx)
        A = np.zeros((K, n, n))
        A[:, np.arange(n), np.arange(n)] = g.precision
        return Pullback(A, g.precision * g.mu)

    def gaussian(self, tm: TaskMap, ctx: Context) -> TaskGaussian:
        qd = tm.xd
        mu = -self.gain * qd
        w = np.full_like(qd, self.weight)
        if self.v_max is not None:
            vmax = np.asarray(self.v_max, dtype=float)
            soft = self.ratio * vmax
            over = np.maximum(np.abs(qd) - soft, 0.0)
            frac = over / np.maximum(vmax - soft, 1e-9)
            mu = mu - self.limit_gain * np.sign(qd) * over
            w = w + self.limit_weight * np.minimum(frac, 10.0) ** 2
        return TaskGaussian(mu, w, diagonal=True)
