"""The compiled fast path of a :class:`PandaModel` with its experts.

:class:`PandaFastPath` packs the model's kinematic constants and the experts' parameters into
the flat arrays the numba kernels read (:mod:`~hipbi_ros.core.fast.experts` describes the
layout), converts each :class:`Context` to arrays, and calls the kernels. It is built only for
what the kernels compute exactly as the numpy reference: the model a :class:`PandaModel` and
every expert exactly one of the eight classes of :mod:`hipbi_ros.core.experts.panda_set` with
finite parameters and valid indices (:func:`unsupported_reason` says why not otherwise, and the
policy then keeps the reference). Contexts the kernels do not cover (not 3-D) return None, and
the caller evaluates the reference.

Expert parameters are read when the path is built; :class:`~hipbi_ros.core.policy.
BlendedPolicy` rebuilds it when any expert attribute is assigned (see
:func:`hipbi_ros.core.experts.base.params_epoch`). Changing an expert's array in place (e.g.
``expert.q_min[0] = ...``) is not seen.
"""

from __future__ import annotations

import numbers
import threading
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core.blending import solve_spd
from hipbi_ros.core.experts.boxes import BoxAvoidance
from hipbi_ros.core.experts.damping import Damping
from hipbi_ros.core.experts.floor import FloorAvoidance
from hipbi_ros.core.experts.goal import GoalAttractor
from hipbi_ros.core.experts.joint_limits import JointLimitAvoidance
from hipbi_ros.core.experts.self_collision import SelfCollisionAvoidance
from hipbi_ros.core.experts.spheres import SphereAvoidance
from hipbi_ros.core.experts.velocity_limits import VelocityLimits
from hipbi_ros.core.fast import layout as kx
from hipbi_ros.core.fast.aot import tick_kernel
from hipbi_ros.core.types import Kinematics, Pullback

#: Expert class -> kernel kind. Exact classes only: a subclass may change the math.
KINDS = {
    GoalAttractor: kx.GOAL,
    SphereAvoidance: kx.SPHERES,
    BoxAvoidance: kx.BOXES,
    FloorAvoidance: kx.FLOOR,
    SelfCollisionAvoidance: kx.SELF_COLLISION,
    JointLimitAvoidance: kx.JOINT_LIMITS,
    Damping: kx.DAMPING,
    VelocityLimits: kx.DAMPING,
}
#: Samples per compiled step call in the rollouts (their work arrays stay in cache).
ROLLOUT_BLOCK = 16
_F = kx.FPAR_COLUMNS


class Unsupported(Exception):
    """The fast path does not cover this model / expert configuration (message: why)."""


class ModelConstants(NamedTuple):
    """Kinematic constants of the Panda in kernel layout (see ``panda_kinematics``)."""

    w_a: np.ndarray
    w_b: np.ndarray
    w_c: np.ndarray
    w_t: np.ndarray
    axis: np.ndarray
    parents: np.ndarray
    support: np.ndarray
    point_joint: np.ndarray
    point_offset: np.ndarray
    radii: np.ndarray
    anchor: np.ndarray
    reach: np.ndarray


def body_bounds(point_joint, point_offset, radii, bodies: int):
    """Bounds of the robot points on each body, for the experts' out-of-reach tests.

    Each body's points are fixed in its frame, so each lies within ``reach[j]`` of the body's
    anchor point ``anchor[j]`` (one of them): ``|x_p - x_anchor| + r_p <= reach[j]`` in any
    configuration. The anchor is the point whose bound is the tightest. Bodies without points
    get anchor -1 (no bound). ``reach`` is raised by a relative 1e-12 for rounding.

    Args:
        point_joint: (P,) body of each point; point_offset: (P, 3) its offset in the body
            frame [m]; radii: (P,) [m]; bodies: number of bodies.

    Returns:
        ``anchor`` (bodies,) int64 and ``reach`` (bodies,) [m].
    """
    anchor = np.full(bodies, -1, dtype=np.int64)
    reach = np.zeros(bodies)
    pj = np.asarray(point_joint)
    off = np.asarray(point_offset, dtype=float)
    r = np.asarray(radii, dtype=float)
    for j in range(bodies):
        on = np.flatnonzero(pj == j)
        if on.size == 0:
            continue
        d = np.linalg.norm(off[on, None, :] - off[None, on, :], axis=-1) + r[None, on]
        worst = d.max(axis=1)  # (candidate anchor,)
        best = int(np.argmin(worst))
        anchor[j] = on[best]
        reach[j] = worst[best] * (1.0 + 1e-12) + 1e-12
    return anchor, reach


def no_bounds(bodies: int):
    """Anchors of :func:`body_bounds` that bound nothing (every test is made)."""
    return np.full(bodies, -1, dtype=np.int64), np.zeros(bodies)


class ExpertTable(NamedTuple):
    """Packed expert parameters: kinds (E,), fpar (E, 8), vpar (E, 2, n), span (E, 3), idx:
    expert e's point (or flat pair) indices are ``idx[span[e, 0]:span[e, 1]]``; the self
    collision's runs of pairs on the same two bodies (:func:`pair_runs`) follow them, in
    ``idx[span[e, 1]:span[e, 2]]`` (empty for the other kinds)."""

    kinds: np.ndarray
    fpar: np.ndarray
    vpar: np.ndarray
    span: np.ndarray
    idx: np.ndarray


def _f64(x) -> np.ndarray:
    """``x`` as a writable C-contiguous float64 array (one compiled signature per kernel)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def snapshot_arrays(owner, ctx, pack):
    """``pack(ctx)``, kept in ``owner._ctx_cache`` while the same context object comes back
    (a controller predicts one snapshot for many ticks; contexts are frozen and their arrays
    never written in place by this package)."""
    cached = owner._ctx_cache
    if cached is not None and cached[0] is ctx:
        return cached[1]
    arrs = pack(ctx)
    owner._ctx_cache = (ctx, arrs)
    return arrs


def model_limits(model) -> tuple:
    """``(a_max, v_max, q_min, q_max)`` of ``model`` as float64 C arrays, read now, as its
    ``integrate`` reads them (:meth:`RobotModel._limit_arrays
    <hipbi_ros.core.models.base.RobotModel._limit_arrays>`: the same objects while the
    attributes are)."""
    if hasattr(model, "_limit_arrays"):
        return model._limit_arrays()
    return tuple(_f64(x) for x in (model.a_max, model.v_max, model.q_min, model.q_max))


def model_constants(model) -> ModelConstants:
    """The constants of a :class:`PandaModel` (raises :class:`Unsupported` otherwise)."""
    from hipbi_ros.core.models.panda import PandaModel

    if type(model) is not PandaModel:
        raise Unsupported(f"model: {type(model).__name__} is not a PandaModel")
    W = model._W
    support = _f64(model._support)
    anchor, reach = body_bounds(model._point_joint, model._point_offset, model.radii,
                                support.shape[0])
    return ModelConstants(
        _f64(W[:, :, 0:3]), _f64(W[:, :, 3:6]), _f64(W[:, :, 6:9]), _f64(W[:, :, 9]),
        _f64(model._axis), np.ascontiguousarray(model._parents, dtype=np.int64),
        support, np.ascontiguousarray(model._point_joint, dtype=np.int64),
        _f64(model._point_offset), _f64(model.radii), anchor, _f64(reach),
    )


def _scalar(e, name: str) -> float:
    v = getattr(e, name)
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v):
        raise Unsupported(f"experts.{e.name}.{name}: {v!r} is not a finite number")
    return float(v)


def _indices(e, name: str, values, P: int) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
        raise Unsupported(f"experts.{e.name}.{name}: expected a non-empty list of indices")
    if arr.min() < -P or arr.max() >= P:
        raise Unsupported(f"experts.{e.name}.{name}: indices outside [-{P}, {P})")
    return arr.astype(np.int64) % P


def _vector(e, name: str, n: int) -> np.ndarray:
    v = np.asarray(getattr(e, name), dtype=float)
    try:
        v = np.broadcast_to(v, (n,))
    except ValueError:
        raise Unsupported(f"experts.{e.name}.{name}: shape {v.shape} is not ({n},)") from None
    if not np.all(np.isfinite(v)):
        raise Unsupported(f"experts.{e.name}.{name}: not finite")
    return v


def pair_runs(pairs, point_joint) -> np.ndarray:
    """Starts of the runs of consecutive pairs (``pairs`` (2Q,) flat) on the same two bodies
    of ``point_joint`` (P,), then Q: (runs + 1,) int64. The self-collision kernel makes its
    body test once per run; the pairs keep their order, so the rows add up as before."""
    bodies = np.asarray(point_joint, dtype=np.int64)[np.asarray(pairs, dtype=np.int64)]
    bodies = bodies.reshape(-1, 2)
    change = np.flatnonzero((bodies[1:] != bodies[:-1]).any(axis=1)) + 1
    first = [0] if len(bodies) else []
    return np.concatenate([first, change, [len(bodies)]]).astype(np.int64)


def expert_table(experts, P: int, n: int = 7, point_joint=None) -> ExpertTable:
    """Pack the experts' parameters (raises :class:`Unsupported` naming the first obstacle).

    Args:
        experts: the E experts, in the order of the temperatures.
        P: number of robot points; n: joints.
        point_joint: (P,) body of each point, for the self collision's runs of pairs
            (:func:`pair_runs`); None: every pair a run of its own.
    """
    E = len(experts)
    kinds = np.empty(E, dtype=np.int64)
    fpar = np.zeros((E, _F))
    vpar = np.zeros((E, 2, n))
    span = np.zeros((E, 3), dtype=np.int64)
    idx = []
    for i, e in enumerate(experts):
        kind = KINDS.get(type(e))
        if kind is None:
            raise Unsupported(f"experts.{e.name}: {type(e).__name__} has no compiled kernel")
        kinds[i] = kind
        sel = np.zeros(0, dtype=np.int64)
        if kind == kx.GOAL:
            fpar[i, :6] = [_scalar(e, f) for f in kx.GOAL_FIELDS]
            point = e.point
            if isinstance(point, bool) or not isinstance(point, numbers.Integral):
                raise Unsupported(f"experts.{e.name}.point: {point!r} is not an index")
            sel = _indices(e, "point", [int(point)], P)
        elif kind == kx.DAMPING:
            fpar[i, :5] = [_scalar(e, f) for f in kx.DAMP_FIELDS]
            if e.v_max is not None:
                fpar[i, 5] = 1.0
                vpar[i, 0] = _vector(e, "v_max", n)
        else:
            fpar[i] = [_scalar(e, f) for f in kx.DIST_FIELDS]
            if kind == kx.SELF_COLLISION:  # its pull-back ignores ``points``, as the reference
                pairs = np.asarray(e.pairs)
                if pairs.size and (pairs.min() < 0 or pairs.max() >= P):
                    raise Unsupported(f"experts.{e.name}.pairs: indices outside [0, {P})")
                sel = pairs.astype(np.int64).reshape(-1)
            elif kind == kx.JOINT_LIMITS:
                if e.points is not None:
                    raise Unsupported(f"experts.{e.name}.points: a joint subset is not compiled")
                q_min, q_max = np.asarray(e.q_min, float), np.asarray(e.q_max, float)
                if q_min.shape != (n,) or q_max.shape != (n,):
                    raise Unsupported(f"experts.{e.name}.q_min/q_max: not ({n},)")
                vpar[i, 0] = _vector(e, "q_min", n)
                vpar[i, 1] = _vector(e, "q_max", n)
            else:
                sel = (np.arange(P, dtype=np.int64) if e.points is None
                       else _indices(e, "points", e.points, P))
        runs = np.zeros(0, dtype=np.int64)
        if kind == kx.SELF_COLLISION:
            runs = (np.arange(len(sel) // 2 + 1, dtype=np.int64) if point_joint is None
                    else pair_runs(sel, point_joint))
        start = sum(len(s) for s in idx)
        span[i] = (start, start + len(sel), start + len(sel) + len(runs))
        idx.append(np.concatenate([sel, runs]).astype(np.int64))
    flat = np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)
    return ExpertTable(kinds, fpar, vpar, span, np.ascontiguousarray(flat, dtype=np.int64))


def unsupported_reason(model, experts) -> Optional[str]:
    """Why the fast path cannot serve ``model`` with ``experts``; None when it can."""
    from hipbi_ros.core import fast

    if not fast.available():
        return f"numba is not importable ({fast.import_error()})"
    try:
        consts = model_constants(model)
        expert_table(experts, consts.radii.shape[0], 7, consts.point_joint)
    except Unsupported as e:
        return str(e)
    return None


def context_arrays(ctx) -> Optional[tuple]:
    """The context as kernel arguments, or None if the kernels do not cover it (not 3-D)."""
    goal, gvel = ctx.goal, ctx.goal_velocity
    sph, bx = ctx.spheres, ctx.boxes
    if (np.shape(goal) != (3,) or np.shape(gvel) != (3,)
            or np.ndim(sph.centers) != 2 or np.shape(sph.centers)[1:] != (3,)
            or np.shape(sph.radii) != np.shape(sph.centers)[:1]
            or np.shape(sph.velocities) != np.shape(sph.centers)
            or np.ndim(bx.centers) != 2 or np.shape(bx.centers)[1:] != (3,)
            or np.shape(bx.half_extents) != np.shape(bx.centers)
            or np.shape(bx.velocities) != np.shape(bx.centers)):
        return None
    fh = ctx.floor_height
    return (_f64(goal), _f64(gvel), _f64(sph.centers), _f64(sph.radii), _f64(sph.velocities),
            _f64(bx.centers), _f64(bx.half_extents), _f64(bx.velocities), fh is not None,
            0.0 if fh is None else float(fh))


class RolloutWorld(NamedTuple):
    """A :class:`~hipbi_ros.core.rollout.Forecast` as rollout kernel arguments, packed once
    per planning cycle (T = H * substeps integration steps).

    Attributes:
        goals: (T, 3) goal at the start of each integration step [m].
        goal_vel: (3,) [m/s].
        sph_c: (T, M, 3) sphere centers; sph_r: (M,); sph_v: (M, 3).
        box_c: (T, B, 3) box centers; box_h: (B, 3); box_v: (B, 3).
        has_floor: bool; floor_h: float [m].
    """

    goals: np.ndarray
    goal_vel: np.ndarray
    sph_c: np.ndarray
    sph_r: np.ndarray
    sph_v: np.ndarray
    box_c: np.ndarray
    box_h: np.ndarray
    box_v: np.ndarray
    has_floor: bool
    floor_h: float


def rollout_world(fc) -> Optional[RolloutWorld]:
    """Pack the step contexts of a forecast; None if the kernels do not cover them (not 3-D).

    The step contexts are :meth:`Context.predict` of one context, which moves only the goal,
    the sphere and the box centers: the other fields are read from the first.
    """
    steps = fc.step_contexts
    first = context_arrays(steps[0]) if steps else None
    if first is None:
        return None
    try:
        goals = np.stack([c.goal for c in steps])
        sph_c = np.stack([c.spheres.centers for c in steps])
        box_c = np.stack([c.boxes.centers for c in steps])
    except ValueError:  # shapes vary along the forecast: not a constant-velocity prediction
        return None
    return RolloutWorld(_f64(goals), first[1], _f64(sph_c), first[3], first[4], _f64(box_c),
                        first[6], first[7], first[8], first[9])


class RolloutBuffers(NamedTuple):
    """Preallocated outputs of a rollout of N samples (reused while N, H, P stay)."""

    qs: np.ndarray
    qds: np.ndarray
    points: np.ndarray
    logdet: np.ndarray
    status: np.ndarray
    clear: np.ndarray


class PandaFastPath:
    """Compiled kinematics, pull-backs and blend of one Panda policy.

    Args:
        model: a :class:`PandaModel`.
        experts: its experts (each one of :data:`KINDS`).

    Raises:
        Unsupported: the model or an expert is not covered (message: which and why).
    """

    def __init__(self, model, experts):
        self.consts = model_constants(model)
        self.table = expert_table(experts, self.consts.radii.shape[0], 7,
                                  self.consts.point_joint)
        self.model = model
        self.expert_ids = [id(e) for e in experts]
        self.num_points = self.consts.radii.shape[0]
        self._buffers: dict = {}
        self._tick_args = None
        self._tick = None
        self._tick_lock = threading.Lock()  # the tick's work arrays: one caller at a time
        self._fused = None
        self._ctx_cache = None

    def _alloc_kin(self, K: int):
        P = self.num_points
        return np.empty((K, P, 3)), np.empty((K, P, 3)), np.empty((K, P, 3, 7)), \
            np.empty((K, P, 3))

    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        """:meth:`PandaModel.kinematics` for checked (K, 7) ``q`` [rad], ``qd`` [rad/s]."""
        from hipbi_ros.core.fast.kinematics import panda_kinematics

        c = self.consts
        q, qd = _f64(q), _f64(qd)
        pts, pv, jac, acc = self._alloc_kin(q.shape[0])
        panda_kinematics(q, qd, c.w_a, c.w_b, c.w_c, c.w_t, c.axis, c.parents, c.support,
                         c.point_joint, c.point_offset, pts, pv, jac, acc)
        return Kinematics(pts, pv, jac, acc, q, qd, self.model.radii)

    def pullbacks_at(self, kin: Kinematics, ctx) -> Optional[Pullback]:
        """Stacked pull-backs A (K, E, 7, 7), b (K, E, 7) at ``kin``; None if not covered."""
        K = kin.J.shape[0]
        if kin.J.shape != (K, self.num_points, 3, 7) or kin.q.shape != (K, 7):
            return None
        arrs = context_arrays(ctx)
        if arrs is None:
            return None
        t = self.table
        E = t.kinds.shape[0]
        A, b = np.empty((K, E, 7, 7)), np.empty((K, E, 7))
        from hipbi_ros.core.fast.experts import all_pullbacks

        # Kinematics from outside need not be rigid (tests, a caller's own): no body bounds.
        c = self.consts
        all_pullbacks(t.kinds, t.fpar, t.vpar, t.span, t.idx, _f64(kin.points),
                      _f64(kin.point_vel), _f64(kin.J), _f64(kin.Jdot_qdot), _f64(kin.q),
                      _f64(kin.qd), _f64(kin.radii), *arrs, c.point_joint,
                      *no_bounds(c.anchor.shape[0]), A, b)
        return Pullback(A, b)

    def step(self, q, qd, ctx, beta, ridge: float, want_logdet: bool = False):
        """Blended, clipped action of checked (K, 7) states for validated (K, E) ``beta``.

        Returns:
            ``(a (K, 7) [rad/s^2], logdet (K,) or None, Kinematics, Pullback)``, or None if
            the context is not covered.
        """
        arrs = context_arrays(ctx)
        if arrs is None:
            return None
        c, t = self.consts, self.table
        q, qd, beta = _f64(q), _f64(qd), _f64(beta)
        K, E = q.shape[0], t.kinds.shape[0]
        pts, pv, jac, acc = self._alloc_kin(K)
        A, b = np.empty((K, E, 7, 7)), np.empty((K, E, 7))
        a, logdet, status = np.empty((K, 7)), np.zeros(K), np.empty(K, dtype=np.int64)
        A_sum, b_sum = np.empty((K, 7, 7)), np.empty((K, 7))
        from hipbi_ros.core.fast.fused import panda_step

        panda_step(q, qd, c.w_a, c.w_b, c.w_c, c.w_t, c.axis, c.parents, c.support, c.point_joint,
                   c.point_offset, c.radii, c.anchor, c.reach, t.kinds, t.fpar, t.vpar, t.span,
                   t.idx, *arrs, beta, float(ridge), _f64(self.model.a_max), bool(want_logdet),
                   pts, pv, jac, acc, A, b, a, logdet, status, A_sum, b_sum)
        bad = np.flatnonzero(status)
        if bad.size:  # a zero pivot: numpy's own solve (its least-squares fallback)
            a[bad] = self.model.clip_acceleration(solve_spd(A_sum[bad], b_sum[bad], ridge))
        kin = Kinematics(pts, pv, jac, acc, q, qd, self.model.radii)
        return a, (logdet if want_logdet else None), kin, Pullback(A, b)


    def action(self, q, qd, ctx, beta, ridge: float) -> Optional[np.ndarray]:
        """:meth:`step`'s action alone (the controller's tick): a fresh (K, 7) array, or None
        if the context is not covered. The kernel's arguments are packed once and its work
        arrays kept per batch size (only the action leaves this call), which halves the
        Python cost of a tick."""
        arrs = context_arrays(ctx)
        if arrs is None:
            return None
        q, qd, beta = _f64(q), _f64(qd), _f64(beta)
        K = q.shape[0]
        work = self._buffers.get(("tick", K))
        if work is None:
            pts, pv, jac, acc = self._alloc_kin(K)
            E = self.table.kinds.shape[0]
            work = (pts, pv, jac, acc, np.empty((K, E, 7, 7)), np.empty((K, E, 7)),
                    np.empty((K, 7)), np.zeros(K), np.empty(K, dtype=np.int64),
                    np.empty((K, 7, 7)), np.empty((K, 7)))
            self._buffers[("tick", K)] = work
        if self._tick is None:
            self._tick = tick_kernel("panda_step")  # ahead-of-time compiled when built
        with self._tick_lock:
            self._tick(q, qd, *self._constants(), *arrs, beta, float(ridge),
                       model_limits(self.model)[0], False, *work)
            a, status, A_sum, b_sum = work[6].copy(), work[8], work[9], work[10]
            if status.any():  # a zero pivot: numpy's own solve (its least-squares fallback)
                bad = np.flatnonzero(status)
                a[bad] = self.model.clip_acceleration(solve_spd(A_sum[bad], b_sum[bad], ridge))
        return a

    def tick(self, q, qd, ctx, age: float, beta, ridge: float, limiter: tuple, a_prev,
             dt: float) -> Optional[tuple]:
        """A controller's NORMAL tick in one call (:func:`~hipbi_ros.core.fast.tick.panda_tick`):
        ``ctx.predict(age)``, :meth:`action`, the command limiter and the model's
        integration step, to the bit as those four in Python.

        Args:
            q, qd: (1, 7) state [rad], [rad/s]; ctx: the world at its snapshot; age: the
                prediction [s].
            beta: (E,) temperatures; ridge: relative ridge of the solve.
            limiter: the limiter's constants (``CommandLimiter._consts``, 7 (7,) arrays).
            a_prev: (7,) last applied acceleration; dt: control period [s].

        Returns:
            ``(a_limited (7,), q_next (1, 7), qd_next (1, 7), a_applied (1, 7))`` (fresh
            arrays), or None where the Python sequence must serve the tick instead: a context
            the kernels do not cover, inputs it would refuse, a zero pivot (see the kernel).
        """
        arrs = self._ctx_arrays(ctx)
        if arrs is None:
            return None
        q, qd, beta, a_prev = _f64(q), _f64(qd), _f64(beta), _f64(a_prev)
        if (q.shape != (1, 7) or qd.shape != (1, 7) or a_prev.shape != (7,)
                or beta.shape != (self.table.kinds.shape[0],) or len(limiter) != 7):
            return None
        work = self._buffers.get("fused")
        if work is None:
            pts, pv, jac, acc = self._alloc_kin(1)
            E = self.table.kinds.shape[0]
            work = (pts, pv, jac, acc, np.empty((1, E, 7, 7)), np.empty((1, E, 7)),
                    np.empty((1, 7)), np.zeros(1), np.zeros(1, dtype=np.int64),
                    np.empty((1, 7, 7)), np.empty((1, 7)))
            self._buffers["fused"] = work
        if self._fused is None:
            self._fused = tick_kernel("panda_tick")  # ahead-of-time compiled when built
        out = (np.empty(7), np.empty((1, 7)), np.empty((1, 7)), np.empty((1, 7)))
        with self._tick_lock:
            self._fused(q, qd, *self._constants(), *arrs[:9], float(arrs[9]), float(age),
                        beta[None], float(ridge), *model_limits(self.model), a_prev, float(dt),
                        *limiter, *work, *out)
            if work[8][0] != 0:
                return None
        return out

    def _constants(self) -> tuple:
        """The model constants and expert table as the tick kernels take them, packed once
        (the same objects on every tick: the ahead-of-time argument check sees them once)."""
        if self._tick_args is None:
            c, t = self.consts, self.table
            self._tick_args = (c.w_a, c.w_b, c.w_c, c.w_t, c.axis, c.parents, c.support,
                               c.point_joint, c.point_offset, c.radii, c.anchor, c.reach,
                               t.kinds, t.fpar, t.vpar, t.span, t.idx)
        return self._tick_args

    def _ctx_arrays(self, ctx):
        """:func:`context_arrays` of ``ctx``, packed once per snapshot (:func:`snapshot_arrays`)."""
        return snapshot_arrays(self, ctx, context_arrays)

    def buffers(self, N: int, H: int) -> RolloutBuffers:
        """Output arrays for N samples over H steps, allocated once per (N, H).

        The arrays are reused by the next rollout of the same size: callers copy what they
        keep (the planner keeps only the costs).
        """
        key = (N, H)
        buf = self._buffers.get(key)
        if buf is None:
            if len(self._buffers) > 16:  # iCEM uses a handful of population sizes
                self._buffers.clear()
            P = self.num_points
            buf = RolloutBuffers(np.empty((N, H, 7)), np.empty((N, H, 7)),
                                 np.empty((N, H, P, 3)), np.zeros((N, H)),
                                 np.zeros(N, dtype=np.int64), np.empty((N, H)))
            self._buffers[key] = buf
        return buf

    def rollout_world(self, fc) -> Optional[RolloutWorld]:
        """:func:`rollout_world` of a forecast (None: not covered)."""
        return rollout_world(fc)

    def rollout(self, q0, qd0, world: RolloutWorld, beta, horizon: int, h: float,
                substeps: int, ridge: float, want_logdet: bool = False, threads: int = 1,
                block: int = ROLLOUT_BLOCK):
        """Integrate N samples over the look-ahead (:func:`panda_rollout`).

        Args:
            q0, qd0: (N, 7) checked start states [rad], [rad/s].
            world: :func:`rollout_world` of the forecast.
            beta: (N, S, E) validated temperatures, S segments over the horizon.
            horizon: H look-ahead steps; h: integration step [s]; substeps: per step.
            ridge: relative ridge of the solve; want_logdet: fill the logdet.
            threads: numba threads (1: the calling thread only).
            block: samples per compiled step call (a cache trade-off; results do not
                depend on it).

        Returns:
            ``(qs (N, H, 7), qds (N, H, 7), points (N, H, P, 3), logdet (N, H))`` in the
            path's reusable buffers, or None when a solve met a zero pivot (the caller then
            runs the reference, whose least-squares fallback the kernel does not port).
        """
        c, t, m = self.consts, self.table, self.model
        beta = _f64(beta)
        N, S = beta.shape[0], beta.shape[1]
        seg = (np.arange(horizon, dtype=np.int64) * S) // horizon
        buf = self.buffers(N, horizon)
        args = (max(1, int(block)), _f64(q0), _f64(qd0), c.w_a, c.w_b, c.w_c, c.w_t, c.axis,
                c.parents, c.support, c.point_joint, c.point_offset, c.radii, c.anchor, c.reach,
                t.kinds, t.fpar, t.vpar, t.span, t.idx, *world, beta, seg, float(ridge),
                _f64(m.a_max), _f64(m.v_max), _f64(m.q_min), _f64(m.q_max), float(h),
                int(substeps), bool(want_logdet), buf.qs, buf.qds, buf.points, buf.logdet,
                buf.status)
        if threads > 1 and N > 1:
            import numba

            from hipbi_ros.core.fast.rollout import panda_rollout_parallel

            numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
            panda_rollout_parallel(min(int(threads), N), *args)
        else:
            from hipbi_ros.core.fast.rollout import panda_rollout

            panda_rollout(*args)
        if buf.status.any():
            return None
        return buf.qs, buf.qds, buf.points, buf.logdet

    def clearance(self, points, radii, fc, idx=None) -> np.ndarray:
        """Compiled :func:`~hipbi_ros.core.rollout.trajectory_clearance` of the points
        ``idx`` (None: all) of ``points`` (K, H, P, 3); returns (K, H) [m] (reused buffer
        when ``points`` is this path's rollout buffer)."""
        from hipbi_ros.core.rollout import trajectory_clearance

        K, H, P = points.shape[:3]
        sel = np.arange(P, dtype=np.int64) if idx is None else np.asarray(idx)
        fh = fc.floor_height
        if (points.shape[-1] != 3 or np.shape(radii) != (P,) or sel.ndim != 1
                or sel.dtype.kind not in "iu" or np.any((sel < -P) | (sel >= P))
                or np.shape(fc.sphere_centers) != (H, np.shape(fc.sphere_radii)[0], 3)
                or np.shape(fc.box_centers) != (H, np.shape(fc.box_half)[0], 3)):
            # the kernel does not check indices or shapes: the reference raises as numpy does
            return trajectory_clearance(points, radii, fc, idx)
        sel = np.ascontiguousarray(sel % P, dtype=np.int64)  # numpy's negative indices
        from hipbi_ros.core.fast.rollout import clearance

        buf = self._buffers.get((K, H))
        out = buf.clear if buf is not None and buf.points is points else np.empty((K, H))
        clearance(_f64(points), _f64(radii), sel, _f64(fc.sphere_centers),
                  _f64(fc.sphere_radii), _f64(fc.box_centers), _f64(fc.box_half),
                  fh is not None, 0.0 if fh is None else float(fh), out)
        return out

    def band_collisions(self, points, radii, fc, idx, margin: float, g_sph, g_box):
        """Compiled :meth:`~hipbi_ros.core.rollout.TaskCost.obstacle_collisions` with its
        uncertainty bands ``g_sph`` (H, M), ``g_box`` (H, B) (:meth:`TaskCost.bands`), in
        one pass; (K, H) shares. None when the inputs are not what the kernel takes (the
        caller then computes it with :meth:`clearance`)."""
        K, H, P = points.shape[:3]
        sel = np.arange(P, dtype=np.int64) if idx is None else np.asarray(idx)
        M, B = np.shape(fc.sphere_radii)[0], np.shape(fc.box_half)[0]
        if (points.shape[-1] != 3 or np.shape(radii) != (P,) or sel.ndim != 1
                or sel.dtype.kind not in "iu" or np.any((sel < -P) | (sel >= P))
                or np.shape(fc.sphere_centers) != (H, M, 3)
                or np.shape(fc.box_centers) != (H, B, 3)
                or np.shape(g_sph) != (H, M) or np.shape(g_box) != (H, B)):
            return None
        sel = np.ascontiguousarray(sel % P, dtype=np.int64)
        g_sph, g_box = _f64(g_sph), _f64(g_box)
        from hipbi_ros.core.fast.rollout import band_collisions

        fh = fc.floor_height
        out = np.empty((K, H))
        band_collisions(_f64(points), _f64(radii), sel, _f64(fc.sphere_centers),
                        _f64(fc.sphere_radii), g_sph, np.any(g_sph > 0.0, axis=0),
                        _f64(fc.box_centers), _f64(fc.box_half), g_box,
                        np.any(g_box > 0.0, axis=0), fh is not None,
                        0.0 if fh is None else float(fh), float(margin),
                        np.empty(M + B), out)
        return out

    def self_clearance(self, points, radii, pairs) -> np.ndarray:
        """Compiled :func:`~hipbi_ros.core.rollout.pair_clearance` of the sphere pairs
        ``pairs`` (Q, 2) of ``points`` (K, H, P, 3); returns (K, H) [m]."""
        from hipbi_ros.core.fast.rollout import pair_clearance
        from hipbi_ros.core.rollout import pair_clearance as reference

        K, H, P = points.shape[:3]
        idx = np.asarray(pairs)
        if idx.size == 0:
            idx = idx.reshape(0, 2)
        if (points.shape[-1] != 3 or np.shape(radii) != (P,) or idx.ndim != 2
                or idx.shape[1] != 2 or idx.dtype.kind not in "iu"
                or np.any((idx < -P) | (idx >= P))):
            # the kernel does not check indices or shapes: the reference raises as numpy does
            return reference(points, radii, pairs)
        idx = np.ascontiguousarray(idx % P, dtype=np.int64)  # numpy's negative indices
        out = np.empty((K, H))
        pair_clearance(_f64(points), _f64(radii), idx, out)
        return out


def _tiny_path() -> PandaFastPath:
    """A 2-point, one-expert-per-kind path with the runtime's argument types (for warm-up)."""
    from types import SimpleNamespace

    from hipbi_ros.core.types import Boxes, Context, Spheres

    path = object.__new__(PandaFastPath)
    eye = np.broadcast_to(np.eye(3), (7, 3, 3))
    path.consts = ModelConstants(
        _f64(eye), _f64(0.0 * eye), _f64(0.0 * eye), _f64(np.full((7, 3), 0.1)),
        _f64(np.tile([0.0, 0.0, 1.0], (7, 1))), np.arange(7, dtype=np.int64),
        _f64(np.tril(np.ones((8, 7)), -1)), np.array([7, 3], dtype=np.int64),
        _f64(np.zeros((2, 3))), _f64([0.0, 0.05]),
        *body_bounds(np.array([7, 3]), np.zeros((2, 3)), np.array([0.0, 0.05]), 8),
    )
    kinds = np.array([kx.GOAL, kx.SPHERES, kx.BOXES, kx.FLOOR, kx.SELF_COLLISION,
                      kx.JOINT_LIMITS, kx.DAMPING], dtype=np.int64)
    fpar = np.tile([1.0, 0.2, 1.0, 0.05, 1.0, 0.5, 0.01, 1e6, 0.0, 0.0], (7, 1))
    vpar = np.stack([np.full((2, 7), -1.0), np.ones((2, 7))], axis=1)
    # Points 0 and 1 for every expert; the self collision's pair (0, 1), one run: (0, 1).
    span = np.array([[0, 1, 1], [0, 2, 2], [0, 2, 2], [0, 2, 2], [0, 2, 4], [0, 0, 0],
                     [0, 0, 0]], dtype=np.int64)
    path.table = ExpertTable(kinds, _f64(fpar), _f64(vpar), span,
                             np.array([0, 1, 0, 1], dtype=np.int64))
    path.model = SimpleNamespace(radii=path.consts.radii, a_max=np.ones(7), v_max=np.ones(7),
                                 q_min=-np.ones(7), q_max=np.ones(7))
    path.num_points = 2
    path.expert_ids = []
    path._buffers = {}
    path._tick_args = None
    path._tick = None
    path._tick_lock = threading.Lock()
    path._fused = None
    path._ctx_cache = None
    ctx = Context(np.zeros(3), spheres=Spheres(np.ones((1, 3)), np.ones(1), np.zeros((1, 3))),
                  boxes=Boxes(np.ones((1, 3)), np.ones((1, 3)), np.zeros((1, 3))),
                  floor_height=0.0)
    path._warm_ctx = ctx
    return path


def warm_up_kernels(parallel: bool = False, rollout: bool = True,
                    tick_only: bool = False) -> None:
    """Compile (or load from the cache) every kernel entry point on a tiny problem.

    Args:
        parallel: also the multi-threaded rollout (slower to compile; only planners with
            ``threads > 1`` use it).
        rollout: also the planner's rollout and clearance kernels (False: a controller's
            tick only, whose process then does not hold their machine code).
        tick_only: only the tick (:meth:`PandaFastPath.action`), e.g. ahead-of-time
            compiled (:mod:`~hipbi_ros.core.fast.aot`): numba is not loaded then.
    """
    path = _tiny_path()
    q, qd = np.full((1, 7), 0.1), np.full((1, 7), 0.2)
    beta = np.full((1, 7), 1.0 / 7)
    one = np.ones(7)
    limiter = (-one, one, one, one, 10.0 * one, one, one)
    if tick_only:
        path.action(q, qd, path._warm_ctx, beta, 1e-6)
        path.tick(q, qd, path._warm_ctx, 0.01, beta[0], 1e-6, limiter, 0.0 * one, 0.001)
        return
    kin = path.kinematics(q, qd)
    path.pullbacks_at(kin, path._warm_ctx)
    path.step(q, qd, path._warm_ctx, beta, 1e-6, True)
    path.action(q, qd, path._warm_ctx, beta, 1e-6)
    path.tick(q, qd, path._warm_ctx, 0.01, beta[0], 1e-6, limiter, 0.0 * one, 0.001)
    if not rollout:
        return
    from hipbi_ros.core.rollout import forecast

    fc = forecast(path._warm_ctx, 2, 0.1, 2)
    world = rollout_world(fc)
    out = path.rollout(q, qd, world, beta[:, None], 2, 0.05, 2, 1e-6, True)
    path.clearance(out[2], path.consts.radii, fc, [1])
    path.band_collisions(out[2], path.consts.radii, fc, np.array([1]), 0.01,
                         np.ones((2, len(fc.sphere_radii))), np.ones((2, len(fc.box_half))))
    path.self_clearance(out[2], path.consts.radii, ((0, 1),))
    if parallel:
        path.rollout(np.repeat(q, 2, 0), np.repeat(qd, 2, 0), world,
                     np.repeat(beta[:, None], 2, 0), 2, 0.05, 2, 1e-6, True, threads=2)
