"""Experts: task maps against finite differences, pull-backs, and the shape of each Gaussian.

Every planar expert of ``config/box.yaml`` and ``config/maze.yaml`` is checked on seeded random
states of the point mass (q in px) and of a planar 2-link arm built here with its own analytic
Jacobian and ``Jdot qdot`` (so the distance task maps see a non-identity, state-dependent J).
Obstacles move: the time derivatives are taken along ``q(t) = q + t qd`` with the world at
``ctx.predict(t)``, so

    xd        == d/dt x(q(t), ctx(t))        (== J qd only for static obstacles)
    Jdot_qdot == d/dt xd(q(t), qd, ctx(t))   (the part of xdd not due to qdd)
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from hipbi_ros.core.experts import BoxAvoidance, Curl, Damping, GoalAttractor, SphereAvoidance
from hipbi_ros.core.experts._shaping import approach_gate, barrier_weight
from hipbi_ros.core.experts.base import pullback
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.types import Boxes, Context, Kinematics, Spheres
from hipbi_ros.scenario import build_experts, load_params

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "config")


def _experts(scenario: str) -> dict:
    params = load_params(os.path.join(CONFIG, f"{scenario}.yaml"))
    return {e.name: e for e in build_experts(params)}


BOX = _experts("box")
MAZE = _experts("maze")


# ------------------------------------------------------------------ robots


class TwoLinkArm:
    """Planar 2-link arm [px, rad]: robot points are the elbow and the end effector.

    The end effector is point 1 (the goal and curl experts look at it).
    """

    dof = 2

    def __init__(self, base=(500.0, 300.0), l1=180.0, l2=140.0, radii=(4.0, 6.0)):
        self.base = np.asarray(base, float)
        self.l1, self.l2 = l1, l2
        self.radii = np.asarray(radii, float)

    def kinematics(self, q, qd) -> Kinematics:
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        K = q.shape[0]
        q1, q12 = q[:, 0], q[:, 0] + q[:, 1]
        w1, w12 = qd[:, 0], qd[:, 0] + qd[:, 1]
        u1 = np.stack([np.cos(q1), np.sin(q1)], -1)
        u12 = np.stack([np.cos(q12), np.sin(q12)], -1)
        v1 = np.stack([-np.sin(q1), np.cos(q1)], -1)
        v12 = np.stack([-np.sin(q12), np.cos(q12)], -1)
        p1 = self.base + self.l1 * u1
        p2 = p1 + self.l2 * u12
        J = np.zeros((K, 2, 2, 2))
        J[:, 0, :, 0] = self.l1 * v1
        J[:, 1, :, 0] = self.l1 * v1 + self.l2 * v12
        J[:, 1, :, 1] = self.l2 * v12
        pts = np.stack([p1, p2], 1)
        vel = np.einsum("kpdn,kn->kpd", J, qd)
        jdq1 = -self.l1 * u1 * w1[:, None] ** 2
        jdq2 = jdq1 - self.l2 * u12 * w12[:, None] ** 2
        return Kinematics(pts, vel, J, np.stack([jdq1, jdq2], 1), q, qd, self.radii)


ARM = TwoLinkArm()
PM = PointMass(a_max=6.0, v_max=10.0, radius=5.0)


def _arm_states(rng, K):
    return rng.uniform(-np.pi, np.pi, (K, 2)), rng.uniform(-1.5, 1.5, (K, 2))


def _pm_states(rng, K):
    return rng.uniform(250.0, 750.0, (K, 2)), rng.uniform(-10.0, 10.0, (K, 2))


def _context(rng) -> Context:
    """Moving circles and boxes scattered over the arm's and the point mass's workspace."""
    spheres = Spheres(
        rng.uniform(250.0, 750.0, (5, 2)), rng.uniform(20.0, 50.0, 5), rng.uniform(-6, 6, (5, 2))
    )
    boxes = Boxes(
        rng.uniform(250.0, 750.0, (4, 2)), rng.uniform(10.0, 90.0, (4, 2)),
        rng.uniform(-6, 6, (4, 2)),
    )
    return Context(
        goal=rng.uniform(300.0, 700.0, 2), goal_velocity=rng.uniform(-3, 3, 2),
        spheres=spheres, boxes=boxes,
    )


def _static(ctx: Context) -> Context:
    return Context(
        goal=ctx.goal,
        spheres=Spheres(ctx.spheres.centers, ctx.spheres.radii, 0 * ctx.spheres.velocities),
        boxes=Boxes(ctx.boxes.centers, ctx.boxes.half_extents, 0 * ctx.boxes.velocities),
    )


# Expert cases: (id, expert, robot, state sampler, FD step on q).
PLANAR_EXPERTS = [
    ("box.goal", BOX["goal"]),
    ("box.boxes", BOX["boxes"]),
    ("box.damping", BOX["damping"]),
    ("box.curl_ccw", BOX["curl_ccw"]),
    ("box.curl_cw", BOX["curl_cw"]),
    ("maze.goal", MAZE["goal"]),
    ("maze.spheres", MAZE["spheres"]),
    ("maze.damping", MAZE["damping"]),
    ("maze.curl_ccw", MAZE["curl_ccw"]),
    ("damping_vmax", Damping(gain=0.05, weight=0.1, v_max=np.array([8.0, 8.0]))),
]


def _for_arm(expert):
    """The same expert looking at the arm's end effector (point 1) where it looks at one point."""
    if isinstance(expert, (GoalAttractor, Curl)):
        from dataclasses import replace

        return replace(expert, point=1)
    return expert


ROBOTS = [
    ("point_mass", PM, _pm_states, 1e-3),
    ("two_link_arm", ARM, _arm_states, 1e-5),
]

CASES = [
    pytest.param(e if rname == "point_mass" else _for_arm(e), robot, sampler, h,
                 id=f"{name}-{rname}")
    for name, e in PLANAR_EXPERTS
    for rname, robot, sampler, h in ROBOTS
]


def _smooth_mask(expert, kin, ctx, margin, flat_faces_only=False):
    """(K, m) rows where the task map is smooth enough for finite differences.

    Boxes: inside, the nearest face must be unique; for curvature, also outside only face
    regions (the box expert models the curvature of a flat face, exactly zero).
    Spheres: away from the centres.
    """
    if isinstance(expert, BoxAvoidance):
        rel = kin.points[:, :, None, :] - ctx.boxes.centers
        u = np.abs(rel) - ctx.boxes.half_extents  # (K, P, M, 2)
        us = np.sort(u, axis=-1)
        inside = us[..., -1] < 0
        ok_in = inside & (us[..., -1] - us[..., -2] > margin) & (us[..., -1] < -margin)
        if flat_faces_only:
            ok_out = (us[..., -1] > margin) & (us[..., -2] < -margin)
        else:
            ok_out = us[..., -1] > margin
        K = u.shape[0]
        return (ok_in | ok_out).reshape(K, -1)
    if isinstance(expert, SphereAvoidance):
        d = np.linalg.norm(kin.points[:, :, None, :] - ctx.spheres.centers, axis=-1)
        return (d > 1.0).reshape(d.shape[0], -1)
    return None


@pytest.mark.parametrize("expert,robot,sampler,h", CASES)
def test_task_map_jacobian_matches_central_differences(expert, robot, sampler, h):
    rng = np.random.default_rng(11)
    ctx = _context(rng)
    q, qd = sampler(rng, 64)
    tm = expert.task_map(robot.kinematics(q, qd), ctx)
    K, m, n = tm.J.shape
    assert tm.x.shape == (K, m) and tm.xd.shape == (K, m) and tm.Jdot_qdot.shape == (K, m)
    J_fd = np.empty_like(tm.J)
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        xp = expert.task_map(robot.kinematics(q + e, qd), ctx).x
        xm = expert.task_map(robot.kinematics(q - e, qd), ctx).x
        J_fd[..., j] = (xp - xm) / (2 * h)
    mask = _smooth_mask(expert, robot.kinematics(q, qd), ctx, margin=0.1)
    if mask is None:
        mask = np.ones((K, m), bool)
    assert mask.mean() > 0.5, "too few smooth samples to test"
    scale = 1.0 + np.abs(tm.J).max()
    err = np.abs(tm.J - J_fd)[mask]
    assert err.max() < 1e-6 * scale, f"J differs from finite differences by {err.max():.3g}"


@pytest.mark.parametrize("expert,robot,sampler,h", CASES)
def test_task_velocity_is_total_time_derivative_and_J_qd_when_static(expert, robot, sampler, h):
    rng = np.random.default_rng(12)
    ctx = _context(rng)
    q, qd = sampler(rng, 64)
    tm = expert.task_map(robot.kinematics(q, qd), ctx)
    mask = _smooth_mask(expert, robot.kinematics(q, qd), ctx, margin=0.1)
    mask = np.ones(tm.x.shape, bool) if mask is None else mask
    # Moving world: xd = d/dt x(q + t qd, ctx.predict(t)) (relative to the obstacles).
    xp = expert.task_map(robot.kinematics(q + h * qd, qd), ctx.predict(h)).x
    xm = expert.task_map(robot.kinematics(q - h * qd, qd), ctx.predict(-h)).x
    fd = (xp - xm) / (2 * h)
    scale = 1.0 + np.abs(tm.xd).max()
    assert np.abs(tm.xd - fd)[mask].max() < 1e-6 * scale
    # Static world: xd == J qd.
    st = expert.task_map(robot.kinematics(q, qd), _static(ctx))
    np.testing.assert_allclose(st.xd, np.einsum("kmn,kn->km", st.J, qd), rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("expert,robot,sampler,h", CASES)
def test_jdot_qdot_matches_time_derivative_of_task_velocity(expert, robot, sampler, h):
    rng = np.random.default_rng(13)
    ctx = _context(rng)
    q, qd = sampler(rng, 256)
    kin = robot.kinematics(q, qd)
    tm = expert.task_map(kin, ctx)
    mask = _smooth_mask(expert, kin, ctx, margin=0.1, flat_faces_only=True)
    mask = np.ones(tm.x.shape, bool) if mask is None else mask
    assert mask.sum() > 100, "too few smooth samples to test"
    vp = expert.task_map(robot.kinematics(q + h * qd, qd), ctx.predict(h)).xd
    vm = expert.task_map(robot.kinematics(q - h * qd, qd), ctx.predict(-h)).xd
    fd = (vp - vm) / (2 * h)
    scale = 1.0 + np.abs(tm.Jdot_qdot).max()
    err = np.abs(tm.Jdot_qdot - fd)[mask]
    assert err.max() < 1e-5 * scale, f"Jdot qdot differs from d/dt xd by {err.max():.3g}"


def test_two_link_arm_kinematics_matches_finite_differences():
    """The test robot itself must be right, or the checks above prove nothing."""
    rng = np.random.default_rng(14)
    q, qd = _arm_states(rng, 32)
    kin = ARM.kinematics(q, qd)
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (ARM.kinematics(q + e, qd).points - ARM.kinematics(q - e, qd).points) / (2 * h)
        np.testing.assert_allclose(kin.J[..., j], fd, atol=1e-5)
    h = 1e-4
    fd = (ARM.kinematics(q + h * qd, qd).point_vel - ARM.kinematics(q - h * qd, qd).point_vel)
    np.testing.assert_allclose(kin.Jdot_qdot, fd / (2 * h), atol=1e-4)
    assert np.abs(kin.Jdot_qdot).max() > 1.0  # non-trivial curvature


# ------------------------------------------------------------------ pull-backs


ALL_EXPERTS = [pytest.param(e, id=n) for n, e in PLANAR_EXPERTS] + [
    pytest.param(MAZE["curl_cw"], id="maze.curl_cw"),
]


@pytest.mark.parametrize("robot,sampler", [(PM, _pm_states), (ARM, _arm_states)],
                         ids=["point_mass", "two_link_arm"])
@pytest.mark.parametrize("expert", ALL_EXPERTS)
def test_pullback_is_symmetric_psd_and_finite(expert, robot, sampler):
    rng = np.random.default_rng(21)
    ctx = _context(rng)
    q, qd = sampler(rng, 128)
    # Include states deep inside obstacles and fast ones.
    q[:4] = ctx.spheres.centers[:4] if robot is PM else q[:4]
    qd[4:8] *= 50.0
    e = _for_arm(expert) if robot is ARM else expert
    pb = e.pullback(robot.kinematics(q, qd), ctx)
    assert pb.A.shape == (128, 2, 2) and pb.b.shape == (128, 2)
    assert np.all(np.isfinite(pb.A)) and np.all(np.isfinite(pb.b))
    np.testing.assert_allclose(pb.A, np.swapaxes(pb.A, -1, -2), rtol=1e-12, atol=1e-12)
    ev = np.linalg.eigvalsh(pb.A)
    assert np.all(ev >= -1e-9 * np.maximum(1.0, ev.max(axis=-1, keepdims=True)))


@pytest.mark.parametrize("expert", ALL_EXPERTS)
def test_pullback_equals_dense_formula(expert):
    """A = J^T L J and b = J^T L (mu - Jdot qdot), with L dense or diagonal."""
    rng = np.random.default_rng(22)
    ctx = _context(rng)
    q, qd = _arm_states(rng, 16)
    e = _for_arm(expert)
    kin = ARM.kinematics(q, qd)
    tm = e.task_map(kin, ctx)
    g = e.gaussian(tm, ctx)
    L = np.apply_along_axis(np.diag, -1, g.precision) if g.diagonal else g.precision
    A = np.einsum("kmi,kmn,knj->kij", tm.J, L, tm.J)
    b = np.einsum("kmi,kmn,kn->ki", tm.J, L, g.mu - tm.Jdot_qdot)
    pb = pullback(tm, g)
    np.testing.assert_allclose(pb.A, A, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(pb.b, b, rtol=1e-10, atol=1e-10)


# ------------------------------------------------------------------ obstacle metrics


def _circle_ctx(v_obstacle=(0.0, 0.0)):
    return Context(
        goal=np.array([1000.0, 0.0]),
        spheres=Spheres(np.zeros((1, 2)), np.array([20.0]), np.array([v_obstacle], float)),
        boxes=Boxes(np.zeros((1, 2)), np.array([[20.0, 60.0]]), np.array([v_obstacle], float)),
    )


def _metric_at(expert, s, v_particle, v_obstacle=(0.0, 0.0)):
    """Metric of the pair particle-obstacle at clearance s along +x, particle speed along x."""
    s = np.atleast_1d(np.asarray(s, float))
    q = np.stack([20.0 + PM.radius + s, np.zeros_like(s)], -1)
    qd = np.tile([v_particle, 0.0], (s.shape[0], 1))
    ctx = _circle_ctx(v_obstacle)
    tm = expert.task_map(PM.kinematics(q, qd), ctx)
    np.testing.assert_allclose(tm.x[:, 0], s, atol=1e-9)
    return expert.gaussian(tm, ctx).precision[:, 0], expert.pullback(PM.kinematics(q, qd), ctx)


OBSTACLE_EXPERTS = [pytest.param(MAZE["spheres"], id="spheres"),
                    pytest.param(BOX["boxes"], id="boxes")]


@pytest.mark.parametrize("expert", OBSTACLE_EXPERTS)
def test_obstacle_metric_vanishes_beyond_influence_radius(expert):
    r_w = expert.r_w
    lam, pb = _metric_at(expert, [r_w, 1.01 * r_w, 2 * r_w, 10 * r_w], v_particle=-5.0)
    assert np.all(lam == 0.0)
    assert np.all(pb.A == 0.0) and np.all(pb.b == 0.0)
    lam_in, _ = _metric_at(expert, [0.99 * r_w], v_particle=-5.0)
    assert lam_in[0] > 0.0


@pytest.mark.parametrize("expert", OBSTACLE_EXPERTS)
def test_obstacle_metric_grows_towards_the_surface(expert):
    s = np.array([55.0, 40.0, 20.0, 10.0, 5.0, 2.0, 1.0, 0.5])
    lam, _ = _metric_at(expert, s, v_particle=-5.0)
    assert np.all(np.diff(lam) > 0), lam
    assert lam[-1] > 100 * lam[0]
    # It reaches the cap, and stays finite, inside the obstacle.
    lam_pen, pb = _metric_at(expert, [-3.0, -10.0], v_particle=-5.0)
    assert np.all(np.isfinite(lam_pen)) and np.all(lam_pen <= expert.max_metric)
    assert np.all(np.isfinite(pb.b))


@pytest.mark.parametrize("expert", OBSTACLE_EXPERTS)
def test_obstacle_metric_is_gate_eps_small_when_moving_away(expert):
    s = np.array([2.0, 10.0, 30.0])
    fast = 10.0 * expert.sigma_v
    lam_app, _ = _metric_at(expert, s, v_particle=-fast)
    lam_away, _ = _metric_at(expert, s, v_particle=+fast)
    eps = expert.gate_eps
    np.testing.assert_allclose(lam_away / lam_app, eps / (1.0 + eps), rtol=1e-6)
    np.testing.assert_allclose(
        lam_away, expert.weight * barrier_weight(s, expert.r_w) * eps, rtol=1e-12
    )
    # Relative motion counts: a resting particle with the obstacle coming at it is approaching,
    # with the obstacle leaving it is not.
    lam_hit, _ = _metric_at(expert, s, v_particle=0.0, v_obstacle=(fast, 0.0))
    lam_leave, _ = _metric_at(expert, s, v_particle=0.0, v_obstacle=(-fast, 0.0))
    np.testing.assert_allclose(lam_hit, lam_app, rtol=1e-12)
    np.testing.assert_allclose(lam_leave, lam_away, rtol=1e-12)


def test_shaping_functions_limits():
    assert barrier_weight(np.array([1.0, 2.0]), 1.0).tolist() == [0.0, 0.0]
    np.testing.assert_allclose(approach_gate(np.array([0.0, 3.0]), 1.0, 1e-3), 1e-3, rtol=1e-12)
    assert approach_gate(np.array([-100.0]), 1.0, 1e-3)[0] == pytest.approx(1.0 + 1e-3)


# ------------------------------------------------------------------ goal, curl, damping


@pytest.mark.parametrize("cfg", [BOX, MAZE], ids=["box", "maze"])
def test_curl_pair_with_equal_weights_cancels_in_the_forcing(cfg):
    rng = np.random.default_rng(31)
    ctx = _context(rng)
    ccw, cw = cfg["curl_ccw"], cfg["curl_cw"]
    q, qd = _pm_states(rng, 64)
    kin = PM.kinematics(q, qd)
    p1, p2 = ccw.pullback(kin, ctx), cw.pullback(kin, ctx)
    assert np.abs(p1.b).max() > 1e-3  # each alone does push
    np.testing.assert_allclose(p1.b + p2.b, 0.0, atol=1e-12)
    np.testing.assert_allclose(p1.A, p2.A, rtol=1e-12)
    # Through the arm the task-space forcings still cancel exactly ...
    qa, qda = _arm_states(rng, 64)
    e1, e2 = _for_arm(ccw), _for_arm(cw)
    tm = e1.task_map(ARM.kinematics(qa, qda), ctx)
    g1, g2 = e1.gaussian(tm, ctx), e2.gaussian(tm, ctx)
    np.testing.assert_allclose(g1.mu + g2.mu, 0.0, atol=1e-12)
    # ... and are normal to the goal direction.
    to_goal = ctx.goal - tm.x
    np.testing.assert_allclose(np.sum(g1.mu * to_goal, -1), 0.0, atol=1e-9)


@pytest.mark.parametrize("expert", [BOX["goal"], MAZE["goal"]], ids=["box", "maze"])
def test_goal_attractor_forcing_points_to_the_goal(expert):
    rng = np.random.default_rng(32)
    ctx = _context(rng)
    q = rng.uniform(0.0, 1000.0, (64, 2))
    qd = np.tile(ctx.goal_velocity, (64, 1))  # moving with the goal: no damping term
    kin = PM.kinematics(q, qd)
    tm = expert.task_map(kin, ctx)
    g = expert.gaussian(tm, ctx)
    to_goal = ctx.goal - q
    cos = np.sum(g.mu * to_goal, -1) / (
        np.linalg.norm(g.mu, axis=-1) * np.linalg.norm(to_goal, axis=-1)
    )
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    assert np.all(np.linalg.norm(g.mu, axis=-1) <= expert.gain + 1e-12)
    # The pulled-back expert on the point mass pushes the same way.
    b = expert.pullback(kin, ctx).b
    assert np.all(np.sum(b * to_goal, -1) > 0)
    # The metric is stiffer at the goal than far away.
    w = expert.metric_scale(np.array([[0.0, 0.0], [1e4, 0.0]]))
    assert w[0] == pytest.approx(expert.w_near) and w[1] == pytest.approx(expert.w_far)


def test_damping_without_v_max_is_plain_damping():
    d = BOX["damping"]
    rng = np.random.default_rng(33)
    q, qd = _pm_states(rng, 16)
    tm = d.task_map(PM.kinematics(q, qd), _context(rng))
    g = d.gaussian(tm, None)
    np.testing.assert_allclose(g.mu, -d.gain * qd)
    np.testing.assert_allclose(g.precision, d.weight)


def test_damping_with_v_max_brakes_harder_and_stiffens_above_the_limit():
    v_max = np.array([8.0, 8.0])
    d = Damping(gain=0.05, weight=0.1, v_max=v_max, ratio=0.8)
    qd = np.array([[1.0, -2.0], [7.0, -7.5], [12.0, -20.0]])
    tm = d.task_map(PM.kinematics(np.zeros_like(qd), qd), None)
    g = d.gaussian(tm, None)
    assert np.all(g.mu * qd < 0)  # always opposes the motion
    np.testing.assert_allclose(g.mu[0], -d.gain * qd[0])  # below ratio * v_max: plain
    np.testing.assert_allclose(g.precision[0], d.weight)
    assert np.all(np.abs(g.mu[2]) > np.abs(g.mu[1]))
    assert np.all(np.abs(g.mu[1]) > d.gain * np.abs(qd[1]))
    assert np.all(g.precision[2] > g.precision[1])
    assert np.all(g.precision[1] > d.weight)
    assert np.all(np.isfinite(g.precision))


def test_context_predict_moves_what_moves_and_keeps_the_rest():
    """Context.predict (built directly, without dataclasses.replace) against the fields
    replace would give, on a 3-D context with every field set."""
    import dataclasses

    from hipbi_ros.core.types import Boxes, Context, Spheres

    rng = np.random.default_rng(4)
    sph = Spheres(rng.normal(size=(3, 3)), rng.uniform(0.1, 0.2, 3), rng.normal(size=(3, 3)))
    bx = Boxes(rng.normal(size=(2, 3)), rng.uniform(0.1, 0.2, (2, 3)), rng.normal(size=(2, 3)))
    ctx = Context(rng.normal(size=3), rng.normal(size=3), sph, bx, floor_height=0.1, time=2.0,
                  extras={"k": 1})
    got = ctx.predict(0.25)
    want = dataclasses.replace(
        ctx, goal=ctx.goal + 0.25 * ctx.goal_velocity,
        spheres=dataclasses.replace(sph, centers=sph.centers + 0.25 * sph.velocities),
        boxes=dataclasses.replace(bx, centers=bx.centers + 0.25 * bx.velocities), time=2.25)
    for f in dataclasses.fields(Context):
        a, b = getattr(got, f.name), getattr(want, f.name)
        if isinstance(a, (Spheres, Boxes)):
            for g in dataclasses.fields(a):
                np.testing.assert_array_equal(getattr(a, g.name), getattr(b, g.name))
        elif isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b, f.name
    assert got.extras is ctx.extras and type(got.spheres) is Spheres


def test_the_brake_asks_at_least_the_deceleration_that_stops_the_approach():
    # mu >= brake * sdot^2 / (2 s) while approaching: a moving obstacle that closes in fast
    # gets the push that stops it within the clearance; leaving, or with brake 0, mu is the
    # forcing term alone.
    base = dict(r_w=0.2, gain=6.0, length=0.04, damping=4.0)
    off, on = SphereAvoidance(**base), SphereAvoidance(**base, brake=2.0)
    s = np.array([0.1, 0.05, 0.02, 0.01])
    for v_obst in (-0.6, 0.6):  # the obstacle comes towards the point (at +x), then leaves
        ctx = _circle_ctx((-v_obst, 0.0))
        q = np.stack([20.0 + PM.radius + s, np.zeros_like(s)], -1)
        kin = PM.kinematics(q, np.zeros_like(q))
        tm = on.task_map(kin, ctx)
        np.testing.assert_allclose(tm.xd[:, 0], v_obst, atol=1e-12)
        mu_on, mu_off = on.gaussian(tm, ctx).mu[:, 0], off.gaussian(tm, ctx).mu[:, 0]
        if v_obst < 0:
            need = v_obst ** 2 / (2 * s)
            assert np.all(mu_on >= 2.0 * need * (1 - 1e-9))
            assert np.all(mu_on >= mu_off) and np.any(mu_on > mu_off)
            assert np.all(mu_off < 2.0 * need)  # the forcing term alone asks for less
        else:
            np.testing.assert_array_equal(mu_on, mu_off)


def test_max_damping_caps_the_damping_term_and_nothing_else():
    # Near the surface the damping term's rate grows to 10 x damping; max_damping bounds it,
    # so that one control period does not reverse the approach. Far out, leaving, or with
    # the cap above the rate, mu is unchanged; the repulsion gain term is never capped.
    base = dict(r_w=60.0, gain=4.0, length=15.0, damping=2.0)
    off, on = SphereAvoidance(**base), SphereAvoidance(**base, max_damping=0.5)
    s = np.array([1.0, 5.0, 30.0, 59.0])
    q = np.stack([20.0 + PM.radius + s, np.zeros_like(s)], -1)
    kin = PM.kinematics(q, np.zeros_like(q))
    for v_obst in (-3.0, 3.0):
        ctx = _circle_ctx((-v_obst, 0.0))
        tm = on.task_map(kin, ctx)
        mu_on, mu_off = on.gaussian(tm, ctx).mu[:, 0], off.gaussian(tm, ctx).mu[:, 0]
        push = 4.0 * np.exp(-s / 15.0)
        if v_obst < 0:
            damp_off = mu_off - push
            np.testing.assert_allclose(mu_on, push + np.minimum(damp_off, 0.5 * 3.0))
            assert np.any(damp_off > 1.5) and np.any(mu_on < mu_off)
        else:
            np.testing.assert_array_equal(mu_on, mu_off)


@pytest.mark.parametrize("field", ["brake", "max_damping"])
@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), True, "2"])
def test_a_bad_brake_or_max_damping_is_refused_with_its_name(field, bad):
    from hipbi_ros.core.exceptions import ConfigError

    with pytest.raises(ConfigError, match=rf"experts\.spheres\.{field}"):
        SphereAvoidance(**{field: bad})
