"""The compiled planar fast path against the numpy reference it ports
(``hipbi_ros.core.fast.planar``).

The box and maze scenarios as configured (``config/box.yaml``, ``config/maze.yaml``): seeded
world resets, their contexts (moving box and goal, moving circles), K = 1 and 64 states of
which most sit within reach of an obstacle and move towards it, so every expert is active.
Each expert's ``A`` and ``b``, the blended action, the ``log det`` and a full HiPBI planning
cycle must agree to 1e-9.
"""

import dataclasses

import numpy as np
import pytest

from hipbi_ros import scenario as scen
from hipbi_ros.core import fast
from hipbi_ros.core.blending import check_beta
from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.core.experts import BoxAvoidance, Curl, Damping, GoalAttractor, SphereAvoidance
from hipbi_ros.core.experts.floor import FloorAvoidance
from hipbi_ros.core.experts.velocity_limits import VelocityLimits
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.planners.hipbi import HiPBIPlanner
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.rollout import PolicyRollout, Trajectory, forecast, trajectory_clearance
from hipbi_ros.core.types import Boxes, Context, Spheres

pytestmark = pytest.mark.skipif(not fast.available(), reason="numba is not installed")

TOL = dict(rtol=1e-9, atol=1e-9)
WORLDS = ("box", "maze")
KIN_FIELDS = ("points", "point_vel", "J", "Jdot_qdot", "q", "qd", "radii")


@pytest.fixture(scope="module", params=WORLDS)
def setup(request):
    params = scen.scenario_params(request.param)
    return scen.build(params), scen.build_world(params)


def _policies(model, experts):
    return (BlendedPolicy(model, experts, fast=True), BlendedPolicy(model, experts, fast=False))


def _context(world, seed, moving=True):
    """The world's context after ``seed`` reset and a few steps (obstacles on the move)."""
    world.reset(seed)
    for _ in range(3):
        world.step(np.zeros(2))
    ctx = world.context()
    if not moving:
        return dataclasses.replace(
            ctx, goal_velocity=np.zeros(2),
            spheres=dataclasses.replace(ctx.spheres,
                                        velocities=np.zeros_like(ctx.spheres.velocities)),
            boxes=dataclasses.replace(ctx.boxes, velocities=np.zeros_like(ctx.boxes.velocities)))
    return ctx


def _states(ctx, model, K, seed):
    """K states: the first 3/4 within ``r_w`` of an obstacle surface (inside it too) heading
    for it, the rest near or at the goal, at random speeds."""
    rng = np.random.default_rng(seed)
    rho = model.radius
    if ctx.spheres.radii.shape[0]:
        m = rng.integers(0, ctx.spheres.radii.shape[0], K)
        ang = rng.uniform(0.0, 2 * np.pi, K)
        u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        r = ctx.spheres.radii[m] + rho + rng.uniform(-5.0, 70.0, K)
        q = ctx.spheres.centers[m] + r[:, None] * u
    else:  # the box world: the walls' surfaces, inside and outside
        m = rng.integers(0, ctx.boxes.centers.shape[0], K)
        c, h = ctx.boxes.centers[m], ctx.boxes.half_extents[m]
        q = c + rng.uniform(-1.0, 1.0, (K, 2)) * (h + rho + 70.0)
        u = -np.sign(q - c)
    qd = -u * rng.uniform(0.0, 10.0, (K, 1)) + rng.normal(0.0, 2.0, (K, 2))
    n_goal = K // 4
    if n_goal:
        q[-n_goal:] = ctx.goal + rng.normal(0.0, 30.0, (n_goal, 2))
        q[-1] = ctx.goal  # exactly at the goal: the soft norm at 0
    return q, qd


def _assert_pullbacks_equal(pf, pr, kin, ctx):
    a, b = pf.pullbacks_at(kin, ctx), pr.pullbacks_at(kin, ctx)
    for e, name in enumerate(pr.names):
        np.testing.assert_allclose(a.A[:, e], b.A[:, e], err_msg=f"{name} A", **TOL)
        np.testing.assert_allclose(a.b[:, e], b.b[:, e], err_msg=f"{name} b", **TOL)
    return b


def test_fast_path_serves_both_planar_scenarios(setup):
    s, _ = setup
    assert s.policy.fast_path() is not None and s.policy.fast_reason is None
    assert type(s.policy.fast_path()).__name__ == "PlanarFastPath"


def test_kinematics_equals_the_reference(setup):
    s, world = setup
    q, qd = _states(_context(world, 0), s.policy.model, 8, 0)
    ref = s.policy.model.kinematics(q, qd)
    kin = BlendedPolicy(s.policy.model, s.policy.experts, fast=True).kinematics(q, qd)
    for f in KIN_FIELDS:
        np.testing.assert_array_equal(getattr(kin, f), getattr(ref, f), err_msg=f)


@pytest.mark.parametrize("K", [1, 64])
@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("seed", [0, 7])
def test_each_expert_pullback_equals_the_reference(setup, K, moving, seed):
    s, world = setup
    model = s.policy.model
    ctx = _context(world, seed, moving)
    q, qd = _states(ctx, model, K, seed + K)
    pf, pr = _policies(model, s.policy.experts)
    ref = _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    if K == 64:  # every expert is exercised somewhere in the batch
        active = np.abs(ref.A).sum(axis=(2, 3)) > 0  # (K, E)
        assert active.any(axis=0).all(), dict(zip(pr.names, active.any(axis=0)))


@pytest.mark.parametrize("K", [1, 64])
def test_blended_action_and_logdet_equal_the_reference(setup, K):
    s, world = setup
    model = s.policy.model
    ctx = _context(world, 3)
    q, qd = _states(ctx, model, K, 5)
    pf, pr = _policies(model, s.policy.experts)
    E = pr.num_experts
    rng = np.random.default_rng(9)
    beta = check_beta(rng.dirichlet(np.ones(E), K), E, K)
    f, r = pf.step(q, qd, ctx, beta, True), pr.step(q, qd, ctx, beta, True)
    np.testing.assert_allclose(f.action, r.action, **TOL)
    np.testing.assert_allclose(f.logdet, r.logdet, **TOL)
    assert f.logdet is not None and pf.step(q, qd, ctx, beta).logdet is None
    assert r.action.any()
    for fld in KIN_FIELDS:
        np.testing.assert_array_equal(getattr(f.kinematics, fld), getattr(r.kinematics, fld))
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)
    w = np.asarray(s.rmpflow_weights, float) / np.sum(s.rmpflow_weights)  # the controller
    np.testing.assert_allclose(pf.action(q[0], qd[0], ctx, w), pr.action(q[0], qd[0], ctx, w),
                               **TOL)


def test_no_obstacles_and_an_all_zero_temperature_row(setup):
    s, world = setup
    model = s.policy.model
    ctx = Context(np.array([500.0, 400.0]), goal_velocity=np.array([1.0, -2.0]))
    q, qd = _states(_context(world, 1), model, 8, 2)
    pf, pr = _policies(model, s.policy.experts)
    _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    E = pr.num_experts
    beta = np.full((8, E), 1.0 / E)
    beta[3] = 0.0  # A = 0: the absolute ridge, a = 0
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)
    assert not pf.action(q, qd, ctx, beta)[3].any()


OVERRIDES = [
    [GoalAttractor(gain=2.0, damping=0.5, softness=0.5, w_far=2.0, w_near=9.0, sigma=10.0,
                   point=-1)],
    [Curl(sign=-1.0, gain=5.0, softness=0.1, weight=3.0, point=-1, name="c")],
    [SphereAvoidance(points=[0, -1], r_w=100.0, max_metric=50.0, gate_eps=0.2, length=5.0)],
    [SphereAvoidance(r_w=100.0, brake=2.0), BoxAvoidance(r_w=80.0, brake=1.0)],
    [SphereAvoidance(r_w=100.0, max_damping=0.5), BoxAvoidance(r_w=80.0, max_damping=0.2,
                                                               brake=1.0)],
    [BoxAvoidance(points=[0], weight=7.0, r_w=80.0, length=30.0, damping=0.5, sigma_v=0.3)],
    [Damping(v_max=np.array([10.0, 6.0]), ratio=0.5)],
    [VelocityLimits(v_max=4.0, ratio=0.3, limit_gain=5.0)],
    [SphereAvoidance(), BoxAvoidance(), Curl(name="curl_a"), Curl(sign=-1.0, name="curl_b"),
     GoalAttractor(), Damping()],
]


@pytest.mark.parametrize("experts", OVERRIDES, ids=range(len(OVERRIDES)))
def test_parameter_overrides_point_subsets_and_orders_equal_the_reference(setup, experts):
    s, world = setup
    model = s.policy.model
    ctx = _context(world, 4)
    q, qd = _states(ctx, model, 32, 21)
    qd[::3] *= 3.0  # beyond the velocity limits' band
    pf, pr = _policies(model, experts)
    assert pf.fast_path() is not None
    _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    beta = np.full(len(experts), 1.0 / len(experts))
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)


def test_both_obstacle_kinds_in_one_context():
    model = PointMass(a_max=6.0, v_max=10.0, radius=5.0)
    experts = [GoalAttractor(), SphereAvoidance(r_w=60.0), BoxAvoidance(r_w=60.0),
               Curl(), Damping()]
    rng = np.random.default_rng(0)
    sph = Spheres(rng.uniform(0, 200, (6, 2)), rng.uniform(10, 30, 6), rng.normal(0, 2, (6, 2)))
    bx = Boxes(rng.uniform(0, 200, (4, 2)), rng.uniform(5, 40, (4, 2)), rng.normal(0, 2, (4, 2)))
    ctx = Context(np.array([100.0, 250.0]), spheres=sph, boxes=bx)
    q, qd = rng.uniform(-20, 220, (64, 2)), rng.normal(0, 5, (64, 2))
    pf, pr = _policies(model, experts)
    ref = _assert_pullbacks_equal(pf, pr, model.kinematics(q, qd), ctx)
    assert (np.abs(ref.A).sum(axis=(2, 3)) > 0).any(axis=0).all()
    beta = check_beta(rng.dirichlet(np.ones(5), 64), 5, 64)
    f, r = pf.step(q, qd, ctx, beta, True), pr.step(q, qd, ctx, beta, True)
    np.testing.assert_allclose(f.action, r.action, **TOL)
    np.testing.assert_allclose(f.logdet, r.logdet, **TOL)


def test_an_unsupported_expert_or_model_falls_back_to_the_reference(setup):
    s, _ = setup

    @dataclasses.dataclass
    class Goal2(GoalAttractor):  # a subclass may change the math: not compiled
        name: str = "goal2"

    for extra in (Goal2(), FloorAvoidance(name="floor")):
        pol = BlendedPolicy(s.policy.model, list(s.policy.experts) + [extra])
        assert pol.fast_path() is None and type(extra).__name__ in pol.fast_reason
        with pytest.raises(ConfigError, match="fast: .*" + type(extra).__name__):
            BlendedPolicy(s.policy.model, list(s.policy.experts) + [extra], fast=True)

    class Mass2(PointMass):
        pass

    pol = BlendedPolicy(Mass2(), [GoalAttractor()])
    assert pol.fast_path() is None and "Mass2" in pol.fast_reason


@pytest.mark.parametrize("bad", [GoalAttractor(point=1), SphereAvoidance(points=[]),
                                 SphereAvoidance(weight=np.nan), Curl(gain=np.inf),
                                 VelocityLimits(), Damping(v_max=np.ones(3))],
                         ids=["point", "no_points", "nan", "inf", "vmax7", "vmax3"])
def test_unsupported_parameters_fall_back_and_keep_the_reference_behaviour(setup, bad):
    s, world = setup
    pol = BlendedPolicy(s.policy.model, [bad, Damping(name="d2")])
    assert pol.fast_path() is None
    ref = BlendedPolicy(s.policy.model, [bad, Damping(name="d2")], fast=False)
    ctx = _context(world, 1)
    q, qd = _states(ctx, s.policy.model, 4, 1)
    try:
        want = ref.action(q, qd, ctx, np.full(2, 0.5))
    except Exception as e:  # noqa: BLE001 - the reference's own error must come out
        with pytest.raises(type(e)):
            pol.action(q, qd, ctx, np.full(2, 0.5))
    else:
        np.testing.assert_array_equal(pol.action(q, qd, ctx, np.full(2, 0.5)), want)


def test_switches_force_the_reference(setup, monkeypatch):
    s, _ = setup
    model, experts = s.policy.model, s.policy.experts
    assert BlendedPolicy(model, experts, fast=False).fast_path() is None
    monkeypatch.setenv("HIPBI_FAST", "0")
    assert BlendedPolicy(model, experts).fast_path() is None
    monkeypatch.setenv("HIPBI_FAST", "1")
    assert BlendedPolicy(model, experts).fast_path() is not None


def test_changing_an_expert_parameter_rebuilds_the_fast_path(setup):
    s, world = setup
    model = s.policy.model
    exps = [dataclasses.replace(e) for e in s.policy.experts]
    pf, pr = _policies(model, exps)
    ctx = _context(world, 6)
    q, qd = _states(ctx, model, 16, 6)
    kin = model.kinematics(q, qd)
    before = pf.pullbacks_at(kin, ctx).A[:, 1].copy()
    exps[1].weight = 5.0 * exps[1].weight
    after = _assert_pullbacks_equal(pf, pr, kin, ctx).A[:, 1]
    np.testing.assert_allclose(after, 5.0 * before, **TOL)
    exps[3] = Curl(sign=0.5, name=exps[3].name)
    _assert_pullbacks_equal(pf, pr, kin, ctx)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the reference's NaN arithmetic
@pytest.mark.parametrize("where", ["center", "radius", "velocity", "half", "goal",
                                   "goal_velocity"])
def test_nan_input_behaves_as_the_reference(setup, where):
    s, world = setup
    model = s.policy.model
    ctx = _context(world, 13)
    q, qd = _states(ctx, model, 12, 13)
    sph, bx = ctx.spheres, ctx.boxes
    obst, attr = (("spheres", sph) if sph.radii.shape[0] else ("boxes", bx))
    if where in ("center", "radius", "velocity", "half"):
        field = {"center": "centers", "velocity": "velocities",
                 "radius": "radii" if obst == "spheres" else "half_extents",
                 "half": "half_extents" if obst == "boxes" else "radii"}[where]
        v = getattr(attr, field).copy()
        v.reshape(v.shape[0], -1)[0, -1] = np.nan
        ctx = dataclasses.replace(ctx, **{obst: dataclasses.replace(attr, **{field: v})})
    elif where == "goal":
        ctx = dataclasses.replace(ctx, goal=np.array([np.nan, 0.0]))
    else:
        ctx = dataclasses.replace(ctx, goal_velocity=np.array([0.0, np.inf]))
    pf, pr = _policies(model, s.policy.experts)
    kin = model.kinematics(q, qd)
    a, b = pf.pullbacks_at(kin, ctx), pr.pullbacks_at(kin, ctx)
    np.testing.assert_array_equal(np.isnan(a.A), np.isnan(b.A))
    np.testing.assert_array_equal(np.isnan(a.b), np.isnan(b.b))
    ok = ~np.isnan(b.A)
    np.testing.assert_allclose(a.A[ok], b.A[ok], **TOL)
    ok = ~np.isnan(b.b)
    np.testing.assert_allclose(a.b[ok], b.b[ok], **TOL)
    E = pr.num_experts
    beta = np.full(E, 1.0 / E)
    fa, ra = pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta)
    assert np.all(np.isfinite(fa))
    np.testing.assert_allclose(fa, ra, **TOL)
    f, r = pf.step(q, qd, ctx, check_beta(beta, E, 12), True), \
        pr.step(q, qd, ctx, check_beta(beta, E, 12), True)
    np.testing.assert_array_equal(np.isnan(f.logdet), np.isnan(r.logdet))
    ok = ~np.isnan(r.logdet)
    np.testing.assert_allclose(f.logdet[ok], r.logdet[ok], **TOL)
    assert (np.isnan(b.A) | np.isnan(b.b)[..., None]).any()  # the NaN did reach the solve


def test_a_non_planar_context_is_left_to_the_reference(setup):
    s, _ = setup
    pf, _ = _policies(s.policy.model, s.policy.experts)
    q, qd = np.zeros((2, 2)), np.ones((2, 2))
    ctx = Context(np.zeros(3), spheres=Spheres(np.zeros((1, 3)), np.ones(1), np.zeros((1, 3))))
    path = pf.fast_path()
    assert path.pullbacks_at(s.policy.model.kinematics(q, qd), ctx) is None
    assert path.step(q, qd, ctx, np.full((2, 5), 0.2), 1e-6) is None


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the reference's 0 / 0
@pytest.mark.parametrize("experts", [
    [GoalAttractor(softness=0.0, sigma=0.0), Curl(softness=0.0)],
    [SphereAvoidance(r_w=0.0, length=0.0, sigma_v=0.0), BoxAvoidance(r_w=0.0, length=0.0)],
    [SphereAvoidance(r_w=60.0, length=0.0, sigma_v=0.0), BoxAvoidance(r_w=60.0, length=0.0),
     Damping(v_max=np.zeros(2), ratio=1.0)],
], ids=["goal_curl", "distance_r_w", "distance_length"])
def test_zero_parameters_divide_as_numpy(setup, experts):
    """Divisions by a zero parameter give numpy's inf / NaN (no ZeroDivisionError)."""
    s, world = setup
    model = s.policy.model
    ctx = _context(world, 8)
    q, qd = _states(ctx, model, 16, 8)
    pf, pr = _policies(model, experts)
    assert pf.fast_path() is not None
    kin = model.kinematics(q, qd)
    a, b = pf.pullbacks_at(kin, ctx), pr.pullbacks_at(kin, ctx)
    np.testing.assert_array_equal(np.isnan(a.A), np.isnan(b.A))
    np.testing.assert_array_equal(np.isnan(a.b), np.isnan(b.b))
    np.testing.assert_allclose(np.nan_to_num(a.A), np.nan_to_num(b.A), **TOL)
    np.testing.assert_allclose(np.nan_to_num(a.b), np.nan_to_num(b.b), **TOL)
    beta = np.full(len(experts), 1.0 / len(experts))
    np.testing.assert_allclose(pf.action(q, qd, ctx, beta), pr.action(q, qd, ctx, beta), **TOL)


def test_model_limits_assigned_later_are_seen(setup):
    s, world = setup
    model = PointMass(a_max=6.0, v_max=10.0, radius=5.0)
    pf, pr = _policies(model, s.policy.experts)
    ctx = _context(world, 9)
    q, qd = _states(ctx, model, 16, 9)
    model.a_max = np.array([0.5, 2.0])  # the reference reads the model at each call
    beta = np.full(pr.num_experts, 1.0 / pr.num_experts)
    a = pf.action(q, qd, ctx, beta)
    np.testing.assert_allclose(a, pr.action(q, qd, ctx, beta), **TOL)
    assert np.abs(a[:, 0]).max() == 0.5


# ------------------------------------------------------------------ compiled rollout
class _CompiledRollout:
    """The planner's rollout piece served by :meth:`PlanarFastPath.rollout` and
    :meth:`~PlanarFastPath.clearance` (the wiring proposed for ``PolicyRollout``)."""

    def __init__(self, policy, cfg):
        self.policy, self.cfg = policy, cfg
        self.path = policy.fast_path()

    def reset(self, q, qd, ctx):
        c = self.cfg
        self.start = (q[:1], qd[:1])
        self.fc = forecast(ctx, c.horizon, c.dt, c.substeps)
        self.world = self.path.rollout_world(self.fc)
        return self.fc

    def __call__(self, beta, want_logdet=False):
        c, (q, qd), N = self.cfg, self.start, beta.shape[0]
        out = self.path.rollout(np.repeat(q, N, 0), np.repeat(qd, N, 0), self.world, beta,
                                c.horizon, c.dt / c.substeps, c.substeps, self.policy.ridge,
                                want_logdet)
        assert out is not None
        return Trajectory(out[2], out[0], out[1], self.path.radii, self.fc.end_contexts,
                          out[3], self.fc)

    def clearance(self, points, radii, fc, idx=None):
        return self.path.clearance(points, radii, fc, idx)


@pytest.mark.parametrize("substeps,segments", [(1, 1), (2, 3)])
@pytest.mark.parametrize("N", [1, 64])
def test_compiled_rollout_equals_the_reference_simulation(setup, substeps, segments, N):
    s, world = setup
    model = s.policy.model
    ctx = _context(world, 5)
    q0, qd0 = _states(ctx, model, 1, 5)
    pf, pr = _policies(model, s.policy.experts)
    H = 30
    ro = PolicyRollout(pr, H, 1.0, substeps)
    fc = ro.reset(q0, qd0, ctx)
    E = pr.num_experts
    beta = np.random.default_rng(N).dirichlet(np.ones(E), (N, segments))
    ref = ro(beta, want_logdet=True)
    path = pf.fast_path()
    out = path.rollout(np.repeat(q0, N, 0), np.repeat(qd0, N, 0), path.rollout_world(fc), beta,
                       H, 1.0 / substeps, substeps, pf.ridge, True)
    for got, want, name in zip(out, (ref.q, ref.qd, ref.points, ref.logdet),
                               ("q", "qd", "points", "logdet")):
        assert got.shape == want.shape, name
        np.testing.assert_allclose(got, want, err_msg=name, **TOL)
    for idx in (None, (0,), [-1]):
        np.testing.assert_allclose(path.clearance(out[2], ref.radii, fc, idx),
                                   trajectory_clearance(ref.points, ref.radii, fc, idx), **TOL)


def test_compiled_rollout_keeps_the_position_limits():
    model = PointMass(a_max=6.0, v_max=10.0, radius=5.0)
    model.q_min, model.q_max = np.array([0.0, -50.0]), np.array([120.0, 40.0])
    experts = [GoalAttractor(gain=3.0, softness=0.025), Damping(gain=0.05, weight=0.1)]
    ctx = Context(np.array([300.0, -200.0]), spheres=Spheres(
        np.array([[60.0, 0.0]]), np.array([20.0]), np.array([[0.5, -0.5]])))
    pf, pr = _policies(model, experts)
    ro = PolicyRollout(pr, 40, 1.0, 2)
    fc = ro.reset(np.array([[100.0, 0.0]]), np.array([[3.0, -4.0]]), ctx)
    beta = np.random.default_rng(0).dirichlet(np.ones(2), (8, 2))
    ref = ro(beta)
    path = pf.fast_path()
    out = path.rollout(np.repeat([[100.0, 0.0]], 8, 0), np.repeat([[3.0, -4.0]], 8, 0),
                       path.rollout_world(fc), beta, 40, 0.5, 2, pf.ridge)
    assert (ref.q[..., 0] == 120.0).any() and (ref.q[..., 1] == -50.0).any()
    np.testing.assert_allclose(out[0], ref.q, **TOL)
    np.testing.assert_allclose(out[1], ref.qd, **TOL)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_compiled_clearance_nan_and_no_obstacles_as_the_reference(setup):
    s, world = setup
    ctx = _context(world, 2)
    fc = forecast(ctx, 5, 1.0)
    pts = np.random.default_rng(1).uniform(0, 1000, (4, 5, 1, 2))
    pts[1, 2, 0, 1] = np.nan
    path = s.policy.fast_path()
    radii = np.array([5.0])
    got, want = path.clearance(pts, radii, fc), trajectory_clearance(pts, radii, fc)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, **TOL)
    empty = forecast(Context(ctx.goal), 5, 1.0)
    np.testing.assert_array_equal(path.clearance(pts, radii, empty),
                                  trajectory_clearance(pts, radii, empty))


@pytest.mark.parametrize("lambda_pi", [0.0, 0.1])
@pytest.mark.parametrize("compiled_rollout", [False, True], ids=["per_step", "rollout"])
def test_planner_plans_the_same_on_both_paths(setup, lambda_pi, compiled_rollout):
    """A full HiPBI cycle of the scenario's configuration (horizon 75, population 64, three
    iCEM iterations), then a warm-started one from a later state; the fast side rolls out
    per step through :meth:`BlendedPolicy.step` (``PolicyRollout``) or by the compiled
    rollout (:class:`_CompiledRollout`)."""
    s, world = setup
    cost = dataclasses.replace(s.cost, lambda_pi=lambda_pi)
    world.reset(2)
    states = []
    for _ in range(6):
        states.append((world.q.copy(), world.qd.copy(), world.context()))
        world.step(np.array([2.0, -1.0]))
    plans = []
    for f in (True, False):
        pl = HiPBIPlanner(BlendedPolicy(s.policy.model, s.policy.experts, fast=f), cost,
                          s.hipbi)
        if f and compiled_rollout:
            pl.rollout = _CompiledRollout(pl.policy, s.hipbi)
        pl.reset(3)
        plans.append([pl.command(*states[0]), pl.command(*states[5])])
    for pf, pr in zip(*plans):
        np.testing.assert_allclose(pf.iteration_costs, pr.iteration_costs, **TOL)
        np.testing.assert_allclose(pf.beta, pr.beta, **TOL)
        np.testing.assert_allclose(pf.schedule, pr.schedule, **TOL)
        assert pf.evaluated == pr.evaluated


def test_warm_up_compiles_every_entry_point_once():
    """After every test above, each planar kernel called from Python has one compiled
    signature: the arguments' types never vary, so nothing compiles after the warm-up."""
    from hipbi_ros.core.fast import planar_experts, planar_rollout
    from hipbi_ros.core.fast.planar import warm_up_planar_kernels

    warm_up_planar_kernels()
    for f in (planar_experts.planar_pullbacks, planar_experts.planar_step,
              planar_rollout.planar_rollout, planar_rollout.planar_clearance):
        assert len(f.signatures) == 1, f
