"""Scenarios: one parameter file drives the benchmarks and the ROS nodes alike.

A scenario file is a ROS 2 parameter YAML file (``/**: ros__parameters: {...}``); nested keys
flatten to the dotted names ROS uses (``planner.horizon``). :func:`load_params` reads it into a
flat dict, :func:`build` turns a flat dict into the core objects (robot model, experts,
RMPflow weights, HiPBI / iCEM-MPC configurations, task cost). Nothing here imports rclpy.

Expert entries: ``experts.names`` lists the experts in the order of the temperatures; each
``experts.<name>.type`` names its class (see :data:`EXPERT_TYPES`), the remaining
``experts.<name>.<field>`` keys are its constructor arguments.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Any, Optional

import numpy as np
import yaml

from hipbi_ros.core.exceptions import ConfigError, UnknownNameError, check_choice
from hipbi_ros.core.experts import BoxAvoidance, Curl, Damping, GoalAttractor, SphereAvoidance
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.planners import HiPBIConfig, ICEMConfig, ICEMMPCConfig
from hipbi_ros.core.policy import BlendedPolicy
from hipbi_ros.core.rollout import TaskCost

EXPERT_TYPES = {
    "goal": GoalAttractor,
    "spheres": SphereAvoidance,
    "boxes": BoxAvoidance,
    "damping": Damping,
    "curl": Curl,
}

SCENARIOS = ("box", "maze", "panda_static", "panda_dynamic")
CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "config")


def config_path(scenario: str) -> str:
    """Path of a scenario's YAML file: the installed share/ copy, else the source tree's."""
    check_choice("scenario", scenario, SCENARIOS)
    candidates = []
    try:  # Installed by colcon / pip: share/hipbi_ros/config.
        from ament_index_python.packages import get_package_share_directory

        candidates.append(os.path.join(get_package_share_directory("hipbi_ros"), "config"))
    except Exception:  # noqa: BLE001 - not installed with an ament index: use the tree.
        pass
    candidates.append(CONFIG_DIR)
    for d in candidates:
        p = os.path.join(d, f"{scenario}.yaml")
        if os.path.isfile(p):
            return p
    raise ConfigError(f"scenario {scenario!r}: no {scenario}.yaml in {candidates}")


def flatten(tree: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}} -> {"a.b": 1}``."""
    out = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def load_params(path: str) -> dict:
    """Read a ROS 2 parameter file into a flat dict of dotted names.

    Accepts ``/**: ros__parameters:`` or ``<node>: ros__parameters:`` (all node sections are
    merged, later ones win) or a plain mapping.

    Raises:
        ConfigError: missing file or malformed YAML, naming the file.
    """
    if not os.path.isfile(path):
        raise ConfigError(f"params file: {path!r} does not exist")
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise ConfigError(f"params file {path!r}: malformed YAML: {e}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"params file {path!r}: expected a mapping at the top level")
    params: dict = {}
    sections = [v for v in doc.values() if isinstance(v, dict) and "ros__parameters" in v]
    if sections:
        for s in sections:
            params.update(flatten(s["ros__parameters"] or {}))
    else:
        params = flatten(doc)
    return params


def scenario_params(scenario: str, overrides: Optional[dict] = None) -> dict:
    """The flat parameters of a named scenario, with ``overrides`` applied."""
    p = load_params(config_path(scenario))
    if overrides:
        p.update(overrides)
    return p


def _sub(params: dict, prefix: str) -> dict:
    n = len(prefix) + 1
    return {k[n:]: v for k, v in params.items() if k.startswith(prefix + ".")}


def _construct(cls, kwargs: dict, where: str):
    known = {f.name for f in fields(cls)}
    unknown = set(kwargs) - known
    if unknown:
        raise ConfigError(
            f"{where}: unknown parameter(s) {sorted(unknown)}; accepted: {sorted(known)}"
        )
    conv = {k: (np.asarray(v, float) if isinstance(v, list) else v) for k, v in kwargs.items()}
    try:
        return cls(**conv)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from None


def build_experts(params: dict, extra_types: Optional[dict] = None) -> list:
    """Experts in the order of ``experts.names``."""
    types = dict(EXPERT_TYPES, **(extra_types or {}))
    names = params.get("experts.names")
    if not isinstance(names, list) or not names:
        raise ConfigError("experts.names: expected a non-empty list of expert names")
    out = []
    for name in names:
        spec = _sub(params, f"experts.{name}")
        if "type" not in spec:
            raise ConfigError(f"experts.{name}.type: missing; expected one of {sorted(types)}")
        t = spec.pop("type")
        if t not in types:
            raise UnknownNameError(
                f"experts.{name}.type: unknown expert type {t!r}; expected one of {sorted(types)}"
            )
        if isinstance(spec.get("points"), list):
            spec["points"] = [int(i) for i in spec["points"]]
        out.append(_construct(types[t], dict(spec, name=name), f"experts.{name}"))
    return out


@dataclass
class Scenario:
    """Everything a method needs for one scenario.

    Attributes:
        name: scenario name; params: the flat parameters it was built from.
        policy: blended policy (model + experts).
        rmpflow_weights: fixed weights of the RMPflow baseline, (E,).
        hipbi: HiPBI configuration; icem_mpc: iCEM-MPC configuration; cost: task cost.
    """

    name: str
    params: dict
    policy: BlendedPolicy
    rmpflow_weights: np.ndarray
    hipbi: HiPBIConfig
    icem_mpc: ICEMMPCConfig
    cost: TaskCost


def _icem(params: dict, prefix: str) -> ICEMConfig:
    return _construct(ICEMConfig, _sub(params, prefix + ".icem"), prefix + ".icem")


def build(params: dict, lookahead: Optional[int] = None, seed: Optional[int] = None) -> Scenario:
    """Build the core objects of a scenario from its flat parameters.

    Args:
        params: flat parameters (see :func:`load_params`).
        lookahead: overrides ``hipbi.horizon`` and ``icem_mpc.horizon``.
        seed: overrides both planners' seeds.
    """
    name = params.get("scenario")
    check_choice("scenario", name, SCENARIOS)
    if name.startswith("panda"):
        model, experts = _panda(params)
    else:
        model = _construct_model(params)
        experts = build_experts(params)
    policy = BlendedPolicy(model, experts, float(params.get("blend.ridge", 1e-6)))
    w = params.get("rmpflow.weights")
    weights = np.ones(len(experts)) if w is None else np.asarray(w, float)
    if weights.shape != (len(experts),):
        raise ConfigError(
            f"rmpflow.weights: expected {len(experts)} values (one per expert in "
            f"experts.names), got {weights.shape[0] if weights.ndim else weights}"
        )
    overrides: dict[str, Any] = {}
    if lookahead is not None:
        overrides["horizon"] = int(lookahead)
    if seed is not None:
        overrides["seed"] = int(seed)
    hp = {k: v for k, v in _sub(params, "hipbi").items() if not k.startswith("icem.")}
    hp.update(overrides)
    if isinstance(hp.get("alpha0"), list):
        hp["alpha0"] = tuple(float(a) for a in hp["alpha0"])
    hipbi = _construct_frozen(HiPBIConfig, hp, _icem(params, "hipbi"), "hipbi")
    ip = {k: v for k, v in _sub(params, "icem_mpc").items() if not k.startswith("icem.")}
    ip.update(overrides)
    icem_mpc = _construct_frozen(ICEMMPCConfig, ip, _icem(params, "icem_mpc"), "icem_mpc")
    cost_kw = _sub(params, "cost")
    if name.startswith("panda") and "points" not in cost_kw:
        # The fixed base spheres sit on the table: only the moving points count for collision.
        cost_kw["points"] = tuple(int(i) for i in model.arm_points)
    if isinstance(cost_kw.get("points"), list):
        cost_kw["points"] = tuple(int(i) for i in cost_kw["points"])
    if name.startswith("panda") and "pairs" not in cost_kw:
        # Self-collision counts as collision too, over the self-collision expert's pairs.
        sc = [e for e in experts if getattr(e, "name", None) == "self_collision"]
        cost_kw["pairs"] = tuple(map(tuple, sc[0].pairs.tolist())) if sc else None
    if isinstance(cost_kw.get("pairs"), list):
        cost_kw["pairs"] = tuple(tuple(int(i) for i in p) for p in cost_kw["pairs"])
    cost = _construct(TaskCost, cost_kw, "cost")
    return Scenario(name, params, policy, weights, hipbi, icem_mpc, cost)


def _construct_frozen(cls, kwargs, icem, where):
    return _construct(cls, dict(kwargs, icem=icem), where)


def _panda(params: dict):
    """Panda model (pinocchio, imported only here) and its eight experts."""
    from hipbi_ros.core.experts.panda_set import EXPERT_NAMES, panda_experts
    from hipbi_ros.core.models.panda import PandaModel

    try:
        model = PandaModel(**_sub(params, "model"))
    except TypeError as e:
        raise ConfigError(f"model: {e}") from None
    names = params.get("experts.names", list(EXPERT_NAMES))
    if list(names) != list(EXPERT_NAMES):
        raise ConfigError(
            f"experts.names: the Panda uses the eight experts {list(EXPERT_NAMES)} in this "
            f"order, got {names}"
        )
    overrides = {}
    for n in EXPERT_NAMES:
        spec = _sub(params, f"experts.{n}")
        spec.pop("type", None)
        overrides[n] = {k: (np.asarray(v, float) if isinstance(v, list) else v)
                        for k, v in spec.items()}
    return model, panda_experts(model, overrides)


def _construct_model(params: dict) -> PointMass:
    kw = _sub(params, "model")
    try:
        return PointMass(**kw)
    except TypeError as e:
        raise ConfigError(f"model: {e}") from None


def build_world(params: dict):
    """The planar world of a scenario (``world.*`` parameters)."""
    from sim_bridge.planar import BoxWorld, BoxWorldConfig, MazeWorld, MazeWorldConfig

    name = params.get("scenario")
    kw = _sub(params, "world")
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()}
    model = _construct_model(params)
    if name == "box":
        return BoxWorld(_construct(BoxWorldConfig, kw, "world"), model)
    if name == "maze":
        return MazeWorld(_construct(MazeWorldConfig, kw, "world"), model)
    raise UnknownNameError(f"scenario: {name!r} has no planar world; expected box or maze")
