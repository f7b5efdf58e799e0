"""Robot model interface: batched kinematics of the points experts look at, and integration.

The action is the joint acceleration ``a = qdd`` (paper, Sec. "Riemannian Motion Policies").
``integrate`` is a semi-implicit Euler step that enforces the model's limits whatever the
experts or planner asked for: acceleration clipped to ``a_max``, velocity to ``v_max``, position
to ``[q_min, q_max]`` (velocity that would leave the range is removed).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from hipbi_ros.core.exceptions import ShapeError, check_finite
from hipbi_ros.core.types import Kinematics


class RobotModel(ABC):
    """A robot as the core sees it.

    Attributes:
        dof: joint-space dimension n.
        a_max: (n,) acceleration limit [unit/s^2].
        v_max: (n,) velocity limit [unit/s].
        q_min, q_max: (n,) position limits (may be -inf / inf).
        joint_names: names of the n joints (used on ROS topics).
    """

    dof: int
    a_max: np.ndarray
    v_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    joint_names: tuple

    @abstractmethod
    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        """Batched kinematics at q (K, n), qd (K, n)."""

    def check_state(self, q, qd):
        """Return (q, qd) as (K, n) float arrays; raise ShapeError on a wrong shape."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        qd = np.atleast_2d(np.asarray(qd, dtype=float))
        if q.shape[-1] != self.dof or qd.shape != q.shape or q.ndim != 2:
            raise ShapeError(
                f"state: expected q and qd of shape (K, {self.dof}), got {q.shape} and {qd.shape}"
            )
        return q, qd

    def check_finite_state(self, q, qd):
        """:meth:`check_state`, and NonFiniteError for a NaN or inf entry."""
        q, qd = self.check_state(q, qd)
        check_finite("q", q)
        check_finite("qd", qd)
        return q, qd

    def clip_acceleration(self, a: np.ndarray) -> np.ndarray:
        """Clip (K, n) accelerations to ``a_max``; non-finite entries become 0."""
        a = np.where(np.isfinite(a), a, 0.0)
        # np.clip's own dispatch costs more than the clip on (K, n): min(max()) is the same.
        return np.minimum(np.maximum(a, -self.a_max), self.a_max)

    def integrate(self, q, qd, a, dt: float):
        """One semi-implicit Euler step of ``dt`` [s] within the limits.

        Returns:
            (q_next (K, n), qd_next (K, n), a_applied (K, n)).
        """
        a = self.clip_acceleration(a)
        qd_n = np.minimum(np.maximum(qd + dt * a, -self.v_max), self.v_max)
        q_n = q + dt * qd_n
        lo = q_n < self.q_min
        hi = q_n > self.q_max
        if (lo | hi).any():
            q_n = np.minimum(np.maximum(q_n, self.q_min), self.q_max)
            qd_n = np.where(lo & (qd_n < 0) | hi & (qd_n > 0), 0.0, qd_n)
        a_applied = (qd_n - qd) / dt
        return q_n, qd_n, a_applied
