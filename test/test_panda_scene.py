"""PyBullet Panda scene and the manipulation episode runner (short, seeded)."""

import numpy as np
import pytest

from hipbi_ros.bench.panda import (
    EXPERT_NAMES,
    PandaEpisodeConfig,
    render_episode_strip,
    run_panda_episode,
)
from hipbi_ros.core.exceptions import (
    ConfigError,
    NonFiniteError,
    ShapeError,
    UnknownNameError,
)
from hipbi_ros.core.models.panda import DQ_MAX, Q_HOME, Q_MAX
from hipbi_ros.core.planners.hipbi import HiPBIConfig
from hipbi_ros.core.planners.icem import ICEMConfig
from sim_bridge.panda_scene import PandaScene, PandaSceneConfig


@pytest.fixture(scope="module")
def scene():
    s = PandaScene()
    yield s
    s.close()


def test_reset_is_seeded(scene):
    scene.reset(4, "static", 5)
    a = (scene.intermediate_box, scene.goal_box, scene.sphere_centers.copy())
    scene.reset(5, "static", 5)
    b = (scene.intermediate_box, scene.goal_box, scene.sphere_centers.copy())
    scene.reset(4, "static", 5)
    assert (scene.intermediate_box, scene.goal_box) == a[:2]
    np.testing.assert_array_equal(scene.sphere_centers, a[2])
    assert not np.array_equal(a[2], b[2])
    for seed in range(12):
        scene.reset(seed, "dynamic", 3)
        assert scene.intermediate_box != scene.goal_box
        assert not scene.collided  # the start pose is clear of everything


def test_static_spheres_rest_between_the_boxes(scene):
    scene.reset(2, "static", 5)
    assert scene.sphere_centers.shape == (5, 3)
    np.testing.assert_array_equal(scene.sphere_vel, 0.0)
    before = scene.sphere_centers.copy()
    scene.step(np.zeros(7))
    np.testing.assert_array_equal(scene.sphere_centers, before)
    scene.reset(2, "static", 0)
    assert scene.context().spheres.centers.shape == (0, 3)


def _bearing(p):
    return np.arctan2(p[..., 1], p[..., 0])


def test_spheres_lie_on_the_arms_way_between_the_targets(scene):
    c = scene.config
    kinds = set()
    for seed in range(16):
        scene.reset(seed, "static", 5)
        t0, t1 = scene.targets[scene.intermediate_box], scene.final_target
        p = scene.sphere_centers
        assert np.all((p[:, 2] >= c.path_height[0]) & (p[:, 2] <= c.path_height[1]))
        turn = np.angle(np.exp(1j * (_bearing(t1) - _bearing(t0))))
        if abs(turn) < 2.0:  # neighbouring boxes: on the arc around the base
            kinds.add("arc")
            rho = np.linalg.norm(p[:, :2], axis=1)
            assert np.all(np.abs(rho - c.arc_radius) <= c.lateral + 1e-9)
            f = np.angle(np.exp(1j * (_bearing(p) - _bearing(t0)))) / turn
            assert np.all((f >= c.path_fraction[0] - 1e-9) & (f <= c.path_fraction[1] + 1e-9))
        else:  # opposite boxes: on the straight segment, past the base column
            kinds.add("segment")
            u = (t1 - t0)[:2]
            d = p[:, :2] - t0[:2]
            f = d @ u / (u @ u)
            off = np.abs(u[0] * d[:, 1] - u[1] * d[:, 0]) / np.linalg.norm(u)
            assert np.all((f >= c.path_fraction[0] - 1e-9) & (f <= c.path_fraction[1] + 1e-9))
            assert np.all(off <= c.lateral + 1e-9)
        gap = np.linalg.norm(p[:, :2], axis=1) - scene.sphere_radii
        assert np.all(gap >= c.axis_clearance)
    assert kinds == {"arc", "segment"}


def _arc_fractions(s):
    t0, t1 = s.targets[s.intermediate_box], s.final_target
    turn = np.angle(np.exp(1j * (_bearing(t1) - _bearing(t0))))
    if abs(turn) > 2.0:
        return None  # opposite boxes
    return np.angle(np.exp(1j * (_bearing(s.sphere_centers) - _bearing(t0)))) / turn


def test_cluster_crowds_the_spheres_into_a_wall():
    spreads = {}
    for cluster in (0.0, 0.08):
        with PandaScene(PandaSceneConfig(cluster=cluster)) as s:
            out = []
            for seed in range(16):
                s.reset(seed, "static", 3)
                f = _arc_fractions(s)
                if f is not None:
                    out.append(np.ptp(f))
            spreads[cluster] = np.array(out)
    assert np.median(spreads[0.08]) <= 2 * 0.08 + 1e-9
    assert np.mean(spreads[0.08]) < np.mean(spreads[0.0])


def test_spheres_never_cover_a_target(scene):
    c = scene.config
    for setting in ("static", "dynamic"):
        for seed in range(12):
            scene.reset(seed, setting, 5)
            anchor = scene.sphere_centers - scene._off[:, None] * scene._axis
            sweep = anchor[:, None] + np.linspace(-1, 1, 9)[None, :, None] * (
                scene._amp[:, None, None] * scene._axis[:, None])
            for t in (scene.targets[scene.intermediate_box], scene.final_target):
                gap = np.linalg.norm(sweep - t, axis=-1) - scene.sphere_radii[:, None]
                assert np.all(gap >= c.target_clearance)


def test_segment_way_keeps_the_spheres_along_the_straight_line():
    cfg = PandaSceneConfig(path="segment", path_height=(0.22, 0.5), axis_clearance=0.25)
    with PandaScene(cfg) as s:
        s.reset(2, "static", 5)
        t0, t1 = s.targets[s.intermediate_box], s.final_target
        u = t1 - t0
        f = (s.sphere_centers - t0) @ u / (u @ u)
        assert np.all((f > 0.1) & (f < 0.9))
        again = s.sphere_centers.copy()
        s.reset(2, "static", 5)
        np.testing.assert_array_equal(s.sphere_centers, again)


def test_scene_config_is_validated():
    with pytest.raises(UnknownNameError, match="path: unknown value 'arc'"):
        PandaSceneConfig(path="arc")
    with pytest.raises(ConfigError, match=r"arc_radius: expected a value in \[0.2, 0.85\]"):
        PandaSceneConfig(arc_radius=1.0)
    with pytest.raises(ConfigError, match="lateral"):
        PandaSceneConfig(lateral=-0.1)
    with pytest.raises(ConfigError, match=r"cluster: expected a value in \[0.0, 1.0\]"):
        PandaSceneConfig(cluster=2.0)
    with pytest.raises(ConfigError, match="path_fraction"):
        PandaSceneConfig(path_fraction=(0.2, 1.5))
    with pytest.raises(ConfigError, match="path_height"):
        PandaSceneConfig(path_height=(0.4, 0.3))


def test_dynamic_spheres_move_at_constant_velocity_and_bounce(scene):
    scene.reset(3, "dynamic", 4)
    anchor = scene.sphere_centers - scene._off[:, None] * scene._axis
    v0 = scene.sphere_vel.copy()
    assert np.all(np.linalg.norm(v0, axis=1) > 0)
    p0 = scene.sphere_centers.copy()
    scene.step(np.zeros(7))
    moved = scene.sphere_centers - p0
    straight = np.all(np.sign(scene.sphere_vel) == np.sign(v0), axis=1)
    np.testing.assert_allclose(moved[straight], scene.dt * v0[straight], atol=1e-12)
    flipped = False
    for _ in range(400):
        scene.step(np.zeros(7))
        off = np.linalg.norm(scene.sphere_centers - anchor, axis=1)
        assert np.all(off <= scene.config.travel + 1e-9)  # stays in its stretch of the path
        flipped |= bool(np.any(np.sum(scene.sphere_vel * v0, axis=1) < 0))
    assert flipped


def test_context_describes_the_scene(scene):
    scene.reset(1, "dynamic", 2)
    ctx = scene.context()
    np.testing.assert_array_equal(ctx.goal, scene.targets[scene.intermediate_box])
    assert ctx.boxes.centers.shape == (4, 3) and ctx.floor_height == 0.0
    assert ctx.spheres.velocities.shape == (2, 3)
    assert scene.phase == "intermediate"


def test_collisions_come_from_pybullet_contacts(scene):
    scene.reset(0, "static", 1)
    assert scene.contacts_now() == []
    # A sphere moved onto the end effector is a contact with that sphere.
    scene.show(scene.state()[0], scene.ee_position()[None])
    hits = scene.contacts_now()
    assert hits and all(c.other == "sphere0" for c in hits) and hits[0].distance <= 0.0
    # Self-collision: fold the hand back onto the base (non-neighbouring links).
    rng = np.random.default_rng(0)
    found = None
    for _ in range(400):
        q = rng.uniform(scene.model.q_min, scene.model.q_max)
        scene.show(q, scene.sphere_centers + 5.0)
        self_hits = [c for c in scene.contacts_now() if c.other.startswith("panda_")]
        if self_hits:
            found = self_hits[0]
            break
    assert found is not None and found.link != found.other


def test_step_integrates_within_the_official_limits(scene):
    scene.reset(0, "static", 0)
    for _ in range(50):
        scene.step(np.full(7, 1e3))
    q, qd = scene.state()
    assert np.all(np.abs(qd) <= DQ_MAX + 1e-12)
    assert np.all(q <= Q_MAX + 1e-12)
    assert scene.steps == 50 and scene.t == pytest.approx(0.5)


def test_bad_inputs_raise_named_errors(scene):
    with pytest.raises(UnknownNameError, match="setting: unknown value 'moving'"):
        scene.reset(0, "moving", 1)
    with pytest.raises(ConfigError, match=r"n_obstacles: expected a value in \[1, 5\], got 0"):
        scene.reset(0, "dynamic", 0)
    with pytest.raises(ConfigError, match="n_obstacles"):
        scene.reset(0, "static", 6)
    scene.reset(0, "static", 0)
    with pytest.raises(ShapeError, match=r"acc: expected shape \(7,\), got \(3,\)"):
        scene.step(np.zeros(3))
    with pytest.raises(NonFiniteError, match="acc"):
        scene.step(np.full(7, np.nan))
    with pytest.raises(ConfigError, match="control_hz"):
        PandaSceneConfig(control_hz=0.0)


def test_render_is_an_rgb_image(scene):
    scene.reset(0, "static", 3)
    img = scene.render(64, 48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 5
    uv = scene.project(scene.ee_position()[None], 64, 48)
    assert np.all((uv >= 0) & (uv <= [64, 48]))


def test_rmpflow_episode_runs_end_to_end_and_is_repeatable(scene):
    cfg = PandaEpisodeConfig()
    res = run_panda_episode("rmpflow", "static", 0, 1, cfg, scene=scene)
    again = run_panda_episode("rmpflow", "static", 0, 1, cfg)  # a fresh scene
    assert res["success"] and res["safe"] and res["reached_intermediate"]
    assert res["l2d"] < scene.config.goal_tolerance
    assert 0 < res["intermediate_ts"] < res["ts"] <= 600
    assert len(res["min_joint_margin"]) == 7 and res["worst_joint_margin"] > 0
    assert 0 < res["max_speed_ratio"] <= 1.0
    assert list(res["mean_beta"]) == list(EXPERT_NAMES)
    for key in ("success", "safe", "l2d", "ts", "collisions", "min_joint_margin"):
        assert res[key] == again[key]


def test_hipbi_episode_plans_asynchronously_and_is_repeatable(scene):
    hip = HiPBIConfig(horizon=4, dt=0.1, substeps=1,
                      icem=ICEMConfig(population=6, elites=2, iterations=1))
    cfg = PandaEpisodeConfig(scene=PandaSceneConfig(max_time=0.35), hipbi=hip)
    with pytest.raises(ConfigError, match="scene: its configuration differs"):
        run_panda_episode("hipbi", "dynamic", 2, 3, cfg, scene=scene)
    res = run_panda_episode("hipbi", "dynamic", 2, 3, cfg)
    again = run_panda_episode("hipbi", "dynamic", 2, 3, cfg)
    assert res["plans"] == 4 and res["latency_steps"] == 10  # 10 Hz plans, used 0.1 s later
    assert res["ts"] == 35 and not res["success"]
    assert sum(res["mean_beta"].values()) == pytest.approx(1.0)
    assert res["mean_beta"] != {k: 1 / 8 for k in EXPERT_NAMES}  # the plans were applied
    assert res["l2d"] == again["l2d"] and res["mean_beta"] == again["mean_beta"]


def test_strip_is_written_as_png(tmp_path):
    cfg = PandaEpisodeConfig(scene=PandaSceneConfig(max_time=0.2))
    out = tmp_path / "strip.png"
    res = render_episode_strip("rmpflow", "static", 2, 0, str(out), frames=2, config=cfg,
                             size=(64, 48))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert res["ts"] == 20


def test_unknown_method_and_expert_are_rejected(scene):
    with pytest.raises(UnknownNameError, match="method: unknown value 'icem'"):
        run_panda_episode("icem", "static", 0, 0, scene=scene)
    with pytest.raises(ConfigError, match=r"experts: unknown expert\(s\) \['gaol'\]"):
        PandaEpisodeConfig(experts={"gaol": {"gain": 1.0}})
    q_home = Q_HOME  # the scene starts at the ready pose
    scene.reset(0, "static", 0)
    np.testing.assert_array_equal(scene.state()[0], q_home)
