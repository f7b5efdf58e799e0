"""Compiled rollouts of the Panda policy and the task cost's clearance (numba ports of
:func:`hipbi_ros.core.rollout.simulate` and :func:`~hipbi_ros.core.rollout.trajectory_clearance`).

:func:`panda_rollout` integrates a population over the whole look-ahead in one call: at each
of the ``H * substeps`` integration steps the fused policy step of
:func:`~hipbi_ros.core.fast.fused.panda_step` (kinematics, pull-backs, blend, clip) in the
world predicted for that step, then the semi-implicit Euler step of
:meth:`RobotModel.integrate` with its clamps (acceleration to ``a_max``, velocity to
``v_max``, position to ``[q_min, q_max]`` with the velocity that would leave the range set
to 0). Each sample is rolled out on its own (a batch of one through the same kernels), so the
result does not depend on how samples are split over threads: :func:`panda_rollout_parallel`
runs chunks of samples on numba's threads. The robot points at the end of each look-ahead step
are the kinematics the next integration step evaluated (one more evaluation for the last), as
in the reference.

:func:`clearance` is :func:`~hipbi_ros.core.rollout.trajectory_clearance` over a subset of
the robot points, without copying the subset; obstacles certainly farther than the running
minimum are skipped before their square root (equal to the reference to rounding).
:func:`pair_clearance` is :func:`~hipbi_ros.core.rollout.pair_clearance` (the self-collision
term of the task cost) with the same skip.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.experts import NQ, body_scratch, nmax, nmin
from hipbi_ros.core.fast.fused import STEP_WS, panda_step_ws
from hipbi_ros.core.fast.kinematics import KIN_WS, kinematics_ws

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast


@njit(cache=True, fastmath=False, error_model="numpy")
def rollout_block(k0, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx, goals,
                  goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h, beta,
                  seg, ridge, a_max, v_max, q_min, q_max, h, substeps, want_logdet, qs, qds,
                  points, logdet, status, q, qd, brow, pts, pv, jac, acc, A, b, a, ld, st, A_sum,
                  b_sum, ws, iws, bws):
    """Roll out the block of samples ``k0 .. k0 + nb - 1``, nb = ``q.shape[0]``, through the
    batch kernels with the block's work arrays (``q`` .. ``b_sum``, leading axis nb)."""
    n = NQ
    E = kinds.shape[0]
    H = qs.shape[1]
    nb = q.shape[0]
    for r in range(nb):
        for i in range(n):
            q[r, i] = q0[k0 + r, i]
            qd[r, i] = qd0[k0 + r, i]
        status[k0 + r] = 0
    cur = -1
    t = 0
    for kk in range(H):
        s = seg[kk]
        if s != cur:
            for r in range(nb):
                for e in range(E):
                    brow[r, e] = beta[k0 + r, s, e]
            cur = s
        for r in range(nb):
            logdet[k0 + r, kk] = 0.0
        for j in range(substeps):
            panda_step_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                          point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx,
                          goals[t], goal_vel, sph_c[t], sph_r, sph_v, box_c[t], box_h, box_v,
                          has_floor, floor_h, brow, ridge, a_max, want_logdet, pts, pv, jac, acc,
                          A, b, a, ld, st, A_sum, b_sum, ws, iws, bws)
            t += 1
            for r in range(nb):
                k = k0 + r
                if st[r] != 0:  # a zero pivot: the caller re-solves with numpy
                    status[k] = 1
                if j == 0 and kk > 0:  # (q, qd) ended look-ahead step kk - 1
                    points[k, kk - 1] = pts[r]
                if want_logdet:
                    logdet[k, kk] += ld[r] / substeps
                for i in range(n):
                    ai = a[r, i]
                    # clip_acceleration, then np.clip(qd + h a, -v_max, v_max).
                    if not math.isfinite(ai):
                        ai = 0.0
                    ai = min(max(ai, -a_max[i]), a_max[i])
                    v = min(max(qd[r, i] + h * ai, -v_max[i]), v_max[i])
                    x = q[r, i] + h * v
                    if x < q_min[i]:
                        x = q_min[i]
                        if v < 0:
                            v = 0.0
                    elif x > q_max[i]:
                        x = q_max[i]
                        if v > 0:
                            v = 0.0
                    q[r, i] = x
                    qd[r, i] = v
        for r in range(nb):
            for i in range(n):
                qs[k0 + r, kk, i] = q[r, i]
                qds[k0 + r, kk, i] = qd[r, i]
    kinematics_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, pts, pv, jac, acc, ws[0:KIN_WS])
    for r in range(nb):
        points[k0 + r, H - 1] = pts[r]


@njit(cache=True, fastmath=False, error_model="numpy")
def rollout_chunk(k0, k1, block, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx, goals,
                  goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h, beta,
                  seg, ridge, a_max, v_max, q_min, q_max, h, substeps, want_logdet, qs, qds,
                  points, logdet, status):
    """Roll out samples ``k0 .. k1 - 1`` in blocks of ``block`` (see :func:`panda_rollout`).

    A block's work arrays (~11 kB per sample) stay in cache over the horizon, and each kernel
    call serves ``block`` samples.
    """
    n = NQ
    P = point_joint.shape[0]
    E = kinds.shape[0]
    ws = np.empty(STEP_WS)
    iws = np.empty(n, dtype=np.int64)
    bws = body_scratch(anchor.shape[0], sph_r.shape[0], box_h.shape[0])
    start = k0
    while start < k1:
        nb = min(block, k1 - start)
        q = np.empty((nb, n))
        qd = np.empty((nb, n))
        brow = np.empty((nb, E))
        pts = np.empty((nb, P, 3))
        pv = np.empty((nb, P, 3))
        jac = np.empty((nb, P, 3, n))
        acc = np.empty((nb, P, 3))
        A = np.empty((nb, E, n, n))
        b = np.empty((nb, E, n))
        a = np.empty((nb, n))
        ld = np.zeros(nb)
        st = np.zeros(nb, dtype=np.int64)
        A_sum = np.empty((nb, n, n))
        b_sum = np.empty((nb, n))
        rollout_block(start, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                      point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx, goals,
                      goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h, beta,
                      seg, ridge, a_max, v_max, q_min, q_max, h, substeps, want_logdet, qs, qds,
                      points, logdet, status, q, qd, brow, pts, pv, jac, acc, A, b, a, ld, st,
                      A_sum, b_sum, ws, iws, bws)
        start += nb


@njit(cache=True, fastmath=False, error_model="numpy")
def panda_rollout(block, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx, goals,
                  goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h, beta,
                  seg, ridge, a_max, v_max, q_min, q_max, h, substeps, want_logdet, qs, qds,
                  points, logdet, status):
    """Roll a population of N samples over H look-ahead steps, on the calling thread.

    Args:
        block: samples per kernel call (work arrays of ~11 kB each; results do not depend
            on it).
        q0, qd0: (N, n) start states [rad], [rad/s].
        w_a .. radii: model constants (:func:`panda_kinematics`, ``radii`` (P,) [m]).
        kinds .. idx: expert table (:func:`~hipbi_ros.core.fast.experts.all_pullbacks`).
        goals: (T, 3) goal at the start of each of the T = H * substeps integration steps;
            goal_vel: (3,) [m/s].
        sph_c: (T, M, 3) sphere centers per integration step; sph_r: (M,); sph_v: (M, 3).
        box_c: (T, B, 3) box centers per integration step; box_h, box_v: (B, 3).
        has_floor, floor_h: the floor plane [m].
        beta: (N, S, E) temperatures per schedule segment; seg: (H,) segment of each step.
        ridge: relative ridge of the solve.
        a_max, v_max, q_min, q_max: (n,) model limits.
        h: integration step [s]; substeps: integration steps per look-ahead step.
        want_logdet: also fill ``logdet``.
        qs, qds: (N, H, n) outputs, the state at the end of each look-ahead step.
        points: (N, H, P, 3) output, the robot points there [m].
        logdet: (N, H) output, the mean over the substeps of ``log |det(A + 1e-9 I)|``.
        status: (N,) output, 1 where a solve met a zero pivot (the sample's action there was
            0, not the reference's least-squares solution: the caller re-runs it).
    """
    rollout_chunk(0, beta.shape[0], block, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support,
                  point_joint, point_offset, radii, anchor, reach, kinds, fpar, vpar, span, idx,
                  goals, goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h,
                  beta, seg, ridge, a_max, v_max, q_min, q_max, h, substeps, want_logdet, qs, qds,
                  points, logdet, status)


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def panda_rollout_parallel(chunks, block, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support,
                           point_joint, point_offset, radii, anchor, reach, kinds, fpar, vpar,
                           span, idx, goals, goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v,
                           has_floor, floor_h, beta, seg, ridge, a_max, v_max, q_min, q_max, h,
                           substeps, want_logdet, qs, qds, points, logdet, status):
    """:func:`panda_rollout` with the samples split in ``chunks`` contiguous chunks, run on
    numba's threads (``numba.set_num_threads``). Results are those of the serial kernel."""
    N = beta.shape[0]
    for c in prange(chunks):
        k0 = (c * N) // chunks
        k1 = ((c + 1) * N) // chunks
        rollout_chunk(k0, k1, block, q0, qd0, w_a, w_b, w_c, w_t, axis, parents, support,
                      point_joint, point_offset, radii, anchor, reach, kinds, fpar, vpar, span,
                      idx, goals, goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor,
                      floor_h, beta, seg, ridge, a_max, v_max, q_min, q_max, h, substeps,
                      want_logdet, qs, qds, points, logdet, status)


@njit(cache=True, fastmath=False, error_model="numpy")
def sphere_min(best, x0, x1, x2, r, c0, c1, c2, rs):
    """``min(best, |x - c| - rs - r)``, its square root skipped for a sphere farther than
    ``best`` by a relative 1e-9 (it could not be the minimum but by rounding, ~1e-16 m)."""
    d0 = x0 - c0
    d1 = x1 - c1
    d2 = x2 - c2
    dsq = d0 * d0 + d1 * d1 + d2 * d2
    reach = best + rs + r
    if reach > 0.0 and dsq > reach * reach * (1.0 + 1e-9):
        return best
    return nmin(best, math.sqrt(dsq) - rs - r)


@njit(cache=True, fastmath=False, error_model="numpy")
def box_min(best, x0, x1, x2, r, c0, c1, c2, h0, h1, h2):
    """``min(best, sdf_box(x) - r)``; outside, the distance is at least the largest
    component: a box farther than ``best`` (by a relative 1e-9, as above) is skipped."""
    u0 = abs(x0 - c0) - h0
    u1 = abs(x1 - c1) - h1
    u2 = abs(x2 - c2) - h2
    umax = nmax(nmax(u0, u1), u2)
    if umax > 0.0 and umax * (1.0 - 1e-9) - r > best:
        return best
    o0 = nmax(u0, 0.0)
    o1 = nmax(u1, 0.0)
    o2 = nmax(u2, 0.0)
    return nmin(best, math.sqrt(o0 * o0 + o1 * o1 + o2 * o2) + nmin(umax, 0.0) - r)


@njit(cache=True, fastmath=False, error_model="numpy")
def clearance(points, radii, sel, sph_c, sph_r, box_c, box_h, has_floor, floor_h, out):
    """Smallest clearance of the points ``sel`` at each look-ahead step (NaN propagates).

    Args:
        points: (K, H, P, 3) robot points [m]; radii: (P,) [m].
        sel: (P',) indices of the points that count.
        sph_c: (H, M, 3) sphere centers at the end of each step; sph_r: (M,) [m].
        box_c: (H, B, 3) box centers; box_h: (B, 3) half extents [m].
        has_floor, floor_h: the floor plane [m].
        out: (K, H) output clearance [m] (+inf without obstacles).
    """
    K, H = points.shape[0], points.shape[1]
    M = sph_r.shape[0]
    B = box_h.shape[0]
    for k in range(K):
        for t in range(H):
            best = math.inf
            for ii in range(sel.shape[0]):
                p = sel[ii]
                x0 = points[k, t, p, 0]
                x1 = points[k, t, p, 1]
                x2 = points[k, t, p, 2]
                r = radii[p]
                for m in range(M):
                    best = sphere_min(best, x0, x1, x2, r, sph_c[t, m, 0], sph_c[t, m, 1],
                                      sph_c[t, m, 2], sph_r[m])
                for m in range(B):
                    best = box_min(best, x0, x1, x2, r, box_c[t, m, 0], box_c[t, m, 1],
                                   box_c[t, m, 2], box_h[m, 0], box_h[m, 1], box_h[m, 2])
                if has_floor:
                    best = nmin(best, x2 - floor_h - r)
            out[k, t] = best


@njit(cache=True, fastmath=False, error_model="numpy")
def band_collisions(points, radii, sel, sph_c, sph_r, sph_g, sph_mov, box_c, box_h, box_g,
                    box_mov, has_floor, floor_h, margin, best, out):
    """:meth:`~hipbi_ros.core.rollout.TaskCost.obstacle_collisions` with ``margin_growth``
    in one pass over the points (the reference calls :func:`clearance` once for the
    obstacles at rest and the floor, and once for each moving obstacle alone).

    Each obstacle keeps the running minimum that its own :func:`clearance` call would keep
    (the obstacles at rest and the floor share one), visited in the same order, so the
    clearances, and the shares, are the same bit for bit.

    Args:
        points, radii, sel, sph_c, sph_r, box_c, box_h, has_floor, floor_h: as
            :func:`clearance`.
        sph_g: (H, M), box_g: (H, B): band width of each obstacle at each step [m].
        sph_mov: (M,), box_mov: (B,): whether the obstacle moves (has a band).
        margin: the cost's collision margin [m].
        best: (M + B,) scratch.
        out: (K, H) output: the share of a collision step, in [0, 1].
    """
    K, H = points.shape[0], points.shape[1]
    M = sph_r.shape[0]
    B = box_h.shape[0]
    for k in range(K):
        for t in range(H):
            rest = math.inf
            for j in range(M + B):
                best[j] = math.inf
            for ii in range(sel.shape[0]):
                p = sel[ii]
                x0 = points[k, t, p, 0]
                x1 = points[k, t, p, 1]
                x2 = points[k, t, p, 2]
                r = radii[p]
                for m in range(M):
                    cur = sphere_min(best[m] if sph_mov[m] else rest, x0, x1, x2, r,
                                     sph_c[t, m, 0], sph_c[t, m, 1], sph_c[t, m, 2], sph_r[m])
                    if sph_mov[m]:
                        best[m] = cur
                    else:
                        rest = cur
                for m in range(B):
                    cur = box_min(best[M + m] if box_mov[m] else rest, x0, x1, x2, r,
                                  box_c[t, m, 0], box_c[t, m, 1], box_c[t, m, 2],
                                  box_h[m, 0], box_h[m, 1], box_h[m, 2])
                    if box_mov[m]:
                        best[M + m] = cur
                    else:
                        rest = cur
                if has_floor:
                    rest = nmin(rest, x2 - floor_h - r)
            share = 1.0 if rest < margin else 0.0
            for j in range(M + B):
                if not (sph_mov[j] if j < M else box_mov[j - M]):
                    continue
                c = best[j]
                g = sph_g[t, j] if j < M else box_g[t, j - M]
                if g > 0.0:
                    v = (margin + g - c) / g
                    if v != v:  # a NaN clearance does not count (np.fmax)
                        continue
                    v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
                else:
                    v = 1.0 if c < margin else 0.0
                if v > share:
                    share = v
            out[k, t] = share


@njit(cache=True, fastmath=False, error_model="numpy")
def pair_clearance(points, radii, pairs, out):
    """Smallest clearance ``|p_a - p_b| - r_a - r_b`` over the sphere pairs at each look-ahead
    step (NaN propagates).

    Args:
        points: (K, H, P, 3) robot points [m]; radii: (P,) [m].
        pairs: (Q, 2) point indices in [0, P).
        out: (K, H) output clearance [m] (+inf without pairs).
    """
    K, H = points.shape[0], points.shape[1]
    Q = pairs.shape[0]
    for k in range(K):
        for t in range(H):
            best = math.inf
            for i in range(Q):
                a = pairs[i, 0]
                b = pairs[i, 1]
                d0 = points[k, t, a, 0] - points[k, t, b, 0]
                d1 = points[k, t, a, 1] - points[k, t, b, 1]
                d2 = points[k, t, a, 2] - points[k, t, b, 2]
                dsq = d0 * d0 + d1 * d1 + d2 * d2
                # As in clearance(): skip a pair certainly farther than the current minimum.
                reach = best + radii[a] + radii[b]
                if reach > 0.0 and dsq > reach * reach * (1.0 + 1e-9):
                    continue
                best = nmin(best, math.sqrt(dsq) - radii[a] - radii[b])
            out[k, t] = best
