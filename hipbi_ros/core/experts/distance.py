"""Shared base of the obstacle experts: 1-D distance task maps, one per (point, obstacle) pair.

For a robot point ``p`` and an obstacle moving at velocity ``v``, the task map is the clearance
``s = dist(p, obstacle) - rho_p`` with ``J_s = n^T J_p`` (``n`` the outward unit normal) and
``sdot = n^T (pdot - v)``. The Gaussian (RMPflow's collision-avoidance RMP, Cheng et al. 2018,
App. D, in dimensionless form):

    metric  Lambda = weight * barrier(s / r_w) * gate(sdot)
    forcing mu     = gain * exp(-s / length) - damping * min(sdot, 0) / max(s / length, 0.1)
    capped damping: the damping term at most max_damping * |min(sdot, 0)|  (when max_damping > 0)
    braking mu     = max(mu, brake * min(sdot, 0)^2 / (2 s))        (when brake > 0)

``brake`` (dimensionless, default 0: off) asks for at least ``brake`` times the deceleration
that stops the approach ``sdot`` within the clearance ``s`` (1: stop at contact; 2: within
half of it). It is the ``sdot^2 / s`` shape of the obstacle geometry in geometric fabrics
(Ratliff et al. 2020). Without it the forcing term above, tuned for obstacles at rest, asks
for too little when an obstacle closes in at 0.3 m/s or more (README, "Fast spheres").

``max_damping`` [1/time unit] (default 0: no cap) bounds the damping term's rate, which grows
to ``10 damping`` at the surface. A rate beyond about ``1 / h`` for a control period ``h``
reverses the approach within one period instead of stopping it: between two obstacles the
point then bounces from one to the other every period (the planar maze at one step per
period: README, "Maze safety").

``barrier`` grows like ``r_w / s`` at the surface and vanishes at ``s >= r_w``; ``gate`` is ~1
while approaching and ``eps`` while moving away, so the expert only acts when moving towards
the obstacle. Penetration (``s <= 0``) is clipped to a small clearance so that everything stays
finite.

Since the metric is exactly 0 at ``s >= r_w``, :meth:`DistanceExpert.pullback` builds the task
map's Jacobian rows only for the (state, point, obstacle) triples within ``r_w`` and sums them
per state: the same ``(A, b)`` as the dense pull-back of every row (the other rows add exact
zeros), at a fraction of the cost, since few of the Panda's 30 spheres x 5 obstacles are near.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core.experts._shaping import approach_gate, barrier_weight
from hipbi_ros.core.experts.base import Expert, pullback as dense_pullback
from hipbi_ros.core.exceptions import ConfigError, check_range
from hipbi_ros.core.types import Context, Kinematics, Pullback, TaskGaussian, TaskMap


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
        brake: braking factor on the approach (see the module docstring); 0 = off.
        max_damping: cap on the damping term's rate [1/time unit]; 0 = no cap.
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
    brake: float = 0.0
    max_damping: float = 0.0

    def __post_init__(self):
        for field in ("brake", "max_damping"):
            name, v = f"experts.{self.name}.{field}", getattr(self, field)
            if isinstance(v, (bool, str)):  # float() would take True and "2"
                raise ConfigError(f"{name}: expected a number, got {v!r}")
            check_range(name, v, 0.0)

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

    def clearance_rows(self, p: np.ndarray, pv: np.ndarray, radii: np.ndarray, ctx: Context):
        """The clearance rows within range, ``s < r_w`` (the only ones with a metric), and any
        NaN rows (so that a NaN still reaches the solve, which then holds, as the dense form).

        Default: :meth:`clearance` of every row, then the rows in range; subclasses may compute
        only those.

        Returns:
            ``((k, i, j), Clearance)``: index arrays (R,) into the (K, P, M) rows, row-major (k
            sorted), and s (R,), normal (R, d), rel_vel (R, d), curvature (R,).
        """
        c = self.clearance(p, pv, radii, ctx)
        k, i, j = np.nonzero(~(c.s >= self.r_w))
        return (k, i, j), Clearance(c.s[k, i, j], c.normal[k, i, j], c.rel_vel[k, i, j],
                                    c.curvature[k, i, j])

    def pullback(self, kin: Kinematics, ctx: Context) -> Pullback:
        """``(J^T L J, J^T L (mu - Jdot qdot))`` over the rows within ``r_w`` only.

        Subclasses with a task map of their own (not :meth:`task_map` on the robot points) get
        the dense pull-back of the base class.

        Returns:
            Pullback with A (K, n, n), b (K, n).
        """
        if type(self).task_map is not DistanceExpert.task_map:
            return super().pullback(kin, ctx)
        K, n = kin.J.shape[0], kin.J.shape[-1]
        A = np.zeros((K, n, n))
        b = np.zeros((K, n))
        if self.points is None:
            idx, p, pv, radii = None, kin.points, kin.point_vel, kin.radii
        else:  # gather positions only; Jacobian rows are gathered for the rows in range
            idx = np.asarray(self.points)
            p, pv, radii = kin.points[:, idx], kin.point_vel[:, idx], kin.radii[idx]
        (k, i, j), c = self.clearance_rows(p, pv, radii, ctx)
        if k.size == 0:
            return Pullback(A, b)
        pi = i if idx is None else idx[i]
        nrm = c.normal[:, None, :]  # (R, 1, d)
        Js = np.matmul(nrm, kin.J[k, pi])  # (R, 1, n): n^T J_p, as in task_map
        sd = np.einsum("rd,rd->r", c.normal, c.rel_vel)
        jdq = np.matmul(nrm, kin.Jdot_qdot[k, pi][..., None])[:, 0, 0] + c.curvature
        tm = TaskMap(c.s[:, None], sd[:, None], Js, jdq[:, None])
        pb = dense_pullback(tm, self.gaussian(tm, ctx))
        if k.size == 1 or k[0] == k[-1]:  # one state (the controller): a plain sum
            A[k[0]] = pb.A.sum(axis=0)
            b[k[0]] = pb.b.sum(axis=0)
            return Pullback(A, b)
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
        rows = k[starts]
        A[rows] = np.add.reduceat(pb.A, starts, axis=0)
        b[rows] = np.add.reduceat(pb.b, starts, axis=0)
        return Pullback(A, b)

    def gaussian(self, tm: TaskMap, ctx: Context) -> TaskGaussian:
        s = np.maximum(tm.x, 1e-4 * self.r_w)
        sd = tm.xd
        lam = self.weight * barrier_weight(s, self.r_w) * approach_gate(sd, self.sigma_v, self.gate_eps)
        lam = np.minimum(lam, self.max_metric)
        closeness = np.maximum(s / self.length, 0.1)
        v = np.minimum(sd, 0.0)
        push = self.gain * np.exp(-s / self.length)
        damp = self.damping * v / closeness
        mu = push - damp
        if self.max_damping > 0.0:
            cap = -self.max_damping * v
            mu = np.where(-damp > cap, push + cap, mu)
        if self.brake > 0.0:
            mu = np.maximum(mu, self.brake * (v * v) / (2.0 * s))
        return TaskGaussian(mu, lam, diagonal=True)
