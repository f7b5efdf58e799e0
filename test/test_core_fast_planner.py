"""The compiled Panda rollout and clearance against the numpy reference (``simulate`` +
``TaskCost``), and HiPBI planning the same on both paths.

Seeded random start states (some at the joint limits and at speed, so that the position and
velocity clamps bind), contexts with static and moving spheres, moving boxes, none at all, a
floor; populations of 1 and 64. Trajectories, points, logdet and costs must agree to 1e-9.
"""

import dataclasses

import numpy as np
import pytest

from hipbi_ros.core import fast
from hipbi_ros.core.experts.panda_set import panda_experts
from hipbi_ros.core.models.panda import DQ_MAX, Q_HOME, Q_MAX, Q_MIN, PandaModel
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.planners.hipbi import HiPBIConfig, HiPBIPlanner
from hipbi_ros.core.planners.icem import ICEMConfig
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.rollout import (PolicyRollout, TaskCost, pair_clearance,
                                   trajectory_clearance)
from hipbi_ros.core.types import Boxes, Context, Spheres

pytestmark = pytest.mark.skipif(not fast.available(), reason="numba is not installed")

TOL = dict(rtol=1e-9, atol=1e-9)
TOL_STATE = dict(rtol=1e-7, atol=1e-7)
H, DT, SUB = 6, 0.1, 2


@pytest.fixture(scope="module")
def model():
    return PandaModel()


@pytest.fixture(scope="module")
def policies(model):
    experts = panda_experts(model)
    return BlendedPolicy(model, experts, fast=True), BlendedPolicy(model, experts, fast=False)


def _start(rng, at_limit):
    """A start state; ``at_limit``: joints on their limits moving outwards, at top speed."""
    q = Q_HOME + rng.normal(0.0, 0.3, 7)
    qd = rng.uniform(-0.5, 0.5, 7) * DQ_MAX
    if at_limit:
        q[:3] = [Q_MIN[0] + 1e-3, Q_MAX[1] - 1e-3, Q_MIN[2] + 1e-3]
        qd[:3] = [-DQ_MAX[0], DQ_MAX[1], -DQ_MAX[2]]
        qd[3] = 1.5 * DQ_MAX[3]  # beyond the limit: the velocity clamp binds
    return np.clip(q, Q_MIN, Q_MAX), qd


def _context(model, q, rng, spheres, moving, boxes, floor):
    kin = model.kinematics(q[None], np.zeros((1, 7)))
    pts = kin.points[0]
    arm = model.arm_points
    c = pts[rng.choice(arm, spheres)] + rng.normal(0.0, 0.08, (spheres, 3))
    v = rng.normal(0.0, 0.5, (spheres, 3)) if moving else np.zeros((spheres, 3))
    sph = Spheres(c, rng.uniform(0.03, 0.1, spheres), v)
    bc = pts[rng.choice(arm, boxes)] + rng.normal(0.0, 0.08, (boxes, 3))
    bv = rng.normal(0.0, 0.3, (boxes, 3)) if moving else np.zeros((boxes, 3))
    bx = Boxes(bc, rng.uniform(0.02, 0.1, (boxes, 3)), bv)
    fh = float(pts[arm, 2].min() - 0.05) if floor else None
    return Context(pts[0] + [0.3, -0.2, 0.1], goal_velocity=rng.normal(0.0, 0.1, 3),
                   spheres=sph, boxes=bx, floor_height=fh)


def _betas(rng, N, S, E):
    beta = rng.dirichlet(np.ones(E), (N, S))
    beta[0, :, :] = 1.0 / E
    return beta


WORLDS = {
    "moving": dict(spheres=5, moving=True, boxes=2, floor=True),
    "static": dict(spheres=3, moving=False, boxes=1, floor=True),
    "no_spheres": dict(spheres=0, moving=True, boxes=2, floor=False),
    "empty": dict(spheres=0, moving=False, boxes=0, floor=False),
}


@pytest.mark.parametrize("world", sorted(WORLDS))
@pytest.mark.parametrize("N", [1, 64])
@pytest.mark.parametrize("at_limit", [False, True])
def test_compiled_rollout_and_cost_equal_the_reference(model, policies, world, N, at_limit):
    rng = np.random.default_rng([sorted(WORLDS).index(world), N, int(at_limit)])
    q, qd = _start(rng, at_limit)
    ctx = _context(model, q, rng, **WORLDS[world])
    pf, pr = policies
    S = 2
    beta = _betas(rng, N, S, pf.num_experts)
    fast_r, ref_r = PolicyRollout(pf, H, DT, SUB), PolicyRollout(pr, H, DT, SUB)
    fc = fast_r.reset(q[None], qd[None], ctx)
    ref_r.reset(q[None], qd[None], ctx)
    assert fast_r.compiled and not ref_r.compiled
    tf, tr = fast_r(beta, want_logdet=True), ref_r(beta, want_logdet=True)
    for name in ("q", "qd", "points", "logdet"):
        np.testing.assert_allclose(getattr(tf, name), getattr(tr, name), err_msg=name,
                                   **TOL_STATE)
    if at_limit:  # whatever the action, the first substep leaves the range: the clamps bind
        h = DT / SUB
        assert q[0] + h * (qd[0] + h * model.a_max[0]) < model.q_min[0]
        assert abs(qd[3]) - h * model.a_max[3] > model.v_max[3]
    idx = tuple(int(i) for i in model.arm_points)
    for points in (None, idx):
        np.testing.assert_allclose(fast_r.clearance(tf.points, tf.radii, fc, points),
                                   trajectory_clearance(tr.points, tr.radii, fc, points), **TOL)
    pairs = model.self_collision_pairs()
    np.testing.assert_allclose(fast_r.self_clearance(tf.points, tf.radii, pairs),
                               pair_clearance(tr.points, tr.radii, pairs), **TOL)
    for cost in (TaskCost(margin=0.02, points=idx), TaskCost(lambda_pi=0.1, terminal_weight=2.0),
                 TaskCost(margin=0.02, points=idx, pairs=pairs, self_margin=0.03),
                 TaskCost(margin=0.02, points=idx, margin_growth=1.0, margin_growth_cap=0.05)):
        np.testing.assert_allclose(
            cost(tf, clearance=fast_r.clearance, self_clearance=fast_r.self_clearance),
            cost(tr), **TOL)
    # Grown margins call the compiled clearance once per moving obstacle, on sub-forecasts;
    # the margin -0.1 (this world's spheres sit on the arm) leaves some steps free.
    grown = TaskCost(margin=-0.1, points=idx, margin_growth=2.0, margin_growth_cap=0.1)
    share = grown.obstacle_collisions(tf, fast_r.clearance)
    np.testing.assert_allclose(share, grown.obstacle_collisions(tr), rtol=0.0, atol=1e-6)
    # The one-pass compiled band: bit for bit the per-obstacle calls of the compiled
    # clearance (also with a NaN point, which must not count), and what the planner scores.
    one = grown.obstacle_collisions(tf, fast_r.clearance, fast_r.band_collisions)
    np.testing.assert_array_equal(one, share)
    nan_pts = tf.points.copy()
    nan_pts[0, 3, idx[2]] = np.nan
    tn = tf._replace(points=nan_pts)
    np.testing.assert_array_equal(grown.obstacle_collisions(tn, fast_r.clearance,
                                                            fast_r.band_collisions),
                                  grown.obstacle_collisions(tn, fast_r.clearance))
    np.testing.assert_array_equal(
        grown(tf, clearance=fast_r.clearance, band=fast_r.band_collisions),
        grown(tf, clearance=fast_r.clearance))
    assert ref_r.band_collisions(tr.points, tr.radii, fc, idx, 0.0, *grown.bands(fc)) is None
    if world in ("moving", "no_spheres") and N == 64 and not at_limit:
        plain = dataclasses.replace(grown, margin_growth=0.0).obstacle_collisions(tr)
        assert plain.sum() < np.sum(share > 0) and share.sum() < share.size


@pytest.mark.parametrize("world", sorted(WORLDS))
@pytest.mark.parametrize("at_limit", [False, True])
def test_compiled_rollout_equals_simulate_with_the_compiled_step(model, policies, world,
                                                                at_limit):
    """The fused rollout is simulate() driven by the compiled step (test_core_fast checks
    that step against the reference), bit for bit."""
    rng = np.random.default_rng([7, sorted(WORLDS).index(world), int(at_limit)])
    q, qd = _start(rng, at_limit)
    ctx = _context(model, q, rng, **WORLDS[world])
    pf = policies[0]
    beta = _betas(rng, 16, 3, pf.num_experts)
    r = PolicyRollout(pf, H, DT, SUB)
    r.reset(q[None], qd[None], ctx)
    tf = r(beta, want_logdet=True)
    tf = [a.copy() for a in (tf.q, tf.qd, tf.points, tf.logdet)]
    r._world = None  # the simulate() branch on the same (compiled) policy
    ts = r(beta, want_logdet=True)
    for a, b in zip(tf, (ts.q, ts.qd, ts.points, ts.logdet)):
        np.testing.assert_array_equal(a, b)


def test_a_zero_pivot_in_the_compiled_rollout_falls_back_to_simulate(model, policies,
                                                                    monkeypatch):
    """The kernel flags a zero pivot (numpy's least-squares fallback is not ported): the
    population is then rolled out step by step, as the reference does."""
    rng = np.random.default_rng(3)
    q, qd = _start(rng, False)
    ctx = _context(model, q, rng, **WORLDS["moving"])
    beta = _betas(rng, 5, 1, policies[0].num_experts)
    r, ref = PolicyRollout(policies[0], H, DT, SUB), PolicyRollout(policies[1], H, DT, SUB)
    r.reset(q[None], qd[None], ctx)
    ref.reset(q[None], qd[None], ctx)
    monkeypatch.setattr(type(r._path), "rollout", lambda *a, **k: None)
    np.testing.assert_allclose(r(beta).q, ref(beta).q, **TOL_STATE)


def test_block_size_does_not_change_the_rollout(model, policies):
    rng = np.random.default_rng(12)
    q, qd = _start(rng, False)
    ctx = _context(model, q, rng, **WORLDS["moving"])
    beta = _betas(rng, 19, 1, policies[0].num_experts)
    r = PolicyRollout(policies[0], H, DT, SUB)
    fc = r.reset(q[None], qd[None], ctx)
    from hipbi_ros.core.fast.panda import rollout_world

    world = rollout_world(fc)
    outs = [r._path.rollout(np.repeat(q[None], 19, 0), np.repeat(qd[None], 19, 0), world,
                            beta, H, DT / SUB, SUB, 1e-6, block=blk)[2].copy()
            for blk in (1, 5, 16, 64)]
    for o in outs[1:]:
        np.testing.assert_array_equal(o, outs[0])


def test_threads_do_not_change_the_rollout(model, policies):
    rng = np.random.default_rng(11)
    q, qd = _start(rng, True)
    ctx = _context(model, q, rng, **WORLDS["moving"])
    beta = _betas(rng, 9, 1, policies[0].num_experts)
    outs = []
    for threads in (1, 2):
        r = PolicyRollout(policies[0], H, DT, SUB, threads=threads)
        r.reset(q[None], qd[None], ctx)
        outs.append(r(beta).points.copy())
    np.testing.assert_array_equal(outs[0], outs[1])


def _cfg(seed, lambda_pi=0.0):
    return HiPBIConfig(horizon=8, dt=0.1, substeps=2, seed=seed, beta_floor=0.05,
                       segments=2, alpha_scale=2.0, prior_mix=0.5, warm_precision=8.0,
                       icem=ICEMConfig(population=24, elites=4, iterations=3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hipbi_plans_identically_on_the_compiled_and_the_reference_path(model, policies,
                                                                       seed):
    rng = np.random.default_rng(100 + seed)
    cost = TaskCost(terminal_weight=2.0, collision_weight=100.0, margin=0.02,
                    points=tuple(int(i) for i in model.arm_points),
                    pairs=model.self_collision_pairs(), self_margin=0.03)
    planners = [HiPBIPlanner(p, cost, _cfg(seed)) for p in policies]
    q, qd = _start(rng, seed == 2)
    ctx = _context(model, q, rng, **WORLDS["moving"])
    for cycle in range(3):  # warm-started cycles: the kept elites must agree as well
        plans = [pl.command(q, qd, ctx) for pl in planners]
        assert planners[0].rollout.compiled and not planners[1].rollout.compiled
        np.testing.assert_allclose(plans[0].iteration_costs, plans[1].iteration_costs, **TOL)
        np.testing.assert_allclose(plans[0].schedule, plans[1].schedule, **TOL)
        np.testing.assert_allclose(plans[0].alpha, plans[1].alpha, **TOL)
        assert plans[0].cost == pytest.approx(plans[1].cost, rel=1e-9, abs=1e-9)
        ctx = ctx.predict(0.1)


def test_same_seed_gives_the_same_plan_on_the_compiled_path(model, policies):
    rng = np.random.default_rng(5)
    q, qd = _start(rng, False)
    ctx = _context(model, q, rng, **WORLDS["moving"])
    cost = TaskCost(margin=0.02)
    plans = [HiPBIPlanner(policies[0], cost, _cfg(4)).command(q, qd, ctx) for _ in range(2)]
    np.testing.assert_array_equal(plans[0].schedule, plans[1].schedule)
    assert plans[0].cost == plans[1].cost


def test_a_policy_without_a_compiled_rollout_runs_simulate(model):
    """A Panda with an expert the kernels do not cover, and a planar point mass on the
    reference: the planner rolls out with simulate(); a point mass on whatever path its
    policy has plans as on the reference."""
    from hipbi_ros.core.experts import Damping, GoalAttractor

    @dataclasses.dataclass
    class Goal2(GoalAttractor):  # a subclass may change the math: not compiled
        name: str = "goal2"

    panda = BlendedPolicy(model, panda_experts(model) + [Goal2()])
    pl = HiPBIPlanner(panda, TaskCost(), HiPBIConfig(horizon=3, dt=0.1, icem=ICEMConfig(
        population=6, elites=2, iterations=2)))
    pl.command(Q_HOME, np.zeros(7), Context(np.array([0.4, 0.0, 0.5])))
    assert panda.fast_path() is None and not pl.rollout.compiled
    plans = []
    for fast_flag in (None, False):
        pm = BlendedPolicy(PointMass(), [GoalAttractor(), Damping(gain=0.1, weight=0.1)],
                           fast=fast_flag)
        pl = HiPBIPlanner(pm, TaskCost(), HiPBIConfig(horizon=5, icem=ICEMConfig(
            population=8, elites=2, iterations=2)))
        plans.append(pl.command(np.zeros(2), np.zeros(2), Context(np.array([1.0, 0.5]))))
        if fast_flag is False:
            assert not pl.rollout.compiled
    np.testing.assert_allclose(plans[0].schedule, plans[1].schedule, **TOL)
    assert plans[0].cost == pytest.approx(plans[1].cost, rel=1e-9, abs=1e-9)


def test_a_non_3d_forecast_keeps_the_panda_on_the_reference(model, policies):
    r = PolicyRollout(policies[0], H, DT, SUB)
    r.reset(Q_HOME[None], np.zeros((1, 7)), Context(np.zeros(2)))
    assert not r.compiled


def test_bad_clearance_indices_raise_as_the_reference(model, policies):
    rng = np.random.default_rng(4)
    q, qd = _start(rng, False)
    ctx = _context(model, q, rng, **WORLDS["moving"])
    r = PolicyRollout(policies[0], H, DT, SUB)
    fc = r.reset(q[None], qd[None], ctx)
    traj = r(_betas(rng, 3, 1, policies[0].num_experts))
    P = model.num_points
    with pytest.raises(IndexError):
        r.clearance(traj.points, traj.radii, fc, (0, P))
    np.testing.assert_allclose(r.clearance(traj.points, traj.radii, fc, (-1, 2)),
                               trajectory_clearance(traj.points, traj.radii, fc, (-1, 2)), **TOL)


def test_compiled_self_clearance_equals_the_reference_on_colliding_poses(model, policies):
    """Poses across the joint ranges (a fifth of them self-colliding), the default pairs, a
    subset, negative indices, none, NaN: the compiled pair clearance is the reference's."""
    rng = np.random.default_rng(12)
    K, H = 40, 5
    q = rng.uniform(Q_MIN, Q_MAX, (K * H, 7))
    kin = model.kinematics(q, np.zeros_like(q))
    pts = kin.points.reshape(K, H, -1, 3)
    path = policies[0].fast_path()
    pairs = model.self_collision_pairs()
    ref = pair_clearance(pts, kin.radii, pairs)
    assert 0.05 < np.mean(ref < 0) < 0.5
    for pp in (pairs, pairs[::7], np.array([[-1, 7], [3, -20]]), np.zeros((0, 2), int)):
        np.testing.assert_allclose(path.self_clearance(pts, kin.radii, pp),
                                   pair_clearance(pts, kin.radii, pp), **TOL)
    pts = pts.copy()
    pts[3, 2, pairs[5, 0], 1] = np.nan
    got = path.self_clearance(pts, kin.radii, pairs)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(pair_clearance(pts, kin.radii, pairs)))
    assert np.isnan(got[3, 2]) and np.isnan(got).sum() == 1
    with pytest.raises(IndexError):
        path.self_clearance(pts, kin.radii, [[0, model.num_points]])


def test_cost_scores_self_collision_on_both_paths(model, policies):
    """The planner's cost (compiled clearances) is the reference's with the self-collision
    term, and the term raises the cost of rollouts from a self-colliding pose."""
    rng = np.random.default_rng(13)
    pairs = model.self_collision_pairs()
    qs = rng.uniform(Q_MIN, Q_MAX, (200, 7))
    kin = model.kinematics(qs, np.zeros_like(qs))
    s = pair_clearance(kin.points[:, None], kin.radii, pairs)[:, 0]
    q, qd = qs[np.argmax(s < -0.03)], np.zeros(7)  # a pose deep in self-collision
    ctx = _context(model, q, rng, spheres=0, moving=False, boxes=0, floor=False)
    beta = _betas(rng, 16, 1, policies[0].num_experts)
    r = PolicyRollout(policies[0], H, DT, SUB)
    r.reset(q[None], qd[None], ctx)
    traj = r(beta)
    cost = TaskCost(pairs=pairs)
    with_pairs = cost(traj, clearance=r.clearance, self_clearance=r.self_clearance)
    np.testing.assert_allclose(with_pairs, cost(traj), **TOL)
    without = dataclasses.replace(cost, pairs=None)(traj)
    assert np.all(with_pairs >= without) and np.any(with_pairs > without)


def test_threads_must_be_positive(model, policies):
    with pytest.raises(Exception, match="threads"):
        HiPBIConfig(threads=0)
    with pytest.raises(Exception, match="threads"):
        PolicyRollout(policies[0], H, DT, SUB, threads=0)


def test_warm_up_compiles_the_rollout_kernels_once(model, policies):
    """After the tests above, the rollout kernels have one compiled signature each."""
    assert fast.warm_up() >= 0.0
    from hipbi_ros.core.fast import rollout

    for f in (rollout.panda_rollout, rollout.clearance, rollout.pair_clearance):
        assert len(f.signatures) == 1, f
    cfg = dataclasses.replace(_cfg(0), threads=2)
    assert cfg.threads == 2
