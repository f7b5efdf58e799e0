"""Blending: the closed-form weighted product of Gaussian experts (paper, Eq. 1).

Properties of ``a* = (sum beta_i A_i)^-1 (sum beta_i b_i)`` and of its input checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from hipbi_ros.core.blending import blend, blend_experts, check_beta, stack_pullbacks
from hipbi_ros.core.exceptions import NonFiniteError, ShapeError
from hipbi_ros.core.experts import Curl, Damping, GoalAttractor, SphereAvoidance
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.types import Context, Pullback, Spheres


def _random_pullbacks(rng, K=8, E=3, n=3, rank=None) -> Pullback:
    """E random PSD experts per state (full rank unless ``rank`` is given)."""
    r = n if rank is None else rank
    M = rng.normal(size=(K, E, n, r))
    A = M @ np.swapaxes(M, -1, -2)
    if rank is None:
        A = A + 0.5 * np.eye(n)  # well conditioned
    b = rng.normal(size=(K, E, n))
    return Pullback(A, b)


def _policy():
    model = PointMass(a_max=1e3, v_max=1e3, radius=1.0)
    experts = [
        GoalAttractor(gain=1.0, damping=0.5, softness=0.1, sigma=5.0),
        SphereAvoidance(weight=10.0, r_w=10.0, length=3.0, sigma_v=0.5),
        Damping(gain=0.1, weight=0.1),
        Curl(sign=1.0, softness=0.1, name="curl_ccw"),
        Curl(sign=-1.0, softness=0.1, name="curl_cw"),
    ]
    ctx = Context(
        goal=np.array([20.0, 0.0]),
        spheres=Spheres(np.array([[10.0, 0.5]]), np.array([3.0]), np.array([[0.0, 0.2]])),
    )
    return BlendedPolicy(model, experts), ctx


def test_product_of_one_expert_is_that_expert():
    rng = np.random.default_rng(0)
    pb = _random_pullbacks(rng, K=16, E=1, n=3)
    expected = np.einsum("knm,km->kn", np.linalg.pinv(pb.A[:, 0]), pb.b[:, 0])
    np.testing.assert_allclose(blend(pb, [1.0], ridge=0.0), expected, rtol=1e-9, atol=1e-12)
    # The default ridge only perturbs it at its relative size.
    np.testing.assert_allclose(blend(pb, [1.0]), expected, rtol=1e-4, atol=1e-6)
    # Any positive temperature of a lone expert gives the same action.
    np.testing.assert_allclose(blend(pb, [0.3], ridge=0.0), expected, rtol=1e-9, atol=1e-12)


def test_product_of_one_goal_expert_is_its_forcing_on_the_point_mass():
    policy, ctx = _policy()
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-30, 30, (10, 2)), rng.normal(size=(10, 2))
    goal = policy.experts[0]
    kin = policy.model.kinematics(q, qd)
    mu = goal.gaussian(goal.task_map(kin, ctx), ctx).mu
    a = blend_experts([goal], kin, ctx, [1.0], ridge=0.0)
    np.testing.assert_allclose(a, mu, rtol=1e-10, atol=1e-12)


def test_zero_weight_removes_an_expert():
    rng = np.random.default_rng(2)
    pb = _random_pullbacks(rng, K=8, E=2, n=3)
    first = Pullback(pb.A[:, :1], pb.b[:, :1])
    np.testing.assert_allclose(blend(pb, [1.0, 0.0]), blend(first, [1.0]), rtol=1e-12)
    # Also with per-state temperatures and a rank-deficient remaining expert.
    pb = _random_pullbacks(rng, K=8, E=3, n=3, rank=2)
    beta = np.column_stack([rng.uniform(0.1, 2, 8), np.zeros(8), rng.uniform(0.1, 2, 8)])
    kept = Pullback(pb.A[:, [0, 2]], pb.b[:, [0, 2]])
    np.testing.assert_allclose(blend(pb, beta), blend(kept, beta[:, [0, 2]]), rtol=1e-12)


def test_zero_weight_removes_an_expert_in_the_policy():
    policy, ctx = _policy()
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-5, 25, (12, 2)), rng.normal(size=(12, 2))
    beta = np.array([0.4, 0.3, 0.1, 0.2, 0.0])
    sub = BlendedPolicy(policy.model, policy.experts[:4])
    np.testing.assert_allclose(
        policy.action(q, qd, ctx, beta), sub.action(q, qd, ctx, beta[:4]), rtol=1e-12
    )


@pytest.mark.parametrize("c", [1e-2, 0.5, 3.0, 1e3, 1e8])
def test_scaling_all_temperatures_leaves_the_action_unchanged(c):
    rng = np.random.default_rng(4)
    pb = _random_pullbacks(rng, K=8, E=3, n=3)
    beta = np.array([0.2, 0.5, 0.3])
    ref = blend(pb, beta)
    np.testing.assert_allclose(blend(pb, c * beta), ref, rtol=1e-4, atol=1e-4 * np.abs(ref).max())


@pytest.mark.parametrize("c", [1e-7, 1e-200])
def test_scaling_all_temperatures_by_a_tiny_factor_leaves_the_action_unchanged(c):
    rng = np.random.default_rng(4)
    pb = _random_pullbacks(rng, K=8, E=3, n=3)
    beta = np.array([0.2, 0.5, 0.3])
    ref = blend(pb, beta)
    np.testing.assert_allclose(blend(pb, c * beta), ref, rtol=1e-4, atol=1e-4 * np.abs(ref).max())


def test_batched_blend_equals_looped():
    rng = np.random.default_rng(5)
    K = 16
    pb = _random_pullbacks(rng, K=K, E=4, n=3, rank=2)
    beta = rng.uniform(0.0, 1.0, (K, 4))
    batched = blend(pb, beta)
    looped = np.concatenate(
        [blend(Pullback(pb.A[k:k + 1], pb.b[k:k + 1]), beta[k]) for k in range(K)]
    )
    np.testing.assert_allclose(batched, looped, rtol=1e-12, atol=1e-14)


def test_batched_policy_action_equals_looped():
    policy, ctx = _policy()
    rng = np.random.default_rng(6)
    K = 16
    q, qd = rng.uniform(-5, 25, (K, 2)), rng.normal(size=(K, 2))
    beta = rng.dirichlet(np.ones(5), K)
    batched = policy.action(q, qd, ctx, beta)
    looped = np.concatenate([policy.action(q[k], qd[k], ctx, beta[k]) for k in range(K)])
    assert batched.shape == (K, 2)
    np.testing.assert_allclose(batched, looped, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("scale", [1e-150, 1e-30, 1e30, 1e150])
def test_extreme_metric_scales_give_finite_correct_actions(scale):
    rng = np.random.default_rng(7)
    pb = _random_pullbacks(rng, K=6, E=2, n=2)
    ref = blend(pb, [1.0, 1.0], ridge=0.0)
    a = blend(Pullback(pb.A * scale, pb.b * scale), [1.0, 1.0], ridge=0.0)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, ref, rtol=1e-8)


def test_no_nan_for_extreme_finite_inputs():
    K, n = 5, 2
    A = np.zeros((K, 3, n, n))
    b = np.zeros((K, 3, n))
    A[0, 0] = 1e300 * np.eye(n)  # huge metric
    b[0, 0] = 1e300
    A[1, 0] = 1e-300 * np.eye(n)  # tiny metric
    b[1, 0] = 1e-300
    A[2, 0], A[2, 1] = 1e200 * np.eye(n), 1e-200 * np.eye(n)  # mixed scales
    b[2, 0], b[2, 1] = 1e200, -1e-200
    A[3, 0] = np.array([[1.0, 1.0], [1.0, 1.0]])  # singular metric, consistent b
    b[3, 0] = [2.0, 2.0]
    # state 4: every expert inactive (all-zero A and b)
    with np.errstate(all="raise"):  # no overflow on the way either
        a = blend(Pullback(A, b), [1.0, 1.0, 1.0])
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a[0], 1.0, rtol=1e-5)
    np.testing.assert_allclose(a[2], 1.0, rtol=1e-5)
    np.testing.assert_allclose(A[3, 0] @ a[3], b[3, 0], rtol=1e-4)
    assert np.all(a[4] == 0.0)


def test_all_zero_precision_gives_the_zero_action():
    pb = Pullback(np.zeros((4, 3, 2, 2)), np.zeros((4, 3, 2)))
    assert np.all(blend(pb, [0.2, 0.3, 0.5]) == 0.0)
    # ... and so do all-zero temperatures.
    rng = np.random.default_rng(8)
    assert np.all(blend(_random_pullbacks(rng, K=4, E=3, n=2), [0.0, 0.0, 0.0]) == 0.0)


@pytest.mark.parametrize(
    "beta,exc,match",
    [
        (np.ones(4), ShapeError, r"^beta: expected shape \(3,\) or \(5, 3\), got \(5, 4\)"),
        (np.ones((4, 3)), ShapeError, r"^beta: expected shape .*got \(4, 3\)"),
        (np.ones((5, 3, 1)), ShapeError, r"^beta: expected shape .*got \(5, 3, 1\)"),
        (np.array([0.5, -0.1, 0.6]), ShapeError,
         r"^beta: temperatures must be >= 0, got min -0\.1"),
        (np.array([0.5, np.nan, 0.5]), NonFiniteError,
         r"^beta: expected finite values, got \d+ NaN/inf"),
        (np.array([0.5, np.inf, 0.5]), NonFiniteError, r"^beta: expected finite values"),
    ],
    ids=["too-many", "wrong-batch", "3d", "negative", "nan", "inf"],
)
def test_bad_temperatures_raise_naming_beta(beta, exc, match):
    rng = np.random.default_rng(9)
    pb = _random_pullbacks(rng, K=5, E=3, n=2)
    with pytest.raises(exc, match=match):
        blend(pb, beta)
    with pytest.raises(exc, match=match):
        check_beta(beta, 3, 5)


def test_check_beta_broadcasts_to_the_batch():
    out = check_beta([0.1, 0.2], 2, 4)
    assert out.shape == (4, 2)
    np.testing.assert_array_equal(out, np.tile([0.1, 0.2], (4, 1)))
    assert check_beta(np.ones((1, 2)), 2, 4).shape == (4, 2)


@pytest.mark.parametrize("which", ["q", "qd"])
def test_policy_action_rejects_non_finite_state_naming_it(which):
    policy, ctx = _policy()
    q, qd = np.zeros((2, 2)), np.zeros((2, 2))
    bad = {"q": q, "qd": qd}[which]
    bad[1, 0] = np.nan
    with pytest.raises(NonFiniteError, match=rf"^{which}: expected finite values, got 1 NaN/inf"):
        policy.action(q, qd, ctx, np.full(5, 0.2))


def test_policy_action_rejects_wrong_state_shape():
    policy, ctx = _policy()
    with pytest.raises(ShapeError, match=r"^state: expected q and qd of shape \(K, 2\)"):
        policy.action(np.zeros((2, 3)), np.zeros((2, 3)), ctx, np.full(5, 0.2))


def test_blend_experts_rejects_nan_state_naming_q():
    policy, ctx = _policy()
    q = np.array([[np.nan, 0.0]])
    kin = policy.model.kinematics(q, np.zeros((1, 2)))
    with pytest.raises(NonFiniteError, match=r"^state q: expected finite values"):
        blend_experts(policy.experts, kin, ctx, np.full(5, 0.2))


def test_stack_pullbacks_shapes():
    rng = np.random.default_rng(10)
    pbs = [Pullback(rng.normal(size=(4, 2, 2)), rng.normal(size=(4, 2))) for _ in range(3)]
    st = stack_pullbacks(pbs)
    assert st.A.shape == (4, 3, 2, 2) and st.b.shape == (4, 3, 2)
    np.testing.assert_array_equal(st.A[:, 1], pbs[1].A)
