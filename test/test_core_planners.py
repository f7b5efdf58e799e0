"""Planners on a tiny seeded 2-D point mass: HiPBI (iCEM over temperatures), iCEM-MPC (iCEM
over actions), the coloured noise they sample with, their configurations, and RMPflow.

The system: a point mass at the origin, the goal 20 units to the right, one slowly moving
circle in between, and the planar experts goal + circle + damping + curl pair (E = 5).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hipbi_ros.core import dirichlet
from hipbi_ros.core.exceptions import ConfigError, ShapeError, UnknownNameError
from hipbi_ros.core.experts import Curl, Damping, GoalAttractor, SphereAvoidance
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.planners import (
    HiPBIConfig,
    HiPBIPlanner,
    ICEMConfig,
    ICEMMPCConfig,
    ICEMMPCPlanner,
    RMPflow,
)
from hipbi_ros.core.planners.distributions import ColoredGaussian, colored_noise
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.geometry import min_clearance
from hipbi_ros.core.rollout import TaskCost, forecast, simulate, trajectory_clearance
from hipbi_ros.core.types import Boxes, Context, Spheres

E = 5
TINY_ICEM = ICEMConfig(population=24, elites=6, iterations=3, keep_elites=0.5, momentum=0.1)


def _system():
    model = PointMass(a_max=1.0, v_max=2.0, radius=0.5)
    experts = [
        GoalAttractor(gain=1.0, damping=0.8, softness=0.2, w_far=1.0, w_near=3.0, sigma=3.0),
        SphereAvoidance(weight=20.0, r_w=4.0, gain=1.0, length=1.0, damping=1.0, sigma_v=0.5),
        Damping(gain=0.1, weight=0.1),
        Curl(sign=1.0, gain=1.0, softness=0.2, name="curl_ccw"),
        Curl(sign=-1.0, gain=1.0, softness=0.2, name="curl_cw"),
    ]
    ctx = Context(
        goal=np.array([20.0, 0.0]),
        spheres=Spheres(np.array([[8.0, 0.3]]), np.array([2.0]), np.array([[0.0, -0.05]])),
    )
    cost = TaskCost(goal_weight=0.1, terminal_weight=0.1, collision_weight=100.0, margin=0.2)
    return BlendedPolicy(model, experts), cost, ctx


Q0 = np.array([0.0, 0.0])
QD0 = np.array([0.5, 0.0])


def _hipbi(seed=0, **kw):
    policy, cost, ctx = _system()
    cfg = HiPBIConfig(horizon=8, dt=1.0, icem=kw.pop("icem", TINY_ICEM), seed=seed,
                      beta_floor=kw.pop("beta_floor", 0.02), **kw)
    planner = HiPBIPlanner(policy, cost, cfg)
    return planner, ctx


def _mpc(seed=0, **kw):
    policy, cost, ctx = _system()
    cfg = ICEMMPCConfig(horizon=10, dt=1.0, icem=kw.pop("icem", TINY_ICEM), seed=seed, **kw)
    return ICEMMPCPlanner(policy.model, cost, cfg), ctx


# ------------------------------------------------------------------ HiPBI


def test_hipbi_command_returns_temperatures_on_the_simplex_above_the_floor():
    planner, ctx = _hipbi()
    plan = planner.command(Q0, QD0, ctx)
    assert plan.beta.shape == (E,)
    assert plan.schedule.shape == (1, E)
    assert plan.alpha.shape == (1, E) and np.all(plan.alpha > 0)
    np.testing.assert_allclose(plan.beta.sum(), 1.0, atol=1e-12)
    dirichlet.check_simplex(plan.beta)
    assert np.all(plan.beta >= planner.config.beta_floor - 1e-15)
    assert np.isfinite(plan.cost)
    assert plan.iteration_costs.shape == (TINY_ICEM.iterations,)
    assert plan.evaluated <= TINY_ICEM.sample_count()


@pytest.mark.parametrize("execute", ["best", "mean"])
def test_hipbi_beta_floor_holds_for_both_execution_rules(execute):
    planner, ctx = _hipbi(execute=execute, beta_floor=0.1)
    for _ in range(3):
        plan = planner.command(Q0, QD0, ctx)
        assert np.all(plan.beta >= 0.1 - 1e-15)
        np.testing.assert_allclose(plan.beta.sum(), 1.0, atol=1e-12)


def test_hipbi_iteration_costs_do_not_increase_and_cycles_do_not_get_worse():
    planner, ctx = _hipbi(seed=3)
    cycle_costs = []
    for _ in range(4):  # replanning from the same state: the kept elites carry over
        plan = planner.command(Q0, QD0, ctx)
        assert np.all(np.diff(plan.iteration_costs) <= 1e-12), plan.iteration_costs
        assert plan.cost == pytest.approx(plan.iteration_costs.min())
        cycle_costs.append(plan.cost)
    assert np.all(np.diff(cycle_costs) <= 1e-12), cycle_costs
    assert min(cycle_costs) <= cycle_costs[0]


def test_hipbi_costs_depend_on_the_temperatures():
    """The test system is not degenerate: different temperatures score differently."""
    policy, cost, ctx = _system()
    betas = dirichlet.sample(np.ones(E), 32, np.random.default_rng(0))
    traj = simulate(
        policy.model, np.tile(Q0, (32, 1)), np.tile(QD0, (32, 1)), ctx,
        lambda k, q, qd, c: (policy.action(q, qd, c, betas), None), 8, 1.0,
    )
    costs = cost(traj)
    assert costs.shape == (32,) and np.all(np.isfinite(costs))
    assert np.ptp(costs) > 1e-2


def _random_planar_rollout(seed: int, K: int, H: int):
    """A seeded world (3 moving circles, 2 moving boxes) and K point-mass rollouts of H steps
    under random accelerations: (ctx, Trajectory)."""
    rng = np.random.default_rng(seed)
    ctx = Context(
        goal=np.array([1.0, 2.0]), goal_velocity=np.array([0.1, 0.0]),
        spheres=Spheres(rng.uniform(-5, 5, (3, 2)), rng.uniform(0.5, 2, 3),
                        rng.uniform(-0.3, 0.3, (3, 2))),
        boxes=Boxes(rng.uniform(-5, 5, (2, 2)), rng.uniform(0.5, 2, (2, 2)),
                    rng.uniform(-0.3, 0.3, (2, 2))),
    )
    model = PointMass(a_max=1.0, v_max=2.0, radius=0.5)
    q0 = rng.uniform(-6, 6, (K, 2))
    acc = rng.uniform(-1, 1, (K, H, 2))
    traj = simulate(model, q0, np.zeros((K, 2)), ctx, lambda k, q, qd, c: (acc[:, k], None),
                    H, 1.0)
    return ctx, traj


def test_task_cost_clearance_matches_geometry():
    """The vectorised clearance of the task cost equals the exact geometry, step by step."""
    H = 6
    ctx, traj = _random_planar_rollout(4, 64, H)
    fc = forecast(ctx, H, 1.0)
    clear = trajectory_clearance(traj.points, traj.radii, fc)
    for k in range(H):
        ref = min_clearance(traj.points[:, k], traj.radii, ctx.predict(k + 1.0))
        np.testing.assert_allclose(clear[:, k], ref, rtol=1e-12, atol=1e-12)
    assert np.any(clear < 0) and np.any(clear > 0)
    cost = TaskCost(goal_weight=1.0, terminal_weight=0.0, collision_weight=0.0)(traj)
    dist = [np.linalg.norm(traj.points[:, k, 0] - ctx.predict(k + 1.0).goal, axis=-1)
            for k in range(H)]
    np.testing.assert_allclose(cost, np.mean(dist, axis=0), rtol=1e-12)


def test_hipbi_is_identical_for_the_same_seed_and_differs_for_another():
    runs = []
    for seed in (5, 5, 6):
        planner, ctx = _hipbi(seed=seed)
        plans = [planner.command(Q0, QD0, ctx) for _ in range(2)]
        runs.append(plans)
    for a, b in zip(runs[0], runs[1]):
        np.testing.assert_array_equal(a.beta, b.beta)
        np.testing.assert_array_equal(a.alpha, b.alpha)
        np.testing.assert_array_equal(a.iteration_costs, b.iteration_costs)
        assert a.cost == b.cost
    assert not np.array_equal(runs[0][0].beta, runs[2][0].beta)


def test_hipbi_reset_with_seed_replays_the_first_plan():
    planner, ctx = _hipbi(seed=1)
    first = planner.command(Q0, QD0, ctx)
    planner.command(Q0, QD0, ctx)
    planner.reset(seed=1)
    again = planner.command(Q0, QD0, ctx)
    np.testing.assert_array_equal(first.beta, again.beta)
    np.testing.assert_array_equal(first.alpha, again.alpha)


def test_hipbi_schedule_with_segments_has_one_weight_vector_per_segment():
    planner, ctx = _hipbi(segments=4)
    plan = planner.command(Q0, QD0, ctx)
    assert plan.schedule.shape == (4, E)
    assert plan.alpha.shape == (4, E)
    dirichlet.check_simplex(plan.schedule)
    assert np.all(plan.schedule >= planner.config.beta_floor - 1e-15)
    np.testing.assert_array_equal(plan.beta, plan.schedule[0])


def test_hipbi_rejects_a_nan_state_naming_q():
    planner, ctx = _hipbi()
    with pytest.raises(ValueError, match=r"^q: expected finite values"):
        planner.command([np.nan, 0.0], QD0, ctx)


# ------------------------------------------------------------------ iCEM-MPC


def test_icem_mpc_actions_are_within_limits_and_sequence_has_shape_h_by_n():
    planner, ctx = _mpc()
    a_max = planner.model.a_max
    for _ in range(3):
        plan = planner.command(Q0, QD0, ctx)
        assert plan.action.shape == (2,)
        assert plan.sequence.shape == (10, 2)
        assert np.all(np.abs(plan.sequence) <= a_max + 1e-12)
        np.testing.assert_array_equal(plan.action, plan.sequence[0])
    x = planner.dist.sample(64, np.random.default_rng(0))
    assert x.shape == (64, 10, 2) and np.all(np.abs(x) <= a_max)


def test_icem_mpc_reruns_are_identical_under_a_seed():
    out = []
    for seed in (2, 2, 3):
        planner, ctx = _mpc(seed=seed)
        out.append([planner.command(Q0, QD0, ctx) for _ in range(2)])
    for a, b in zip(out[0], out[1]):
        np.testing.assert_array_equal(a.sequence, b.sequence)
        np.testing.assert_array_equal(a.iteration_costs, b.iteration_costs)
    assert not np.array_equal(out[0][0].sequence, out[2][0].sequence)


def test_icem_mpc_cost_falls_over_iterations():
    planner, ctx = _mpc(seed=0, icem=ICEMConfig(population=32, elites=6, iterations=5))
    plan = planner.command(Q0, QD0, ctx)
    c = plan.iteration_costs
    assert np.all(np.diff(c) <= 1e-12), c
    assert c[-1] < c[0], c
    assert plan.cost == pytest.approx(c.min())


# ------------------------------------------------------------------ coloured noise


@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.0, 3.5])
def test_colored_noise_paths_are_normalised_to_unit_scale(exponent):
    """Each path has unit scale: std about its mean <= 1 <= root mean square about 0 (one of
    them exactly 1, whichever the normalisation)."""
    x = colored_noise(exponent, (400, 2, 32), np.random.default_rng(0))
    assert x.shape == (400, 2, 32) and np.all(np.isfinite(x))
    std, rms = x.std(axis=-1), np.sqrt(np.mean(x**2, axis=-1))
    assert np.all(std <= 1.0 + 1e-10) and np.all(rms >= 1.0 - 1e-10)
    assert np.allclose(std, 1.0, rtol=1e-10) or np.allclose(rms, 1.0, rtol=1e-10)


def test_white_colored_noise_has_unit_marginal_variance():
    x = colored_noise(0.0, (4000, 64), np.random.default_rng(0))
    assert x.var(axis=0).mean() == pytest.approx(1.0, abs=0.05)
    assert abs(x.mean()) < 0.02


@pytest.mark.parametrize("exponent", [2.0, 3.5])
def test_colored_noise_has_unit_marginal_variance(exponent):
    x = colored_noise(exponent, (4000, 32), np.random.default_rng(0))
    assert x.var(axis=0).mean() == pytest.approx(1.0, abs=0.05)


def test_colored_noise_exponent_two_has_more_low_frequency_power_than_white():
    rng = np.random.default_rng(1)
    H = 64
    def low_share(exponent):
        x = colored_noise(exponent, (2000, H), rng)
        p = np.abs(np.fft.rfft(x, axis=-1)) ** 2
        return p[:, 1:5].sum() / p[:, 1:].sum()
    white, pink, red = low_share(0.0), low_share(1.0), low_share(2.0)
    assert white == pytest.approx(4 / 32, rel=0.1)  # flat spectrum
    assert red > pink > white
    assert red > 5 * white


def test_colored_gaussian_warm_start_shifts_the_mean_and_resets_the_spread():
    g = ColoredGaussian(4, 2, np.array([1.0, 1.0]), np.array([0.5, 0.5]))
    g.mean = np.arange(8, dtype=float).reshape(4, 2)
    g.std = np.full((4, 2), 0.01)
    g.warm_start()
    np.testing.assert_array_equal(g.mean, [[2, 3], [4, 5], [6, 7], [0, 0]])
    np.testing.assert_array_equal(g.std, np.full((4, 2), 0.5))


# ------------------------------------------------------------------ configuration


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"population": 0}, r"^population: expected a value in \[2, inf\], got 0"),
        ({"population": 4, "elites": 5}, r"^elites: expected <= population \(4\), got 5"),
        ({"elites": 0}, r"^elites: expected a value in \[1, inf\], got 0"),
        ({"iterations": 0}, r"^iterations: "),
        ({"population_decay": 0.5}, r"^population_decay: "),
        ({"keep_elites": 1.5}, r"^keep_elites: "),
        ({"momentum": 1.0}, r"^momentum: expected a value in \[0\.0, 1\.0\), got 1\.0"),
    ],
)
def test_icem_config_bad_values_raise_naming_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ICEMConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        ({"horizon": 0}, ConfigError, r"^horizon: expected a value in \[1, inf\], got 0"),
        ({"dt": 0.0}, ConfigError, r"^dt: expected a value in \(0\.0, inf\]"),
        ({"segments": 9, "horizon": 8}, ConfigError,
         r"^segments: expected a value in \[1, 8\], got 9"),
        ({"beta_floor": 0.6}, ConfigError,
         r"^beta_floor: expected a value in \[0\.0, 0\.5\], got 0\.6"),
        ({"beta_floor": -0.1}, ConfigError, r"^beta_floor: "),
        ({"alpha_scale": 0.0}, ConfigError, r"^alpha_scale: "),
        ({"execute": "worst"}, UnknownNameError,
         r"^execute: unknown value 'worst'; expected one of best, mean"),
    ],
)
def test_hipbi_config_bad_values_raise_naming_the_field(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        HiPBIConfig(**kwargs)


@pytest.mark.parametrize("kwargs", [{"horizon": 0}, {"horizon": -3}])
def test_icem_mpc_config_bad_horizon_raises_naming_it(kwargs):
    with pytest.raises(ConfigError, match=r"^horizon: expected a value in \[1, inf\]"):
        ICEMMPCConfig(**kwargs)


@pytest.mark.parametrize("floor", [0.2, 0.25, 0.4])
def test_beta_floor_times_experts_at_least_one_raises_naming_beta_floor(floor):
    with pytest.raises(ConfigError, match=rf"^beta_floor: expected < 1/E = 0\.2 for 5 experts, "
                       rf"got {floor}"):
        _hipbi(beta_floor=floor)
    _hipbi(beta_floor=0.19)  # just below 1/E is fine


def test_hipbi_alpha0_of_the_wrong_length_raises_naming_alpha0():
    with pytest.raises(ConfigError, match=r"^alpha0: expected 5 values \(one per expert\)"):
        _hipbi(alpha0=(1.0, 1.0, 1.0))


# ------------------------------------------------------------------ RMPflow


def test_rmpflow_uses_its_fixed_weights():
    policy, _, ctx = _system()
    w = np.array([1.0, 2.0, 0.5, 0.3, 0.7])
    r = RMPflow(policy, w)
    q, qd = np.array([[3.0, 1.0]]), np.array([[0.2, -0.1]])
    np.testing.assert_array_equal(r.action(q, qd, ctx), policy.action(q, qd, ctx, w))
    np.testing.assert_array_equal(RMPflow(policy).weights, np.ones(E))


@pytest.mark.parametrize("weights", [np.ones(4), np.ones(6), np.ones((2, 5))],
                         ids=["short", "long", "2d"])
def test_rmpflow_with_weights_of_the_wrong_length_raises(weights):
    policy, _, _ = _system()
    with pytest.raises(ShapeError, match=r"expected shape \(5,\)"):
        RMPflow(policy, weights)


def test_rmpflow_with_negative_or_nan_weights_raises():
    policy, _, _ = _system()
    with pytest.raises(ShapeError, match=r">= 0"):
        RMPflow(policy, [1.0, -1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"expected finite values"):
        RMPflow(policy, [1.0, np.nan, 1.0, 1.0, 1.0])


def test_rmpflow_wrong_weights_message_names_weights():
    policy, _, _ = _system()
    with pytest.raises(ShapeError, match=r"^weights: "):
        RMPflow(policy, np.ones(4))


def _pair_trajectory(gap: float):
    """One rollout of 3 steps: two spheres of radius 0.05 m,, ``gap`` apart at step 1
    (0.3 m elsewhere), no obstacles; point 0 sits on the goal."""
    from hipbi_ros.core.rollout import Trajectory

    ctx = Context(goal=np.zeros(3))
    fc = forecast(ctx, 3, 0.1)
    points = np.zeros((1, 3, 3, 3))
    points[0, :, 2, 0] = 0.1 + 0.3  # sphere 2 is 0.3 m clear of sphere 1 (at the origin)
    points[0, 1, 2, 0] = 0.1 + gap
    radii = np.array([0.0, 0.05, 0.05])
    return Trajectory(points, np.zeros((1, 3, 7)), np.zeros((1, 3, 7)), radii,
                      fc.end_contexts, np.zeros((1, 3)), fc)


def test_pair_clearance_is_the_self_collision_experts_clearance():
    from hipbi_ros.core.rollout import pair_clearance

    traj = _pair_trajectory(-0.02)
    np.testing.assert_allclose(pair_clearance(traj.points, traj.radii, ((1, 2),)),
                               [[0.3, -0.02, 0.3]], atol=1e-12)
    assert np.all(pair_clearance(traj.points, traj.radii, ()) == np.inf)


def test_overlapping_self_collision_spheres_count_as_a_collision_step():
    cost = TaskCost(goal_weight=0.0, terminal_weight=0.0, collision_weight=3.0,
                    pairs=((1, 2),), self_margin=0.01)
    assert cost(_pair_trajectory(-0.02))[0] == pytest.approx(1.0)  # one step of three
    assert cost(_pair_trajectory(0.005))[0] == pytest.approx(1.0)  # inside self_margin
    assert cost(_pair_trajectory(0.02))[0] == 0.0
    # Without pairs the same overlap is free: the planar cost has no self-collision term.
    assert dataclasses.replace(cost, pairs=None)(_pair_trajectory(-0.02))[0] == 0.0


def test_task_cost_rejects_pairs_that_are_not_index_pairs():
    with pytest.raises(ShapeError, match="pairs"):
        TaskCost(pairs=((1, 2, 3),))
    with pytest.raises(ShapeError, match="pairs"):
        TaskCost(pairs=((0.5, 1.0),))
    with pytest.raises(ConfigError, match="self_margin"):
        TaskCost(self_margin=float("nan"))
    assert TaskCost(pairs=[[1, 2]]).pairs == ((1, 2),)


def test_planar_task_cost_is_unchanged_by_the_self_collision_term():
    """Seeded point-mass rollouts cost what they cost before the self-collision term (the
    values of the cost without ``pairs``, recorded from that code)."""
    _, traj = _random_planar_rollout(11, 16, 6)
    cost = TaskCost(goal_weight=0.5, terminal_weight=2.0, collision_weight=100.0, margin=0.3)
    assert cost.pairs is None
    before = [93.21135470059042, 35.42501541966875, 33.61527026668634, 26.43829830416177,
              66.57616761358099, 63.170403811763066, 25.474813606154594, 58.12533142290343,
              96.0901336047776, 21.662545743640884, 32.23442565350767, 35.47642295618153,
              49.329939962410805, 39.72236768442364, 9.951646195027594, 43.721305866904736]
    np.testing.assert_allclose(cost(traj), before, rtol=1e-14, atol=0.0)


def test_task_cost_rejects_a_negative_or_nan_margin_growth():
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match=r"^margin_growth: expected a value in \[0.0, inf\]"):
            TaskCost(margin_growth=bad)
    for bad in (-0.01, float("nan"), -float("inf")):
        with pytest.raises(ConfigError, match=r"^margin_growth_cap: expected a value in"):
            TaskCost(margin_growth=1.0, margin_growth_cap=bad)
    assert TaskCost().margin_growth == 0.0 and TaskCost().margin_growth_cap == float("inf")
    TaskCost(margin_growth=2.0, margin_growth_cap=0.0)  # a zero cap is the plain margin


def test_zero_margin_growth_is_the_paper_cost():
    """The default, and a cap without growth, cost what the cost without the growth did (the
    recorded values of test_planar_task_cost_is_unchanged_by_the_self_collision_term); a
    growth in a world at rest changes nothing either."""
    ctx, traj = _random_planar_rollout(11, 16, 6)
    before = [93.21135470059042, 35.42501541966875, 33.61527026668634, 26.43829830416177,
              66.57616761358099, 63.170403811763066, 25.474813606154594, 58.12533142290343,
              96.0901336047776, 21.662545743640884, 32.23442565350767, 35.47642295618153,
              49.329939962410805, 39.72236768442364, 9.951646195027594, 43.721305866904736]
    kw = dict(goal_weight=0.5, terminal_weight=2.0, collision_weight=100.0, margin=0.3)
    for extra in ({}, {"margin_growth": 0.0, "margin_growth_cap": 0.5}):
        np.testing.assert_array_equal(TaskCost(**kw, **extra)(traj), before)
    rest = Context(goal=ctx.goal, spheres=dataclasses.replace(
        ctx.spheres, velocities=np.zeros_like(ctx.spheres.velocities)), boxes=dataclasses.replace(
        ctx.boxes, velocities=np.zeros_like(ctx.boxes.velocities)))
    still = traj._replace(forecast=forecast(rest, 6, 1.0))
    np.testing.assert_array_equal(TaskCost(**kw, margin_growth=3.0)(still), TaskCost(**kw)(still))


def _passing_trajectory(moving: str, velocity: float):
    """A bare point resting at the origin for 5 steps of 1 s; a circle (``moving="sphere"``,
    radius 1 at x = 1.45) or a box (half extents 1 at x = 1.45) moving along x at
    ``velocity``, so its clearance is 0.45 + velocity * t at t = 1..5. A circle at rest
    0.3 away below the point never comes within the margin 0.2."""
    from hipbi_ros.core.rollout import Trajectory

    still = Spheres(np.array([[0.0, -1.3]]), np.array([1.0]), np.zeros((1, 2)))
    if moving == "sphere":
        ctx = Context(goal=np.zeros(2), spheres=Spheres(
            np.array([[0.0, -1.3], [1.45, 0.0]]), np.array([1.0, 1.0]),
            np.array([[0.0, 0.0], [velocity, 0.0]])))
    else:
        ctx = Context(goal=np.zeros(2), spheres=still, boxes=Boxes(
            np.array([[1.45, 0.0]]), np.ones((1, 2)), np.array([[velocity, 0.0]])))
    fc = forecast(ctx, 5, 1.0)
    return Trajectory(np.zeros((1, 5, 1, 2)), np.zeros((1, 5, 2)), np.zeros((1, 5, 2)),
                      np.zeros(1), fc.end_contexts, np.zeros((1, 5)), fc)


@pytest.mark.parametrize("moving", ["sphere", "box"])
def test_a_moving_obstacles_band_grows_with_look_ahead_time(moving):
    """An obstacle receding at 0.1 /s: clearance 0.55, 0.65, 0.75, 0.85, 0.95 against the
    margin 0.2 and the band g = min(growth * 0.1 * t, cap). Growth 2: g = 0.2, 0.4, 0.6, 0.8,
    1.0 (margin + g = 0.4, 0.6, 0.8, 1.0, 1.2), so t = 3, 4, 5 count (0.8 - 0.75) / 0.6,
    (1.0 - 0.85) / 0.8, (1.2 - 0.95) / 1.0; the cap 0.58 leaves (0.78 - 0.75) / 0.58 at t = 3;
    the cap 0.5 (margin + g <= 0.7) and growth 1 (margin + g = 0.2 + 0.1 t) nothing."""
    traj = _passing_trajectory(moving, 0.1)
    cost = TaskCost(goal_weight=0.0, terminal_weight=0.0, collision_weight=5.0, margin=0.2)
    np.testing.assert_allclose(trajectory_clearance(traj.points, traj.radii, traj.forecast),
                               [[0.3, 0.3, 0.3, 0.3, 0.3]], atol=1e-12)  # the circle at rest
    assert cost(traj)[0] == 0.0
    cases = [(2.0, float("inf"), [0, 0, 0.05 / 0.6, 0.15 / 0.8, 0.25 / 1.0]),
             (2.0, 0.58, [0, 0, 0.03 / 0.58, 0, 0]),
             (2.0, 0.5, [0, 0, 0, 0, 0]), (1.0, float("inf"), [0, 0, 0, 0, 0])]
    for growth, cap, share in cases:
        grown = dataclasses.replace(cost, margin_growth=growth, margin_growth_cap=cap)
        sph, box = grown.bands(traj.forecast)
        np.testing.assert_allclose((sph if moving == "sphere" else box)[:, -1],
                                   np.minimum(growth * 0.1 * np.arange(1, 6), cap))
        np.testing.assert_array_equal(sph[:, 0], 0.0)  # the circle at rest has no band
        np.testing.assert_allclose(grown.obstacle_collisions(traj)[0], share, atol=1e-12)
        assert grown(traj)[0] == pytest.approx(5.0 * sum(share) / 5, abs=1e-12)


def test_a_step_within_the_margin_counts_fully_whatever_the_band():
    """An obstacle approaching at 0.1 /s: clearance 0.35, 0.25, 0.15, 0.05, -0.05. Steps 3-5
    are within the margin 0.2: whole collision steps, with or without growth; with growth 2
    steps 1 and 2 count (0.4 - 0.35) / 0.2 and (0.6 - 0.25) / 0.4 of one."""
    traj = _passing_trajectory("sphere", -0.1)
    cost = TaskCost(goal_weight=0.0, terminal_weight=0.0, collision_weight=5.0, margin=0.2)
    np.testing.assert_array_equal(cost.obstacle_collisions(traj)[0], [0, 0, 1, 1, 1])
    assert cost(traj)[0] == pytest.approx(3.0)
    grown = dataclasses.replace(cost, margin_growth=2.0)
    np.testing.assert_allclose(grown.obstacle_collisions(traj)[0],
                               [0.05 / 0.2, 0.35 / 0.4, 1, 1, 1], atol=1e-12)
    assert grown(traj)[0] == pytest.approx(3.0 + 0.25 + 0.875)


def test_grown_margins_count_each_obstacle_against_its_own_band():
    """On seeded planar rollouts (3 moving circles, 2 moving boxes) a step's share of a
    collision is the largest over the obstacles, each alone against its own band (the exact
    geometry); more steps count than with the plain margin."""
    H = 6
    ctx, traj = _random_planar_rollout(4, 64, H)
    margin, growth, cap = 0.3, 1.5, 0.8
    share = TaskCost(margin=margin, margin_growth=growth, margin_growth_cap=cap
                     ).obstacle_collisions(traj)
    speeds = [np.linalg.norm(ctx.spheres.velocities, axis=-1),
              np.linalg.norm(ctx.boxes.velocities, axis=-1)]
    ref = np.zeros_like(share)
    for k in range(H):
        t = k + 1.0
        world = ctx.predict(t)
        for kind, speed in zip(("spheres", "boxes"), speeds):
            group = getattr(world, kind)
            for i, v in enumerate(speed):
                one = dataclasses.replace(group, **{f: getattr(group, f)[i:i + 1] for f in (
                    ("centers", "radii", "velocities") if kind == "spheres"
                    else ("centers", "half_extents", "velocities"))})
                clear = min_clearance(traj.points[:, k], traj.radii,
                                      Context(goal=world.goal, **{kind: one}))
                g = min(growth * v * t, cap)
                ref[:, k] = np.maximum(ref[:, k], np.clip((margin + g - clear) / g, 0.0, 1.0))
    np.testing.assert_allclose(share, ref, rtol=1e-12, atol=1e-12)
    plain = TaskCost(margin=margin).obstacle_collisions(traj)
    assert np.all(share[plain] == 1.0)
    assert np.sum(share > 0) > plain.sum() and np.any((share > 0) & (share < 1))
