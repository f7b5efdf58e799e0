"""One compiled call per evaluation: Panda kinematics, every pull-back, blend and clip.

The controller's tick and each integration step of the planner's rollouts are a single call
of :func:`panda_step` (the kernels of :mod:`~hipbi_ros.core.fast.kinematics`,
:mod:`~hipbi_ros.core.fast.experts` and :mod:`~hipbi_ros.core.fast.blend` in sequence), so
their Python dispatch is paid once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.blend import blend_solve_ws
from hipbi_ros.core.fast.experts import EXP_WS, NQ, body_scratch, pullbacks_ws
from hipbi_ros.core.fast.kinematics import KIN_WS, kinematics_ws

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast

#: Scratch size of :func:`panda_step_ws` (float64 entries): kinematics, experts, blend.
STEP_WS = KIN_WS + EXP_WS + NQ * NQ + NQ


@njit(cache=True, fastmath=False, error_model="numpy")
def panda_step(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint, point_offset, radii,
               anchor, reach, kinds, fpar, vpar, span, idx, goal, goal_vel, sph_c, sph_r, sph_v,
               box_c, box_h, box_v, has_floor, floor_h, beta, ridge, a_max, want_logdet, pts, pv,
               jac, acc, A, b, a_out, logdet, status, A_sum, b_sum):
    """Kinematics, pull-backs and the blended, clipped action of a batch of K states.

    Arguments are those of :func:`panda_kinematics` (model constants, outputs ``pts``, ``pv``,
    ``jac``, ``acc``), the body bounds ``anchor``, ``reach`` (:func:`~hipbi_ros.core.fast.
    panda.body_bounds`), :func:`all_pullbacks` (expert table, context arrays, outputs ``A``
    (K, E, n, n), ``b`` (K, E, n)) and :func:`blend_solve` (``beta`` (K, E), ``ridge``,
    ``a_max``, outputs ``a_out`` (K, n), ``logdet`` (K,), ``status`` (K,), ``A_sum``,
    ``b_sum``).
    """
    panda_step_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint, point_offset,
                  radii, anchor, reach, kinds, fpar, vpar, span, idx, goal, goal_vel, sph_c,
                  sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h, beta, ridge, a_max,
                  want_logdet, pts, pv, jac, acc, A, b, a_out, logdet, status, A_sum, b_sum,
                  np.empty(STEP_WS), np.empty(NQ, dtype=np.int64),
                  body_scratch(anchor.shape[0], sph_r.shape[0], box_h.shape[0]))


@njit(cache=True, fastmath=False, error_model="numpy")
def panda_step_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx, goal,
                  goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h, beta,
                  ridge, a_max, want_logdet, pts, pv, jac, acc, A, b, a_out, logdet, status,
                  A_sum, b_sum, ws, iws, bws):
    """:func:`panda_step` with its scratch in ``ws`` (:data:`STEP_WS`,), ``iws`` (n,) int and
    ``bws`` (:func:`~hipbi_ros.core.fast.experts.body_scratch`): no allocation (the rollouts
    call it at every integration step)."""
    kinematics_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, pts, pv, jac, acc, ws[0:KIN_WS])
    pullbacks_ws(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, q, qd, radii, goal,
                 goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h,
                 point_joint, anchor, reach, A, b, ws[KIN_WS:KIN_WS + EXP_WS], bws)
    blend_solve_ws(A, b, beta, ridge, a_max, want_logdet, a_out, logdet, status, A_sum, b_sum,
                   ws[KIN_WS + EXP_WS:STEP_WS], iws)
