"""The compiled command limiter (hipbi_ros.core.fast.limiter) equals the numpy reference
(CommandLimiter.limit_reference) to the bit, braking, NaN and unbounded joints included."""

import numpy as np
import pytest

pytest.importorskip("numba")

from hipbi_ros.core.safety import CommandLimiter, Limits  # noqa: E402
from test_core_safety import PANDA, run_limited  # noqa: E402

PLANAR = Limits(q_min=np.full(2, -np.inf), q_max=np.full(2, np.inf), v_max=np.full(2, 3.0),
                a_max=np.full(2, 0.5), j_max=np.full(2, np.inf))


def states(lim: Limits, rng, k: int):
    """k random (q, qd, a_prev, a_req) around and beyond the limits, some non-finite."""
    n = lim.a_max.shape[0]
    lo = np.where(np.isfinite(lim.q_min), lim.q_min, -5.0)
    hi = np.where(np.isfinite(lim.q_max), lim.q_max, 5.0)
    for i in range(k):
        q = rng.uniform(lo - 0.05, hi + 0.05)
        qd = rng.uniform(-1.3, 1.3, n) * lim.v_max
        a_prev = rng.uniform(-1.2, 1.2, n) * lim.a_max
        a_req = rng.normal(0.0, 3.0, n) * lim.a_max
        if i % 7 == 0:
            a_req[rng.integers(n)] = np.nan  # the brake branch
        if i % 11 == 0:
            a_req[rng.integers(n)] = np.inf
        if i % 13 == 0:
            qd[rng.integers(n)] = 0.0
            a_prev[:] = 0.0
        if i % 17 == 0:
            qd[rng.integers(n)] = np.nan  # garbage in: NaN where numpy has NaN
        yield q, qd, a_prev, a_req


@pytest.mark.parametrize("lim, margin, dt", [(PANDA, 0.0, 1e-3), (PANDA, 0.05, 5e-3),
                                             (PLANAR, 0.02, 1.0)])
def test_compiled_limiter_equals_reference_bit_for_bit(lim, margin, dt):
    fast = CommandLimiter(lim, margin)
    assert fast._kernel is not None
    ref = CommandLimiter(lim, margin, fast=False)
    assert ref._kernel is None
    rng = np.random.default_rng(3)
    checked = 0
    with np.errstate(invalid="ignore"):
        for q, qd, a_prev, a_req in states(lim, rng, 500):
            got = fast.limit(q, qd, a_prev, a_req, dt)
            want = ref.limit(q, qd, a_prev, a_req, dt)
            np.testing.assert_array_equal(got, want)
            checked += np.isfinite(want).sum()
    assert checked > 0.8 * 500 * lim.a_max.shape[0]  # mostly finite commands, not only NaN


def test_compiled_limiter_closed_loop_matches_reference():
    rng = np.random.default_rng(1)
    requests = rng.normal(0.0, 40.0, (400, 7))
    requests[100:120] = np.nan
    q0 = 0.5 * (PANDA.q_min + PANDA.q_max)
    out_fast = run_limited(requests, q0, np.zeros(7), CommandLimiter(PANDA, 0.02))
    out_ref = run_limited(requests, q0, np.zeros(7), CommandLimiter(PANDA, 0.02, fast=False))
    for a, b in zip(out_fast, out_ref):
        np.testing.assert_array_equal(a, b)


def test_wrong_shapes_still_raise_the_reference_error():
    lim = CommandLimiter(PANDA)
    with pytest.raises(Exception, match=r"limit: expected \(n,\)"):
        lim.limit(np.zeros(6), np.zeros(6), np.zeros(7), np.zeros(6), 1e-3)


def test_env_switch_keeps_numpy(monkeypatch):
    monkeypatch.setenv("HIPBI_FAST", "0")
    assert CommandLimiter(PANDA)._kernel is None
    assert CommandLimiter(PANDA, fast=True)._kernel is not None
