"""Compiled pull-backs of the planar worlds' experts (numba ports of ``core/experts``, d = 2).

The box and maze worlds' point mass (:class:`~hipbi_ros.core.models.point_mass.PointMass`,
n = 2 joints, robot points in d = 2) with :class:`~hipbi_ros.core.experts.goal.GoalAttractor`,
:class:`~hipbi_ros.core.experts.curl.Curl`, the circle and box avoidance of
:mod:`hipbi_ros.core.experts.distance` and :class:`~hipbi_ros.core.experts.damping.Damping`.
Each kernel writes an expert's ``A = J^T Lambda J`` (K, 2, 2) and ``b = J^T Lambda (mu - Jdot
qdot)`` (K, 2) with the formulas of its numpy class term by term, in the reference's order of
operations, through the point Jacobians of the kinematics (the identity for the point mass,
whose products with 0 and 1 keep numpy's NaN / inf propagation). The distance rows count
where the reference counts them, ``not (s >= r_w)``, and share the barrier Gaussian
:func:`~hipbi_ros.core.fast.experts.barrier_gaussian` with the Panda's kernels.

Parameter layout (built by :mod:`hipbi_ros.core.fast.planar`): ``kinds`` (E,) the codes of
:mod:`hipbi_ros.core.fast.experts` (``GOAL``, ``SPHERES``, ``BOXES``, ``DAMPING``) and
:data:`CURL`; ``fpar`` (E, 8) scalars (``DIST_FIELDS``, ``GOAL_FIELDS``, ``DAMP_FIELDS``,
:data:`CURL_FIELDS` order); ``vpar`` (E, 2) damping's ``v_max``; ``span`` (E, 2) a slice of
``idx`` with the expert's robot point indices.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.blend import lu_inplace, lu_solve
from hipbi_ros.core.fast.experts import (BOXES, DAMPING, GOAL, SPHERES, barrier_gaussian,
                                         logaddexp0, nmax, nmin)
from hipbi_ros.core.fast.layout import CURL, CURL_FIELDS, N2  # noqa: F401

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast



@njit(cache=True, fastmath=False, error_model="numpy")
def soft_norm2(v0, v1, c):
    """``_shaping.soft_norm`` of the vector (v0, v1) with sharpness ``c``: ``v / h(|v|)``."""
    z = math.sqrt(v0 * v0 + v1 * v1)
    h = z + logaddexp0(-2.0 * c * z) / c
    return v0 / h, v1 / h


@njit(cache=True, fastmath=False, error_model="numpy")
def goal_pullback2(fp, point, pts, pv, jac, acc, goal, goal_vel, A, b):
    """:class:`GoalAttractor`: soft-normalised damped attractor, isotropic metric."""
    gain, damping, softness, w_far, w_near, sigma = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5]
    K = jac.shape[0]
    wr = np.empty(N2)
    for k in range(K):
        e0 = pts[k, point, 0] - goal[0]
        e1 = pts[k, point, 1] - goal[1]
        s0, s1 = soft_norm2(e0, e1, softness)
        r2 = e0 * e0 + e1 * e1
        w = w_far + (w_near - w_far) * math.exp(-r2 / (2 * sigma ** 2))
        mu0 = -gain * s0 - damping * (pv[k, point, 0] - goal_vel[0])
        mu1 = -gain * s1 - damping * (pv[k, point, 1] - goal_vel[1])
        wr[0] = w * (mu0 - acc[k, point, 0])
        wr[1] = w * (mu1 - acc[k, point, 1])
        for i in range(N2):
            for j in range(N2):
                v = 0.0
                for d in range(N2):
                    v += jac[k, point, d, i] * (w * jac[k, point, d, j])
                A[k, i, j] = v
            v = 0.0
            for d in range(N2):
                v += wr[d] * jac[k, point, d, i]
            b[k, i] = v


@njit(cache=True, fastmath=False, error_model="numpy")
def curl_pullback2(fp, point, pts, pv, jac, acc, goal, A, b):
    """:class:`Curl`: ``mu = sign gain R90 soft_norm(g - x)``, rank-one metric along it."""
    sign, gain, softness, weight = fp[0], fp[1], fp[2], fp[3]
    K = jac.shape[0]
    lam = np.empty((N2, N2))
    nn = np.empty(N2)
    r = np.empty(N2)
    pr = np.empty(N2)
    lj = np.empty((N2, N2))
    for k in range(K):
        s0, s1 = soft_norm2(goal[0] - pts[k, point, 0], goal[1] - pts[k, point, 1], softness)
        # normal = s @ R90.T, R90 = [[0, -1], [1, 0]]: products with 0 and 1 kept for NaN.
        m0 = s0 * 0.0 + s1 * -1.0
        m1 = s0 * 1.0 + s1 * 0.0
        sg = sign * gain
        z2 = math.sqrt(m0 * m0 + m1 * m1)
        den = nmax(z2, 1e-12)
        nn[0], nn[1] = m0 / den, m1 / den
        wz = weight * z2
        for i in range(N2):
            for j in range(N2):
                lam[i, j] = (wz * nn[i]) * nn[j]
        r[0] = sg * m0 - acc[k, point, 0]
        r[1] = sg * m1 - acc[k, point, 1]
        for i in range(N2):  # precision @ J and precision r
            for j in range(N2):
                v = 0.0
                for m in range(N2):
                    v += lam[i, m] * jac[k, point, m, j]
                lj[i, j] = v
            v = 0.0
            for m in range(N2):
                v += lam[i, m] * r[m]
            pr[i] = v
        for i in range(N2):
            for j in range(N2):
                v = 0.0
                for m in range(N2):
                    v += jac[k, point, m, i] * lj[m, j]
                A[k, i, j] = v
            v = 0.0
            for m in range(N2):
                v += jac[k, point, m, i] * pr[m]
            b[k, i] = v


@njit(cache=True, fastmath=False, error_model="numpy")
def add_row2(A, b, k, js0, js1, lam, lr):
    """``A[k] += js^T lam js``, ``b[k] += lr js`` for one 1-D task row ``js`` (2,)."""
    l0 = lam * js0  # the reference's ``Lambda J``
    l1 = lam * js1
    A[k, 0, 0] += js0 * l0
    A[k, 0, 1] += js0 * l1
    A[k, 1, 0] += js1 * l0
    A[k, 1, 1] += js1 * l1
    b[k, 0] += lr * js0
    b[k, 1] += lr * js1


@njit(cache=True, fastmath=False, error_model="numpy")
def distance_row2(jac, acc, k, p, n0, n1, s, sd, curv, fp, A, b):
    """One clearance row of point ``p``: ``js = n^T J_p``, ``jdq = n^T Jdot_p qdot + curv``,
    the barrier Gaussian, added into ``A[k]``, ``b[k]``."""
    js0 = n0 * jac[k, p, 0, 0] + n1 * jac[k, p, 1, 0]
    js1 = n0 * jac[k, p, 0, 1] + n1 * jac[k, p, 1, 1]
    jdq = (n0 * acc[k, p, 0] + n1 * acc[k, p, 1]) + curv
    lam, lr = barrier_gaussian(s, sd, jdq, fp)
    add_row2(A, b, k, js0, js1, lam, lr)


@njit(cache=True, fastmath=False, error_model="numpy")
def spheres_pullback2(fp, points, pts, pv, jac, acc, radii, centers, sph_r, sph_v, A, b):
    """:class:`SphereAvoidance` (circles) over the rows within ``r_w`` (and NaN rows)."""
    r_w = fp[1]
    K = jac.shape[0]
    M = centers.shape[0]
    for k in range(K):
        for ii in range(points.shape[0]):
            p = points[ii]
            for m in range(M):
                d0 = pts[k, p, 0] - centers[m, 0]
                d1 = pts[k, p, 1] - centers[m, 1]
                dist = math.sqrt(d0 * d0 + d1 * d1)
                s = dist - sph_r[m] - radii[p]
                if s >= r_w:
                    continue
                safe = nmax(dist, 1e-9)
                n0, n1 = d0 / safe, d1 / safe
                w0 = pv[k, p, 0] - sph_v[m, 0]
                w1 = pv[k, p, 1] - sph_v[m, 1]
                nw = n0 * w0 + n1 * w1
                curv = (w0 * w0 + w1 * w1 - nw * nw) / safe
                distance_row2(jac, acc, k, p, n0, n1, s, nw, curv, fp, A, b)


@njit(cache=True, fastmath=False, error_model="numpy")
def boxes_pullback2(fp, points, pts, pv, jac, acc, radii, centers, half, box_v, A, b):
    """:class:`BoxAvoidance`: signed box distance, the normal of ``geometry.box_normal``."""
    r_w = fp[1]
    K = jac.shape[0]
    B = centers.shape[0]
    for k in range(K):
        for ii in range(points.shape[0]):
            p = points[ii]
            for m in range(B):
                rel0 = pts[k, p, 0] - centers[m, 0]
                rel1 = pts[k, p, 1] - centers[m, 1]
                u0 = abs(rel0) - half[m, 0]
                u1 = abs(rel1) - half[m, 1]
                o0, o1 = nmax(u0, 0.0), nmax(u1, 0.0)
                out_norm = math.sqrt(o0 * o0 + o1 * o1)
                umax = nmax(u0, u1)
                s = (umax if umax < 0 else out_norm) - radii[p]
                if s >= r_w:
                    continue
                # argmax of u: the first maximum, or the first NaN (numpy's rule).
                kmax = 0
                if u0 == u0 and (u1 != u1 or u1 > u0):
                    kmax = 1
                sg0 = 1.0 if rel0 >= 0 else -1.0
                sg1 = 1.0 if rel1 >= 0 else -1.0
                if umax < 0 or out_norm < 1e-12:
                    n0 = sg0 * (1.0 if kmax == 0 else 0.0)
                    n1 = sg1 * (1.0 if kmax == 1 else 0.0)
                else:
                    den = nmax(out_norm, 1e-12)
                    n0 = sg0 * o0 / den
                    n1 = sg1 * o1 / den
                w0 = pv[k, p, 0] - box_v[m, 0]
                w1 = pv[k, p, 1] - box_v[m, 1]
                sd = n0 * w0 + n1 * w1
                distance_row2(jac, acc, k, p, n0, n1, s, sd, 0.0, fp, A, b)


@njit(cache=True, fastmath=False, error_model="numpy")
def damping_pullback2(fp, v_max, qd, A, b):
    """:class:`Damping` (and :class:`VelocityLimits`): ``diag(w)``, ``w mu``."""
    gain, weight, ratio, limit_gain, limit_weight, has_vmax = (
        fp[0], fp[1], fp[2], fp[3], fp[4], fp[5])
    K = qd.shape[0]
    for k in range(K):
        for j in range(N2):
            v = qd[k, j]
            mu = -gain * v
            w = weight
            if has_vmax != 0.0:
                soft = ratio * v_max[j]
                over = nmax(abs(v) - soft, 0.0)
                frac = over / nmax(v_max[j] - soft, 1e-9)
                sgn = 0.0 if v == 0.0 else (1.0 if v > 0 else (-1.0 if v < 0 else v))
                mu = mu - limit_gain * sgn * over
                w = w + limit_weight * nmin(frac, 10.0) ** 2
            A[k, j, j] = w
            b[k, j] = w * mu


@njit(cache=True, fastmath=False, error_model="numpy")
def planar_pullbacks(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, qd, radii, goal,
                     goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, A, b):
    """Every expert's pull-back into ``A`` (K, E, 2, 2) and ``b`` (K, E, 2) (zeroed here).

    Args:
        kinds, fpar, vpar, span, idx: the expert table (module docstring).
        pts, pv: (K, P, 2) robot points [px] and their velocities [px/step].
        jac: (K, P, 2, 2) point Jacobians; acc: (K, P, 2) ``Jdot qdot``.
        qd: (K, 2) joint velocities [px/step]; radii: (P,) point radii [px].
        goal, goal_vel: (2,); sph_c, sph_r, sph_v: (M, 2), (M,), (M, 2) circles;
            box_c, box_h, box_v: (B, 2) boxes.
        A, b: outputs.
    """
    A[:] = 0.0
    b[:] = 0.0
    for e in range(kinds.shape[0]):
        kind = kinds[e]
        sel = idx[span[e, 0]:span[e, 1]]
        Ae = A[:, e]
        be = b[:, e]
        if kind == GOAL:
            goal_pullback2(fpar[e], sel[0], pts, pv, jac, acc, goal, goal_vel, Ae, be)
        elif kind == CURL:
            curl_pullback2(fpar[e], sel[0], pts, pv, jac, acc, goal, Ae, be)
        elif kind == SPHERES:
            spheres_pullback2(fpar[e], sel, pts, pv, jac, acc, radii, sph_c, sph_r, sph_v,
                              Ae, be)
        elif kind == BOXES:
            boxes_pullback2(fpar[e], sel, pts, pv, jac, acc, radii, box_c, box_h, box_v, Ae,
                            be)
        elif kind == DAMPING:
            damping_pullback2(fpar[e], vpar[e], qd, Ae, be)


@njit(cache=True, fastmath=False, error_model="numpy")
def blend_solve2(A, b, beta, ridge, a_max, want_logdet, a_out, logdet, status, A_sum, b_sum):
    """:func:`hipbi_ros.core.fast.blend.blend_solve` for n = 2: blend, solve and clip.

    Args:
        A, b: pull-backs (K, E, 2, 2), (K, E, 2).
        beta: (K, E) temperatures (validated by the caller).
        ridge: relative ridge of the solve. a_max: (2,) acceleration limit [px/step^2].
        want_logdet: also fill ``logdet`` (K,).
        a_out: (K, 2) output action, finite and within ``a_max``.
        logdet: (K,) output ``log |det(sum beta A + 1e-9 I)|`` (untouched unless asked).
        status: (K,) output, 1 where the solve met a zero pivot (``a_out`` then 0).
        A_sum, b_sum: (K, 2, 2), (K, 2) outputs, the blended ``A`` and ``b``.
    """
    K, E = A.shape[0], A.shape[1]
    n = N2
    M = np.empty((n, n))
    perm = np.empty(n, dtype=np.int64)
    x = np.empty(n)
    for k in range(K):
        for i in range(n):
            for j in range(n):
                v = 0.0
                for e in range(E):
                    v += beta[k, e] * A[k, e, i, j]
                A_sum[k, i, j] = v
            v = 0.0
            for e in range(E):
                v += beta[k, e] * b[k, e, i]
            b_sum[k, i] = v
        if want_logdet:
            for i in range(n):
                for j in range(n):
                    M[i, j] = A_sum[k, i, j] + (1e-9 if i == j else 0.0)
            if lu_inplace(M, perm):
                ld = 0.0
                for i in range(n):
                    ld += math.log(abs(M[i, i]))
                logdet[k] = ld
            else:
                logdet[k] = -math.inf
        tr = 0.0
        for i in range(n):
            for j in range(n):
                M[i, j] = 0.5 * (A_sum[k, i, j] + A_sum[k, j, i])
            tr += M[i, i]
        scale = ridge * (tr / n if (math.isfinite(tr) and tr > 0) else 1.0)
        for i in range(n):
            M[i, i] = M[i, i] + scale
        status[k] = 0
        if not lu_inplace(M, perm):
            status[k] = 1
            for i in range(n):
                a_out[k, i] = 0.0
            continue
        lu_solve(M, perm, b_sum[k], x)
        finite = True
        for i in range(n):
            if not math.isfinite(x[i]):
                finite = False
        for i in range(n):
            v = x[i] if finite else 0.0
            # clip_acceleration: np.clip(a, -a_max, a_max).
            if v < -a_max[i]:
                v = -a_max[i]
            if v > a_max[i]:
                v = a_max[i]
            a_out[k, i] = v


@njit(cache=True, fastmath=False, error_model="numpy")
def planar_step(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, qd, radii, goal, goal_vel,
                sph_c, sph_r, sph_v, box_c, box_h, box_v, beta, ridge, a_max, want_logdet,
                A, b, a_out, logdet, status, A_sum, b_sum):
    """Pull-backs and the blended, clipped action of a batch of K planar states in one call.

    Arguments are those of :func:`planar_pullbacks` (expert table, kinematics, context,
    outputs ``A``, ``b``) and :func:`blend_solve2` (``beta`` (K, E), ``ridge``, ``a_max``,
    ``want_logdet``, outputs ``a_out`` (K, 2), ``logdet``, ``status``, ``A_sum``, ``b_sum``).
    """
    planar_pullbacks(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, qd, radii, goal,
                     goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, A, b)
    blend_solve2(A, b, beta, ridge, a_max, want_logdet, a_out, logdet, status, A_sum, b_sum)
