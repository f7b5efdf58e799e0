"""Expert base class: a Gaussian policy in a task space, pulled back to joint space.

An expert ``pi_i(a | s) = N(mu_i(s), Lambda_i(s)^-1)`` (paper, Sec. "Weighted superposition of
reactive policies") owns a task map ``x = phi(q)`` and a task-space Gaussian over
``xdd``. Since ``xdd = J qdd + Jdot qdot``, the expert pulled back to joint space is, in
natural form,

    A_i = J^T Lambda J,        b_i = J^T Lambda (mu - Jdot qdot),

which is what :mod:`hipbi_ros.core.blending` adds up with the temperatures ``beta``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from hipbi_ros.core.types import Context, Kinematics, Pullback, TaskGaussian, TaskMap

_EPOCH = [0]


def params_epoch() -> int:
    """A counter that grows whenever any expert's attribute is assigned.

    Compiled paths that read expert parameters once (:mod:`hipbi_ros.core.fast`) compare it
    to know when to read them again.
    """
    return _EPOCH[0]


class Expert(ABC):
    """One reactive expert. Subclasses implement :meth:`task_map` and :meth:`gaussian`.

    Attributes:
        name: unique name used on topics and in configs (e.g. ``goal``, ``spheres``).
    """

    name: str = "expert"

    def __setattr__(self, name, value):
        super().__setattr__(name, value)
        _EPOCH[0] += 1

    @abstractmethod
    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        """Evaluate ``phi`` on the batch. Returns a TaskMap with leading axis K."""

    @abstractmethod
    def gaussian(self, tm: TaskMap, ctx: Context) -> TaskGaussian:
        """Task-space Gaussian (forcing term, metric) at the task map's state."""

    def pullback(self, kin: Kinematics, ctx: Context) -> Pullback:
        """Pull the expert back to joint space: ``(J^T L J, J^T L (mu - Jdot qdot))``.

        Args:
            kin: batched robot kinematics, leading axis K.
            ctx: world context.

        Returns:
            Pullback with A (K, n, n) and b (K, n).
        """
        tm = self.task_map(kin, ctx)
        g = self.gaussian(tm, ctx)
        return pullback(tm, g)


def pullback(tm: TaskMap, g: TaskGaussian) -> Pullback:
    """Pull a task-space Gaussian back through its task map (see module docstring)."""
    r = g.mu - tm.Jdot_qdot  # (K, m)
    if g.diagonal:
        LJ = g.precision[..., :, None] * tm.J  # (K, m, n)
        b = np.einsum("km,kmn->kn", g.precision * r, tm.J)
    else:
        LJ = g.precision @ tm.J
        b = np.einsum("kmn,km->kn", tm.J, np.einsum("kij,kj->ki", g.precision, r))
    A = np.swapaxes(tm.J, -1, -2) @ LJ
    return Pullback(A, b)
