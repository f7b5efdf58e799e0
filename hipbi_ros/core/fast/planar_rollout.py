"""Compiled rollouts of the planar point-mass policy and the task cost's clearance (numba
ports of :func:`hipbi_ros.core.rollout.simulate` and
:func:`~hipbi_ros.core.rollout.trajectory_clearance` for d = 2).

:func:`planar_rollout` integrates a population over the whole look-ahead in one call: at each
of the ``H * substeps`` integration steps the fused policy step of
:func:`~hipbi_ros.core.fast.planar_experts.planar_step` (pull-backs, blend, clip) of every
sample in the world predicted for that step, then the semi-implicit Euler step of
:meth:`RobotModel.integrate` with its clamps (acceleration to ``a_max``, velocity to
``v_max``, position to ``[q_min, q_max]`` with the velocity that would leave the range set to
0). The point mass's one robot point is ``q``, so the points at the end of each look-ahead step
are the states there, as the reference's kinematics gives them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.experts import nmax, nmin
from hipbi_ros.core.fast.planar_experts import N2, planar_step

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast


@njit(cache=True, fastmath=False, error_model="numpy")
def planar_rollout(q0, qd0, kinds, fpar, vpar, span, idx, radii, goals, goal_vel, sph_c,
                   sph_r, sph_v, box_c, box_h, box_v, beta, seg, ridge, a_max, v_max, q_min,
                   q_max, h, substeps, want_logdet, jac, acc, qs, qds, logdet, status):
    """Roll N samples out over H look-ahead steps of ``substeps`` integration steps each.

    Args:
        q0, qd0: (N, 2) start states [px], [px/step].
        kinds, fpar, vpar, span, idx: the expert table (:mod:`.planar_experts`).
        radii: (1,) point radius [px].
        goals: (T, 2) goal at the start of each of the T = H * substeps integration steps;
            goal_vel: (2,).
        sph_c: (T, M, 2) circle centers; sph_r: (M,); sph_v: (M, 2).
        box_c: (T, B, 2) box centers; box_h: (B, 2); box_v: (B, 2).
        beta: (N, S, E) temperatures; seg: (H,) segment of each look-ahead step.
        ridge: relative ridge of the solve. a_max, v_max, q_min, q_max: (2,) model limits.
        h: integration step [step]; substeps: integration steps per look-ahead step.
        want_logdet: fill ``logdet``.
        jac, acc: (N, 1, 2, 2) identity, (N, 1, 2) zeros: the point mass's kinematics.
        qs, qds: (N, H, 2) outputs, the state at the end of each look-ahead step.
        logdet: (N, H) output, the mean over its integration steps of ``log |det A|``.
        status: (N,) output, 1 where a solve met a zero pivot (the caller then runs the
            reference, whose least-squares fallback is not ported).
    """
    N = q0.shape[0]
    E = kinds.shape[0]
    H = qs.shape[1]
    q = q0.copy()
    qd = qd0.copy()
    brow = np.empty((N, E))
    A = np.empty((N, E, N2, N2))
    b = np.empty((N, E, N2))
    a = np.empty((N, N2))
    ld = np.zeros(N)
    st = np.zeros(N, dtype=np.int64)
    A_sum = np.empty((N, N2, N2))
    b_sum = np.empty((N, N2))
    status[:] = 0
    cur = -1
    t = 0
    for kk in range(H):
        s = seg[kk]
        if s != cur:
            for r in range(N):
                for e in range(E):
                    brow[r, e] = beta[r, s, e]
            cur = s
        for r in range(N):
            logdet[r, kk] = 0.0
        for j in range(substeps):
            planar_step(kinds, fpar, vpar, span, idx, q.reshape((N, 1, N2)),
                        qd.reshape((N, 1, N2)), jac, acc, qd, radii, goals[t], goal_vel,
                        sph_c[t], sph_r, sph_v, box_c[t], box_h, box_v, brow, ridge, a_max,
                        want_logdet, A, b, a, ld, st, A_sum, b_sum)
            t += 1
            for r in range(N):
                if st[r] != 0:
                    status[r] = 1
                if want_logdet:
                    logdet[r, kk] += ld[r] / substeps
                lo = False
                hi = False
                for i in range(N2):
                    ai = a[r, i]
                    # clip_acceleration, then np.clip(qd + h a, -v_max, v_max).
                    if not math.isfinite(ai):
                        ai = 0.0
                    ai = nmin(nmax(ai, -a_max[i]), a_max[i])
                    v = nmin(nmax(qd[r, i] + h * ai, -v_max[i]), v_max[i])
                    x = q[r, i] + h * v
                    lo_i = x < q_min[i]
                    hi_i = x > q_max[i]
                    lo = lo or lo_i
                    hi = hi or hi_i
                    q[r, i] = x
                    qd[r, i] = v
                if lo or hi:  # integrate's clamp, applied per state like np.where
                    for i in range(N2):
                        x = q[r, i]
                        lo_i = x < q_min[i]
                        hi_i = x > q_max[i]
                        q[r, i] = nmin(nmax(x, q_min[i]), q_max[i])
                        if (lo_i and qd[r, i] < 0) or (hi_i and qd[r, i] > 0):
                            qd[r, i] = 0.0
        for r in range(N):
            for i in range(N2):
                qs[r, kk, i] = q[r, i]
                qds[r, kk, i] = qd[r, i]


@njit(cache=True, fastmath=False, error_model="numpy")
def planar_clearance(points, radii, sel, sph_c, sph_r, box_c, box_h, out):
    """:func:`~hipbi_ros.core.rollout.trajectory_clearance` of the points ``sel`` for d = 2.

    Args:
        points: (K, H, P, 2) robot points [px]; radii: (P,); sel: indices into P.
        sph_c: (H, M, 2) circle centers at the end of each look-ahead step; sph_r: (M,).
        box_c: (H, B, 2) box centers; box_h: (B, 2) half extents.
        out: (K, H) output clearance (+inf without obstacles; NaN propagates as in numpy).
    """
    K, H = points.shape[0], points.shape[1]
    M, B = sph_r.shape[0], box_h.shape[0]
    for k in range(K):
        for hh in range(H):
            c = math.inf
            for ii in range(sel.shape[0]):
                p = sel[ii]
                x0, x1 = points[k, hh, p, 0], points[k, hh, p, 1]
                for m in range(M):
                    d0 = x0 - sph_c[hh, m, 0]
                    d1 = x1 - sph_c[hh, m, 1]
                    c = nmin(c, math.sqrt(d0 * d0 + d1 * d1) - sph_r[m] - radii[p])
                for m in range(B):
                    u0 = abs(x0 - box_c[hh, m, 0]) - box_h[m, 0]
                    u1 = abs(x1 - box_c[hh, m, 1]) - box_h[m, 1]
                    o0, o1 = nmax(u0, 0.0), nmax(u1, 0.0)
                    sdf = math.sqrt(o0 * o0 + o1 * o1) + nmin(nmax(u0, u1), 0.0)
                    c = nmin(c, sdf - radii[p])
            out[k, hh] = c
