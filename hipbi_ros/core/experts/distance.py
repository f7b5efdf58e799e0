"""Shared base of the obstacle experts: 1-D distance task maps, one per (point, obstacle) pair.

For a robot point ``p`` and an obstacle moving at velocity ``v``, the task map is the clearance
``s = dist(p, obstacle) - rho_p`` with ``J_s = n^T J_p`` (``n`` the outward unit normal) and
``sdot = n^T (pdot - v)``. The Gaussian (RMPflow's collision-avoidance RMP, Cheng et al. 2018,
App. D, in dimensionless form):

    metric  Lambda = weight * barrier(s / r_w) * gate(sdot)
    forcing mu     = gain * exp(-s / length) - damping * min(sdot, 0) / max(s / length, 0.1)

``barrier`` grows like ``r_w / s`` at the surface and vanishes at ``s >= r_w``; ``gate`` is ~1
while approaching and ``eps`` while moving away, so the expert only acts when moving towards
the obstacle. Penetration (``s <= 0``) is clipped to a small clearance so that everything stays
finite.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core.experts._shaping import approach_gate, barrier_weight
from hipbi_ros.core.experts.base import Expert
from hipbi_ros.core.types import Context, Kinematics, TaskGaussian, TaskMap


class Clearance(NamedTuple):
    """Clearances of robot points to obstacles.

    Attributes:
        s: clearance, (K, P, M).
        normal: outward unit normal, (K, P, M, d).
        rel_vel: point velocity relative to the obstacle, (K, P, M, d).
        curvature: ``d^2 s / dt^2`` not due to ``pdd`` (beyond ``n^T Jdot qdot``), (K, P, M).
    """

    s: np.ndarray
    normal: np.ndarray
    rel_vel: np.ndarray
    curvature: np.ndarray


@dataclass
class DistanceExpert(Expert):
    """Base of sphere / box / floor avoidance. Subclasses implement :meth:`clearance`.

    Attributes:
        weight: metric scale.
        r_w: range of influence [unit]; the metric is 0 beyond it.
        gain: repulsion at the surface [unit/s^2]; length: its decay length [unit].
        damping: braking gain on the approach speed [1/s].
        sigma_v: approach-speed scale of the gate [unit/s]; gate_eps: gate when leaving.
        points: indices of the robot points to protect (None: all).
        max_metric: cap on the metric so penetration stays finite.
    """

    weight: float = 1.0
    r_w: float = 0.2
    gain: float = 1.0
    length: float = 0.05
    damping: float = 1.0
    sigma_v: float = 0.5
    gate_eps: float = 1e-3
    points: Optional[list] = None
    max_metric: float = 1e6

    @abstractmethod
    def clearance(self, p: np.ndarray, pv: np.ndarray, radii: np.ndarray, ctx: Context) -> Clearance:
        """Clearances for points ``p`` (K, P, d) with velocities ``pv`` and radii (P,)."""

    def _select(self, kin: Kinematics):
        if self.points is None:
            return kin.points, kin.point_vel, kin.J, kin.Jdot_qdot, kin.radii
        i = np.asarray(self.points)
        return kin.points[:, i], kin.point_vel[:, i], kin.J[:, i], kin.Jdot_qdot[:, i], kin.radii[i]

    def task_map(self, kin: Kinematics, ctx: Context) -> TaskMap:
        p, pv, Jp, Jdqd, radii = self._select(kin)
        c = self.clearance(p, pv, radii, ctx)
        K, P, M = c.s.shape
        n = Jp.shape[-1]
        Js = np.matmul(c.normal, Jp).reshape(K, P * M, n)  # n^T J_p per (point, obstacle)
        sd = np.einsum("kpmd,kpmd->kpm", c.normal, c.rel_vel).reshape(K, P * M)
        jdq = (np.matmul(c.normal, Jdqd[..., None])[..., 0] + c.curvature).reshape(K, P * M)
        return TaskMap(c.s.reshape(K, P * M), sd, Js, jdq)

    def gaussian(self, tm: TaskMap, ctx: Context) -> TaskGaussian:
        s = np.maximum(tm.x, 1e-4 * self.r_w)
        sd = tm.xd
        lam = self.weight * barrier_weight(s, self.r_w) * approach_gate(sd, self.sigma_v, self.gate_eps)
        lam = np.minimum(lam, self.max_metric)
        closeness = np.maximum(s / self.length, 0.1)
        mu = self.gain * np.exp(-s / self.length) - self.damping * np.minimum(sd, 0.0) / closeness
        return TaskGaussian(mu, lam, diagonal=True)
