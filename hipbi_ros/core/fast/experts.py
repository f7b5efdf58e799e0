"""Compiled pull-backs of the Panda's eight experts (numba ports of ``core/experts``).

Each kernel adds an expert's ``A = J^T Lambda J`` (K, n, n) and ``b = J^T Lambda (mu - Jdot
qdot)`` (K, n) into zeroed output slices, with the formulas of its numpy class term by term
(the reference and the spec): :class:`~hipbi_ros.core.experts.goal.GoalAttractor`, the
distance experts of :mod:`hipbi_ros.core.experts.distance` (spheres, boxes, floor, self
collision, joint limits) with their shared barrier Gaussian, and
:class:`~hipbi_ros.core.experts.damping.Damping` (velocity limits are a damping). Distance rows
count where the reference counts them, ``not (s >= r_w)``, so that a NaN clearance reaches the
solve as in numpy. ``np.maximum`` / ``np.minimum`` propagate NaN; so do :func:`nmax` and
:func:`nmin` (Python's ``max`` / ``min`` would not).

Parameter layout (built by :mod:`hipbi_ros.core.fast.panda`): ``kinds`` (E,) expert kind codes
``GOAL`` ...; ``fpar`` (E, F) scalars (:data:`DIST_FIELDS`, :data:`GOAL_FIELDS`,
:data:`DAMP_FIELDS` order); ``vpar`` (E, 2, n) vectors (joint limits ``q_min``, ``q_max``;
damping ``v_max``); ``span`` (E, 3): ``idx[span[e, 0]:span[e, 1]]`` the expert's point
indices (or pair indices, two per pair), then ``idx[span[e, 1]:span[e, 2]]`` the self
collision's runs of pairs on the same two bodies (see :func:`self_collision_pullback`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.layout import (BOXES, DAMP_FIELDS, DAMPING, DIST_FIELDS,  # noqa: F401
                                        FLOOR, GOAL, GOAL_FIELDS, JOINT_LIMITS, NQ,
                                        SELF_COLLISION, SPHERES)

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast

#: ``barrier_weight``'s default ``s_eps`` (the experts never pass another).
S_EPS = 1e-3
LOGE2 = math.log(2.0)
#: Scratch size of :func:`pullbacks_ws` (float64 entries).
EXP_WS = 32
#: Slack [m] of the body bounds (:func:`far_from_sphere`): far beyond rounding (~1e-15 m),
#: so a body judged out of reach holds no point that the per-point test would keep.
BODY_TOL = 1e-9


@njit(cache=True, fastmath=False, error_model="numpy")
def nmax(a, b):
    """``np.maximum`` of two floats (NaN if either is NaN)."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@njit(cache=True, fastmath=False, error_model="numpy")
def nmin(a, b):
    """``np.minimum`` of two floats (NaN if either is NaN)."""
    if a != a or b != b:
        return math.nan
    return a if a <= b else b


@njit(cache=True, fastmath=False, error_model="numpy")
def logaddexp0(y):
    """``np.logaddexp(0.0, y)``, with numpy's branches."""
    if y == 0.0:
        return LOGE2
    tmp = -y
    if tmp > 0:
        return math.log1p(math.exp(-tmp))
    if tmp <= 0:
        return y + math.log1p(math.exp(tmp))
    return tmp


@njit(cache=True, fastmath=False, error_model="numpy")
def barrier_gaussian(s, sd, jdq, fp):
    """The distance experts' 1-D Gaussian (``DistanceExpert.gaussian``) of one row.

    Args:
        s: clearance [m or rad]; sd: its rate; jdq: ``Jdot qdot`` of the row.
        fp: the expert's ``fpar`` row (:data:`DIST_FIELDS`).

    Returns:
        (lam, lam * (mu - jdq)): the metric and the row's weight in ``b``.
    """
    weight, r_w, gain, length, damping, sigma_v, gate_eps, max_metric, brake, max_damping = (
        fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7], fp[8], fp[9])
    s = nmax(s, 1e-4 * r_w)
    x = s / r_w
    bw = nmax(0.0, 1.0 - x) ** 2 / nmax(x, S_EPS)
    v = nmin(sd, 0.0)
    # exp(-0 / c) is 1 (c > 0; a NaN or zero sigma_v takes the full expression, as numpy).
    gate = gate_eps + 1.0 - (1.0 if v == 0.0 and sigma_v != 0.0 and sigma_v == sigma_v
                             else math.exp(-(v * v) / (2.0 * sigma_v * sigma_v)))
    lam = nmin(weight * bw * gate, max_metric)
    closeness = nmax(s / length, 0.1)
    push = gain * math.exp(-s / length)
    damp = damping * v / closeness
    mu = push - damp
    if max_damping > 0.0:
        cap = -max_damping * v
        if -damp > cap:
            mu = push + cap
    if brake > 0.0:
        mu = nmax(mu, brake * (v * v) / (2.0 * s))
    return lam, lam * (mu - jdq)


@njit(cache=True, fastmath=False, error_model="numpy")
def add_row(A, b, k, js, lam, lr, ljs):
    """``A[k] += js^T lam js`` (lower triangle only: :func:`mirror_lower` completes it) and
    ``b[k] += lr js`` for one 1-D task row ``js`` (7,) (``ljs`` (7,): scratch).

    A point's Jacobian has exact zero columns for the joints that do not move it (a point on
    link 3 has four), so the row's products stop at its last non-zero column: the terms
    skipped are exact zeros. With a non-finite factor every term is kept, so that NaN
    reaches the same entries as in the reference.
    """
    nz = NQ
    chk = lam + lr
    for j in range(NQ):
        chk += js[j]
    if math.isfinite(chk):
        while nz > 0 and js[nz - 1] == 0.0:
            nz -= 1
    for j in range(nz):
        ljs[j] = lam * js[j]  # the reference's ``Lambda J``
    for i in range(nz):
        for j in range(i + 1):
            A[k, i, j] += js[i] * ljs[j]
        b[k, i] += lr * js[i]


@njit(cache=True, fastmath=False, error_model="numpy")
def mirror_lower(A):
    """Copy the lower triangle of each ``A[k]`` (K, n, n) to its upper triangle."""
    for k in range(A.shape[0]):
        for i in range(1, NQ):
            for j in range(i):
                A[k, j, i] = A[k, i, j]


@njit(cache=True, fastmath=False, error_model="numpy")
def row_terms(jac, acc, k, p, n0, n1, n2, js):
    """``js = n^T J_p`` (into ``js``) and ``n^T Jdot_p qdot`` for point ``p`` of state ``k``."""
    for c in range(NQ):
        js[c] = n0 * jac[k, p, 0, c] + n1 * jac[k, p, 1, c] + n2 * jac[k, p, 2, c]
    return n0 * acc[k, p, 0] + n1 * acc[k, p, 1] + n2 * acc[k, p, 2]


@njit(cache=True, fastmath=False, error_model="numpy")
def far_from_sphere(pts, k, a, reach, c0, c1, c2, extra):
    """Whether no point of a body can be within ``extra`` of a sphere (center ``c``, radius
    included in ``extra``): the body's points lie within ``reach`` of its anchor point ``a``
    (:func:`hipbi_ros.core.fast.panda.body_bounds`; ``a < 0``: no bound, never far). NaN
    anywhere is not far, so NaN reaches the per-point test as before."""
    if a < 0:
        return False
    d0 = pts[k, a, 0] - c0
    d1 = pts[k, a, 1] - c1
    d2 = pts[k, a, 2] - c2
    lim = reach + extra + BODY_TOL
    return lim > 0.0 and d0 * d0 + d1 * d1 + d2 * d2 > lim * lim


@njit(cache=True, fastmath=False, error_model="numpy")
def far_from_box(pts, k, a, reach, c0, c1, c2, h0, h1, h2, extra):
    """:func:`far_from_sphere` for a box (center ``c``, half extents ``h``): the box's signed
    distance is 1-Lipschitz, so ``sdf(anchor) > reach + extra`` bounds every point."""
    if a < 0:
        return False
    u0 = abs(pts[k, a, 0] - c0) - h0
    u1 = abs(pts[k, a, 1] - c1) - h1
    u2 = abs(pts[k, a, 2] - c2) - h2
    lim = reach + extra + BODY_TOL
    if not lim > 0.0 or u0 != u0 or u1 != u1 or u2 != u2:
        return False
    if u0 > lim or u1 > lim or u2 > lim:
        return True
    o0 = u0 if u0 > 0.0 else 0.0
    o1 = u1 if u1 > 0.0 else 0.0
    o2 = u2 if u2 > 0.0 else 0.0
    return o0 * o0 + o1 * o1 + o2 * o2 > lim * lim


@njit(cache=True, fastmath=False, error_model="numpy")
def body_mask(pts, k, j, anchor, reach, centers, sph_r, box_h, is_box, r_w, far):
    """Fill ``far[j, 1 + m]`` (1.0: obstacle m is out of reach of body j) and ``far[j, 0]``
    (1.0: all are) for state ``k``, spheres (``centers``, ``sph_r``) or boxes (``box_h``)."""
    a = anchor[j]
    allfar = 1.0
    for m in range(centers.shape[0]):
        if is_box:
            f = far_from_box(pts, k, a, reach[j], centers[m, 0], centers[m, 1], centers[m, 2],
                             box_h[m, 0], box_h[m, 1], box_h[m, 2], r_w)
        else:
            f = far_from_sphere(pts, k, a, reach[j], centers[m, 0], centers[m, 1],
                                centers[m, 2], sph_r[m] + r_w)
        far[j, 1 + m] = 1.0 if f else 0.0
        if not f:
            allfar = 0.0
    far[j, 0] = allfar


@njit(cache=True, fastmath=False, error_model="numpy")
def goal_pullback(fp, point, pts, pv, jac, acc, goal, goal_vel, A, b, ws):
    """:class:`GoalAttractor`: soft-normalised damped attractor, isotropic metric."""
    gain, damping, softness, w_far, w_near, sigma = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5]
    K = jac.shape[0]
    e = ws[0:3]
    wr = ws[3:6]
    for k in range(K):
        for d in range(3):
            e[d] = pts[k, point, d] - goal[d]
        z = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        h = z + logaddexp0(-2.0 * softness * z) / softness
        r2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        w = w_far + (w_near - w_far) * math.exp(-r2 / (2 * sigma ** 2))
        for d in range(3):
            mu = -gain * (e[d] / h) - damping * (pv[k, point, d] - goal_vel[d])
            wr[d] = w * (mu - acc[k, point, d])
        for i in range(NQ):
            for j in range(i + 1):
                v = 0.0
                for d in range(3):
                    v += jac[k, point, d, i] * (w * jac[k, point, d, j])
                A[k, i, j] = v
                A[k, j, i] = v
            v = 0.0
            for d in range(3):
                v += wr[d] * jac[k, point, d, i]
            b[k, i] = v


@njit(cache=True, fastmath=False, error_model="numpy")
def spheres_pullback(fp, points, pts, pv, jac, acc, radii, centers, sph_r, sph_v, point_joint,
                     anchor, reach, far, A, b, ws):
    """:class:`SphereAvoidance` over the rows within ``r_w`` (and NaN rows).

    ``point_joint``, ``anchor``, ``reach``: the body of each point and the bodies' bounds
    (:func:`hipbi_ros.core.fast.panda.body_bounds`); ``far`` (bodies, 1 + M) scratch. A body
    out of reach of a sphere (:func:`body_mask`) skips its points' tests for it: those rows
    would fail the test below.
    """
    r_w = fp[1]
    K = jac.shape[0]
    M = centers.shape[0]
    js = ws[0:NQ]
    ljs = ws[NQ:2 * NQ]
    for k in range(K):
        for j in range(anchor.shape[0]):
            far[j, 0] = -1.0
        for ii in range(points.shape[0]):
            p = points[ii]
            jb = point_joint[p]
            if far[jb, 0] < 0.0:
                body_mask(pts, k, jb, anchor, reach, centers, sph_r, centers, False, r_w, far)
            if far[jb, 0] == 1.0:
                continue
            for m in range(M):
                if far[jb, 1 + m] == 1.0:
                    continue
                d0 = pts[k, p, 0] - centers[m, 0]
                d1 = pts[k, p, 1] - centers[m, 1]
                d2 = pts[k, p, 2] - centers[m, 2]
                dsq = d0 * d0 + d1 * d1 + d2 * d2
                # Out of reach by the squared distance first (no square root): a row skipped
                # here but kept by the reference sits within rounding of r_w, where its metric
                # is ~(1 - s / r_w)^2 ~ 1e-32.
                lim = r_w + sph_r[m] + radii[p]
                if lim > 0.0 and dsq > lim * lim * (1.0 + 1e-12):
                    continue
                dist = math.sqrt(dsq)
                s = dist - sph_r[m] - radii[p]
                if s >= r_w:
                    continue
                safe = nmax(dist, 1e-9)
                n0, n1, n2 = d0 / safe, d1 / safe, d2 / safe
                w0 = pv[k, p, 0] - sph_v[m, 0]
                w1 = pv[k, p, 1] - sph_v[m, 1]
                w2 = pv[k, p, 2] - sph_v[m, 2]
                nw = n0 * w0 + n1 * w1 + n2 * w2
                curv = (w0 * w0 + w1 * w1 + w2 * w2 - nw * nw) / safe
                jdq = row_terms(jac, acc, k, p, n0, n1, n2, js) + curv
                lam, lr = barrier_gaussian(s, nw, jdq, fp)
                add_row(A, b, k, js, lam, lr, ljs)


@njit(cache=True, fastmath=False, error_model="numpy")
def boxes_pullback(fp, points, pts, pv, jac, acc, radii, centers, half, box_v, point_joint,
                   anchor, reach, far, A, b, ws):
    """:class:`BoxAvoidance`: signed box distance, the normal of ``geometry.box_normal``
    (bodies out of reach skipped as in :func:`spheres_pullback`)."""
    r_w = fp[1]
    K = jac.shape[0]
    B = centers.shape[0]
    js = ws[0:NQ]
    ljs = ws[NQ:2 * NQ]
    rel = ws[14:17]
    u = ws[17:20]
    out = ws[20:23]
    nrm = ws[23:26]
    for k in range(K):
        for j in range(anchor.shape[0]):
            far[j, 0] = -1.0
        for ii in range(points.shape[0]):
            p = points[ii]
            jb = point_joint[p]
            if far[jb, 0] < 0.0:
                body_mask(pts, k, jb, anchor, reach, centers, radii, half, True, r_w, far)
            if far[jb, 0] == 1.0:
                continue
            for m in range(B):
                if far[jb, 1 + m] == 1.0:
                    continue
                for d in range(3):
                    rel[d] = pts[k, p, d] - centers[m, d]
                    u[d] = abs(rel[d]) - half[m, d]
                    out[d] = nmax(u[d], 0.0)
                # Outside the box the distance is at least its largest component: a box
                # farther than r_w that way is skipped before the square root.
                if nmax(nmax(out[0], out[1]), out[2]) - radii[p] > r_w * (1.0 + 1e-12):
                    continue
                out_norm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
                umax = nmax(nmax(u[0], u[1]), u[2])
                s = (umax if umax < 0 else out_norm) - radii[p]
                if s >= r_w:
                    continue
                # argmax of u: the first maximum, or the first NaN (numpy's rule).
                kmax = 0
                for d in range(3):
                    if u[d] != u[d]:
                        kmax = d
                        break
                    if u[d] > u[kmax]:
                        kmax = d
                inside = umax < 0 or out_norm < 1e-12
                den = nmax(out_norm, 1e-12)
                for d in range(3):
                    sgn = 1.0 if rel[d] >= 0 else -1.0
                    if inside:
                        nrm[d] = sgn * (1.0 if d == kmax else 0.0)
                    else:
                        nrm[d] = sgn * out[d] / den
                w0 = pv[k, p, 0] - box_v[m, 0]
                w1 = pv[k, p, 1] - box_v[m, 1]
                w2 = pv[k, p, 2] - box_v[m, 2]
                sd = nrm[0] * w0 + nrm[1] * w1 + nrm[2] * w2
                jdq = row_terms(jac, acc, k, p, nrm[0], nrm[1], nrm[2], js) + 0.0
                lam, lr = barrier_gaussian(s, sd, jdq, fp)
                add_row(A, b, k, js, lam, lr, ljs)


@njit(cache=True, fastmath=False, error_model="numpy")
def floor_pullback(fp, points, pts, pv, jac, acc, radii, height, A, b, ws):
    """:class:`FloorAvoidance`: clearance above ``z = height``, normal ``e_z``."""
    r_w = fp[1]
    K = jac.shape[0]
    js = ws[0:NQ]
    ljs = ws[NQ:2 * NQ]
    for k in range(K):
        for ii in range(points.shape[0]):
            p = points[ii]
            s = pts[k, p, 2] - height - radii[p]
            if s >= r_w:
                continue
            jdq = row_terms(jac, acc, k, p, 0.0, 0.0, 1.0, js) + 0.0
            lam, lr = barrier_gaussian(s, pv[k, p, 2], jdq, fp)
            add_row(A, b, k, js, lam, lr, ljs)


@njit(cache=True, fastmath=False, error_model="numpy")
def self_collision_pullback(fp, pairs, starts, pts, pv, jac, acc, radii, point_joint, anchor,
                            reach, far2, A, b, ws):
    """:class:`SelfCollisionAvoidance` over the pairs within reach, ``pairs`` (2Q,) flat.

    ``far2`` (bodies, bodies) scratch: 1.0 where two bodies' bounds are out of reach of each
    other (their pairs are skipped: each would fail the test below), -1.0 not yet known. The
    test is made once per run of pairs on the same two bodies: ``starts`` (runs + 1,), each
    run's first pair, then Q (:func:`hipbi_ros.core.fast.panda.pair_runs`, in the table).
    """
    r_w = fp[1]
    K = jac.shape[0]
    js = ws[0:NQ]
    ljs = ws[NQ:2 * NQ]
    NB = anchor.shape[0]
    for k in range(K):
        for i in range(NB):
            for j in range(NB):
                far2[i, j] = -1.0
        for g in range(starts.shape[0] - 1):
            q0 = starts[g]
            ja = point_joint[pairs[2 * q0]]
            jb = point_joint[pairs[2 * q0 + 1]]
            f = far2[ja, jb]
            if f < 0.0:
                ab = anchor[jb]
                f = 0.0
                if ab >= 0 and far_from_sphere(pts, k, anchor[ja], reach[ja], pts[k, ab, 0],
                                               pts[k, ab, 1], pts[k, ab, 2], reach[jb] + r_w):
                    f = 1.0
                far2[ja, jb] = f
                far2[jb, ja] = f
            if f == 1.0:
                continue
            for qq in range(q0, starts[g + 1]):
                pa = pairs[2 * qq]
                pb = pairs[2 * qq + 1]
                d0 = pts[k, pa, 0] - pts[k, pb, 0]
                d1 = pts[k, pa, 1] - pts[k, pb, 1]
                d2 = pts[k, pa, 2] - pts[k, pb, 2]
                lim = r_w + radii[pa] + radii[pb]
                if not (d0 * d0 + d1 * d1 + d2 * d2 < lim * lim):
                    continue
                dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                safe = nmax(dist, 1e-9)
                n0, n1, n2 = d0 / safe, d1 / safe, d2 / safe
                w0 = pv[k, pa, 0] - pv[k, pb, 0]
                w1 = pv[k, pa, 1] - pv[k, pb, 1]
                w2 = pv[k, pa, 2] - pv[k, pb, 2]
                nw = n0 * w0 + n1 * w1 + n2 * w2
                curv = (w0 * w0 + w1 * w1 + w2 * w2 - nw * nw) / safe
                for c in range(NQ):
                    js[c] = (n0 * (jac[k, pa, 0, c] - jac[k, pb, 0, c])
                             + n1 * (jac[k, pa, 1, c] - jac[k, pb, 1, c])
                             + n2 * (jac[k, pa, 2, c] - jac[k, pb, 2, c]))
                jdq = (n0 * (acc[k, pa, 0] - acc[k, pb, 0]) + n1 * (acc[k, pa, 1] - acc[k, pb, 1])
                       + n2 * (acc[k, pa, 2] - acc[k, pb, 2])) + curv
                lam, lr = barrier_gaussian(dist - radii[pa] - radii[pb], nw, jdq, fp)
                add_row(A, b, k, js, lam, lr, ljs)


@njit(cache=True, fastmath=False, error_model="numpy")
def joint_limits_pullback(fp, q_min, q_max, q, qd, A, b):
    """:class:`JointLimitAvoidance`: rows ``q - q_min`` (J = e_j) and ``q_max - q`` (-e_j).

    A row at ``r_w`` or farther with a finite rate adds exact zeros when the parameters are
    regular (:func:`zero_beyond_reach`), so it is skipped: ``A`` and ``b`` start at +0 and
    never hold -0, so adding a zero of either sign changes no entry.
    """
    K = q.shape[0]
    r_w = fp[1]
    skip = zero_beyond_reach(fp)
    for k in range(K):
        for j in range(NQ):
            v = qd[k, j]
            s_lo = q[k, j] - q_min[j]
            s_hi = q_max[j] - q[k, j]
            far = skip and math.isfinite(v)
            lo = not (far and s_lo >= r_w)
            hi = not (far and s_hi >= r_w)
            if lo and hi:
                lam_lo, lr_lo = barrier_gaussian(s_lo, 1.0 * v, 0.0, fp)
                lam_hi, lr_hi = barrier_gaussian(s_hi, -1.0 * v, 0.0, fp)
                A[k, j, j] += lam_lo + lam_hi
                b[k, j] += lr_lo - lr_hi
            elif lo:
                lam_lo, lr_lo = barrier_gaussian(s_lo, 1.0 * v, 0.0, fp)
                A[k, j, j] += lam_lo
                b[k, j] += lr_lo
            elif hi:
                lam_hi, lr_hi = barrier_gaussian(s_hi, -1.0 * v, 0.0, fp)
                A[k, j, j] += lam_hi
                b[k, j] += -lr_hi


@njit(cache=True, fastmath=False, error_model="numpy")
def zero_beyond_reach(fp):
    """Whether :func:`barrier_gaussian` returns exact zeros (+-0) for every clearance
    ``s >= r_w`` with a finite rate and ``jdq = 0``: finite parameters, ``r_w > 0`` (the
    barrier weight is then +0), ``length > 0`` (a finite ``mu``), ``sigma_v != 0`` (a
    finite gate), ``max_metric >= 0`` and a finite ``brake`` and ``max_damping``."""
    for i in range(10):
        if not math.isfinite(fp[i]):
            return False
    return fp[1] > 0.0 and fp[3] > 0.0 and fp[5] != 0.0 and fp[7] >= 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def damping_pullback(fp, v_max, qd, A, b):
    """:class:`Damping` (and :class:`VelocityLimits`): ``diag(w)``, ``w mu``."""
    gain, weight, ratio, limit_gain, limit_weight, has_vmax = (
        fp[0], fp[1], fp[2], fp[3], fp[4], fp[5])
    K = qd.shape[0]
    for k in range(K):
        for j in range(NQ):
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
def all_pullbacks(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, q, qd, radii, goal,
                  goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h,
                  point_joint, anchor, reach, A, b):
    """Every expert's pull-back into ``A`` (K, E, n, n) and ``b`` (K, E, n) (zeroed here).

    ``point_joint`` (P,), ``anchor`` (bodies,), ``reach`` (bodies,): the body bounds of
    :func:`hipbi_ros.core.fast.panda.body_bounds` (anchors -1: none, every test is made).
    """
    pullbacks_ws(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, q, qd, radii, goal,
                 goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h,
                 point_joint, anchor, reach, A, b, np.empty(EXP_WS),
                 body_scratch(anchor.shape[0], sph_r.shape[0], box_h.shape[0]))


@njit(cache=True, fastmath=False, error_model="numpy")
def body_scratch(NB, M, B):
    """Scratch of the body tests of :func:`pullbacks_ws` for NB bodies, M spheres, B boxes:
    ``far`` (NB, 1 + max(M, B)) then ``far2`` (NB, NB), flat."""
    return np.empty(NB * (1 + max(M, B)) + NB * NB)


@njit(cache=True, fastmath=False, error_model="numpy")
def pullbacks_ws(kinds, fpar, vpar, span, idx, pts, pv, jac, acc, q, qd, radii, goal,
                 goal_vel, sph_c, sph_r, sph_v, box_c, box_h, box_v, has_floor, floor_h,
                 point_joint, anchor, reach, A, b, ws, bws):
    """:func:`all_pullbacks` with its scratch in ``ws`` (:data:`EXP_WS`,) and ``bws``
    (:func:`body_scratch`) (no allocation)."""
    NB = anchor.shape[0]
    W = 1 + max(sph_r.shape[0], box_h.shape[0])
    far = bws[0:NB * W].reshape((NB, W))
    far2 = bws[NB * W:NB * W + NB * NB].reshape((NB, NB))
    A[:] = 0.0
    b[:] = 0.0
    for e in range(kinds.shape[0]):
        kind = kinds[e]
        sel = idx[span[e, 0]:span[e, 1]]
        Ae = A[:, e]
        be = b[:, e]
        if kind == GOAL:
            goal_pullback(fpar[e], sel[0], pts, pv, jac, acc, goal, goal_vel, Ae, be, ws)
        elif kind == SPHERES:
            spheres_pullback(fpar[e], sel, pts, pv, jac, acc, radii, sph_c, sph_r, sph_v,
                             point_joint, anchor, reach, far, Ae, be, ws)
        elif kind == BOXES:
            boxes_pullback(fpar[e], sel, pts, pv, jac, acc, radii, box_c, box_h, box_v,
                           point_joint, anchor, reach, far, Ae, be, ws)
        elif kind == FLOOR:
            if has_floor:
                floor_pullback(fpar[e], sel, pts, pv, jac, acc, radii, floor_h, Ae, be, ws)
        elif kind == SELF_COLLISION:
            self_collision_pullback(fpar[e], sel, idx[span[e, 1]:span[e, 2]], pts, pv, jac,
                                    acc, radii, point_joint, anchor, reach, far2, Ae, be, ws)
        if kind == SPHERES or kind == BOXES or kind == FLOOR or kind == SELF_COLLISION:
            mirror_lower(Ae)  # their rows filled the lower triangle (add_row)
        elif kind == JOINT_LIMITS:
            joint_limits_pullback(fpar[e], vpar[e, 0], vpar[e, 1], q, qd, Ae, be)
        elif kind == DAMPING:
            damping_pullback(fpar[e], vpar[e, 0], qd, Ae, be)
