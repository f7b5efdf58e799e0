"""Compiled Panda kinematics: the numba port of :meth:`PandaModel.kinematics`.

The same recursion as the numpy reference (:mod:`hipbi_ros.core.models.panda`), one state at a
time: joint ``i`` with parent ``p`` has the world rotation ``R_i = R_p (W_a + cos q_i W_b +
sin q_i W_c)`` and origin ``o_i = o_p + R_p t_i``; the Jacobian column of a point ``x`` on a
body supported by joint ``i`` is ``z_i x x + o_i x z_i``; and

    Jdot qdot = alpha_j x x - T2_j + omega_j x xdot,

with ``omega_j`` the body angular velocity, ``alpha_j = sum_i qd_i (omega_i x z_i)`` and
``T2_j = sum_i (qd_i zdot_i) x o_i + (qd_i z_i) x odot_i`` over the joints supporting body
``j``. Results equal the reference to rounding (~1e-15 m).

Per state, :func:`state_frames` computes the joint frames and rates and the point positions,
then :func:`point_terms` each point's Jacobian, velocity and ``Jdot qdot`` (inlined by numba:
3.5% shorter rollouts than the same loop written in place, bit for bit the same).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast

#: Joints of the Panda: a compile-time constant, so that the loops over joints unroll.
NQ = 7
#: Scratch size of :func:`kinematics_ws` (float64 entries).
KIN_WS = 309  # R 72, scratch 99, one frame record 138
#: Rows (of 3) of a state's frame record (:func:`state_frames`), and where each part starts.
FRAME_ROWS = 46
Z, O, OMEGA, ALPHA, T2, OXZ = 0, 7, 15, 23, 31, 39


@njit(cache=True, fastmath=False, error_model="numpy")
def cross_into(a0, a1, a2, b0, b1, b2, out, i):
    """``out[i] = a x b`` for 3-vectors given by components."""
    out[i, 0] = a1 * b2 - a2 * b1
    out[i, 1] = a2 * b0 - a0 * b2
    out[i, 2] = a0 * b1 - a1 * b0


@njit(cache=True, fastmath=False, error_model="numpy")
def panda_kinematics(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                     point_offset, pts, pv, jac, acc):
    """Batched kinematics of the robot points, written into preallocated arrays.

    Args:
        q, qd: (K, n) joint positions [rad] and velocities [rad/s].
        w_a, w_b, w_c: (n, 3, 3) ``R_place a a^T``, ``R_place (I - a a^T)``, ``R_place [a]x``.
        w_t: (n, 3) joint placement translations [m].
        axis: (n, 3) unit joint axes in the joint frames.
        parents: (n,) parent joint of each joint (0 = base; joint i is frame i + 1).
        support: (n + 1, n) 1 where joint i moves body j, else 0.
        point_joint: (P,) body (frame) each point is fixed to.
        point_offset: (P, 3) point position in its body frame [m].
        pts, pv: (K, P, 3) outputs: positions [m], velocities [m/s].
        jac: (K, P, 3, n) output Jacobians [m/rad].
        acc: (K, P, 3) output ``Jdot qdot`` [m/s^2].
    """
    kinematics_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, pts, pv, jac, acc, np.empty(KIN_WS))


@njit(cache=True, fastmath=False, error_model="numpy")
def kinematics_ws(q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                  point_offset, pts, pv, jac, acc, ws):
    """:func:`panda_kinematics` with its scratch in ``ws`` (:data:`KIN_WS`,) (no allocation:
    the rollouts call it for a batch of one at every integration step)."""
    n = NQ
    R = ws[0:72].reshape((n + 1, 3, 3))
    sc = ws[72:171].reshape((33, 3))
    fr = ws[171:171 + 3 * FRAME_ROWS].reshape((FRAME_ROWS, 3))
    tmp = sc[21:23]
    for k in range(q.shape[0]):
        state_frames(k, q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                     point_offset, pts, fr, R, sc)
        for p in range(point_joint.shape[0]):
            point_terms(k, p, qd, support, point_joint, pts, fr, pv, jac, acc, tmp)


@njit(cache=True, fastmath=False, error_model="numpy")
def state_frames(k, q, qd, w_a, w_b, w_c, w_t, axis, parents, support, point_joint,
                 point_offset, pts, fr, R, sc):
    """State ``k``'s joint frames and rates into the record ``fr`` (rows: world joint
    axes ``z`` from :data:`Z`, frame origins ``o`` from :data:`O`, body angular velocities
    ``omega`` from :data:`OMEGA`, the sums ``alpha`` from :data:`ALPHA` and ``T2`` from
    :data:`T2`, each joint's ``o_i x z_i`` from :data:`OXZ`), and ``pts[k]``. Scratch: ``R``
    (n + 1, 3, 3), ``sc`` (33, 3)."""
    n = NQ
    R[0] = 0.0  # the base frame: identity at the origin
    R[0, 0, 0] = 1.0
    R[0, 1, 1] = 1.0
    R[0, 2, 2] = 1.0
    for r in range(3):
        fr[O, r] = 0.0
    # sc rows: w 0-6, vo 7-13, wz 14-20, tmp 21-22, M 23-25, T2 terms 26-32.
    for i in range(n):
        par = parents[i]
        c = np.cos(q[k, i])
        s = np.sin(q[k, i])
        for r in range(3):
            for cc in range(3):
                sc[23 + r, cc] = w_a[i, r, cc] + c * w_b[i, r, cc] + s * w_c[i, r, cc]
        for r in range(3):
            tr = 0.0
            for m in range(3):
                tr += R[par, r, m] * w_t[i, m]
            fr[O + i + 1, r] = fr[O + par, r] + tr
            for cc in range(3):
                v = 0.0
                for m in range(3):
                    v += R[par, r, m] * sc[23 + m, cc]
                R[i + 1, r, cc] = v
        for r in range(3):
            fr[Z + i, r] = (R[i + 1, r, 0] * axis[i, 0] + R[i + 1, r, 1] * axis[i, 1]
                           + R[i + 1, r, 2] * axis[i, 2])
            sc[i, r] = qd[k, i] * fr[Z + i, r]
        # The Jacobian columns' point-independent part, once per joint (point_terms).
        cross_into(fr[O + i + 1, 0], fr[O + i + 1, 1], fr[O + i + 1, 2], fr[Z + i, 0],
                   fr[Z + i, 1], fr[Z + i, 2], fr, OXZ + i)
    # Body angular velocities, joint-origin velocities and the acceleration sums.
    for j in range(n + 1):
        for r in range(3):
            v = 0.0
            for i in range(n):
                if support[j, i] != 0.0:
                    v += sc[i, r]
            fr[OMEGA + j, r] = v
    for i in range(n):
        vx = 0.0
        vy = 0.0
        vz = 0.0
        for m in range(n):
            if support[i + 1, m] != 0.0:
                cross_into(sc[m, 0], sc[m, 1], sc[m, 2], fr[O + i + 1, 0] - fr[O + m + 1, 0],
                           fr[O + i + 1, 1] - fr[O + m + 1, 1],
                           fr[O + i + 1, 2] - fr[O + m + 1, 2], sc, 21)
                vx += sc[21, 0]
                vy += sc[21, 1]
                vz += sc[21, 2]
        sc[7 + i, 0] = vx
        sc[7 + i, 1] = vy
        sc[7 + i, 2] = vz
        cross_into(fr[OMEGA + i + 1, 0], fr[OMEGA + i + 1, 1], fr[OMEGA + i + 1, 2], fr[Z + i, 0],
                   fr[Z + i, 1], fr[Z + i, 2], sc, 14 + i)
        for r in range(3):
            sc[14 + i, r] *= qd[k, i]
    # Joint i's term of T2, (qd_i zdot_i) x o_i + (qd_i z_i) x odot_i, once per joint; then
    # each body sums the terms of the joints that move it, in joint order.
    for i in range(n):
        cross_into(sc[14 + i, 0], sc[14 + i, 1], sc[14 + i, 2], fr[O + i + 1, 0],
                   fr[O + i + 1, 1], fr[O + i + 1, 2], sc, 21)
        cross_into(sc[i, 0], sc[i, 1], sc[i, 2], sc[7 + i, 0], sc[7 + i, 1],
                   sc[7 + i, 2], sc, 22)
        for r in range(3):
            sc[26 + i, r] = sc[21, r] + sc[22, r]
    for j in range(n + 1):
        for r in range(3):
            fr[ALPHA + j, r] = 0.0
            fr[T2 + j, r] = 0.0
        for i in range(n):
            if support[j, i] != 0.0:
                for r in range(3):
                    fr[ALPHA + j, r] += sc[14 + i, r]
                    fr[T2 + j, r] += sc[26 + i, r]
    # The point positions.
    for p in range(point_joint.shape[0]):
        j = point_joint[p]
        for r in range(3):
            pts[k, p, r] = (R[j, r, 0] * point_offset[p, 0] + R[j, r, 1] * point_offset[p, 1]
                            + R[j, r, 2] * point_offset[p, 2] + fr[O + j, r])


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def point_terms(k, p, qd, support, point_joint, pts, fr, pv, jac, acc, tmp):
    """Jacobian ``jac[k, p]``, velocity ``pv[k, p]`` and ``acc[k, p]`` (``Jdot qdot``) of
    point ``p`` of state ``k`` from the state's frame record ``fr`` (:func:`state_frames`)
    and its position ``pts[k, p]`` (``tmp`` (2, 3): scratch)."""
    n = NQ
    j = point_joint[p]
    x0 = pts[k, p, 0]
    x1 = pts[k, p, 1]
    x2 = pts[k, p, 2]
    # The velocity J qd in the same pass, each component summed over i in order from 0.0
    # (the zero columns included, so a non-finite rate still gives NaN).
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for i in range(n):
        if support[j, i] != 0.0:
            z0, z1, z2 = fr[Z + i, 0], fr[Z + i, 1], fr[Z + i, 2]
            # z_i x x + o_i x z_i, as the reference's (P, 4) x (4, 21) product (o_i x z_i
            # from the record: the same value as computed here, once per joint).
            c0 = (z1 * x2 - z2 * x1) + fr[OXZ + i, 0]
            c1 = (z2 * x0 - z0 * x2) + fr[OXZ + i, 1]
            c2 = (z0 * x1 - z1 * x0) + fr[OXZ + i, 2]
        else:
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
        jac[k, p, 0, i] = c0
        jac[k, p, 1, i] = c1
        jac[k, p, 2, i] = c2
        qi = qd[k, i]
        v0 += c0 * qi
        v1 += c1 * qi
        v2 += c2 * qi
    pv[k, p, 0] = v0
    pv[k, p, 1] = v1
    pv[k, p, 2] = v2
    cross_into(fr[ALPHA + j, 0], fr[ALPHA + j, 1], fr[ALPHA + j, 2], x0, x1, x2,
               tmp, 0)
    cross_into(fr[OMEGA + j, 0], fr[OMEGA + j, 1], fr[OMEGA + j, 2], v0, v1, v2, tmp, 1)
    for r in range(3):
        acc[k, p, r] = tmp[0, r] - fr[T2 + j, r] + tmp[1, r]
