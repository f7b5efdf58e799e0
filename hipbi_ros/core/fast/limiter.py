"""Compiled command limiter: the numba port of :meth:`hipbi_ros.core.safety.CommandLimiter.limit`
(with :func:`~hipbi_ros.core.safety.brake_acceleration` for a non-finite request).

The numpy code of :mod:`hipbi_ros.core.safety` is the reference and the spec: every expression
below is the same expression, element by element, with NaN-propagating ``min`` / ``max`` (as
``np.minimum`` / ``np.maximum``) and numpy's division rules (``error_model="numpy"``), so the
two agree to the last bit (``test/test_safety_fast.py``). It runs once per controller tick,
where the numpy version's ~60 small-array calls cost ~100 us of Python dispatch.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.experts import nmax, nmin

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast


@njit(cache=True, fastmath=False, error_model="numpy")
def clip(x, lo, hi):
    """``np.minimum(np.maximum(x, lo), hi)`` of floats."""
    return nmin(nmax(x, lo), hi)


@njit(cache=True, fastmath=False, error_model="numpy")
def ramp(gap, j_max, dt):
    """``safety._ramp`` of one joint."""
    jdt = j_max * dt
    a = 2.0 * j_max * gap / (jdt + math.sqrt(jdt * jdt + 2.0 * j_max * nmax(gap, 0.0)))
    if math.isfinite(j_max) and gap > 0:
        return a
    return gap / dt


@njit(cache=True, fastmath=False, error_model="numpy")
def sign(x):
    """``np.sign`` of a float (NaN for NaN)."""
    if x != x:
        return x
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def brake_into(qd, a_prev, a_max, j_max, dt, out):
    """``safety.brake_acceleration`` (shrunk limits ``a_max``, ``j_max``) into ``out`` (n,)."""
    for i in range(qd.shape[0]):
        v = abs(qd[i])
        r = 2.0 * v / (0.5 * dt + math.sqrt(0.25 * dt * dt + 2.0 * v / j_max[i]))
        mag = 0.0 if v == 0 else nmin(a_max[i], r)
        target = -sign(qd[i]) * mag
        lo = a_prev[i] - j_max[i] * dt
        hi = a_prev[i] + j_max[i] * dt
        a = clip(target, lo, hi)
        if abs(qd[i]) <= abs(a) * dt:
            a = clip(-qd[i] / dt, lo, hi)
        out[i] = a


@njit(cache=True, fastmath=False, error_model="numpy")
def limit_into(q, qd, a_prev, a_req, dt, q_min, q_max, v_max, a_max, j_max, hard_v, hard_a,
               out):
    """``CommandLimiter.limit`` of checked (n,) arrays into ``out`` (n,).

    Args:
        q, qd, a_prev, a_req: state, last command and request (model units).
        dt: control period.
        q_min, q_max, v_max, a_max, j_max: the shrunk limits (``CommandLimiter.lim``).
        hard_v, hard_a: the hard velocity and acceleration limits (``CommandLimiter.limits``).
    """
    n = q.shape[0]
    finite = True
    for i in range(n):
        if not math.isfinite(a_req[i]):
            finite = False
    if finite:
        for i in range(n):
            out[i] = a_req[i]
    else:
        brake_into(qd, a_prev, a_max, j_max, dt, out)
    for i in range(n):
        lo = a_prev[i] - j_max[i] * dt
        hi = a_prev[i] + j_max[i] * dt
        a = clip(out[i], lo, hi)
        a = clip(a, -a_max[i], a_max[i])
        a = clip(a, -ramp(v_max[i] + qd[i], j_max[i], dt), ramp(v_max[i] - qd[i], j_max[i], dt))
        a = clip(a, lo, hi)
        a = clip(a, (-hard_v[i] - qd[i]) / dt, (hard_v[i] - qd[i]) / dt)
        qn = q[i] + dt * (qd[i] + dt * a)
        up = math.sqrt(2.0 * a_max[i] * nmax(q_max[i] - qn, 0.0))
        dn = -math.sqrt(2.0 * a_max[i] * nmax(qn - q_min[i], 0.0))
        a = clip(a, (dn - qd[i]) / dt, (up - qd[i]) / dt)
        out[i] = clip(a, -hard_a[i], hard_a[i])


def warm_up_limiter() -> None:
    """Compile (or load from the cache) :func:`limit_into`, the braking branch included."""
    z, one = np.zeros(2), np.ones(2)
    out = np.empty(2)
    for a_req in (z, np.full(2, np.nan)):
        limit_into(z, z, z, a_req, 0.01, -one, one, one, one, one * 10.0, one, one, out)
