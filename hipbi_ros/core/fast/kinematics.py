"""Compiled Panda kinematics: the numba port of :meth:`PandaModel.kinematics`.

The same recursion as the numpy reference (:mod:`hipbi_ros.core.models.panda`), one state at a
time: joint ``i`` with parent ``p`` has the world rotation ``R_i = R_p (W_a + cos q_i W_b +
sin q_i W_c)`` and origin ``o_i = o_p + R_p t_i``; the Jacobian column of a point ``x`` on a
body supported by joint ``i`` is ``z_i x x + o_i x z_i``; and

    Jdot qdot = alpha_j x x - T2_j + omega_j x xdot,

with ``omega_j`` the body angular velocity, ``alpha_j = sum_i qd_i (omega_i x z_i)`` and
``T2_j = sum_i (qd_i zdot_i) x o_i + (qd_i z_i) x odot_i`` over the joints supporting body
``j``. Results equal the reference to rounding (~1e-15 m).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Joints of the Panda: a compile-time constant, so that the loops over joints unroll.
NQ = 7
#: Scratch size of :func:`kinematics_ws` (float64 entries).
KIN_WS = 270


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
    K = q.shape[0]
    n = NQ
    P = point_joint.shape[0]
    R = ws[0:72].reshape((n + 1, 3, 3))
    o = ws[72:96].reshape((n + 1, 3))
    z = ws[96:117].reshape((n, 3))
    w = ws[117:138].reshape((n, 3))
    omega = ws[138:162].reshape((n + 1, 3))
    vo = ws[162:183].reshape((n, 3))
    wz = ws[183:204].reshape((n, 3))
    alpha = ws[204:228].reshape((n + 1, 3))
    t2 = ws[228:252].reshape((n + 1, 3))
    tmp = ws[252:258].reshape((2, 3))
    M = ws[258:267].reshape((3, 3))
    x = ws[267:270]
    R[0] = 0.0  # the base frame: identity at the origin (joint frames are all written)
    o[0] = 0.0
    for k in range(K):
        R[0, 0, 0] = 1.0
        R[0, 1, 1] = 1.0
        R[0, 2, 2] = 1.0
        for i in range(n):
            par = parents[i]
            c = np.cos(q[k, i])
            s = np.sin(q[k, i])
            for r in range(3):
                for cc in range(3):
                    M[r, cc] = w_a[i, r, cc] + c * w_b[i, r, cc] + s * w_c[i, r, cc]
            for r in range(3):
                tr = 0.0
                for m in range(3):
                    tr += R[par, r, m] * w_t[i, m]
                o[i + 1, r] = o[par, r] + tr
                for cc in range(3):
                    v = 0.0
                    for m in range(3):
                        v += R[par, r, m] * M[m, cc]
                    R[i + 1, r, cc] = v
            for r in range(3):
                z[i, r] = (R[i + 1, r, 0] * axis[i, 0] + R[i + 1, r, 1] * axis[i, 1]
                           + R[i + 1, r, 2] * axis[i, 2])
                w[i, r] = qd[k, i] * z[i, r]
        # Body angular velocities, joint-origin velocities and the acceleration sums.
        for j in range(n + 1):
            for r in range(3):
                v = 0.0
                for i in range(n):
                    if support[j, i] != 0.0:
                        v += w[i, r]
                omega[j, r] = v
        for i in range(n):
            oi = o[i + 1]
            vx = 0.0
            vy = 0.0
            vz = 0.0
            for m in range(n):
                if support[i + 1, m] != 0.0:
                    om = o[m + 1]
                    cross_into(w[m, 0], w[m, 1], w[m, 2], oi[0] - om[0], oi[1] - om[1],
                               oi[2] - om[2], tmp, 0)
                    vx += tmp[0, 0]
                    vy += tmp[0, 1]
                    vz += tmp[0, 2]
            vo[i, 0] = vx
            vo[i, 1] = vy
            vo[i, 2] = vz
            cross_into(omega[i + 1, 0], omega[i + 1, 1], omega[i + 1, 2], z[i, 0], z[i, 1],
                       z[i, 2], wz, i)
            for r in range(3):
                wz[i, r] *= qd[k, i]
        for j in range(n + 1):
            for r in range(3):
                alpha[j, r] = 0.0
                t2[j, r] = 0.0
            for i in range(n):
                if support[j, i] != 0.0:
                    oi = o[i + 1]
                    cross_into(wz[i, 0], wz[i, 1], wz[i, 2], oi[0], oi[1], oi[2], tmp, 0)
                    cross_into(w[i, 0], w[i, 1], w[i, 2], vo[i, 0], vo[i, 1], vo[i, 2], tmp, 1)
                    for r in range(3):
                        alpha[j, r] += wz[i, r]
                        t2[j, r] += tmp[0, r] + tmp[1, r]
        # The points.
        for p in range(P):
            j = point_joint[p]
            for r in range(3):
                x[r] = (R[j, r, 0] * point_offset[p, 0] + R[j, r, 1] * point_offset[p, 1]
                        + R[j, r, 2] * point_offset[p, 2] + o[j, r])
                pts[k, p, r] = x[r]
            for i in range(n):
                if support[j, i] != 0.0:
                    oi = o[i + 1]
                    zi = z[i]
                    # z_i x x + o_i x z_i, as the reference's (P, 4) x (4, 21) product.
                    jac[k, p, 0, i] = (zi[1] * x[2] - zi[2] * x[1]) + (oi[1] * zi[2]
                                                                       - oi[2] * zi[1])
                    jac[k, p, 1, i] = (zi[2] * x[0] - zi[0] * x[2]) + (oi[2] * zi[0]
                                                                       - oi[0] * zi[2])
                    jac[k, p, 2, i] = (zi[0] * x[1] - zi[1] * x[0]) + (oi[0] * zi[1]
                                                                       - oi[1] * zi[0])
                else:
                    jac[k, p, 0, i] = 0.0
                    jac[k, p, 1, i] = 0.0
                    jac[k, p, 2, i] = 0.0
            for r in range(3):
                v = 0.0
                for i in range(n):
                    v += jac[k, p, r, i] * qd[k, i]
                pv[k, p, r] = v
            cross_into(alpha[j, 0], alpha[j, 1], alpha[j, 2], x[0], x[1], x[2], tmp, 0)
            cross_into(omega[j, 0], omega[j, 1], omega[j, 2], pv[k, p, 0], pv[k, p, 1],
                       pv[k, p, 2], tmp, 1)
            for r in range(3):
                acc[k, p, r] = tmp[0, r] - t2[j, r] + tmp[1, r]
