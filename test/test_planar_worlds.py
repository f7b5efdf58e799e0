"""Planar worlds: exact geometry, collision and goal tests, obstacle motion, seeded episodes."""

from __future__ import annotations

import numpy as np
import pytest

from hipbi_ros.bench.episode import run_episode
from hipbi_ros.core.geometry import box_sdf, min_clearance, sphere_sdf
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.types import Boxes, Context, Spheres
from hipbi_ros.scenario import build, build_world, scenario_params
from sim_bridge.planar import BoxWorld, BoxWorldConfig, MazeWorld, MazeWorldConfig

# ------------------------------------------------------------------ geometry


def test_sphere_sdf_at_hand_computed_points():
    centers = np.array([[0.0, 0.0], [10.0, 0.0]])
    radii = np.array([1.0, 2.0])
    p = np.array([[3.0, 4.0], [0.5, 0.0], [0.0, 0.0], [10.0, 3.0]])
    expected = np.array([[4.0, np.hypot(7, 4) - 2], [-0.5, 7.5], [-1.0, 8.0],
                         [np.hypot(10, 3) - 1, 1.0]])
    np.testing.assert_allclose(sphere_sdf(p, centers, radii), expected, rtol=1e-12)


@pytest.mark.parametrize(
    "p,sdf,normal",
    [
        ((5.0, 0.0), 3.0, (1.0, 0.0)),  # face
        ((0.0, -4.0), 3.0, (0.0, -1.0)),  # face
        ((5.0, 5.0), 5.0, (0.6, 0.8)),  # corner (2, 1): (3, 4) away
        ((-5.0, -5.0), 5.0, (-0.6, -0.8)),
        ((0.5, 0.2), -0.8, (0.0, 1.0)),  # inside, nearest face y = +1
        ((-1.9, 0.0), -0.1, (-1.0, 0.0)),  # inside, nearest face x = -2
        ((2.0, 0.0), 0.0, (1.0, 0.0)),  # on the surface
        ((0.0, 0.0), -1.0, None),  # centre: distance to the nearest face
    ],
)
def test_box_sdf_at_hand_computed_points(p, sdf, normal):
    c, h = np.array([[0.0, 0.0]]), np.array([[2.0, 1.0]])
    d, n = box_sdf(np.array([p]), c, h)
    assert d.shape == (1, 1) and n.shape == (1, 1, 2)
    assert d[0, 0] == pytest.approx(sdf, abs=1e-12)
    if normal is not None:
        np.testing.assert_allclose(n[0, 0], normal, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n[0, 0]), 1.0, rtol=1e-12)


def test_min_clearance_subtracts_radii_and_takes_the_worst_obstacle():
    ctx = Context(
        goal=np.zeros(2),
        spheres=Spheres(np.array([[10.0, 0.0]]), np.array([2.0]), np.zeros((1, 2))),
        boxes=Boxes(np.array([[0.0, 10.0]]), np.array([[1.0, 1.0]]), np.zeros((1, 2))),
    )
    pts = np.array([[[0.0, 0.0]], [[7.0, 0.0]], [[0.0, 9.5]]])  # (K=3, P=1, 2)
    np.testing.assert_allclose(min_clearance(pts, np.array([0.5]), ctx), [7.5, 0.5, -1.0])
    assert min_clearance(pts, np.array([0.5]), Context(goal=np.zeros(2)))[0] == np.inf


# ------------------------------------------------------------------ box world


def _static_box(wall=20.0, v_max=40.0):
    world = BoxWorld(BoxWorldConfig(speed=0.0, wall=wall), PointMass(a_max=6.0, v_max=v_max,
                                                                      radius=5.0))
    world.reset(0)
    return world


def _place(world, q, qd=(0.0, 0.0)):
    world.q = np.array([q], float)
    world.qd = np.array([qd], float)


def test_particle_overlapping_a_wall_is_collided():
    world = _static_box()
    cx, cy = world.center
    left_inner = cx - 160.0 + 20.0  # the left wall spans [cx - 160, cx - 140]
    _place(world, (left_inner - 10.0, cy))  # inside the wall
    world.step(np.zeros(2))
    assert world.collided and world.collisions == 1
    assert world.clearance() < 0


@pytest.mark.parametrize("gap,collided", [(-1.0, True), (1.0, False), (30.0, False)])
def test_particle_disc_radius_counts_in_the_collision(gap, collided):
    world = _static_box()
    cx, cy = world.center
    _place(world, (cx - 140.0 + 5.0 + gap, cy))  # disc edge `gap` px right of the left wall
    world.step(np.zeros(2))
    assert world.collided is collided
    assert world.clearance() == pytest.approx(gap)


def test_fast_particle_crossing_a_thin_wall_between_two_ticks_is_detected():
    world = _static_box(wall=2.0)  # left wall spans [cx - 160, cx - 158]
    cx, cy = world.center
    wall_left = cx - 160.0
    _place(world, (wall_left - 20.0, cy), (30.0, 0.0))
    assert world.clearance() > 0
    world.step(np.zeros(2))
    assert world.q[0, 0] == pytest.approx(wall_left + 10.0)  # jumped 30 px across the wall
    assert world.clearance() > 0  # both ends of the tick are clear ...
    assert world.collided  # ... but the swept test saw the crossing


@pytest.mark.parametrize(
    "wall,speed,particle_v,x_rel",
    [
        (2.0, 20.0, 0.0, -150.0),  # thin wall sweeps over a resting particle
        (20.0, 30.0, -1.0, -134.5),  # paper's box at the ablation's top speed, creeping particle
    ],
    ids=["thin-wall-resting", "box-config-speed-30"],
)
def test_fast_obstacle_sweeping_over_a_particle_is_detected(wall, speed, particle_v, x_rel):
    world = BoxWorld(BoxWorldConfig(speed=speed, wall=wall, travel=100.0),
                     PointMass(a_max=6.0, v_max=10.0, radius=5.0))
    world.reset(0)
    world.vx = speed  # box moving right: its left wall moves towards the particle inside
    cx, cy = world.center
    _place(world, (cx + x_rel, cy), (particle_v, 0.0))
    assert world.clearance() > 0
    world.step(np.zeros(2))
    assert world.clearance() > 0  # the wall is now on the other side of the particle
    assert world.q[0, 0] < world.center[0] - 160.0  # the particle is outside the box
    assert world.collided


def test_box_reversing_at_the_end_of_its_travel_does_not_collide_with_a_clear_particle():
    world = BoxWorld(BoxWorldConfig(speed=30.0, travel=100.0),
                     PointMass(a_max=6.0, v_max=10.0, radius=5.0))
    world.reset(0)
    x0 = world.config.center[0]
    world.center = np.array([x0 + 90.0, world.center[1]])  # 10 px before the right end
    world.vx = 30.0
    right_face = world.center[0] + 160.0
    _place(world, (right_face + 20.0, world.center[1]))  # 15 px clear of the right wall
    world.step(np.zeros(2))
    assert world.center[0] == pytest.approx(x0 + 100.0) and world.vx < 0  # clipped, reversed
    assert world.clearance() == pytest.approx(5.0)  # the box stopped 5 px short of the disc
    assert not world.collided  # it never touched the particle


def test_goal_is_reached_within_tolerance_only():
    world = _static_box()
    cx, cy = world.center
    _place(world, (cx + 20.0, cy))
    world.step(np.zeros(2))
    assert not world.reached and not world.done
    assert world.goal_distance() == pytest.approx(20.0)
    _place(world, (cx + 10.0, cy + 5.0))
    world.step(np.zeros(2))
    assert world.reached and world.done
    assert world.goal_distance() < world.goal_tolerance


def test_box_reverses_at_the_ends_of_its_travel():
    cfg = BoxWorldConfig(speed=30.0, travel=100.0)
    world = BoxWorld(cfg, PointMass(radius=5.0))
    world.reset(1)
    x0 = cfg.center[0]
    xs, vs = [world.center[0]], [world.vx]
    for _ in range(40):
        world.step(np.zeros(2))
        xs.append(world.center[0])
        vs.append(world.vx)
        ctx = world.context()
        np.testing.assert_allclose(ctx.boxes.velocities[:, 0], world.vx)
        np.testing.assert_allclose(ctx.goal, world.center)
    xs, vs = np.array(xs), np.array(vs)
    assert np.all(xs >= x0 - cfg.travel - 1e-9) and np.all(xs <= x0 + cfg.travel + 1e-9)
    assert np.all(np.abs(vs) == cfg.speed)
    flips = np.nonzero(np.sign(vs[1:]) != np.sign(vs[:-1]))[0] + 1
    assert len(flips) >= 4
    # It turns exactly at the ends (and only there), reaching both of them.
    np.testing.assert_allclose(np.abs(xs[flips] - x0), cfg.travel)
    inner = np.abs(xs - x0) < cfg.travel - 1e-9
    assert not np.any(np.isin(np.nonzero(inner)[0], flips))
    assert np.all(np.abs(np.diff(xs)) <= cfg.speed + 1e-9)
    assert xs.min() == pytest.approx(x0 - cfg.travel)
    assert xs.max() == pytest.approx(x0 + cfg.travel)


def test_box_world_reset_is_reproducible():
    a, b = BoxWorld(), BoxWorld()
    starts = []
    for seed in range(6):
        a.reset(seed)
        b.reset(seed)
        np.testing.assert_array_equal(a.q, b.q)
        assert a.vx == b.vx
        starts.append(a.q[0].copy())
        # The start lies outside the box, left or right of it.
        assert abs(a.q[0, 0] - a.center[0]) >= a.config.start_offset[0]
        assert a.clearance() > 0
    assert len({tuple(s) for s in starts}) == 6
    assert len({np.sign(s[0] - 500.0) for s in starts}) == 2  # both sides occur


# ------------------------------------------------------------------ maze world


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_maze_start_and_goal_are_clear_of_obstacles(seed):
    cfg = MazeWorldConfig()
    world = MazeWorld(cfg, PointMass(radius=5.0))
    world.reset(seed)
    start, goal = world.q[0], world.goal
    assert np.linalg.norm(goal - start) >= cfg.min_separation
    assert world.centers.shape == (cfg.obstacles, 2)
    for p in (start, goal):
        d = np.linalg.norm(world.centers - p, axis=1) - world.radii
        assert np.all(d > cfg.clearance)
    assert np.all((world.radii >= cfg.radius[0]) & (world.radii <= cfg.radius[1]))
    speeds = np.linalg.norm(world.vel, axis=1)
    n_moving = int(round(cfg.moving_fraction * cfg.obstacles))
    assert np.count_nonzero(speeds) == n_moving
    assert np.all(speeds[speeds > 0] >= cfg.speed[0] - 1e-12)
    assert np.all(speeds <= cfg.speed[1] + 1e-12)


@pytest.mark.parametrize("seed", [0, 3])
def test_maze_obstacles_stay_within_their_region(seed):
    cfg = MazeWorldConfig(obstacles=12, moving_fraction=0.5, speed=(3.0, 6.0))
    world = MazeWorld(cfg, PointMass(radius=5.0))
    world.reset(seed)
    lo, hi = world.region
    moved = np.zeros(world.centers.shape[0], bool)
    c_start = world.centers.copy()
    bounced = False
    for _ in range(300):
        v_before = world.vel.copy()
        world.step(np.zeros(2))
        assert np.all(world.centers >= lo - 1e-9) and np.all(world.centers <= hi + 1e-9)
        bounced |= bool(np.any(np.sign(world.vel) != np.sign(v_before)))
        moved |= np.any(world.centers != c_start, axis=1)
    assert bounced
    assert np.count_nonzero(moved) == 6  # the moving half moved, the static half did not
    assert not np.any(moved[6:])
    ctx = world.context()
    np.testing.assert_array_equal(ctx.spheres.centers, world.centers)
    np.testing.assert_array_equal(ctx.spheres.velocities, world.vel)


def test_maze_reset_is_reproducible():
    a, b = MazeWorld(), MazeWorld()
    a.reset(7)
    b.reset(7)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.goal, b.goal)
    np.testing.assert_array_equal(a.centers, b.centers)
    np.testing.assert_array_equal(a.vel, b.vel)
    b.reset(8)
    assert not np.array_equal(a.centers, b.centers)
    # Resetting after an episode replays it from scratch.
    for _ in range(5):
        a.step(np.ones(2))
    a.reset(7)
    c = MazeWorld()
    c.reset(7)
    np.testing.assert_array_equal(a.centers, c.centers)
    assert a.t == 0 and not a.collided and len(a.path) == 1


# ------------------------------------------------------------------ episodes


def _box(max_steps):
    params = scenario_params("box", {"world.max_steps": max_steps})
    return build(params, lookahead=10), params


@pytest.fixture(scope="module")
def box_scenario():
    return _box(40)


# async replans at every tick (latency 1 at look-ahead 10): fewer ticks keep it quick.
@pytest.mark.parametrize("method,mode,steps", [("rmpflow", "sync", 40), ("hipbi", "sync", 40),
                                               ("hipbi", "async", 15)])
def test_same_seed_gives_the_same_episode(method, mode, steps):
    scen, params = _box(steps)
    r1 = run_episode(build_world(params), scen, method, mode, seed=3)
    r2 = run_episode(build_world(params), scen, method, mode, seed=3)
    assert r1.ts == r2.ts == steps
    assert (r1.success, r1.safe, r1.collisions, r1.plans, r1.latency) == (
        r2.success, r2.safe, r2.collisions, r2.plans, r2.latency)
    assert r1.l2d == r2.l2d
    np.testing.assert_array_equal(r1.path, r2.path)
    np.testing.assert_array_equal(r1.betas, r2.betas)
    assert r1.path.shape == (steps + 1, 2)
    if method == "hipbi":
        assert r1.plans > 0 and r1.betas.shape == (r1.betas.shape[0], 5)
        np.testing.assert_allclose(r1.betas.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(r1.betas >= scen.hipbi.beta_floor - 1e-15)


def test_another_seed_gives_another_episode(box_scenario):
    scen, params = box_scenario
    r1 = run_episode(build_world(params), scen, "rmpflow", "sync", seed=3)
    r2 = run_episode(build_world(params), scen, "rmpflow", "sync", seed=4)
    assert not np.array_equal(r1.path, r2.path)


def test_run_episode_rejects_unknown_method_and_mode(box_scenario):
    scen, params = box_scenario
    with pytest.raises(ValueError, match=r"^method: unknown value 'mppi'"):
        run_episode(build_world(params), scen, "mppi", "sync", 0)
    with pytest.raises(ValueError, match=r"^mode: unknown value 'later'"):
        run_episode(build_world(params), scen, "rmpflow", "later", 0)
