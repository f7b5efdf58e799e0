"""The fused Panda tick (hipbi_ros.core.fast.tick, PandaFastPath.tick) gives what the Python
sequence gives, to the bit: Supervisor.step with the policy (world predicted, blended action),
the command limiter, then the model's integration; and it hands every case that sequence
would refuse or treat specially back to it."""

import numpy as np
import pytest

pytest.importorskip("numba")

from hipbi_ros.core.experts.panda_set import panda_experts  # noqa: E402
from hipbi_ros.core.models.panda import DQ_MAX, Q_MAX, Q_MIN, PandaModel  # noqa: E402
from hipbi_ros.core.policy import BlendedPolicy  # noqa: E402
from hipbi_ros.core.safety import Limits, Mode, SafetyConfig, Supervisor  # noqa: E402
from hipbi_ros.core.types import Boxes, Context, Spheres  # noqa: E402


def same_bits(x, y) -> bool:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return x.shape == y.shape and x.tobytes() == y.tobytes()


@pytest.fixture(scope="module")
def setup():
    model = PandaModel()
    policy = BlendedPolicy(model, panda_experts(model))
    assert policy.fast_path() is not None, policy.fast_reason
    return model, policy


def supervisor(model, policy):
    E = policy.num_experts
    sup = Supervisor(Limits.of_model(model), SafetyConfig(), np.full(E, 1.0 / E))
    assert sup.limiter.kernel_constants is not None
    sup.state(1.0)  # (a stamp of 0 means never stamped: WAITING)
    sup.obstacles(1.0)
    return sup


def world(model, rng, q):
    """A context at its snapshot around the arm: spheres near its points, moving."""
    pts = model.kinematics(q, 0.0 * q).points[0]
    M = int(rng.integers(0, 6))
    sph = Spheres(pts[rng.integers(1, 34, M)] + rng.normal(0, 0.1, (M, 3)),
                  rng.uniform(0.03, 0.1, M), rng.normal(0, 0.3, (M, 3)))
    bx = Boxes(pts[rng.integers(1, 34, 2)] + rng.normal(0, 0.15, (2, 3)),
               rng.uniform(0.02, 0.1, (2, 3)), rng.normal(0, 0.1, (2, 3)))
    return Context(pts[0] + rng.normal(0, 0.2, 3), goal_velocity=rng.normal(0, 0.05, 3),
                   spheres=sph, boxes=bx, floor_height=float(pts[1:, 2].min() - 0.05))


def both(model, policy, sup_ref, sup_new, q, qd, ctx, age, dt, now):
    """One tick each way; returns the two decisions and the two integrations."""
    def pol(beta):
        return policy.action(q, qd, ctx.predict(age), beta)[0]

    d_ref = sup_ref.step(now, q[0], qd[0], dt, pol)
    i_ref = model.integrate(q, qd, d_ref.a[None], dt)
    path = policy.fast_path()
    consts = sup_new.limiter.kernel_constants

    def fused(beta, a_prev):
        return path.tick(q, qd, ctx, age, beta, policy.ridge, consts, a_prev, dt)

    d_new = sup_new.step(now, q[0], qd[0], dt, pol, fused)
    return d_ref, i_ref, d_new


def test_fused_ticks_equal_the_python_sequence_bit_for_bit_in_closed_loop(setup):
    model, policy = setup
    rng = np.random.default_rng(21)
    fused_ticks = 0
    for episode in range(6):
        sup_ref, sup_new = supervisor(model, policy), supervisor(model, policy)
        q = rng.uniform(Q_MIN + 0.1, Q_MAX - 0.1, (1, 7))
        qd = rng.uniform(-0.5, 0.5, (1, 7)) * DQ_MAX
        ctx = world(model, rng, q)
        dt = (1e-3, 1e-2)[episode % 2]
        for k in range(150):
            now = 1.0 + k * dt
            sup_ref.state(now)
            sup_new.state(now)
            if k % 30 == 0:  # a new plan: temperatures anywhere on the simplex
                beta = rng.dirichlet(np.full(policy.num_experts, 0.5))
                sup_ref.temperatures(beta, now)
                sup_new.temperatures(beta, now)
            if k % 50 == 49:  # a new world snapshot
                ctx = world(model, rng, q)
            age = float(rng.uniform(0.0, 0.05))
            d_ref, i_ref, d_new = both(model, policy, sup_ref, sup_new, q, qd, ctx, age, dt,
                                       now)
            assert d_new.mode is d_ref.mode is Mode.NORMAL
            assert d_new.integrated is not None
            fused_ticks += 1
            assert same_bits(d_new.a, d_ref.a), (episode, k)
            assert same_bits(d_new.beta, d_ref.beta)
            for x, y in zip(d_new.integrated, i_ref):
                assert same_bits(x, y), (episode, k)
            assert same_bits(sup_new.a_prev, sup_ref.a_prev)
            q, qd, a = i_ref
            sup_ref.applied(a[0])
            sup_new.applied(d_new.integrated[2][0])
    assert fused_ticks == 900


def test_near_the_limits_the_fused_tick_still_matches(setup):
    """States at and beyond the limiter's margins: the limiter and the position clamp act."""
    model, policy = setup
    rng = np.random.default_rng(8)
    for i in range(200):
        sup_ref, sup_new = supervisor(model, policy), supervisor(model, policy)
        q = rng.uniform(Q_MIN - 0.01, Q_MAX + 0.01, (1, 7))
        q[0, i % 7] = (Q_MIN if i % 2 else Q_MAX)[i % 7]
        qd = rng.uniform(-1.2, 1.2, (1, 7)) * DQ_MAX
        sup_ref.a_prev = sup_new.a_prev = rng.normal(0, 5.0, 7)
        ctx = world(model, rng, np.clip(q, Q_MIN, Q_MAX))
        d_ref, i_ref, d_new = both(model, policy, sup_ref, sup_new, q, qd, ctx, 0.01, 1e-3,
                                   1.0)
        assert d_new.integrated is not None
        assert same_bits(d_new.a, d_ref.a)
        for x, y in zip(d_new.integrated, i_ref):
            assert same_bits(x, y)


def test_what_the_python_sequence_would_refuse_goes_back_to_it(setup):
    model, policy = setup
    path = policy.fast_path()
    sup = supervisor(model, policy)
    consts = sup.limiter.kernel_constants
    q, qd = np.zeros((1, 7)), np.zeros((1, 7))
    ctx = world(model, np.random.default_rng(0), q)
    E = policy.num_experts
    beta = np.full(E, 1.0 / E)
    a0 = np.zeros(7)
    assert path.tick(q, qd, ctx, 0.0, beta, policy.ridge, consts, a0, 1e-3) is not None
    bad_beta = beta.copy()
    bad_beta[2] = -0.1
    nan_q = q.copy()
    nan_q[0, 3] = np.nan
    for args in ((q, qd, ctx, 0.0, bad_beta, 1e-3),              # check_beta refuses
                 (q, qd, ctx, 0.0, np.full(E, np.nan), 1e-3),
                 (nan_q, qd, ctx, 0.0, beta, 1e-3),                # a non-finite state
                 (q, qd, ctx, 0.0, beta, 0.0),                     # integrate refuses dt
                 (q, qd, ctx, 0.0, beta[:-1], 1e-3),               # a wrong shape
                 (np.zeros((2, 7)), np.zeros((2, 7)), ctx, 0.0, beta, 1e-3),
                 (q, qd, Context(np.zeros(2)), 0.0, beta, 1e-3)):  # a context not covered
        q_, qd_, c_, age, b_, dt = args
        assert path.tick(q_, qd_, c_, age, b_, policy.ridge, consts, a0, dt) is None

    # The supervisor then asks the policy, which raises for the bad temperatures: a brake.
    def pol(b):
        return policy.action(q, qd, ctx, b)[0]

    sup.temperatures(bad_beta, 1.0)
    sup.fallback.last = bad_beta  # as if accepted (the node checks them on receipt)

    def fused(b, a_prev):
        return path.tick(q, qd, ctx, 0.0, b, policy.ridge, consts, a_prev, 1e-3)

    d = sup.step(1.0, q[0], qd[0], 1e-3, pol, fused)
    assert d.integrated is None and "policy failed" in d.reason


def test_a_fused_callable_that_raises_hands_the_tick_to_the_policy(setup):
    model, policy = setup
    sup = supervisor(model, policy)

    def boom(beta, a_prev):
        raise RuntimeError("fused")

    d = sup.step(1.0, np.zeros(7), np.zeros(7), 1e-3, lambda b: np.ones(7), boom)
    assert d.integrated is None and d.reason == "" and np.all(np.isfinite(d.a))
    assert sup.fused_errors == 1 and sup.last_fused_error == "RuntimeError: fused"


def test_the_ahead_of_time_tick_is_the_one_in_use_when_built(setup):
    from hipbi_ros.core.fast import aot

    if aot.load() is None:
        pytest.skip(aot.aot_reason())
    _, policy = setup
    path = policy.fast_path()
    q = np.zeros((1, 7))
    E = policy.num_experts
    sup = supervisor(policy.model, policy)
    path.tick(q, q, Context(np.array([0.4, 0.0, 0.4])), 0.0, np.full(E, 1.0 / E),
              policy.ridge, sup.limiter.kernel_constants, np.zeros(7), 1e-3)
    assert path._fused is aot.tick_kernel("panda_tick")
    assert path._fused._jit is None  # every call matched the compiled signature


@pytest.mark.parametrize("name", ["maze", "box"])
def test_the_point_mass_fused_tick_equals_the_python_sequence(name):
    """The planar worlds' policies (curl experts included) through planar_tick."""
    from hipbi_ros import scenario as scen

    s = scen.build(scen.scenario_params(name))
    policy, model = s.policy, s.policy.model
    path = policy.fast_path()
    assert path is not None and hasattr(path, "tick"), policy.fast_reason
    rng = np.random.default_rng(3)
    E = policy.num_experts
    for episode in range(4):
        sup_ref, sup_new = (Supervisor(Limits.of_model(model), SafetyConfig(planner_period=10.0),
                                       np.full(E, 1.0 / E)) for _ in range(2))
        q = rng.uniform(10.0, 90.0, (1, 2))
        qd = rng.normal(0.0, 2.0, (1, 2))
        M = int(rng.integers(0, 8))
        ctx = Context(rng.uniform(10.0, 90.0, 2), goal_velocity=rng.normal(0, 0.3, 2),
                      spheres=Spheres(q + rng.normal(0, 15.0, (M, 2)), rng.uniform(2, 8, M),
                                      rng.normal(0, 0.5, (M, 2))),
                      boxes=Boxes(q + rng.normal(0, 15.0, (1, 2)), np.full((1, 2), 6.0),
                                  rng.normal(0, 0.5, (1, 2))))
        for k in range(120):
            now = 1.0 + k
            for sup in (sup_ref, sup_new):
                sup.state(now)
                sup.obstacles(now)
            if k % 20 == 0:
                beta = rng.dirichlet(np.full(E, 0.5))
                sup_ref.temperatures(beta, now)
                sup_new.temperatures(beta, now)
            age = float(rng.uniform(0.0, 0.9))
            d_ref, i_ref, d_new = both(model, policy, sup_ref, sup_new, q, qd, ctx, age, 1.0,
                                       now)
            assert d_new.integrated is not None, (episode, k)
            assert same_bits(d_new.a, d_ref.a), (episode, k)
            for x, y in zip(d_new.integrated, i_ref):
                assert same_bits(x, y), (episode, k)
            q, qd, a = i_ref
            sup_ref.applied(a[0])
            sup_new.applied(d_new.integrated[2][0])
