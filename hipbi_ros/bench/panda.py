"""Episode runner of the manipulation environment (paper, Sec. V, "Manipulation Environment").

Interface (used by ``hipbi-bench --env panda_static,panda_dynamic --obstacles 0,1,2,3,4,5``):

- :func:`panda_experts` - the paper's eight experts for the Panda, in the order of the
  temperatures: ``goal, spheres, boxes, floor, self_collision, joint_limits, velocity_limits,
  damping``, with the defaults tuned here (metres, seconds, radians).
- :func:`run_panda_episode(method, setting, n_obstacles, seed, config)
  <run_panda_episode>` - one seeded episode, returns a dict of metrics (below).
- :func:`render_episode_strip` - the same episode, rendered as a strip of frames to a PNG.

Methods:

- ``rmpflow``: the eight experts blended with fixed weights ``config.rmpflow_weights``
  (default all ones), at the control rate (``scene.control_hz``, 100 Hz).
- ``hipbi``: the same experts and controller; the temperatures come from
  :class:`~hipbi_ros.core.planners.hipbi.HiPBIPlanner`, run asynchronously: a plan starts every
  ``1 / plan_hz`` s (10 Hz) from the state then, looks ``hipbi.horizon`` steps of
  ``hipbi.dt`` ahead (25 x 0.1 s = 2.5 s, as in the paper) and is applied ``latency`` s later
  (default one planning period); in between the controller keeps reacting at 100 Hz with the
  previous temperatures (the Dirichlet prior mean, uniform, before the first plan). When the
  intermediate target is reached the planner's warm start is reset. The latency is simulated
  time, not wall-clock time, so the same seed gives the same result on any machine.

Metrics (the paper's SUC, SAFE, L2D, TS, plus limit margins):
``success`` (final target reached), ``safe`` (no PyBullet contact during the episode),
``l2d`` (final end-effector distance to the final target [m]), ``ts`` (control steps until
success, ``max_steps`` if never), ``reached_intermediate``, ``intermediate_ts``,
``collisions`` (control steps in contact), ``first_contact`` (``"step link other"`` or None),
``min_joint_margin`` (7 values: closest approach of each joint to its official limit [rad]),
``worst_joint_margin`` [rad], ``max_speed_ratio`` (max over the episode and joints of
``|qd| / dq_max``), ``plans`` (planning cycles), ``latency_steps``, ``wall_time`` [s],
``mean_beta`` (mean temperatures applied, by expert name).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from hipbi_ros.core.exceptions import ConfigError, check_choice, check_range
from hipbi_ros.core.experts.panda_set import EXPERT_NAMES, panda_experts  # noqa: F401
from hipbi_ros.core.models.panda import Q_HOME, PandaModel, self_collision_pairs
from hipbi_ros.core.planners.hipbi import HiPBIConfig, HiPBIPlanner
from hipbi_ros.core.planners.icem import ICEMConfig
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.rollout import TaskCost

METHODS = ("rmpflow", "hipbi")


def _default_hipbi() -> HiPBIConfig:
    return HiPBIConfig(
        horizon=25, dt=0.1, substeps=2, icem=ICEMConfig(population=32, elites=6, iterations=3),
        alpha_scale=2.0, seed=0,
    )


@dataclass(frozen=True)
class PandaEpisodeConfig:
    """Configuration of a manipulation episode.

    Attributes:
        scene: the PyBullet scene (imported lazily; None = defaults).
        experts: per-expert overrides, ``{"goal": {"gain": 2.0}, ...}``.
        rmpflow_weights: fixed weights of RMPflow, (8,); None = all ones.
        hipbi: the HiPBI planner (look-ahead 25 x 0.1 s).
        cost: the planner's task cost (goal distance [1/m], collision steps, obstacles and
            the default model's self-collision pairs).
        plan_hz: planning rate [Hz]; latency: delay from a plan's start to its use [s]
            (None = one planning period).
    """

    scene: Optional[object] = None
    experts: dict = field(default_factory=dict)
    rmpflow_weights: Optional[tuple] = None
    hipbi: HiPBIConfig = field(default_factory=_default_hipbi)
    cost: TaskCost = field(
        default_factory=lambda: TaskCost(
            goal_weight=1.0, terminal_weight=2.0, collision_weight=5.0, margin=0.005,
            pairs=tuple(map(tuple, self_collision_pairs().tolist())), self_margin=0.01,
        )
    )
    plan_hz: float = 10.0
    latency: Optional[float] = None

    def __post_init__(self):
        check_range("plan_hz", self.plan_hz, 0.0, low_open=True)
        if self.latency is not None:
            check_range("latency", self.latency, 0.0)
        unknown = set(self.experts) - set(EXPERT_NAMES)
        if unknown:
            raise ConfigError(
                f"experts: unknown expert(s) {sorted(unknown)}; expected {list(EXPERT_NAMES)}"
            )


def episode_config(scen) -> PandaEpisodeConfig:
    """The episode configuration of a Panda scenario file (:func:`hipbi_ros.scenario.build`).

    ``world.*`` (except setting / n_obstacles / floor_height, which the benchmark sweeps or
    the scene fixes) are scene fields, ``bench.control_hz`` is the control rate and
    ``bench.plan_hz`` the planning rate; experts, weights, HiPBI and cost come from the
    scenario itself.
    """
    from sim_bridge.panda_scene import PandaSceneConfig

    p = scen.params
    kw = {k[6:]: v for k, v in p.items() if k.startswith("world.")}
    for k in ("setting", "n_obstacles", "floor_height"):
        kw.pop(k, None)
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()}
    kw["control_hz"] = float(p.get("bench.control_hz", 100.0))
    try:
        scene = PandaSceneConfig(**kw)
    except TypeError as e:
        raise ConfigError(f"world: {e}") from None
    return PandaEpisodeConfig(
        scene=scene,
        rmpflow_weights=tuple(float(w) for w in scen.rmpflow_weights),
        hipbi=scen.hipbi,
        cost=scen.cost,
        plan_hz=float(p.get("bench.plan_hz", 10.0)),
    )


def _make_scene(config: PandaEpisodeConfig, model: PandaModel):
    from sim_bridge.panda_scene import PandaScene  # pybullet stays out of the core

    return PandaScene(config.scene, model)


def run_panda_episode(
    method: str,
    setting: str,
    n_obstacles: int,
    seed: int,
    config: Optional[PandaEpisodeConfig] = None,
    *,
    policy: Optional[BlendedPolicy] = None,
    scene=None,
    record: bool = False,
) -> dict:
    """Run one seeded manipulation episode.

    Args:
        method: ``rmpflow`` or ``hipbi``.
        setting: ``static`` or ``dynamic``.
        n_obstacles: spheres, 0..5 (static) or 1..5 (dynamic).
        seed: seeds the scene and the planner; the same seed gives the same result.
        config: episode configuration (default :class:`PandaEpisodeConfig`).
        policy: a ready blended policy over a :class:`PandaModel` (e.g. built from a scenario
            YAML); default the model and :func:`panda_experts`.
        scene: a :class:`~sim_bridge.panda_scene.PandaScene` to reuse (saves start-up time);
            its configuration must equal ``config.scene`` when that is given.
        record: also return ``q`` (T+1, 7) and ``spheres`` (T+1, M, 3) histories.

    Returns:
        The metrics dict described in the module docstring.
    """
    check_choice("method", method, METHODS)
    config = config or PandaEpisodeConfig()
    if policy is None:
        model = scene.model if scene is not None else PandaModel()
        policy = BlendedPolicy(model, panda_experts(model, config.experts))
    if not isinstance(policy.model, PandaModel):
        raise ConfigError(f"policy: expected a PandaModel, got {type(policy.model).__name__}")
    if scene is not None and config.scene is not None and scene.config != config.scene:
        raise ConfigError("scene: its configuration differs from config.scene")
    own_scene = scene is None
    scene = scene if scene is not None else _make_scene(config, policy.model)
    try:
        return _run(method, setting, n_obstacles, seed, config, policy, scene, record)
    finally:
        if own_scene:
            scene.close()


def _run(method, setting, n_obstacles, seed, config, policy, scene, record) -> dict:
    t_wall = time.perf_counter()
    scene.reset(seed, setting, n_obstacles)
    E = policy.num_experts
    hz = scene.config.control_hz
    period = max(1, int(round(hz / config.plan_hz)))
    latency = period if config.latency is None else int(round(config.latency * hz))
    planner = None
    if method == "hipbi":
        planner = HiPBIPlanner(policy, config.cost, replace(config.hipbi, seed=int(seed)))
        planner.reset(int(seed))
        beta = np.full(E, 1.0 / E)  # the uniform prior's mean until the first plan lands
    else:
        w = np.ones(E) if config.rmpflow_weights is None else config.rmpflow_weights
        beta = np.asarray(w, dtype=float)
        if beta.shape != (E,):
            raise ConfigError(f"rmpflow_weights: expected {E} values, got {beta.shape}")
    pending = None  # (ready step, temperatures)
    next_plan = 0
    plans = 0
    beta_sum = np.zeros(E)
    max_ratio = 0.0
    phase = scene.phase
    qs, sph = [scene.q[0].copy()], [scene.sphere_centers.copy()]
    while not scene.done:
        k = scene.steps
        if planner is not None:
            if scene.phase != phase:
                phase = scene.phase
                planner.reset()  # the warm start aimed at the previous target
            if pending is not None and k >= pending[0]:
                beta = pending[1]
                pending = None
            if pending is None and k >= next_plan:
                q, qd = scene.state()
                plan = planner.command(q, qd, scene.context())
                plans += 1
                pending = (k + latency, plan.beta.copy())
                next_plan = k + period
                if latency == 0:
                    beta, pending = plan.beta.copy(), None
        q, qd = scene.state()
        a = policy.action(q, qd, scene.context(), beta)[0]
        scene.step(a)
        beta_sum += beta
        max_ratio = max(max_ratio, float(np.max(np.abs(scene.qd[0]) / policy.model.v_max)))
        if record:
            qs.append(scene.q[0].copy())
            sph.append(scene.sphere_centers.copy())
    steps = max(scene.steps, 1)
    first = None
    if scene.contacts:
        s, c = scene.contacts[0]
        first = f"{s} {c.link} {c.other}"
    out = dict(
        method=method,
        setting=setting,
        n_obstacles=int(n_obstacles),
        seed=int(seed),
        success=bool(scene.success),
        safe=not scene.collided,
        l2d=scene.final_distance(),
        ts=int(scene.steps if scene.success else scene.max_steps),
        reached_intermediate=scene.reached_intermediate_at is not None,
        intermediate_ts=scene.reached_intermediate_at,
        collisions=int(scene.collisions),
        first_contact=first,
        min_joint_margin=[float(m) for m in scene.min_joint_margin],
        worst_joint_margin=float(np.min(scene.min_joint_margin)),
        max_speed_ratio=max_ratio,
        plans=plans,
        latency_steps=int(latency) if planner is not None else 0,
        wall_time=time.perf_counter() - t_wall,
        mean_beta=dict(zip(policy.names, (beta_sum / steps).tolist())),
    )
    if record:
        out["q"] = np.array(qs)
        out["spheres"] = np.array(sph)
        out["ee_path"] = np.array(scene.ee_path)
    return out


def render_episode_strip(
    method: str,
    setting: str,
    n_obstacles: int,
    seed: int,
    path: str,
    frames: int = 4,
    config: Optional[PandaEpisodeConfig] = None,
    size: tuple = (320, 240),
) -> dict:
    """Run an episode and save ``frames`` evenly spaced snapshots side by side as a PNG.

    The end effector's path up to each snapshot is drawn in blue (paper, Fig. 4).

    Args:
        method, setting, n_obstacles, seed, config: as :func:`run_panda_episode`.
        path: output PNG file.
        frames: number of snapshots (>= 1), from the start to the last step.
        size: (width, height) of each snapshot [px].

    Returns:
        The episode's metrics (without the recorded histories).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    check_range("frames", frames, 1, 20)
    config = config or PandaEpisodeConfig()
    model = PandaModel()
    scene = _make_scene(config, model)
    try:
        res = run_panda_episode(method, setting, n_obstacles, seed, config, scene=scene,
                                record=True)
        qs, sph, ee = res.pop("q"), res.pop("spheres"), res.pop("ee_path")
        T = qs.shape[0] - 1
        ticks = np.linspace(0, T, frames).round().astype(int)
        w, h = size
        fig, axes = plt.subplots(1, frames, figsize=(frames * w / 100, h / 100 + 0.35), dpi=100)
        axes = np.atleast_1d(axes)
        for ax, k in zip(axes, ticks):
            scene.show(qs[k], sph[k])
            ax.imshow(scene.render(w, h))
            uv = scene.project(ee[: k + 1], w, h)
            ax.plot(uv[:, 0], uv[:, 1], color="tab:blue", lw=1.5)
            ax.set_title(f"t = {k / scene.config.control_hz:.1f} s", fontsize=8)
            ax.axis("off")
        status = ("success" if res["success"] else "fail") + ("" if res["safe"] else ", contact")
        fig.suptitle(f"{method}, {setting}, {n_obstacles} obstacles, seed {seed}: {status}",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    finally:
        scene.close()
    return res


def panda_timings(K: int = 128, repeats: int = 20, seed: int = 0) -> dict:
    """Wall-clock cost of the Panda kinematics and of each expert's pullback at batch size K.

    States are the kind a rollout visits: the ready pose perturbed by N(0, 0.4 rad) (clipped to
    the limits) at random speeds up to ``dq_max / 2``, in a dynamic scene with five spheres.
    A benchmark, not a test: the numbers depend on the machine and its load.

    Returns:
        ``{"K": K, "kinematics_us_per_config": .., "kinematics_ms": ..,
        "reference_us_per_config": .. (pinocchio loop), "pullback_ms": {name: ..},
        "policy_step_ms": .. (kinematics, eight pullbacks and the blend)}``.
    """
    from sim_bridge.panda_scene import PandaScene

    check_range("K", K, 1)
    check_range("repeats", repeats, 1)
    model = PandaModel()
    rng = np.random.default_rng(seed)
    q = np.clip(Q_HOME + rng.normal(0.0, 0.4, (K, 7)), model.q_min, model.q_max)
    qd = rng.uniform(-0.5, 0.5, (K, 7)) * model.v_max
    with PandaScene(model=model) as scene:
        scene.reset(seed, "dynamic", 5)
        ctx = scene.context()

    def clock(fn, n=repeats):
        fn()
        t = time.perf_counter()
        for _ in range(n):
            fn()
        return (time.perf_counter() - t) / n

    t_kin = clock(lambda: model.kinematics(q, qd))
    n_ref = min(K, 16)
    t_ref = clock(lambda: model.kinematics_reference(q[:n_ref], qd[:n_ref]), 2) / n_ref
    kin = model.kinematics(q, qd)
    experts = panda_experts(model)
    policy = BlendedPolicy(model, experts)
    beta = np.full(len(experts), 1.0 / len(experts))
    return dict(
        K=K,
        kinematics_ms=round(t_kin * 1e3, 3),
        kinematics_us_per_config=round(t_kin / K * 1e6, 2),
        reference_us_per_config=round(t_ref * 1e6, 1),
        pullback_ms={e.name: round(clock(lambda e=e: e.pullback(kin, ctx)) * 1e3, 3)
                     for e in experts},
        policy_step_ms=round(clock(lambda: policy.action(q, qd, ctx, beta)) * 1e3, 3),
    )


if __name__ == "__main__":
    import json

    print(json.dumps(panda_timings()))
