"""Batched rollouts over the look-ahead horizon and the task cost that scores them.

A rollout integrates a population of K states for ``horizon`` look-ahead steps of ``dt`` (each
split into ``substeps`` integration steps), with the world predicted by the constant-velocity
model (:meth:`Context.predict`). One vectorised call per integration step serves the whole
population. The cost is the paper's task cost ``J_C = sum_k c_k`` (goal distance and
collision), averaged over the horizon, plus a terminal goal term. A step is in collision when a
robot point comes within ``margin`` of an obstacle or, for a robot with self-collision sphere
pairs (the Panda), two paired spheres come within ``self_margin`` of each other. The
constant-velocity forecast misses an obstacle that stops or turns back (after a reversal at
``tau`` it is off by ``2 |v| (t - tau)`` at look-ahead time ``t``); with ``margin_growth > 0``
a moving obstacle has an uncertainty band ``g(t) = min(margin_growth |v| t,
margin_growth_cap)`` beyond the margin, and a step whose clearance ``c`` falls into it counts
as the share ``(margin + g - c) / g`` of a collision step (the chance of a collision if the
forecast's error were uniform in [0, g]).

:func:`simulate` and :class:`TaskCost` with :func:`trajectory_clearance` and
:func:`pair_clearance` are the reference.
:class:`PolicyRollout` is the planner's rollout piece for a blended policy: for a Panda served
by the compiled path it rolls the whole population out in one compiled call
(:mod:`hipbi_ros.core.fast.rollout`) and offers the compiled clearance, else it runs
:func:`simulate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

import numpy as np

from hipbi_ros.core.exceptions import ShapeError, check_range
from hipbi_ros.core.geometry import max_last, norm_last
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.types import Context


class Forecast(NamedTuple):
    """The world over the look-ahead under the constant-velocity model, computed once per
    planning cycle (it is the same for every iCEM iteration and every sample).

    Attributes:
        step_contexts: context at the start of each integration step, H * substeps entries.
        end_contexts: context at the end of each look-ahead step, H entries.
        goals: (H, d) goal at the end of each look-ahead step.
        sphere_centers: (H, M, d); sphere_radii: (M,).
        box_centers: (H, B, d); box_half: (B, d).
        floor_height: floor height or None.
        times: (H,) look-ahead time at the end of each look-ahead step [s or world steps].
        sphere_velocities: (M, d); box_velocities: (B, d), the forecast's constant velocities.
    """

    step_contexts: list
    end_contexts: list
    goals: np.ndarray
    sphere_centers: np.ndarray
    sphere_radii: np.ndarray
    box_centers: np.ndarray
    box_half: np.ndarray
    floor_height: object
    times: np.ndarray
    sphere_velocities: np.ndarray
    box_velocities: np.ndarray


def forecast(ctx: Context, horizon: int, dt: float, substeps: int = 1) -> Forecast:
    """Predict the world for a rollout of ``horizon`` steps of ``dt`` (see :class:`Forecast`)."""
    check_range("horizon", horizon, 1)
    check_range("substeps", substeps, 1)
    h = dt / substeps
    steps = [ctx.predict(k * dt + j * h) for k in range(horizon) for j in range(substeps)]
    ends = [ctx.predict((k + 1) * dt) for k in range(horizon)]
    return Forecast(
        steps,
        ends,
        np.stack([c.goal for c in ends]),
        np.stack([c.spheres.centers for c in ends]),
        ctx.spheres.radii,
        np.stack([c.boxes.centers for c in ends]),
        ctx.boxes.half_extents,
        ctx.floor_height,
        dt * np.arange(1, horizon + 1),
        ctx.spheres.velocities,
        ctx.boxes.velocities,
    )


class Trajectory(NamedTuple):
    """Result of a rollout.

    Attributes:
        points: robot points at every look-ahead step, (K, H, P, d).
        q, qd: joint state at every look-ahead step, (K, H, n).
        radii: robot point radii, (P,).
        contexts: the predicted world at the end of each look-ahead step, H entries.
        logdet: ``log det A`` of the blended precision at each step, (K, H) (0 if not asked).
        forecast: the forecast the rollout used.
    """

    points: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    radii: np.ndarray
    contexts: list
    logdet: np.ndarray
    forecast: Forecast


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
    fc: Forecast = None,
    kinematics: Optional[Callable] = None,
) -> Trajectory:
    """Roll a batch forward.

    Args:
        model: robot model (limits enforced at every integration step).
        q0, qd0: (K, n) start states.
        ctx: world now.
        action_fn: ``action_fn(k, q, qd, ctx_k) -> (a (K, n), logdet (K,) or None)``, called
            at each integration step with the look-ahead step index ``k``; it may return a third
            item, the :class:`Kinematics` it evaluated at ``(q, qd)``, whose points then serve
            the previous look-ahead step's end (so the cost needs no second kinematics pass
            over the whole horizon, only one for the last step).
        horizon: number of look-ahead steps H (>= 1).
        dt: look-ahead step [s or world steps].
        substeps: integration steps per look-ahead step.
        fc: precomputed :func:`forecast` of ``ctx`` (computed here when None).
        kinematics: ``kinematics(q, qd) -> Kinematics`` for the points the cost needs
            (default ``model.kinematics``; the policy's compiled one when it has it).
    """
    kinematics = model.kinematics if kinematics is None else kinematics
    if fc is None:
        fc = forecast(ctx, horizon, dt, substeps)
    K, n = q0.shape
    h = dt / substeps
    q, qd = q0, qd0
    qs = np.empty((K, horizon, n))
    qds = np.empty((K, horizon, n))
    logdet = np.zeros((K, horizon))
    step_points = []  # points at the end of look-ahead steps 0 .. H-2, from action_fn
    i = 0
    for k in range(horizon):
        for j in range(substeps):
            out = action_fn(k, q, qd, fc.step_contexts[i])
            a, ld = out[0], out[1]
            if j == 0 and k > 0 and len(out) > 2:
                step_points.append(out[2].points)  # (q, qd) ended look-ahead step k - 1
            i += 1
            if ld is not None:
                logdet[:, k] += ld / substeps
            q, qd, _ = model.integrate(q, qd, a, h)
        qs[:, k] = q
        qds[:, k] = qd
    if len(step_points) == horizon - 1:
        kin = kinematics(q, qd)  # the last step's end
        points = np.stack(step_points + [kin.points], axis=1)  # (K, H, P, d)
    else:
        kin = kinematics(qs.reshape(K * horizon, n), qds.reshape(K * horizon, n))
        P, d = kin.points.shape[1:]
        points = kin.points.reshape(K, horizon, P, d)
    return Trajectory(points, qs, qds, kin.radii, fc.end_contexts, logdet, fc)


def trajectory_clearance(points: np.ndarray, radii: np.ndarray, fc: Forecast,
                         idx: Optional[np.ndarray] = None) -> np.ndarray:
    """Smallest clearance at each look-ahead step, vectorised over the horizon.

    Args:
        points: (K, H, P, d) robot points; radii: (P,).
        fc: the forecast of the rollout.
        idx: indices of the points that count (None: all).

    Returns:
        (K, H) clearance (+inf without obstacles), negative in collision.
    """
    if idx is not None:
        idx = np.asarray(idx)
        points, radii = points[:, :, idx], radii[idx]
    K, H = points.shape[:2]
    out = np.full((K, H), np.inf)
    if fc.sphere_radii.shape[0]:
        diff = points[:, :, :, None, :] - fc.sphere_centers[None, :, None]  # (K,H,P,M,d)
        d = np.sqrt(np.einsum("khpmd,khpmd->khpm", diff, diff))
        d = d - fc.sphere_radii - radii[:, None]
        out = np.minimum(out, d.min(axis=(-1, -2)))
    if fc.box_half.shape[0]:
        rel = points[:, :, :, None, :] - fc.box_centers[None, :, None]  # (K,H,P,B,d)
        u = np.abs(rel) - fc.box_half
        outside = norm_last(np.maximum(u, 0.0))
        sdf = outside + np.minimum(max_last(u), 0.0)
        out = np.minimum(out, (sdf - radii[:, None]).min(axis=(-1, -2)))
    if fc.floor_height is not None and points.shape[-1] == 3:
        d = points[..., 2] - fc.floor_height - radii
        out = np.minimum(out, d.min(axis=-1))
    return out


def pair_clearance(points: np.ndarray, radii: np.ndarray, pairs) -> np.ndarray:
    """Smallest clearance ``|p_a - p_b| - r_a - r_b`` over robot sphere pairs at each
    look-ahead step (the clearance of
    :class:`~hipbi_ros.core.experts.self_collision.SelfCollisionAvoidance`).

    Args:
        points: (K, H, P, d) robot points [m]; radii: (P,) [m].
        pairs: (Q, 2) robot-point index pairs.

    Returns:
        (K, H) clearance [m] (+inf without pairs), negative where two spheres overlap.
    """
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    K, H = points.shape[:2]
    if pairs.shape[0] == 0:
        return np.full((K, H), np.inf)
    a, b = pairs[:, 0], pairs[:, 1]
    diff = points[:, :, a] - points[:, :, b]  # (K, H, Q, d)
    s = np.sqrt(np.einsum("khqd,khqd->khq", diff, diff)) - radii[a] - radii[b]
    return s.min(axis=-1)


@dataclass(frozen=True)
class TaskCost:
    """The task cost of a rollout (paper, ``J_C``; ``lambda_pi = 0`` by default as in the paper).

    Attributes:
        goal_weight: weight of the mean goal distance over the horizon [1/unit].
        terminal_weight: weight of the goal distance at the last step [1/unit].
        collision_weight: cost of each look-ahead step spent in collision (clearance < margin).
        margin: clearance below which a step counts as a collision [unit].
        margin_growth: growth of a moving obstacle's uncertainty band per unit of the
            distance it moves along the forecast (>= 0, dimensionless): at look-ahead time
            ``t`` an obstacle of speed ``|v|`` has the band ``g = min(margin_growth |v| t,
            margin_growth_cap)`` beyond ``margin``, and a step with clearance ``c`` in it
            counts as ``(margin + g - c) / g`` of a collision step (1 within ``margin``, as
            before). It covers the forecast's error when an obstacle stops or turns back
            without being told where it would, and keeps the planner off the margin of a fast
            obstacle. 0 (the default): ``margin`` for every obstacle, the paper's cost.
        margin_growth_cap: widest band [unit] (>= 0; default unbounded).
        point: robot point whose distance to the goal is measured.
        lambda_pi: weight of ``log pi(a | beta, s)`` (HiPBI only; see the planner).
        points: robot points whose clearance counts (None: all), e.g. the Panda's moving
            spheres without the fixed base spheres that rest on the table.
        pairs: (Q, 2) robot-point index pairs whose self-collision clearance counts, as
            tuples (the Panda: its self-collision expert's pairs); None: no self-collision
            term (the planar worlds).
        self_margin: pair clearance below which a step counts as a collision [m] (used only
            with ``pairs``). Apart from ``margin``, which is tuned to the obstacles'
            constant-velocity forecast error; this one covers what the spheres miss of the
            link meshes (PyBullet reported a link2-hand contact at a sphere clearance of
            5 mm), so 0.01 m.
    """

    goal_weight: float = 1.0
    terminal_weight: float = 1.0
    collision_weight: float = 1000.0
    margin: float = 0.0
    point: int = 0
    lambda_pi: float = 0.0
    points: Optional[tuple] = None
    pairs: Optional[tuple] = None
    self_margin: float = 0.01
    margin_growth: float = 0.0
    margin_growth_cap: float = math.inf

    def __post_init__(self):
        check_range("self_margin", self.self_margin)
        check_range("margin_growth", self.margin_growth, 0.0)
        if self.margin_growth_cap != math.inf:  # unbounded is allowed, not NaN or negative
            check_range("margin_growth_cap", self.margin_growth_cap, 0.0)
        if self.pairs is not None:
            arr = np.asarray(self.pairs)
            if arr.size == 0:
                arr = arr.reshape(0, 2)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.dtype.kind not in "iu":
                raise ShapeError(
                    f"pairs: expected (Q, 2) integer point indices, got shape {arr.shape} "
                    f"of {arr.dtype}"
                )
            object.__setattr__(self, "pairs", tuple(map(tuple, arr.tolist())))

    def __call__(self, traj: Trajectory, clearance: Callable = trajectory_clearance,
                 self_clearance: Callable = pair_clearance,
                 band: Optional[Callable] = None) -> np.ndarray:
        """Cost of each rollout, (K,).

        Args:
            traj: the rollouts.
            clearance: ``clearance(points, radii, fc, idx) -> (K, H)``, the signature of
                :func:`trajectory_clearance` (the default, the reference); the planner passes
                the compiled one of :class:`PolicyRollout`.
            self_clearance: ``self_clearance(points, radii, pairs) -> (K, H)``, the signature
                of :func:`pair_clearance` (the default, the reference); used when ``pairs``
                is set.
            band: ``band(points, radii, fc, idx, margin, g_sph, g_box) -> (K, H) or None``,
                a one-pass :meth:`obstacle_collisions` with ``margin_growth`` (the planner
                passes :meth:`PolicyRollout.band_collisions`); None: per obstacle with
                ``clearance``.
        """
        fc = traj.forecast
        dist = np.linalg.norm(traj.points[:, :, self.point] - fc.goals[None], axis=-1)  # (K, H)
        hit = self.obstacle_collisions(traj, clearance, band)
        if self.pairs is not None:
            hit = np.maximum(hit, self_clearance(traj.points, traj.radii, self.pairs)
                             < self.self_margin)
        cost = self.goal_weight * dist.mean(axis=1) + self.terminal_weight * dist[:, -1]
        cost = cost + self.collision_weight * np.mean(hit, axis=1)
        if self.lambda_pi:
            # log pi(a*|beta, s) at the mode = 0.5 log det A - (n/2) log(2 pi).
            cost = cost - self.lambda_pi * 0.5 * traj.logdet.sum(axis=1)
        return cost

    def bands(self, fc: Forecast) -> tuple:
        """Width of each obstacle's uncertainty band at each look-ahead step, ``g`` of
        ``margin_growth``: ((H, M) spheres, (H, B) boxes) [unit], 0 for those at rest."""

        def band(velocities):
            speed = np.linalg.norm(np.asarray(velocities, float), axis=-1)  # (N,)
            return np.minimum(self.margin_growth * fc.times[:, None] * speed,
                              self.margin_growth_cap)

        return band(fc.sphere_velocities), band(fc.box_velocities)

    def obstacle_collisions(self, traj: Trajectory, clearance: Callable = trajectory_clearance,
                            band: Optional[Callable] = None) -> np.ndarray:
        """Share of a collision step of each look-ahead step, (K, H): bool (clearance <
        ``margin``) without ``margin_growth``, else in [0, 1] (see ``margin_growth``).

        ``clearance`` is as in :meth:`__call__`. With ``margin_growth`` it is called once for
        the obstacles at rest and the floor, and once for each moving obstacle alone (the
        clearance functions take radii per obstacle, not per step, so the bands cannot be
        folded into the radii).
        """
        fc, pts, radii, idx = traj.forecast, traj.points, traj.radii, self.points
        if self.margin_growth == 0.0:
            return clearance(pts, radii, fc, idx) < self.margin
        g_sph, g_box = self.bands(fc)
        if band is not None:
            out = band(pts, radii, fc, idx, self.margin, g_sph, g_box)
            if out is not None:
                return out
        ms, mb = np.any(g_sph > 0.0, axis=0), np.any(g_box > 0.0, axis=0)  # moving ones
        H, d = fc.sphere_centers.shape[0], fc.sphere_centers.shape[-1]
        no_box = dict(box_centers=np.zeros((H, 0, d)), box_half=np.zeros((0, d)))
        no_sph = dict(sphere_centers=np.zeros((H, 0, d)), sphere_radii=np.zeros(0))
        rest = fc._replace(sphere_centers=fc.sphere_centers[:, ~ms],
                           sphere_radii=fc.sphere_radii[~ms],
                           box_centers=fc.box_centers[:, ~mb], box_half=fc.box_half[~mb])
        out = (clearance(pts, radii, rest, idx) < self.margin).astype(float)
        alone = [(fc._replace(sphere_centers=fc.sphere_centers[:, m:m + 1],
                              sphere_radii=fc.sphere_radii[m:m + 1], floor_height=None,
                              **no_box), g_sph[:, m]) for m in np.flatnonzero(ms)]
        alone += [(fc._replace(box_centers=fc.box_centers[:, b:b + 1],
                               box_half=fc.box_half[b:b + 1], floor_height=None, **no_sph),
                   g_box[:, b]) for b in np.flatnonzero(mb)]
        for one, g in alone:
            c = clearance(pts, radii, one, idx)
            share = np.where(c < self.margin, 1.0, 0.0)
            inside = g > 0.0  # (H,) every step of a moving obstacle but a zero look-ahead
            share[:, inside] = np.clip((self.margin + g[inside] - c[:, inside]) / g[inside],
                                       0.0, 1.0)
            out = np.fmax(out, share)  # a NaN clearance does not count, as without growth
        return out


class PolicyRollout:
    """Rollouts of a :class:`~hipbi_ros.core.policy.BlendedPolicy` for a population of
    temperature schedules, from one start state in one forecast world (the planner's rollout
    piece; sampling and cost stay outside).

    When the policy's compiled path has a compiled rollout (the Panda's, see
    :mod:`hipbi_ros.core.fast`), the whole population is integrated over the horizon by one
    compiled call (:func:`hipbi_ros.core.fast.rollout.panda_rollout`) and the clearance is
    compiled too;
    otherwise :func:`simulate` with :meth:`BlendedPolicy.step` (the reference) runs. Both give
    the same trajectories to rounding.

    Args:
        policy: the blended policy.
        horizon: look-ahead steps H; dt: look-ahead step [s]; substeps: integration steps
            per look-ahead step.
        threads: threads of the compiled rollout (1: the calling thread only).
    """

    def __init__(self, policy, horizon: int, dt: float, substeps: int = 1, threads: int = 1):
        check_range("horizon", horizon, 1)
        check_range("substeps", substeps, 1)
        check_range("threads", threads, 1)
        self.policy = policy
        self.horizon, self.dt, self.substeps = int(horizon), float(dt), int(substeps)
        self.threads = int(threads)
        self._start = None
        self._world = None
        self._path = None
        self._radii = None

    def reset(self, q: np.ndarray, qd: np.ndarray, ctx: Context,
              fc: Optional[Forecast] = None) -> Forecast:
        """Set the start state (1, n) and the world; packs the forecast once for the cycle.

        Returns:
            the forecast (computed when ``fc`` is None).
        """
        if fc is None:
            fc = forecast(ctx, self.horizon, self.dt, self.substeps)
        self._start = (q[:1], qd[:1], ctx, fc)
        path = self.policy.fast_path()
        self._path, self._world = path, None
        # A compiled path with a compiled rollout (``rollout_world``, ``rollout``,
        # ``clearance``, as PandaFastPath) packs the forecast once for the cycle.
        if path is not None and hasattr(path, "rollout_world"):
            self._world = path.rollout_world(fc)
            # The point radii of the trajectories, as simulate() takes them from kinematics.
            self._radii = self.policy.kinematics(q[:1], qd[:1]).radii
        return fc

    @property
    def compiled(self) -> bool:
        """Whether the compiled rollout serves the current world."""
        return self._world is not None

    def __call__(self, beta: np.ndarray, want_logdet: bool = False) -> Trajectory:
        """Roll out N schedules ``beta`` (N, S, E), already checked (S segments over H).

        The compiled path returns arrays that the next call of the same N reuses.
        """
        if self._start is None:
            raise RuntimeError("PolicyRollout: call reset(q, qd, ctx) first")
        q, qd, ctx, fc = self._start
        N, S = beta.shape[:2]
        H = self.horizon
        policy = self.policy
        if self._world is not None and policy.fast_path() is self._path:
            out = self._path.rollout(
                np.repeat(q, N, 0), np.repeat(qd, N, 0), self._world, beta, H,
                self.dt / self.substeps, self.substeps, policy.ridge, want_logdet,
                self.threads)
            if out is not None:
                qs, qds, points, logdet = out
                return Trajectory(points, qs, qds, self._radii, fc.end_contexts, logdet, fc)
        seg = [np.ascontiguousarray(beta[:, i]) for i in range(S)]

        def action(k, qk, qdk, ctx_k):
            # simulate reuses the step's kinematics points for the cost.
            return policy.step(qk, qdk, ctx_k, seg[k * S // H], want_logdet)

        return simulate(policy.model, np.repeat(q, N, 0), np.repeat(qd, N, 0), ctx, action, H,
                        self.dt, self.substeps, fc, kinematics=policy.kinematics)

    def clearance(self, points: np.ndarray, radii: np.ndarray, fc: Forecast,
                  idx=None) -> np.ndarray:
        """:func:`trajectory_clearance`, compiled when the compiled rollout serves the world."""
        if self._world is not None:
            return self._path.clearance(points, radii, fc, idx)
        return trajectory_clearance(points, radii, fc, idx)

    def band_collisions(self, points, radii, fc: Forecast, idx, margin: float, g_sph, g_box):
        """:meth:`TaskCost.obstacle_collisions` with bands, compiled in one pass when the
        compiled rollout serves the world and the compiled path has it (the Panda's); None
        otherwise (the cost then computes it with :meth:`clearance`)."""
        if self._world is not None and hasattr(self._path, "band_collisions"):
            return self._path.band_collisions(points, radii, fc, idx, margin, g_sph, g_box)
        return None

    def self_clearance(self, points: np.ndarray, radii: np.ndarray, pairs) -> np.ndarray:
        """:func:`pair_clearance`, compiled when the compiled rollout serves the world and
        the compiled path has it (the Panda's)."""
        if self._world is not None and hasattr(self._path, "self_clearance"):
            return self._path.self_clearance(points, radii, pairs)
        return pair_clearance(points, radii, pairs)
