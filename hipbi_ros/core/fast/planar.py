"""The compiled fast path of the planar worlds' point mass with its experts.

:class:`PlanarFastPath` packs a :class:`~hipbi_ros.core.models.point_mass.PointMass` and its
experts into the arrays of :mod:`~hipbi_ros.core.fast.planar_experts`, converts each
:class:`Context` to arrays and calls :func:`~hipbi_ros.core.fast.planar_experts.planar_step`
(pull-backs, blend, solve and clip in one call). It is built only for what the kernels compute
exactly as the numpy reference: the model exactly a :class:`PointMass` and every expert
exactly one of :data:`KINDS` with finite parameters and valid point indices
(:class:`~hipbi_ros.core.fast.panda.Unsupported` says why not otherwise, and the policy keeps
the reference). Contexts the kernels do not cover (not 2-D) return None, and the caller
evaluates the reference.

The point mass's kinematics is the identity (one point at ``q``, ``J = I``, ``Jdot qdot =
0``); the path returns the reference's :class:`Kinematics` of it. As for the Panda, expert
parameters are read when the path is built, and the policy rebuilds it when any expert
attribute is assigned.
"""

from __future__ import annotations

import numbers
import threading
from typing import NamedTuple, Optional

import numpy as np

from hipbi_ros.core.blending import solve_spd
from hipbi_ros.core.experts.boxes import BoxAvoidance
from hipbi_ros.core.experts.curl import Curl
from hipbi_ros.core.experts.damping import Damping
from hipbi_ros.core.experts.goal import GoalAttractor
from hipbi_ros.core.experts.spheres import SphereAvoidance
from hipbi_ros.core.experts.velocity_limits import VelocityLimits
from hipbi_ros.core.fast import layout as kx
from hipbi_ros.core.fast.aot import tick_kernel
from hipbi_ros.core.fast.panda import (ExpertTable, Unsupported, _f64, _indices, _scalar,
                                       _vector, snapshot_arrays)
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.types import Kinematics, Pullback

#: Expert class -> kernel kind. Exact classes only: a subclass may change the math.
KINDS = {
    GoalAttractor: kx.GOAL,
    Curl: kx.CURL,
    SphereAvoidance: kx.SPHERES,
    BoxAvoidance: kx.BOXES,
    Damping: kx.DAMPING,
    VelocityLimits: kx.DAMPING,
}
_F = kx.FPAR_COLUMNS
_D = 2  # joints = workspace dimension


def _point(e, P: int) -> np.ndarray:
    point = e.point
    if isinstance(point, bool) or not isinstance(point, numbers.Integral):
        raise Unsupported(f"experts.{e.name}.point: {point!r} is not an index")
    return _indices(e, "point", [int(point)], P)


def planar_table(experts, P: int = 1) -> ExpertTable:
    """Pack the experts' parameters (raises :class:`Unsupported` naming the first obstacle).

    Args:
        experts: the E experts, in the order of the temperatures.
        P: number of robot points (1 for the point mass).

    Returns:
        kinds (E,), fpar (E, 8), vpar (E, 2) (damping's ``v_max``), span (E, 2), idx.
    """
    E = len(experts)
    kinds = np.empty(E, dtype=np.int64)
    fpar = np.zeros((E, _F))
    vpar = np.zeros((E, _D))
    span = np.zeros((E, 2), dtype=np.int64)
    idx = []
    for i, e in enumerate(experts):
        kind = KINDS.get(type(e))
        if kind is None:
            raise Unsupported(f"experts.{e.name}: {type(e).__name__} has no planar kernel")
        kinds[i] = kind
        sel = np.zeros(0, dtype=np.int64)
        if kind == kx.GOAL:
            fpar[i, :6] = [_scalar(e, f) for f in kx.GOAL_FIELDS]
            sel = _point(e, P)
        elif kind == kx.CURL:
            fpar[i, :4] = [_scalar(e, f) for f in kx.CURL_FIELDS]
            sel = _point(e, P)
        elif kind == kx.DAMPING:
            fpar[i, :5] = [_scalar(e, f) for f in kx.DAMP_FIELDS]
            if e.v_max is not None:
                fpar[i, 5] = 1.0
                vpar[i] = _vector(e, "v_max", _D)
        else:
            fpar[i] = [_scalar(e, f) for f in kx.DIST_FIELDS]
            sel = (np.arange(P, dtype=np.int64) if e.points is None
                   else _indices(e, "points", e.points, P))
        start = sum(len(s) for s in idx)
        span[i] = (start, start + len(sel))
        idx.append(sel)
    flat = np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)
    return ExpertTable(kinds, _f64(fpar), _f64(vpar), span,
                       np.ascontiguousarray(flat, dtype=np.int64))


def planar_context(ctx) -> Optional[tuple]:
    """The context as kernel arguments, or None if the kernels do not cover it (not 2-D).

    Returns:
        ``(goal (2,), goal_vel (2,), sph_c (M, 2), sph_r (M,), sph_v (M, 2), box_c (B, 2),
        box_h (B, 2), box_v (B, 2))``.
    """
    goal, gvel = ctx.goal, ctx.goal_velocity
    sph, bx = ctx.spheres, ctx.boxes
    if (np.shape(goal) != (2,) or np.shape(gvel) != (2,)
            or np.ndim(sph.centers) != 2 or np.shape(sph.centers)[1:] != (2,)
            or np.shape(sph.radii) != np.shape(sph.centers)[:1]
            or np.shape(sph.velocities) != np.shape(sph.centers)
            or np.ndim(bx.centers) != 2 or np.shape(bx.centers)[1:] != (2,)
            or np.shape(bx.half_extents) != np.shape(bx.centers)
            or np.shape(bx.velocities) != np.shape(bx.centers)):
        return None
    return (_f64(goal), _f64(gvel), _f64(sph.centers), _f64(sph.radii), _f64(sph.velocities),
            _f64(bx.centers), _f64(bx.half_extents), _f64(bx.velocities))


class PlanarFastPath:
    """Compiled pull-backs and blend of one point-mass policy.

    Args:
        model: a :class:`PointMass`.
        experts: its experts (each one of :data:`KINDS`).

    Raises:
        Unsupported: the model or an expert is not covered (message: which and why).
    """

    def __init__(self, model, experts):
        if type(model) is not PointMass:
            raise Unsupported(f"model: {type(model).__name__} is not a PointMass")
        self.model = model
        if self._model_arrays() is None:
            raise Unsupported(f"model: a PointMass with radii of shape {np.shape(model._radii)}"
                              f" and limits of shapes {np.shape(model.a_max)}, "
                              f"{np.shape(model.v_max)}, {np.shape(model.q_min)}, "
                              f"{np.shape(model.q_max)} (not one point, not (2,))")
        self.table = planar_table(experts, 1)
        self.expert_ids = [id(e) for e in experts]
        self._consts: dict = {}
        self._step = None  # the tick kernel, looked up at the first step()
        self._fused = None  # the fused tick's kernel, at the first tick()
        self._ctx_cache = None
        self._lock = threading.Lock()  # the fused tick's work arrays: one caller at a time

    @property
    def radii(self) -> np.ndarray:
        """(1,) radius of the point mass [px] (the model's, read at each call)."""
        return _f64(self.model._radii)

    def _model_arrays(self) -> Optional[tuple]:
        """``(radii (1,), a_max, v_max, q_min, q_max (2,))`` of the model as it is now (read
        at each call, as the reference does), or None when a shape does not fit the kernels
        (the caller then runs the reference)."""
        m = self.model
        arrs = (_f64(m._radii), _f64(m.a_max), _f64(m.v_max), _f64(m.q_min), _f64(m.q_max))
        if arrs[0].shape != (1,) or m.dof != _D or any(a.shape != (_D,) for a in arrs[1:]):
            return None
        return arrs

    def _constants(self, K: int):
        """Identity Jacobians and zero ``Jdot qdot``: the kernels' (writable, private) and
        the reference's read-only views returned in :class:`Kinematics`, one pair per K."""
        c = self._consts.get(K)
        if c is None:
            if len(self._consts) > 16:  # iCEM uses a handful of population sizes
                self._consts.clear()
            jac = np.zeros((K, 1, _D, _D))
            jac[:, 0, 0, 0] = jac[:, 0, 1, 1] = 1.0
            J = np.broadcast_to(np.eye(_D), (K, 1, _D, _D))
            zero = np.zeros((K, 1, _D))
            zero.flags.writeable = False
            c = (jac, np.zeros((K, 1, _D)), J, zero)
            self._consts[K] = c
        return c

    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        """:meth:`PointMass.kinematics` for checked (K, 2) ``q`` [px], ``qd`` [px/step]."""
        _, _, J, zero = self._constants(q.shape[0])
        return Kinematics(q[:, None, :], qd[:, None, :], J, zero, q, qd, self.model._radii)

    def pullbacks_at(self, kin: Kinematics, ctx) -> Optional[Pullback]:
        """Stacked pull-backs A (K, E, 2, 2), b (K, E, 2) at ``kin``; None if not covered."""
        K = kin.J.shape[0]
        if (kin.J.shape != (K, 1, _D, _D) or kin.points.shape != (K, 1, _D)
                or kin.point_vel.shape != (K, 1, _D) or kin.Jdot_qdot.shape != (K, 1, _D)
                or kin.qd.shape != (K, _D) or np.shape(kin.radii) != (1,)):
            return None
        arrs = planar_context(ctx)
        if arrs is None:
            return None
        t = self.table
        E = t.kinds.shape[0]
        A, b = np.empty((K, E, _D, _D)), np.empty((K, E, _D))
        from hipbi_ros.core.fast.planar_experts import planar_pullbacks

        planar_pullbacks(t.kinds, t.fpar, t.vpar, t.span, t.idx, _f64(kin.points),
                         _f64(kin.point_vel), _f64(kin.J), _f64(kin.Jdot_qdot), _f64(kin.qd),
                         _f64(kin.radii), *arrs, A, b)
        return Pullback(A, b)

    def step(self, q, qd, ctx, beta, ridge: float, want_logdet: bool = False):
        """Blended, clipped action of checked (K, 2) states for validated (K, E) ``beta``.

        Returns:
            ``(a (K, 2) [px/step^2], logdet (K,) or None, Kinematics, Pullback)``, or None if
            the context is not covered.
        """
        arrs = planar_context(ctx)
        model = self._model_arrays()
        if arrs is None or model is None:
            return None
        t = self.table
        q, qd, beta = _f64(q), _f64(qd), _f64(beta)
        K, E = q.shape[0], t.kinds.shape[0]
        jac, acc, J, zero = self._constants(K)
        A, b = np.empty((K, E, _D, _D)), np.empty((K, E, _D))
        a, logdet, status = np.empty((K, _D)), np.zeros(K), np.empty(K, dtype=np.int64)
        A_sum, b_sum = np.empty((K, _D, _D)), np.empty((K, _D))
        if self._step is None:
            self._step = tick_kernel("planar_step")  # ahead-of-time compiled when built
        self._step(t.kinds, t.fpar, t.vpar, t.span, t.idx, q.reshape(K, 1, _D),
                   qd.reshape(K, 1, _D), jac, acc, qd, model[0], *arrs, beta, float(ridge),
                   model[1], bool(want_logdet), A, b, a, logdet, status, A_sum, b_sum)
        bad = np.flatnonzero(status)
        if bad.size:  # a zero pivot: numpy's own solve (its least-squares fallback)
            a[bad] = self.model.clip_acceleration(solve_spd(A_sum[bad], b_sum[bad], ridge))
        kin = Kinematics(q[:, None, :], qd[:, None, :], J, zero, q, qd, self.model._radii)
        return a, (logdet if want_logdet else None), kin, Pullback(A, b)

    def tick(self, q, qd, ctx, age: float, beta, ridge: float, limiter: tuple, a_prev,
             dt: float) -> Optional[tuple]:
        """:meth:`PandaFastPath.tick <hipbi_ros.core.fast.panda.PandaFastPath.tick>` of the
        point mass (:func:`~hipbi_ros.core.fast.tick.planar_tick`): ``ctx.predict(age)``,
        the blended action, the command limiter and the integration step in one call;
        ``(a_limited (2,), q_next, qd_next, a_applied (1, 2))`` or None (the Python
        sequence serves the tick)."""
        arrs = snapshot_arrays(self, ctx, planar_context)
        model = self._model_arrays()
        if arrs is None or model is None:
            return None
        t = self.table
        E = t.kinds.shape[0]
        q, qd, beta, a_prev = _f64(q), _f64(qd), _f64(beta), _f64(a_prev)
        if (q.shape != (1, _D) or qd.shape != (1, _D) or a_prev.shape != (_D,)
                or beta.shape != (E,) or len(limiter) != 7):
            return None
        work = self._consts.get("fused")
        if work is None:
            work = (np.empty((1, E, _D, _D)), np.empty((1, E, _D)), np.empty((1, _D)),
                    np.zeros(1), np.zeros(1, dtype=np.int64), np.empty((1, _D, _D)),
                    np.empty((1, _D)))
            self._consts["fused"] = work
        if self._fused is None:
            self._fused = tick_kernel("planar_tick")  # ahead-of-time compiled when built
        jac, acc, _, _ = self._constants(1)
        out = (np.empty(_D), np.empty((1, _D)), np.empty((1, _D)), np.empty((1, _D)))
        with self._lock:
            self._fused(t.kinds, t.fpar, t.vpar, t.span, t.idx, jac, acc, model[0], *arrs,
                        float(age), q, qd, beta[None], float(ridge), *model[1:], a_prev,
                        float(dt), *limiter, *work, *out)
            if work[4][0] != 0:
                return None
        return out

    # ------------------------------------------------------------------ compiled rollout
    def rollout_world(self, fc) -> Optional[PlanarRolloutWorld]:
        """:func:`planar_rollout_world` of a forecast (None: not covered)."""
        return planar_rollout_world(fc)

    def buffers(self, N: int, H: int) -> PlanarRolloutBuffers:
        """Output arrays for N samples over H steps, allocated once per (N, H).

        The arrays are reused by the next rollout of the same size: callers copy what they
        keep (the planner keeps only the costs).
        """
        key = ("rollout", N, H)
        buf = self._consts.get(key)
        if buf is None:
            buf = PlanarRolloutBuffers(np.empty((N, H, _D)), np.empty((N, H, _D)),
                                       np.zeros((N, H)), np.zeros(N, dtype=np.int64),
                                       np.empty((N, H)))
            self._consts[key] = buf
        return buf

    def rollout(self, q0, qd0, world: PlanarRolloutWorld, beta, horizon: int, h: float,
                substeps: int, ridge: float, want_logdet: bool = False, threads: int = 1):
        """Integrate N samples over the look-ahead (:func:`planar_rollout`): the signature
        of :meth:`PandaFastPath.rollout`.

        Args:
            q0, qd0: (N, 2) checked start states [px], [px/step].
            world: :meth:`rollout_world` of the forecast.
            beta: (N, S, E) validated temperatures, S segments over the horizon.
            horizon: H look-ahead steps; h: integration step [step]; substeps: per step.
            ridge: relative ridge of the solve; want_logdet: fill the logdet.
            threads: ignored (the planar rollout runs on the calling thread).

        Returns:
            ``(qs (N, H, 2), qds (N, H, 2), points (N, H, 1, 2), logdet (N, H))`` in the
            path's reusable buffers (``points`` a view of ``qs``: the point mass's point is
            ``q``), or None when a solve met a zero pivot (the caller then runs the
            reference, whose least-squares fallback the kernel does not port) or the
            model's arrays no longer fit the kernels.
        """
        model = self._model_arrays()
        if model is None:
            return None
        t = self.table
        beta = _f64(beta)
        N, S = beta.shape[0], beta.shape[1]
        seg = (np.arange(horizon, dtype=np.int64) * S) // horizon
        buf = self.buffers(N, horizon)
        jac, acc, _, _ = self._constants(N)
        from hipbi_ros.core.fast.planar_rollout import planar_rollout

        planar_rollout(_f64(q0), _f64(qd0), t.kinds, t.fpar, t.vpar, t.span, t.idx, model[0],
                       *world, beta, seg, float(ridge), *model[1:], float(h), int(substeps),
                       bool(want_logdet), jac, acc, buf.qs, buf.qds, buf.logdet, buf.status)
        if buf.status.any():
            return None
        return buf.qs, buf.qds, buf.qs.reshape(N, horizon, 1, _D), buf.logdet

    def clearance(self, points, radii, fc, idx=None) -> np.ndarray:
        """Compiled :func:`~hipbi_ros.core.rollout.trajectory_clearance` of the points
        ``idx`` (None: all) of ``points`` (K, H, P, 2); returns (K, H) [px] (reused buffer
        when ``points`` is this path's rollout buffer)."""
        from hipbi_ros.core.rollout import trajectory_clearance

        K, H, P = points.shape[:3]
        sel = (np.arange(P, dtype=np.int64) if idx is None
               else np.ascontiguousarray(idx, dtype=np.int64))
        if (points.shape[-1] != _D or np.shape(radii) != (P,) or sel.ndim != 1
                or sel.size == 0 or np.any((sel < -P) | (sel >= P))
                or np.shape(fc.sphere_centers)[1:] != (np.shape(fc.sphere_radii)[0], _D)
                or np.shape(fc.box_centers)[1:] != (np.shape(fc.box_half)[0], _D)
                or np.shape(fc.sphere_centers)[0] != H or np.shape(fc.box_centers)[0] != H):
            return trajectory_clearance(points, radii, fc, idx)  # the reference's errors too
        sel = sel % P
        buf = self._consts.get(("rollout", K, H))
        ours = buf is not None and (points is buf.qs or points.base is buf.qs)
        out = buf.clear if ours else np.empty((K, H))
        from hipbi_ros.core.fast.planar_rollout import planar_clearance

        planar_clearance(_f64(points), _f64(radii), sel, _f64(fc.sphere_centers),
                         _f64(fc.sphere_radii), _f64(fc.box_centers), _f64(fc.box_half), out)
        return out


class PlanarRolloutWorld(NamedTuple):
    """A :class:`~hipbi_ros.core.rollout.Forecast` as :func:`planar_rollout` arguments,
    packed once per planning cycle (T = H * substeps integration steps).

    Attributes:
        goals: (T, 2) goal at the start of each integration step [px]; goal_vel: (2,).
        sph_c: (T, M, 2) circle centers; sph_r: (M,); sph_v: (M, 2).
        box_c: (T, B, 2) box centers; box_h: (B, 2); box_v: (B, 2).
    """

    goals: np.ndarray
    goal_vel: np.ndarray
    sph_c: np.ndarray
    sph_r: np.ndarray
    sph_v: np.ndarray
    box_c: np.ndarray
    box_h: np.ndarray
    box_v: np.ndarray


class PlanarRolloutBuffers(NamedTuple):
    """Preallocated outputs of a rollout of N samples over H steps (reused while N, H stay)."""

    qs: np.ndarray
    qds: np.ndarray
    logdet: np.ndarray
    status: np.ndarray
    clear: np.ndarray


def planar_rollout_world(fc) -> Optional[PlanarRolloutWorld]:
    """Pack the step contexts of a forecast; None if the kernels do not cover them (not 2-D,
    or shapes varying along the forecast).

    The step contexts are :meth:`Context.predict` of one context, which moves only the goal,
    the circle and the box centers: the other fields are read from the first.
    """
    steps = fc.step_contexts
    first = planar_context(steps[0]) if steps else None
    if first is None:
        return None
    try:
        goals = np.stack([c.goal for c in steps])
        sph_c = np.stack([c.spheres.centers for c in steps])
        box_c = np.stack([c.boxes.centers for c in steps])
    except ValueError:
        return None
    return PlanarRolloutWorld(_f64(goals), first[1], _f64(sph_c), first[3], first[4],
                              _f64(box_c), first[6], first[7])


def warm_up_planar_kernels(rollout: bool = True, tick_only: bool = False) -> None:
    """Compile (or load from the cache) the planar kernels' entry points on a tiny problem:
    every expert kind once, the pull-backs alone, the fused step (with the logdet), and (with
    ``rollout``, a planner's) the compiled rollout and its clearance. ``tick_only``: the
    fused step alone (ahead-of-time compiled: numba is not loaded)."""
    from hipbi_ros.core.rollout import forecast
    from hipbi_ros.core.types import Boxes, Context, Spheres

    experts = [GoalAttractor(), Curl(), SphereAvoidance(), BoxAvoidance(),
               Damping(v_max=np.ones(_D))]
    path = PlanarFastPath(PointMass(radius=1.0), experts)
    ctx = Context(np.zeros(2), spheres=Spheres(np.ones((1, 2)), np.ones(1), np.zeros((1, 2))),
                  boxes=Boxes(np.ones((1, 2)), np.ones((1, 2)), np.zeros((1, 2))))
    q, qd = np.full((1, 2), 0.1), np.full((1, 2), 0.2)
    beta = np.full((1, 5), 0.2)
    one = np.ones(_D)
    limiter = (-one, one, one, one, 10.0 * one, one, one)
    if tick_only:
        path.step(q, qd, ctx, beta, 1e-6, True)
        path.tick(q, qd, ctx, 0.5, beta[0], 1e-6, limiter, 0.0 * one, 1.0)
        return
    path.pullbacks_at(path.kinematics(q, qd), ctx)
    path.step(q, qd, ctx, beta, 1e-6, True)
    path.tick(q, qd, ctx, 0.5, beta[0], 1e-6, limiter, 0.0 * one, 1.0)
    if not rollout:
        return
    fc = forecast(ctx, 2, 1.0, 2)
    out = path.rollout(q, qd, path.rollout_world(fc), beta[:, None], 2, 0.5, 2, 1e-6, True)
    path.clearance(out[2], path.radii, fc)
