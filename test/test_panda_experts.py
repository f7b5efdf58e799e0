"""The Panda's eight experts: task-map derivatives, pullback properties, named behaviours."""

import numpy as np
import pytest

from hipbi_ros.bench.panda import EXPERT_NAMES, panda_experts
from hipbi_ros.core.exceptions import ShapeError
from hipbi_ros.core.experts.base import Expert
from hipbi_ros.core.experts.floor import FloorAvoidance
from hipbi_ros.core.experts.joint_limits import JointLimitAvoidance
from hipbi_ros.core.experts.self_collision import SelfCollisionAvoidance
from hipbi_ros.core.experts.velocity_limits import VelocityLimits
from hipbi_ros.core.models.panda import DQ_MAX, Q_HOME, Q_MAX, Q_MIN, PandaModel
from hipbi_ros.core.types import Boxes, Context, Spheres


@pytest.fixture(scope="module")
def model():
    return PandaModel()


@pytest.fixture(scope="module")
def experts(model):
    return panda_experts(model)


def _context():
    rng = np.random.default_rng(3)
    centers = np.array([[0.45, 0.1, 0.45], [0.3, -0.3, 0.3], [0.1, 0.45, 0.6]])
    boxes = Boxes(
        np.array([[0.42, 0.42, 0.1], [0.42, -0.42, 0.1], [-0.42, 0.42, 0.1], [-0.42, -0.42, 0.1]]),
        np.full((4, 3), 0.1),
        np.zeros((4, 3)),
    )
    return Context(
        goal=np.array([0.4, 0.3, 0.35]),
        spheres=Spheres(centers, np.array([0.05, 0.06, 0.07]), rng.normal(0, 0.2, (3, 3))),
        boxes=boxes,
        floor_height=0.0,
    )


@pytest.fixture(scope="module")
def ctx():
    return _context()


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(11)
    q = np.clip(Q_HOME + rng.normal(0, 0.6, (8, 7)), Q_MIN + 0.02, Q_MAX - 0.02)
    qd = rng.uniform(-0.7, 0.7, (8, 7)) * DQ_MAX
    return q, qd


def _task(expert, model, q, qd, ctx):
    return expert.task_map(model.kinematics(q, qd), ctx)


def _edge_rows(model, q, qd, ctx, expert):
    """Box rows whose nearest feature is an edge or corner (curvature not modelled there)."""
    kin = model.kinematics(q, qd)
    p = kin.points[:, expert.points]
    u = np.abs(p[:, :, None] - ctx.boxes.centers) - ctx.boxes.half_extents
    return (np.sum(u > 0, axis=-1) > 1).reshape(q.shape[0], -1)


@pytest.mark.parametrize("name", EXPERT_NAMES)
def test_task_jacobian_matches_finite_differences(name, model, experts, states, ctx):
    e = experts[EXPERT_NAMES.index(name)]
    q, qd = states
    tm = _task(e, model, q, qd, ctx)
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        fd = (_task(e, model, q + dq, qd, ctx).x - _task(e, model, q - dq, qd, ctx).x) / (2 * h)
        np.testing.assert_allclose(tm.J[..., i], fd, atol=1e-6, err_msg=f"{name} column {i}")


@pytest.mark.parametrize("name", EXPERT_NAMES)
def test_task_velocity_and_curvature_match_finite_differences(name, model, experts, states,
                                                              ctx):
    """Along ``q(t) = q + t qd`` with the world predicted to t: ``dx/dt = xd``, and
    ``d2x/dt2 = Jdot qdot`` (qdd = 0)."""
    e = experts[EXPERT_NAMES.index(name)]
    q, qd = states
    tm = _task(e, model, q, qd, ctx)
    h = 1e-4

    def x(t):
        return _task(e, model, q + t * qd, qd, ctx.predict(t)).x

    x0, xp, xm = x(0.0), x(h), x(-h)
    np.testing.assert_allclose(tm.xd, (xp - xm) / (2 * h), atol=1e-6, err_msg=name)
    fd2 = (xp - 2 * x0 + xm) / h**2
    keep = np.ones_like(fd2, dtype=bool)
    if name == "boxes":
        keep = ~_edge_rows(model, q, qd, ctx, e)
    np.testing.assert_allclose(tm.Jdot_qdot[keep], fd2[keep], atol=2e-4, rtol=1e-4,
                               err_msg=name)


@pytest.mark.parametrize("name", EXPERT_NAMES)
def test_pullback_is_finite_symmetric_psd(name, model, experts, ctx):
    e = experts[EXPERT_NAMES.index(name)]
    rng = np.random.default_rng(5)
    # Random states, including ones at the limits, at full speed and inside obstacles.
    q = rng.uniform(Q_MIN, Q_MAX, (16, 7))
    q[0], q[1] = Q_MIN, Q_MAX
    qd = rng.uniform(-1.0, 1.0, (16, 7)) * DQ_MAX
    qd[2] = 0.0
    pb = e.pullback(model.kinematics(q, qd), ctx)
    assert pb.A.shape == (16, 7, 7) and pb.b.shape == (16, 7)
    assert np.all(np.isfinite(pb.A)) and np.all(np.isfinite(pb.b))
    np.testing.assert_allclose(pb.A, np.swapaxes(pb.A, 1, 2), atol=1e-9 * (1 + np.abs(pb.A).max()))
    eig = np.linalg.eigvalsh(0.5 * (pb.A + np.swapaxes(pb.A, 1, 2)))
    assert eig.min() >= -1e-9 * (1 + np.abs(eig).max())


def test_expert_names_are_the_papers_eight(experts):
    assert [e.name for e in experts] == list(EXPERT_NAMES)
    assert len(EXPERT_NAMES) == 8


def test_sparse_self_collision_pullback_equals_dense(model, ctx):
    e = SelfCollisionAvoidance(pairs=model.self_collision_pairs(), r_w=0.15)
    rng = np.random.default_rng(2)
    q = rng.uniform(Q_MIN, Q_MAX, (32, 7))
    qd = rng.uniform(-1, 1, (32, 7)) * DQ_MAX
    kin = model.kinematics(q, qd)
    sparse, dense = e.pullback(kin, ctx), Expert.pullback(e, kin, ctx)
    c = e.clearance(kin.points, kin.point_vel, kin.radii, ctx)
    np.testing.assert_allclose(c.s[..., 0], e.task_map(kin, ctx).x, atol=1e-15)
    assert np.abs(dense.A).max() > 0  # some pairs are within range
    np.testing.assert_allclose(sparse.A, dense.A, atol=1e-9 * np.abs(dense.A).max())
    np.testing.assert_allclose(sparse.b, dense.b, atol=1e-9 * np.abs(dense.b).max())


def test_self_collision_rejects_bad_pairs(model):
    with pytest.raises(ShapeError, match=r"pairs: expected shape \(Q, 2\)"):
        SelfCollisionAvoidance(pairs=[1, 2, 3])
    with pytest.raises(ShapeError, match="pairs: a sphere cannot be paired with itself"):
        SelfCollisionAvoidance(pairs=[[3, 3]])
    e = SelfCollisionAvoidance(pairs=[[1, 99]])
    with pytest.raises(ShapeError, match="pairs: indices must lie in"):
        e.pullback(model.kinematics(Q_HOME, np.zeros(7)), _context())


def _action(expert, model, q, qd, ctx):
    pb = expert.pullback(model.kinematics(q, qd), ctx)
    return np.linalg.lstsq(pb.A[0], pb.b[0], rcond=None)[0], pb


def test_joint_limit_expert_brakes_before_the_limit(model, ctx):
    e = JointLimitAvoidance()
    q = Q_HOME.copy()
    q[3] = Q_MAX[3] - 0.05
    qd = np.zeros(7)
    qd[3] = 1.0
    a, pb = _action(e, model, q[None], qd[None], ctx)
    assert a[3] < 0 and pb.A[0, 3, 3] > 0
    # Far from every limit and at rest it does nothing.
    mid = (Q_MIN + Q_MAX) / 2
    pb = e.pullback(model.kinematics(mid, np.zeros(7)), ctx)
    np.testing.assert_array_equal(pb.A, 0.0)


def test_velocity_limits_inactive_below_the_band_and_brake_above(model, ctx):
    e = VelocityLimits()
    kin = model.kinematics(Q_HOME, 0.5 * DQ_MAX)
    np.testing.assert_array_equal(e.pullback(kin, ctx).A, 0.0)
    a, _ = _action(e, model, Q_HOME[None], (0.95 * DQ_MAX)[None], ctx)
    assert np.all(a < 0)
    np.testing.assert_array_equal(e.v_max, DQ_MAX)


def test_floor_expert_pushes_up_near_the_floor_and_vanishes_without_one(model, ctx):
    e = FloorAvoidance(points=[0])
    kin = model.kinematics(Q_HOME, np.zeros(7))
    low = Context(goal=ctx.goal, floor_height=float(kin.points[0, 0, 2]) - 0.02)
    pb = e.pullback(kin, low)
    a = np.linalg.lstsq(pb.A[0], pb.b[0], rcond=None)[0]
    assert (kin.J[0, 0] @ a)[2] > 0  # the end effector accelerates upwards
    none = Context(goal=ctx.goal, floor_height=None)
    assert e.task_map(kin, none).x.shape == (1, 0)
    np.testing.assert_array_equal(e.pullback(kin, none).A, 0.0)


@pytest.mark.parametrize("env", ["panda_static", "panda_dynamic"])
def test_panda_scenario_cost_scores_the_self_collision_experts_pairs(env):
    from hipbi_ros.scenario import build, scenario_params

    scen = build(scenario_params(env))
    sc = [e for e in scen.policy.experts if e.name == "self_collision"][0]
    assert scen.cost.pairs == tuple(map(tuple, sc.pairs.tolist())) and scen.cost.pairs
    assert scen.cost.self_margin == pytest.approx(0.01)


def test_planar_scenario_cost_has_no_self_collision_pairs():
    from hipbi_ros.scenario import build, scenario_params

    assert build(scenario_params("box")).cost.pairs is None
    assert build(scenario_params("maze")).cost.pairs is None


def test_default_panda_episode_cost_scores_the_default_pairs(model):
    from hipbi_ros.bench.panda import PandaEpisodeConfig

    pairs = PandaEpisodeConfig().cost.pairs
    assert pairs == tuple(map(tuple, model.self_collision_pairs().tolist()))


@pytest.mark.parametrize("env", ["panda_static", "panda_dynamic"])
def test_the_sphere_experts_brake_comes_from_the_scenario_and_a_bad_one_is_named(env):
    from hipbi_ros.core.exceptions import ConfigError
    from hipbi_ros.scenario import build, scenario_params

    file_value = build(scenario_params(env)).policy.experts[1].brake
    assert file_value == scenario_params(env)["experts.spheres.brake"]
    scen = build(scenario_params(env, {"experts.spheres.brake": 3.0}))
    assert scen.policy.experts[1].name == "spheres" and scen.policy.experts[1].brake == 3.0
    with pytest.raises(ConfigError, match=r"experts\.spheres\.brake"):
        build(scenario_params(env, {"experts.spheres.brake": -1.0}))
