"""The compiled fast path against the numpy reference it ports (``hipbi_ros.core.fast``).

Seeded random states (K = 1 and 64) and contexts built so that every expert is active on some
states: spheres and boxes placed at robot points, a floor just below the arm, joints near
their limits and at speed, configurations whose hand comes close to the arm. Each expert's
``A`` and ``b``, the blended action and the planner's ``log det`` must agree to 1e-9.
"""

import dataclasses

import numpy as np
import pytest

from hipbi_ros.core import fast
from hipbi_ros.core.blending import check_beta
from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.core.experts.curl import Curl
from hipbi_ros.core.experts.goal import GoalAttractor
from hipbi_ros.core.experts.panda_set import panda_experts
from hipbi_ros.core.experts.spheres import SphereAvoidance
from hipbi_ros.core.models.panda import DQ_MAX, Q_HOME, Q_MAX, Q_MIN, PandaModel
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.planners.hipbi import HiPBIConfig, HiPBIPlanner
from hipbi_ros.core.planners.icem import ICEMConfig
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.rollout import TaskCost
from hipbi_ros.core.types import Boxes, Context, Spheres

pytestmark = pytest.mark.skipif(not fast.available(), reason="numba is not installed")

TOL = dict(rtol=1e-9, atol=1e-9)


@pytest.fixture(scope="module")
def model():
    return PandaModel()


@pytest.fixture(scope="module")
def experts(model):
    return panda_experts(model)


def _states(model, K, seed):
    """K states: uniform within the limits, a third near a limit, at speed beyond the band
    of the velocity limits, and (from a pool) configurations with a close self-collision pair."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(Q_MIN, Q_MAX, (K, 7))
    qd = rng.uniform(-1.0, 1.0, (K, 7)) * DQ_MAX
    near = rng.random((K, 7)) < 0.3
    lo = rng.random((K, 7)) < 0.5
    q = np.where(near & lo, Q_MIN + rng.uniform(0.0, 0.3, (K, 7)), q)
    q = np.where(near & ~lo, Q_MAX - rng.uniform(0.0, 0.3, (K, 7)), q)
    if K > 1:  # the hand folded back over the arm: self-collision rows within range
        pool = rng.uniform(Q_MIN, Q_MAX, (2000, 7))
        kin = model.kinematics(pool, np.zeros_like(pool))
        pairs = model.self_collision_pairs()
        d = np.linalg.norm(kin.points[:, pairs[:, 0]] - kin.points[:, pairs[:, 1]], axis=-1)
        d = d - model.radii[pairs[:, 0]] - model.radii[pairs[:, 1]]
        close = pool[np.argsort(d.min(axis=1))[: K // 4]]
        q[: close.shape[0]] = close
    return q, qd


def _context(model, q, rng, spheres=5, moving=True, boxes=2, floor=True, goal="far"):
    """Obstacles placed around robot points of the first state, so they are in range."""
    kin = model.kinematics(q[:1], np.zeros((1, 7)))
    pts = kin.points[0]
    arm = model.arm_points
    c = pts[rng.choice(arm, spheres)] + rng.normal(0.0, 0.08, (spheres, 3))
    v = rng.normal(0.0, 0.5, (spheres, 3)) if moving else np.zeros((spheres, 3))
    sph = Spheres(c, rng.uniform(0.03, 0.1, spheres), v)
    bc = pts[rng.choice(arm, boxes)] + rng.normal(0.0, 0.08, (boxes, 3))
    bx = Boxes(bc, rng.uniform(0.02, 0.1, (boxes, 3)), rng.normal(0.0, 0.2, (boxes, 3)))
    goal_p = pts[0] + (rng.normal(0.0, 0.03, 3) if goal == "near" else [0.4, -0.3, 0.2])
    fh = float(pts[arm, 2].min() - 0.1) if floor else None
    return Context(goal_p, goal_velocity=rng.normal(0.0, 0.1, 3), spheres=sph, boxes=bx,
                   floor_height=fh)


def _policies(model, experts):
    return (BlendedPolicy(model, experts, fast=True), BlendedPolicy(model, experts, fast=False))


def _assert_pullbacks_equal(pf, pr, kin, ctx):
    a, b = pf.pullbacks_at(kin, ctx), pr.pullbacks_at(kin, ctx)
    for e, name in enumerate(pr.names):
        np.testing.assert_allclose(a.A[:, e], b.A[:, e], err_msg=f"{name} A", **TOL)
        np.testing.assert_allclose(a.b[:, e], b.b[:, e], err_msg=f"{name} b", **TOL)
    return b


def test_fast_path_serves_the_panda_with_its_eight_experts(model, experts):
    pol = BlendedPolicy(model, experts)
    assert pol.fast_path() is not None and pol.fast_reason is None


@pytest.mark.parametrize("K", [1, 64])
def test_kinematics_equals_the_reference(model, experts, K):
    q, qd = _states(model, K, 3)
    ref = model.kinematics(q, qd)
    kin = BlendedPolicy(model, experts, fast=True).kinematics(q, qd)
    for f in ("points", "point_vel", "J", "Jdot_qdot"):
        np.testing.assert_allclose(getattr(kin, f), getattr(ref, f), rtol=0, atol=1e-12,
                                   err_msg=f)
    np.testing.assert_array_equal(kin.radii, ref.radii)


@pytest.mark.parametrize("K", [1, 64])
@pytest.mark.parametrize("spheres,moving", [(0, False), (1, False), (5, False), (5, True)])
@pytest.mark.parametrize("goal", ["near", "far"])
def test_each_expert_pullback_equals_the_reference(model, experts, K, spheres, moving, goal):
    q, qd = _states(model, K, 11 + spheres)
    rng = np.random.default_rng(K + spheres)
    ctx = _context(model, q, rng, spheres, moving, goal=goal)
    pf, pr = _policies(model, experts)
    ref = _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    if K == 64 and spheres == 5:  # every expert is exercised somewhere in the batch
        active = np.abs(ref.A).sum(axis=(2, 3)) > 0  # (K, E)
        assert active.any(axis=0).all(), dict(zip(pr.names, active.any(axis=0)))


@pytest.mark.parametrize("K", [1, 64])
def test_blended_action_and_logdet_equal_the_reference(model, experts, K):
    q, qd = _states(model, K, 5)
    rng = np.random.default_rng(9)
    ctx = _context(model, q, rng)
    pf, pr = _policies(model, experts)
    beta = check_beta(rng.dirichlet(np.ones(8), K), 8, K)
    f, r = pf.step(q, qd, ctx, beta, True), pr.step(q, qd, ctx, beta, True)
    np.testing.assert_allclose(f.action, r.action, **TOL)
    np.testing.assert_allclose(f.logdet, r.logdet, **TOL)
    assert r.action.any()
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)
    w = np.full(8, 1.0 / 8)  # one beta for the batch, as the controller
    np.testing.assert_allclose(pf.action(q[0], qd[0], ctx, w), pr.action(q[0], qd[0], ctx, w),
                               **TOL)


def test_tick_actions_are_fresh_arrays_across_calls_and_batch_sizes(model, experts):
    """The tick entry point keeps its work arrays between calls: what it returned before
    must not change, whatever batch size comes next."""
    q, qd = _states(model, 3, 7)
    rng = np.random.default_rng(2)
    ctx = _context(model, q, rng)
    pf, pr = _policies(model, experts)
    w = np.full(8, 1.0 / 8)
    first = pf.action(q[:1], qd[:1], ctx, w)
    kept = first.copy()
    both = pf.action(q, qd, ctx, w)
    again = pf.action(q[1:2], qd[1:2], ctx, w)
    np.testing.assert_array_equal(first, kept)
    assert not np.shares_memory(first, again)
    np.testing.assert_allclose(both, pr.action(q, qd, ctx, w), **TOL)
    np.testing.assert_allclose(again, both[1:2], rtol=0, atol=0)


def test_no_obstacles_no_floor_and_an_all_zero_temperature_row(model, experts):
    q, qd = _states(model, 8, 2)
    ctx = Context(np.array([0.5, 0.0, 0.5]))
    pf, pr = _policies(model, experts)
    _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    beta = np.full((8, 8), 1.0 / 8)
    beta[3] = 0.0  # A = 0: the absolute ridge, a = 0
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)
    assert not pf.action(q, qd, ctx, beta)[3].any()


@pytest.mark.parametrize("overrides", [
    {"spheres": {"points": [0, 5, 33, -1], "r_w": 0.3, "max_metric": 50.0, "gate_eps": 0.2}},
    {"boxes": {"points": [12, 12, 20], "weight": 7.0, "length": 0.1, "damping": 0.5}},
    {"floor": {"points": None, "r_w": 0.5, "gain": 1.0, "sigma_v": 0.3}},
    {"self_collision": {"r_w": 0.3, "gain": 3.0, "pairs": np.array([[25, 3], [30, 6]])}},
    {"joint_limits": {"r_w": 0.8, "weight": 0.5, "q_min": Q_MIN + 0.2}},
    {"velocity_limits": {"ratio": 0.3, "limit_gain": 5.0, "v_max": 1.5}},
    {"damping": {"v_max": DQ_MAX, "ratio": 0.5}},
    {"goal": {"point": 30, "softness": 2.0, "w_near": 20.0, "sigma": 0.3}},
    {"spheres": {"brake": 2.0, "r_w": 0.3}, "boxes": {"brake": 1.0},
     "self_collision": {"brake": 1.5}, "joint_limits": {"brake": 1.0}},
    {"spheres": {"max_damping": 5.0, "brake": 2.0, "r_w": 0.3}, "boxes": {"max_damping": 2.0},
     "self_collision": {"max_damping": 3.0}, "floor": {"max_damping": 1.0}},
])
def test_parameter_overrides_and_point_subsets_equal_the_reference(model, overrides):
    exps = panda_experts(model, overrides)
    q, qd = _states(model, 32, 21)
    ctx = _context(model, q, np.random.default_rng(4))
    pf, pr = _policies(model, exps)
    assert pf.fast_path() is not None
    _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    beta = np.full(8, 1.0 / 8)
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)


def test_brake_and_max_damping_change_the_compiled_pullbacks_as_the_reference(model):
    # The cases above with brake or max_damping on would pass if the kernels ignored them
    # where they never bind: on these states each changes the reference's pull-backs, and
    # the compiled ones follow.
    q, qd = _states(model, 32, 21)
    ctx = _context(model, q, np.random.default_rng(4))
    kin = model.kinematics(q, qd)
    off = _policies(model, panda_experts(model, {"spheres": {"r_w": 0.3}}))
    b_off = off[1].pullbacks_at(kin, ctx).b[:, 1]
    for extra in ({"brake": 2.0}, {"max_damping": 2.0}):
        on = _policies(model, panda_experts(model, {"spheres": {"r_w": 0.3, **extra}}))
        b_on = on[1].pullbacks_at(kin, ctx).b[:, 1]
        assert np.any(np.abs(b_on - b_off) > 1e-3 * np.abs(b_off)), extra
        _assert_pullbacks_equal(*on, kin, ctx)


def test_a_subset_in_another_order_is_served(model, experts):
    sub = [experts[i] for i in (4, 0, 1, 7)]
    q, qd = _states(model, 16, 8)
    ctx = _context(model, q, np.random.default_rng(8))
    pf, pr = _policies(model, sub)
    _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)


def test_an_unsupported_expert_falls_back_to_the_reference(model, experts):
    @dataclasses.dataclass
    class Goal2(GoalAttractor):  # a subclass may change the math: not compiled
        name: str = "goal2"

    for extra in (Goal2(), Curl(name="curl")):
        pol = BlendedPolicy(model, list(experts) + [extra])
        assert pol.fast_path() is None and type(extra).__name__ in pol.fast_reason
        with pytest.raises(ConfigError, match="fast: .*" + type(extra).__name__):
            BlendedPolicy(model, list(experts) + [extra], fast=True)


@pytest.mark.parametrize("bad", [{"goal": {"point": 99}}, {"spheres": {"points": []}},
                                 {"spheres": {"weight": np.nan}},
                                 {"joint_limits": {"points": [0, 1]}}])
def test_unsupported_parameters_fall_back_and_keep_the_reference_behaviour(model, bad):
    pol = BlendedPolicy(model, panda_experts(model, bad))
    assert pol.fast_path() is None
    ref = BlendedPolicy(model, panda_experts(model, bad), fast=False)
    q, qd = _states(model, 4, 1)
    ctx = _context(model, q, np.random.default_rng(1))
    try:
        want = ref.action(q, qd, ctx, np.full(8, 0.125))
    except Exception as e:  # noqa: BLE001 - the reference's own error must come out
        with pytest.raises(type(e)):
            pol.action(q, qd, ctx, np.full(8, 0.125))
    else:
        np.testing.assert_array_equal(pol.action(q, qd, ctx, np.full(8, 0.125)), want)


def test_switches_force_the_reference(model, experts, monkeypatch):
    assert BlendedPolicy(model, experts, fast=False).fast_path() is None
    monkeypatch.setenv("HIPBI_FAST", "0")
    assert BlendedPolicy(model, experts).fast_path() is None
    monkeypatch.setenv("HIPBI_FAST", "1")
    assert BlendedPolicy(model, experts).fast_path() is not None
    with pytest.raises(ConfigError, match="fast"):
        BlendedPolicy(model, experts, fast="yes")
    pm = BlendedPolicy(PointMass(), [GoalAttractor()])  # the planar path's (its own tests)
    assert type(pm.fast_path()).__name__ == "PlanarFastPath"


def test_changing_an_expert_parameter_rebuilds_the_fast_path(model):
    exps = panda_experts(model)
    pf, pr = _policies(model, exps)
    q, qd = _states(model, 16, 6)
    ctx = _context(model, q, np.random.default_rng(6))
    kin = model.kinematics(q, qd)
    before = pf.pullbacks_at(kin, ctx).A[:, 1].copy()
    exps[1].weight = 10.0
    after = _assert_pullbacks_equal(pf, pr, kin, ctx).A[:, 1]
    np.testing.assert_allclose(after, 5.0 * before, **TOL)  # weight 2 -> 10
    exps[1] = SphereAvoidance(name="spheres", points=[3, 4])
    _assert_pullbacks_equal(pf, pr, kin, ctx)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the reference's NaN arithmetic
@pytest.mark.parametrize("where", ["sphere_center", "sphere_radius", "box", "floor", "goal"])
def test_nan_obstacle_input_behaves_as_the_reference(model, experts, where):
    q, qd = _states(model, 6, 13)
    ctx = _context(model, q, np.random.default_rng(13))
    if where == "sphere_center":
        c = ctx.spheres.centers.copy()
        c[0, 1] = np.nan
        ctx = dataclasses.replace(ctx, spheres=dataclasses.replace(ctx.spheres, centers=c))
    elif where == "sphere_radius":
        r = ctx.spheres.radii.copy()
        r[2] = np.nan
        ctx = dataclasses.replace(ctx, spheres=dataclasses.replace(ctx.spheres, radii=r))
    elif where == "box":
        h = ctx.boxes.half_extents.copy()
        h[1, 0] = np.nan
        ctx = dataclasses.replace(ctx, boxes=dataclasses.replace(ctx.boxes, half_extents=h))
    elif where == "floor":
        ctx = dataclasses.replace(ctx, floor_height=np.nan)
    else:
        ctx = dataclasses.replace(ctx, goal=np.array([np.nan, 0.0, 0.5]))
    pf, pr = _policies(model, experts)
    kin = model.kinematics(q, qd)
    a, b = pf.pullbacks_at(kin, ctx), pr.pullbacks_at(kin, ctx)
    np.testing.assert_array_equal(np.isnan(a.A), np.isnan(b.A))
    np.testing.assert_array_equal(np.isnan(a.b), np.isnan(b.b))
    ok = ~np.isnan(b.A)
    np.testing.assert_allclose(a.A[ok], b.A[ok], **TOL)
    beta = np.full(8, 0.125)
    fa, ra = pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta)
    assert np.all(np.isfinite(fa))
    np.testing.assert_allclose(fa, ra, **TOL)
    assert np.isnan(b.A).any()  # the NaN did reach the solve, which held those states
    held = np.isnan(b.A).any(axis=(1, 2, 3))
    assert not fa[held].any()


def test_body_bounds_hold_in_every_configuration(model):
    """Every robot point lies within its body's reach of the body's anchor point, whatever
    the configuration (the experts' out-of-reach tests rest on it)."""
    from hipbi_ros.core.fast.panda import model_constants

    c = model_constants(model)
    q, _ = _states(model, 500, 21)
    kin = model.kinematics(q, np.zeros_like(q))
    pj = c.point_joint
    assert np.all(c.anchor[pj] >= 0)  # every body with points has an anchor on it
    assert np.array_equal(pj[c.anchor[pj]], pj)
    far = np.linalg.norm(kin.points - kin.points[:, c.anchor[pj]], axis=-1) + model.radii
    assert np.all(far <= c.reach[pj])
    for j in np.unique(pj):  # tight: the farthest point of each body touches its bound
        assert c.reach[j] - far[:, pj == j].max() < 1e-9


@pytest.mark.parametrize("spread", [0.08, 0.4])
def test_body_bounds_skip_only_rows_that_would_not_count(model, experts, spread):
    """The compiled tick's pull-backs (body bounds on) equal, bit for bit, the same kernels
    with every per-point test made (``pullbacks_at``), on states where the bounds prune."""
    q, qd = _states(model, 64, 17)
    rng = np.random.default_rng(5)
    ctx = _context(model, q, rng)
    ctx = dataclasses.replace(ctx, spheres=dataclasses.replace(
        ctx.spheres, centers=ctx.spheres.centers + rng.normal(0.0, spread, (5, 3))))
    pf, _ = _policies(model, experts)
    path = pf.fast_path()
    beta = check_beta(rng.dirichlet(np.ones(8), 64), 8, 64)
    a, _, kin, pb = path.step(q, qd, ctx, beta, 1e-6)
    ref = path.pullbacks_at(kin, ctx)
    np.testing.assert_array_equal(pb.A, ref.A)
    np.testing.assert_array_equal(pb.b, ref.b)
    assert np.abs(ref.A[:, 1]).sum() > 0 and np.abs(ref.A[:, 4]).sum() > 0  # rows counted
    c = path.consts
    xa = kin.points[:, c.anchor]  # (K, bodies, 3): bodies out of reach of a sphere exist
    d = np.linalg.norm(xa[:, :, None] - ctx.spheres.centers[None, None], axis=-1)
    far = d > c.reach[None, :, None] + ctx.spheres.radii + experts[1].r_w
    assert far.any() and not far.all()


def test_self_collision_pairs_in_any_order_equal_the_reference(model):
    """The kernel tests the body bounds once per run of pairs on the same two bodies (the
    table's ``pair_runs``, computed once): the runs are maximal and cover every pair once,
    whatever the order, and a shuffled pair list (runs of one) still equals the reference."""
    from hipbi_ros.core.fast.layout import SELF_COLLISION
    from hipbi_ros.core.fast.panda import PandaFastPath, model_constants, pair_runs

    pj = model_constants(model).point_joint
    pairs = model.self_collision_pairs()
    shuffled = pairs[np.random.default_rng(3).permutation(pairs.shape[0])]
    for pr in (pairs, shuffled, pairs[:1], pairs[:0]):
        starts = pair_runs(pr.reshape(-1), pj)
        assert starts.dtype == np.int64 and starts[0] == 0 and starts[-1] == pr.shape[0]
        bodies = np.stack([pj[pr[:, 0]], pj[pr[:, 1]]], axis=1)
        for g in range(starts.size - 1):
            run = bodies[starts[g]:starts[g + 1]]
            assert starts[g + 1] > starts[g] and (run == run[0]).all()
            if g > 0:  # maximal: a run starts where the bodies change
                assert (bodies[starts[g]] != bodies[starts[g] - 1]).any()
    assert pair_runs(pairs.reshape(-1), pj).size < pairs.shape[0] // 4
    t = PandaFastPath(model, panda_experts(model)).table  # the runs sit behind the pairs
    e = int(np.flatnonzero(t.kinds == SELF_COLLISION)[0])
    np.testing.assert_array_equal(t.idx[t.span[e, 0]:t.span[e, 1]], pairs.reshape(-1))
    np.testing.assert_array_equal(t.idx[t.span[e, 1]:t.span[e, 2]], pair_runs(pairs, pj))
    assert (t.span[t.kinds != SELF_COLLISION, 1] == t.span[t.kinds != SELF_COLLISION, 2]).all()
    exps = panda_experts(model, {"self_collision": {"pairs": shuffled}})
    q, qd = _states(model, 32, 23)
    ctx = _context(model, q, np.random.default_rng(6))
    pf, pr = _policies(model, exps)
    a, _, kin, pb = pf.fast_path().step(q, qd, ctx, np.full((32, 8), 1.0 / 8), 1e-6)
    ref = pr.pullbacks_at(kin, ctx)
    e = pr.names.index("self_collision")
    assert np.abs(ref.A[:, e]).sum() > 0  # rows counted
    np.testing.assert_allclose(pb.A[:, e], ref.A[:, e], **TOL)
    np.testing.assert_allclose(pb.b[:, e], ref.b[:, e], **TOL)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the reference's inf arithmetic
@pytest.mark.parametrize("sigma_v", [0.5, 0.0])
def test_joint_limit_rows_beyond_reach_are_skipped_only_where_they_add_zeros(model, sigma_v):
    """A joint-limit row at ``r_w`` or farther is skipped when it adds exact zeros; an
    infinite rate there gives the reference's NaN (0 * inf), and so do parameters under
    which the far rows are not zeros (``sigma_v = 0``: a NaN gate at rest)."""
    exps = panda_experts(model, {"joint_limits": {"sigma_v": sigma_v}})
    e = [x.name for x in exps].index("joint_limits")
    q = np.tile(0.5 * (Q_MIN + Q_MAX), (4, 1))  # every joint far from its limits
    qd = np.zeros((4, 7))
    qd[1, 2] = np.inf
    qd[2, 5] = -np.inf
    q[3, 4] = Q_MIN[4] + 0.01  # one row near its limit
    qd[3, 4] = -0.5
    pf, pr = _policies(model, exps)
    kin = model.kinematics(q, np.where(np.isfinite(qd), qd, 0.0))
    kin = kin._replace(qd=qd)  # the rates the joint-limit rows read
    a, b = pf.pullbacks_at(kin, Context(np.zeros(3))), pr.pullbacks_at(kin, Context(np.zeros(3)))
    for x, y in ((a.A[:, e], b.A[:, e]), (a.b[:, e], b.b[:, e])):
        # NaN in the same states (the reference's dense products spread it over more
        # entries of a state; either way the solve holds that state).
        axes = tuple(range(1, x.ndim))
        np.testing.assert_array_equal(np.isnan(x).any(axis=axes), np.isnan(y).any(axis=axes))
        ok = ~np.isnan(y).any(axis=axes)
        np.testing.assert_allclose(x[ok], y[ok], **TOL)
    if sigma_v:
        assert not a.A[0, e].any() and not a.b[0, e].any()  # far rows: exact zeros
        assert np.isnan(a.b[1, e, 2]) and np.isnan(a.b[2, e, 5])  # 0 * inf, as numpy
        assert not np.isnan(a.b[[0, 3], e]).any() and a.A[3, e, 4, 4] > 0
    else:
        assert np.isnan(a.A[0, e]).any()  # the NaN gate reaches every row, as numpy


def test_a_non_3d_context_is_left_to_the_reference(model, experts):
    pf, pr = _policies(model, experts)
    q, qd = _states(model, 2, 0)
    ctx = Context(np.zeros(3), spheres=Spheres(np.zeros((1, 2)), np.ones(1), np.zeros((1, 2))))
    assert pf.fast_path().pullbacks_at(model.kinematics(q, qd), ctx) is None


def _planner(policy, lambda_pi):
    cfg = HiPBIConfig(horizon=4, dt=0.1, substeps=2, seed=3, beta_floor=0.05,
                      icem=ICEMConfig(population=12, elites=3, iterations=2))
    return HiPBIPlanner(policy, TaskCost(lambda_pi=lambda_pi, margin=0.02,
                                         points=tuple(int(i) for i in policy.model.arm_points)),
                        cfg)


@pytest.mark.parametrize("lambda_pi", [0.0, 0.1])
def test_planner_plans_the_same_on_both_paths(model, experts, lambda_pi):
    q, qd = Q_HOME, np.zeros(7)
    ctx = _context(model, Q_HOME[None], np.random.default_rng(2))
    plans = [_planner(BlendedPolicy(model, experts, fast=f), lambda_pi).command(q, qd, ctx)
             for f in (True, False)]
    np.testing.assert_allclose(plans[0].iteration_costs, plans[1].iteration_costs, **TOL)
    np.testing.assert_allclose(plans[0].beta, plans[1].beta, **TOL)


def test_the_kernel_cache_is_keyed_by_every_kernel_source(tmp_path):
    """numba keys a cached kernel on its own file only; these kernels call across files, so
    their cache directory is named by a hash of all of them: any edit starts a fresh one."""
    import os
    import shutil

    here = os.path.dirname(os.path.abspath(fast.__file__))
    copy = tmp_path / "fast"
    shutil.copytree(here, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert fast.source_hash(str(copy)) == fast.source_hash(here)
    assert fast.kernel_cache_dir() == fast.cache_dir_for(here, os.environ.get("NUMBA_CACHE_DIR",
                                                                              ""))
    before = fast.cache_dir_for(str(copy))
    with open(copy / "kinematics.py", "a") as f:  # a callee changes, its callers do not
        f.write("\n# edited\n")
    after = fast.cache_dir_for(str(copy))
    assert after != before and os.path.dirname(after) == os.path.dirname(before)
    assert fast.cache_dir_for(str(copy), "/var/cache/me").startswith("/var/cache/me/hipbi_ros-")
    fast.warm_up()  # the kernels of several files are cached there
    cached = {f.split(".")[0] for _, _, files in os.walk(fast.kernel_cache_dir())
              for f in files if f.endswith(".nbi")}
    assert {"kinematics", "experts", "fused", "rollout", "limiter"} <= cached, cached


def test_warm_up_compiles_every_entry_point_once():
    """After every test above, each kernel called from Python has one compiled signature:
    the arguments' types never vary, so nothing compiles after :func:`fast.warm_up`."""
    assert fast.warm_up() >= 0.0
    from hipbi_ros.core.fast import experts, fused, kinematics

    for f in (kinematics.panda_kinematics, experts.all_pullbacks, fused.panda_step):
        assert len(f.signatures) == 1, f
