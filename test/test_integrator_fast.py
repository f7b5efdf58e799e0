"""The compiled integration step (hipbi_ros.core.fast.integrator) equals the numpy reference
(RobotModel.integrate_reference) to the bit: clamps, the batch-wide position rule, signed
zeros, NaN and inf included; and RobotModel.integrate uses it only where it applies."""

import numpy as np
import pytest

pytest.importorskip("numba")

from hipbi_ros.core.exceptions import NonFiniteError  # noqa: E402
from hipbi_ros.core.fast.integrator import integrate_into  # noqa: E402
from hipbi_ros.core.models import base  # noqa: E402
from hipbi_ros.core.models.panda import PandaModel  # noqa: E402
from hipbi_ros.core.models.point_mass import PointMass  # noqa: E402


def same_bits(x, y) -> bool:
    """Equal arrays, NaN where NaN and the sign of every zero alike."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return x.shape == y.shape and x.tobytes() == y.tobytes()


def batches(model, rng, count: int):
    """(q, qd, a) batches of 1-5 states around and beyond the limits, some non-finite."""
    n = model.dof
    lo = np.where(np.isfinite(model.q_min), model.q_min, -5.0)
    hi = np.where(np.isfinite(model.q_max), model.q_max, 5.0)
    for i in range(count):
        K = int(rng.integers(1, 6))
        q = rng.uniform(lo - 0.02, hi + 0.02, (K, n))
        qd = rng.uniform(-1.3, 1.3, (K, n)) * np.where(np.isfinite(model.v_max),
                                                      model.v_max, 3.0)
        a = rng.normal(0.0, 2.0, (K, n)) * model.a_max
        if i % 5 == 0:  # at a limit exactly, moving out of it / into it
            j = int(rng.integers(n))
            q[0, j] = hi[j]
            qd[0, j] = 0.0
        if i % 7 == 0:
            a[rng.integers(K), rng.integers(n)] = np.nan
        if i % 11 == 0:
            a[rng.integers(K), rng.integers(n)] = -np.inf
        if i % 13 == 0:
            qd[rng.integers(K), rng.integers(n)] = -0.0
            a[rng.integers(K), rng.integers(n)] = -0.0
        if i % 17 == 0:
            qd[rng.integers(K), rng.integers(n)] = np.nan  # garbage in: NaN where numpy has it
        yield q, qd, a


@pytest.mark.parametrize("model, dt", [(PandaModel(), 1e-3), (PandaModel(margin=0.05), 0.05),
                                       (PointMass(), 1.0), (PointMass(0.5, 3.0), 0.25)])
def test_compiled_integration_equals_the_reference_bit_for_bit(model, dt):
    rng = np.random.default_rng(11)
    clamped = finite = 0
    with np.errstate(invalid="ignore"):
        for q, qd, a in batches(model, rng, 400):
            want = base.RobotModel.integrate_reference(model, q, qd, a, dt)
            got = [np.empty_like(q) for _ in range(3)]
            integrate_into(q, qd, a, dt, *model._limit_arrays(), *got)
            for g, w in zip(got, want):
                assert same_bits(g, w), (q, qd, a, g, w)
            clamped += int(np.any(want[0] == model.q_max) or np.any(want[0] == model.q_min))
            finite += int(np.all(np.isfinite(want[0])))
    if np.all(np.isfinite(model.q_max)):
        assert clamped > 50  # the position rule was exercised, not only the free case
    assert finite > 300


def test_integrate_takes_the_compiled_kernel_and_keeps_the_reference_results():
    model = PandaModel()
    assert base.compiled_integrator() is not None
    rng = np.random.default_rng(2)
    for q, qd, a in batches(model, rng, 100):
        q, qd = np.nan_to_num(q), np.nan_to_num(qd)  # PandaModel refuses non-finite states
        got = model.integrate(q, qd, a, 0.01)
        want = model.integrate_reference(q, qd, a, 0.01)
        assert all(same_bits(g, w) for g, w in zip(got, want))
    # (n,) inputs, a numpy float dt and integer arrays take the reference or the kernel
    # with the same results.
    pm = PointMass()
    for args in ((np.array([1.0, 2.0]), np.array([0.5, -0.5]), np.array([3.0, -9.0]), 1.0),
                 (np.array([[1, 2]]), np.array([[0, 0]]), np.array([[1, 1]]), np.float64(0.5)),
                 (np.ones((2, 2)), np.ones((2, 2)), np.ones((1, 2)), 1)):
        got = pm.integrate(*args)
        want = pm.integrate_reference(*args)
        assert all(same_bits(g, w) for g, w in zip(got, want))


def test_the_panda_model_still_refuses_bad_states():
    model = PandaModel()
    q = np.zeros((1, 7))
    with pytest.raises(NonFiniteError, match="qd"):
        model.integrate(q, np.full((1, 7), np.nan), np.zeros((1, 7)), 0.01)
    with pytest.raises(Exception, match="dt"):
        model.integrate(q, q, q, 0.0)


def test_fast_off_and_a_subclass_with_its_own_rules_take_the_reference(monkeypatch):
    calls = []

    class Clipped(PointMass):
        def clip_acceleration(self, a):
            calls.append(1)
            return np.zeros_like(a)

    q = np.zeros((1, 2))
    a = np.ones((1, 2))
    _, qd, _ = Clipped().integrate(q, q, a, 1.0)
    assert calls and np.all(qd == 0.0)
    monkeypatch.setenv("HIPBI_FAST", "0")
    assert base.compiled_integrator() is None


def test_the_ahead_of_time_integrator_equals_the_jit_kernel():
    from hipbi_ros.core.fast import aot

    if aot.load() is None:
        pytest.skip(aot.aot_reason())
    ahead = aot.tick_kernel("integrate_into")
    model = PandaModel()
    rng = np.random.default_rng(5)
    with np.errstate(invalid="ignore"):
        for q, qd, a in batches(model, rng, 200):
            x = [np.empty_like(q) for _ in range(3)]
            y = [np.empty_like(q) for _ in range(3)]
            ahead(q, qd, a, 0.001, *model._limit_arrays(), *x)
            integrate_into(q, qd, a, 0.001, *model._limit_arrays(), *y)
            assert all(same_bits(u, v) for u, v in zip(x, y))
