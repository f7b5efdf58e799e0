"""Self-collision avoidance: keep pairs of robot collision spheres on distant links apart.

For a sphere pair ``(a, b)`` the task map is the clearance ``s = |p_a - p_b| - rho_a - rho_b``
with ``n = (p_a - p_b) / |p_a - p_b|``, ``J_s = n^T (J_a - J_b)``, ``sdot = n^T w`` with
``w = pdot_a - pdot_b``, and ``Jdot qdot = n^T (Jdot_a - Jdot_b) qdot + (|w|^2 - (n.w)^2) /
|p_a - p_b|`` (the rotation of ``n``, as for moving spheres). The Gaussian is the shared barrier
of :mod:`hipbi_ros.core.experts.distance`.

Which pairs: ``pairs`` (Q, 2) robot-point indices; by default the Panda's
(:func:`hipbi_ros.core.models.panda.self_collision_pairs`: spheres on non-neighbouring bodies
that can come close within the joint limits, the hand against the base, link 1, 2, 4 and 5).

The metric is exactly 0 for pairs farther apart than ``r_w``, so :meth:`pullback` evaluates
Jacobians only for the pairs within range - the same result as the dense base-class pullback
(tested), at a fraction of the cost for the Panda's ~240 pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from hipbi_ros.core.exceptions import ShapeError
from hipbi_ros.core.experts.base import pullback as dense_pullback
from hipbi_ros.core.experts.distance import Clearance, DistanceExpert
from hipbi_ros.core.models.panda import self_collision_pairs
from hipbi_ros.core.types import Context, Kinematics, Pullback, TaskMap


@dataclass
class SelfCollisionAvoidance(DistanceExpert):
    """Repel robot sphere pairs (defaults tuned for the Panda [m, s]).

    Attributes:
        pairs: (Q, 2) robot-point index pairs; None: the Panda's default pairs.
        r_w: range of influence 0.12 m; gain 10 m/s^2 over length 0.04 m; damping 5 1/s;
            sigma_v 0.05 m/s, gate_eps 0.05: see :class:`DistanceExpert`. The range is wide
            because the hand sweeps past the base column at up to ~1 m/s.
    """

    pairs: Optional[np.ndarray] = None
    weight: float = 1.0
    r_w: float = 0.12
    gain: float = 10.0
    length: float = 0.04
    damping: float = 5.0
    sigma_v: float = 0.05
    gate_eps: float = 0.05
    name: str = "self_collision"

    def __post_init__(self):
        super().__post_init__()
        pairs = self_collision_pairs() if self.pairs is None else self.pairs
        pairs = np.asarray(pairs, dtype=int)
        if pairs.ndim != 2 or pairs.shape[1] != 2:
            raise ShapeError(f"pairs: expected shape (Q, 2), got {pairs.shape}")
        if np.any(pairs[:, 0] == pairs[:, 1]):
            raise ShapeError("pairs: a sphere cannot be paired with itself")
        self.pairs = pairs

    def _check(self, kin: Kinematics):
        P = kin.points.shape[1]
        if self.pairs.size and (self.pairs.max() >= P or self.pairs.min() < 0):
            raise ShapeError(
                f"pairs: indices must lie in [0, {P}) for {P} robot points, got "
                f"[{self.pairs.min()}, {self.pairs.max()}]"
            )

    def clearance(self, p, pv, radii, ctx: Context) -> Clearance:
        """Pair clearances for points ``p`` (K, P, d): s (K, Q, 1), normal (K, Q, 1, d)."""
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        c = pair_geometry(p[:, a], p[:, b], pv[:, a], pv[:, b], radii[a], radii[b])
        return Clearance(
            c.s[..., None], c.normal[:, :, None], c.rel_vel[:, :, None], c.curvature[..., None]
        )

    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        """Clearance of every pair, (K, Q), with J (K, Q, n)."""
        self._check(kin)
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        return pair_task_map(kin, (slice(None), a), (slice(None), b))

    def pullback(self, kin: Kinematics, ctx: Context) -> Pullback:
        """``(J^T L J, J^T L (mu - Jdot qdot))`` over the pairs within ``r_w`` only.

        Returns:
            Pullback with A (K, n, n), b (K, n).
        """
        self._check(kin)
        K, _, _, n = kin.J.shape
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        diff = kin.points[:, a] - kin.points[:, b]
        reach = self.r_w + kin.radii[a] + kin.radii[b]  # s < r_w  <=>  |diff| < reach
        k_idx, q_idx = np.nonzero(np.einsum("kqd,kqd->kq", diff, diff) < reach * reach)
        # np.nonzero is row-major, so k_idx is sorted.
        A = np.zeros((K, n, n))
        bvec = np.zeros((K, n))
        if k_idx.size == 0:
            return Pullback(A, bvec)
        tm = pair_task_map(kin, (k_idx, a[q_idx]), (k_idx, b[q_idx]))  # R rows
        tm = TaskMap(tm.x[:, None], tm.xd[:, None], tm.J[:, None], tm.Jdot_qdot[:, None])
        pb = dense_pullback(tm, self.gaussian(tm, ctx))
        # Sum the active rows of each state: contiguous segments of the sorted k_idx.
        starts = np.flatnonzero(np.r_[True, k_idx[1:] != k_idx[:-1]])
        rows = k_idx[starts]
        A[rows] = np.add.reduceat(pb.A, starts, axis=0)
        bvec[rows] = np.add.reduceat(pb.b, starts, axis=0)
        return Pullback(A, bvec)


def pair_geometry(pa, pb, va, vb, ra, rb) -> Clearance:
    """Clearance geometry of sphere pairs; any leading axes ``(...)``.

    Args:
        pa, pb: centres (..., d) [m]; va, vb: their velocities (..., d) [m/s];
        ra, rb: radii, broadcastable to (...) [m].

    Returns:
        Clearance with s (...), normal (..., d) (from b to a), rel_vel (..., d) and the
        curvature ``(|w|^2 - (n.w)^2) / |pa - pb|`` (...).
    """
    diff = pa - pb
    dist = np.linalg.norm(diff, axis=-1)
    safe = np.maximum(dist, 1e-9)
    n = diff / safe[..., None]
    w = va - vb
    nw = np.sum(n * w, axis=-1)
    curv = (np.sum(w * w, axis=-1) - nw * nw) / safe
    return Clearance(dist - ra - rb, n, w, curv)


def pair_task_map(kin: Kinematics, ia: tuple, ib: tuple) -> TaskMap:
    """Task map of the pairs of robot points indexed by ``kin.points[ia]``, ``kin.points[ib]``.

    ``ia`` / ``ib`` index the leading (K, P) axes, e.g. ``(slice(None), a)`` for every state
    or ``(k_idx, a_idx)`` for gathered rows; the result has the indexed leading shape.
    """
    r_a = kin.radii[ia[1]]
    r_b = kin.radii[ib[1]]
    c = pair_geometry(kin.points[ia], kin.points[ib], kin.point_vel[ia], kin.point_vel[ib],
                      r_a, r_b)
    Js = np.einsum("...d,...dn->...n", c.normal, kin.J[ia] - kin.J[ib])
    sd = np.sum(c.normal * c.rel_vel, axis=-1)
    jdq = np.sum(c.normal * (kin.Jdot_qdot[ia] - kin.Jdot_qdot[ib]), axis=-1) + c.curvature
    return TaskMap(c.s, sd, Js, jdq)
