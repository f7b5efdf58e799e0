"""Compiled integration step: the numba port of :meth:`RobotModel.integrate_reference
<hipbi_ros.core.models.base.RobotModel.integrate_reference>`.

The numpy code is the reference and the spec: each expression below is the same expression,
element by element, with NaN-propagating ``min`` / ``max`` (as ``np.minimum`` /
``np.maximum``, :func:`~hipbi_ros.core.fast.experts.nmax`), so the two agree to the last bit
(``test/test_integrator_fast.py``). The position clamp keeps the reference's shape: when any
entry of the batch leaves its range, every entry goes through ``min(max(x, q_min), q_max)``.
A controller tick and every simulator step run it once; the numpy version's 16 small-array
calls cost ~25 us of Python dispatch there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.experts import nmax, nmin

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast


@njit(cache=True, fastmath=False, error_model="numpy")
def integrate_into(q, qd, a, dt, a_max, v_max, q_min, q_max, q_out, qd_out, a_out):
    """``RobotModel.integrate_reference`` of (K, n) arrays into ``q_out``, ``qd_out`` and
    ``a_out`` (K, n).

    Args:
        q, qd, a: (K, n) state and commanded acceleration (model units).
        dt: step (> 0).
        a_max, v_max, q_min, q_max: (n,) the model's limits (may be infinite).
    """
    K, n = q.shape[0], q.shape[1]
    hit = False
    for k in range(K):
        for i in range(n):
            ai = a[k, i]
            if not math.isfinite(ai):  # np.where(np.isfinite(a), a, 0.0)
                ai = 0.0
            ai = nmin(nmax(ai, -a_max[i]), a_max[i])
            v = nmin(nmax(qd[k, i] + dt * ai, -v_max[i]), v_max[i])
            x = q[k, i] + dt * v
            qd_out[k, i] = v
            q_out[k, i] = x
            if x < q_min[i] or x > q_max[i]:
                hit = True
    if hit:  # (lo | hi).any(): the clamp and the velocity rule on the whole batch
        for k in range(K):
            for i in range(n):
                x = q_out[k, i]
                v = qd_out[k, i]
                lo = x < q_min[i]
                hi = x > q_max[i]
                q_out[k, i] = nmin(nmax(x, q_min[i]), q_max[i])
                if (lo and v < 0) or (hi and v > 0):
                    qd_out[k, i] = 0.0
    for k in range(K):
        for i in range(n):
            a_out[k, i] = (qd_out[k, i] - qd[k, i]) / dt


def warm_up_integrator() -> None:
    """Compile (or load from the cache) :func:`integrate_into` with the runtime's types."""
    z = np.zeros((1, 2))
    one = np.ones(2)
    integrate_into(z, z, z, 0.01, one, one, -one, one, np.empty((1, 2)), np.empty((1, 2)),
                   np.empty((1, 2)))
