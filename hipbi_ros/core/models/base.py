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

_INTEGRATOR: list = []  # [kernel or None] per process, see compiled_integrator()


def compiled_integrator():
    """The compiled integration kernel (ahead of time when built, see
    :mod:`hipbi_ros.core.fast.aot`), or None: numba absent, or ``HIPBI_FAST=0``."""
    from hipbi_ros.core import fast as fast_pkg

    if not fast_pkg.env_enabled():
        return None
    if not _INTEGRATOR:
        kernel = None
        if fast_pkg.tick_available():
            from hipbi_ros.core.fast.aot import tick_kernel

            kernel = tick_kernel("integrate_into")
        _INTEGRATOR.append(kernel)
    return _INTEGRATOR[0]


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

        Compiled (:mod:`hipbi_ros.core.fast.integrator`, bit for bit
        :meth:`integrate_reference`) for (K, n) float64 arrays when the fast path is
        available and ``HIPBI_FAST`` does not say 0; other inputs take the reference.

        Returns:
            (q_next (K, n), qd_next (K, n), a_applied (K, n)).
        """
        kernel = compiled_integrator()
        if kernel is not None and self._reference_rules():
            shape = np.shape(q)
            if (len(shape) == 2 and shape[1] == self.dof and np.shape(qd) == shape
                    and np.shape(a) == shape and isinstance(dt, (float, int))
                    and not isinstance(dt, bool)):
                q, qd, a = (np.ascontiguousarray(x, dtype=np.float64) for x in (q, qd, a))
                lim = self._limit_arrays()
                out = (np.empty(shape), np.empty(shape), np.empty(shape))
                kernel(q, qd, a, float(dt), *lim, *out)
                return out
        return self.integrate_reference(q, qd, a, dt)

    def _reference_rules(self) -> bool:
        """Whether this class integrates by the base rules (the compiled port's): a
        subclass that redefines them keeps its own code."""
        cls = type(self)
        return (cls.clip_acceleration is RobotModel.clip_acceleration
                and cls.integrate_reference is RobotModel.integrate_reference)

    def _limit_arrays(self) -> tuple:
        """``(a_max, v_max, q_min, q_max)`` as float64 C arrays, converted once while the
        attributes keep their objects (the compiled kernel's argument check then sees the
        same arrays on every call)."""
        src = (self.a_max, self.v_max, self.q_min, self.q_max)
        cached = getattr(self, "_limit_cache", None)
        if cached is None or any(x is not y for x, y in zip(cached[0], src)):
            cached = (src, tuple(np.ascontiguousarray(x, dtype=np.float64) for x in src))
            self._limit_cache = cached
        return cached[1]

    def integrate_reference(self, q, qd, a, dt: float):
        """:meth:`integrate` in numpy (the reference of the compiled port)."""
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
