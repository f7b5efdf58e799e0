"""A controller's NORMAL tick in one compiled call (the Panda's and the point mass's).

A controller tick in NORMAL (or DEGRADED) mode is, in Python (:meth:`Supervisor.step
<hipbi_ros.core.safety.Supervisor.step>` with the policy, then the model's integration):

1. the world predicted to the tick's time (:meth:`Context.predict
   <hipbi_ros.core.types.Context.predict>`: ``x + dt v`` for the goal, spheres and boxes);
2. the blended, clipped action (:meth:`PandaFastPath.action
   <hipbi_ros.core.fast.panda.PandaFastPath.action>`:
   :func:`~hipbi_ros.core.fast.fused.panda_step`);
3. the command limiter (:func:`~hipbi_ros.core.fast.limiter.limit_into`);
4. one integration step (:func:`~hipbi_ros.core.fast.integrator.integrate_into`).

:func:`panda_tick` runs the four kernels in that order on the same values
(:func:`planar_tick` the point mass's, with the pull-backs and blend of
:func:`~hipbi_ros.core.fast.planar_experts.planar_step`), so their results are those of
the Python sequence to the bit (``test/test_tick_fused.py``); the ~100 small-array
calls of the Python glue between them (about half of a tick's CPU in the node) are not made.
Whatever the Python sequence would treat as an error is not computed here but flagged in
``status[0]``, and the caller runs the Python sequence for that tick:

- 1: a zero pivot in the blend's solve (numpy's least-squares fallback is not ported);
- 2: temperatures that ``check_beta`` refuses (negative or non-finite);
- 3: a non-finite state (``check_finite_state`` raises);
- 4: a step ``dt`` that ``integrate`` refuses (not > 0, or non-finite).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.experts import NQ, body_scratch
from hipbi_ros.core.fast.fused import STEP_WS, panda_step_ws
from hipbi_ros.core.fast.integrator import integrate_into
from hipbi_ros.core.fast.limiter import limit_into
from hipbi_ros.core.fast.planar_experts import blend_solve2, planar_pullbacks

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast


@njit(cache=True, fastmath=False, error_model="numpy")
def panda_tick(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint, point_offset,
               radii, anchor, reach, kinds, fpar, vpar, span, idx, goal, goal_vel, sph_c, sph_r,
               sph_v, box_c, box_h, box_v, has_floor, floor_h, age, beta, ridge, a_max, v_max,
               q_min, q_max, a_prev, dt, l_q_min, l_q_max, l_v_max, l_a_max, l_j_max, hard_v,
               hard_a, pts, pv, jac, acc, A, b, a_req, logdet, status, A_sum, b_sum, a_lim,
               q_n, qd_n, a_app):
    """One tick of one state: predict, act, limit, integrate (see the module docstring).

    Args:
        q, qd: (1, 7) the state the command starts from [rad], [rad/s].
        w_a .. idx: model constants and expert table, as :func:`panda_step`.
        goal .. floor_h: the context at its snapshot (``context_arrays``), not yet predicted.
        age: prediction time [s] (``Context.predict(age)``).
        beta: (1, E) temperatures; ridge: relative ridge of the solve.
        a_max, v_max, q_min, q_max: (7,) the model's limits (clip and integration).
        a_prev: (7,) the last applied acceleration; dt: control period [s].
        l_q_min .. hard_a: the command limiter's limits (``CommandLimiter._consts``).
        pts .. b_sum: :func:`panda_step`'s outputs (``a_req`` is its ``a_out``).
        a_lim: (7,) output, the limited acceleration (``Decision.a``).
        q_n, qd_n, a_app: (1, 7) outputs of the integration step.
        status: (1,) int64 output, 0 when every output was computed (codes above).
    """
    n = NQ
    status[0] = refused(q, qd, beta, dt)
    if status[0] != 0:
        return
    goal_w, sph_w, box_w = predicted(goal, goal_vel, sph_c, sph_v, box_c, box_v, age)
    # panda_step's body (not panda_step itself: its one exported signature stays).
    panda_step_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint, point_offset,
                  radii, anchor, reach, kinds, fpar, vpar, span, idx, goal_w, goal_vel, sph_w,
                  sph_r, sph_v, box_w, box_h, box_v, has_floor, floor_h, beta, ridge, a_max,
                  False, pts, pv, jac, acc, A, b, a_req, logdet, status, A_sum, b_sum,
                  np.empty(STEP_WS), np.empty(n, dtype=np.int64),
                  body_scratch(anchor.shape[0], sph_r.shape[0], box_h.shape[0]))
    limited_step(q, qd, a_req, a_prev, dt, l_q_min, l_q_max, l_v_max, l_a_max, l_j_max,
                 hard_v, hard_a, a_max, v_max, q_min, q_max, status, a_lim, q_n, qd_n, a_app)


@njit(cache=True, fastmath=False, error_model="numpy")
def planar_tick(kinds, fpar, vpar, span, idx, jac, acc, radii, goal, goal_vel, sph_c, sph_r,
                sph_v, box_c, box_h, box_v, age, q, qd, beta, ridge, a_max, v_max, q_min, q_max,
                a_prev, dt, l_q_min, l_q_max, l_v_max, l_a_max, l_j_max, hard_v, hard_a, A, b,
                a_req, logdet, status, A_sum, b_sum, a_lim, q_n, qd_n, a_app):
    """:func:`panda_tick` of the point mass: predict, ``planar_step`` (its point is the
    state, ``jac`` the identity, ``acc`` zero: ``PlanarFastPath._constants``), limit,
    integrate; ``radii`` (1,) and the limits as ``PlanarFastPath._model_arrays`` reads them."""
    n = q.shape[1]
    status[0] = refused(q, qd, beta, dt)
    if status[0] != 0:
        return
    goal_w, sph_w, box_w = predicted(goal, goal_vel, sph_c, sph_v, box_c, box_v, age)
    # planar_step's two calls (not planar_step itself: its one exported signature stays).
    planar_pullbacks(kinds, fpar, vpar, span, idx, q.reshape((1, 1, n)), qd.reshape((1, 1, n)),
                     jac, acc, qd, radii, goal_w, goal_vel, sph_w, sph_r, sph_v, box_w, box_h,
                     box_v, A, b)
    blend_solve2(A, b, beta, ridge, a_max, False, a_req, logdet, status, A_sum, b_sum)
    limited_step(q, qd, a_req, a_prev, dt, l_q_min, l_q_max, l_v_max, l_a_max, l_j_max,
                 hard_v, hard_a, a_max, v_max, q_min, q_max, status, a_lim, q_n, qd_n, a_app)


@njit(cache=True, fastmath=False, error_model="numpy")
def limited_step(q, qd, a_req, a_prev, dt, l_q_min, l_q_max, l_v_max, l_a_max, l_j_max,
                 hard_v, hard_a, a_max, v_max, q_min, q_max, status, a_lim, q_n, qd_n, a_app):
    """After the blend: status 1 on its zero pivot (``status[0]`` set), else the command
    limiter on the action ``a_req`` (1, n) and the integration step of what it allows."""
    if status[0] != 0:
        status[0] = 1
        return
    n = q.shape[1]
    limit_into(q[0], qd[0], a_prev, a_req[0], dt, l_q_min, l_q_max, l_v_max, l_a_max,
               l_j_max, hard_v, hard_a, a_lim)
    integrate_into(q, qd, a_lim.reshape((1, n)), dt, a_max, v_max, q_min, q_max, q_n, qd_n,
                   a_app)


@njit(cache=True, fastmath=False, error_model="numpy")
def refused(q, qd, beta, dt):
    """The status code of inputs the Python sequence would refuse (module docstring), or 0:
    temperatures (1, E) ``check_beta`` refuses, a non-finite state (1, n), or a step
    ``integrate`` refuses."""
    for e in range(beta.shape[1]):
        v = beta[0, e]
        if not math.isfinite(v) or v < 0.0:
            return 2
    for i in range(q.shape[1]):
        if not (math.isfinite(q[0, i]) and math.isfinite(qd[0, i])):
            return 3
    if not (math.isfinite(dt) and dt > 0.0):
        return 4
    return 0


@njit(cache=True, fastmath=False, error_model="numpy")
def predicted(goal, goal_vel, sph_c, sph_v, box_c, box_v, age):
    """``Context.predict(age)``'s goal, sphere and box centers: ``x + age * v`` each, as
    numpy computes ``x + dt * v``."""
    d = goal.shape[0]
    goal_w = np.empty(d)
    for r in range(d):
        goal_w[r] = goal[r] + age * goal_vel[r]
    sph_w = np.empty(sph_c.shape)
    for m in range(sph_c.shape[0]):
        for r in range(d):
            sph_w[m, r] = sph_c[m, r] + age * sph_v[m, r]
    box_w = np.empty(box_c.shape)
    for m in range(box_c.shape[0]):
        for r in range(d):
            box_w[m, r] = box_c[m, r] + age * box_v[m, r]
    return goal_w, sph_w, box_w
