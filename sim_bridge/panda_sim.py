"""The Panda scene (:mod:`sim_bridge.panda_scene`) behind the bridge's sim interface.

Parameters: ``world.setting`` (``static`` | ``dynamic``; default from the scenario name),
``world.n_obstacles`` (default 3), ``world.floor_height`` (read by the controller and
planner, the scene's table top is z = 0), every other ``world.<field>`` is a
:class:`~sim_bridge.panda_scene.PandaSceneConfig` field; ``control_hz`` is ``sim.rate`` (one
bridge tick = one control period of 1/sim.rate s; model time is seconds, time_scale 1).
"""

from __future__ import annotations

import numpy as np

from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.core.models.panda import ARM_JOINTS, PandaModel


def _sub(params: dict, prefix: str) -> dict:
    n = len(prefix) + 1
    return {k[n:]: v for k, v in params.items() if k.startswith(prefix + ".")}


class PandaSim:
    """See module docstring."""

    def __init__(self, params: dict):
        from sim_bridge.panda_scene import PandaScene, PandaSceneConfig

        kw = _sub(params, "world")
        default_setting = params["scenario"].split("_", 1)[-1]
        self.setting = kw.pop("setting", default_setting)
        self.n_obstacles = int(kw.pop("n_obstacles", 3))
        kw.pop("floor_height", None)  # the scene's floor is its table top (z = 0)
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()}
        kw["control_hz"] = float(params["sim.rate"])
        try:
            config = PandaSceneConfig(**kw)
        except TypeError as e:
            raise ConfigError(f"world: {e}") from None
        self.scene = PandaScene(config, PandaModel(**_sub(params, "model")))
        self.model = self.scene.model
        self.joint_names = tuple(ARM_JOINTS)
        self.dt_model = 1.0 / config.control_hz
        self._seen = 0

    def reset(self, seed: int) -> None:
        self.scene.reset(seed, self.setting, self.n_obstacles)
        self._seen = self.scene.collisions

    def step(self, a) -> None:
        self.scene.step(np.asarray(a, float).reshape(7))

    @property
    def q(self) -> np.ndarray:
        return self.scene.q[0]

    @property
    def qd(self) -> np.ndarray:
        return self.scene.qd[0]

    def context(self):
        return self.scene.context()

    @property
    def collided_now(self) -> bool:
        new = self.scene.collisions > self._seen
        self._seen = self.scene.collisions
        return new

    @property
    def phase(self) -> str:
        return self.scene.phase

    @property
    def reached(self) -> bool:
        return bool(self.scene.success)

    @property
    def done(self) -> bool:
        return bool(self.scene.done)

    @property
    def steps(self) -> int:
        return int(self.scene.steps)

    def clearance(self) -> float:
        found = self.scene.contacts_now()
        return min((c.distance for c in found), default=0.0)

    def robot_points(self) -> tuple:
        """End effector first (the bag tool's path), then the model's collision spheres."""
        kin = self.model.kinematics(self.scene.q, self.scene.qd)
        pts = np.vstack([self.scene.ee_position()[None], kin.points[0, 1:]])
        return pts, np.concatenate([[0.02], kin.radii[1:]])

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        return self.scene.render(width, height)

    def summary(self) -> dict:
        s = self.scene
        return {
            "success": bool(s.success),
            "safe": not bool(s.collided),
            "collisions": int(s.collisions),
            "steps": int(s.steps),
            "l2d": float(s.final_distance()),
            "reached_intermediate": s.reached_intermediate_at is not None,
            "first_contact": (f"{s.contacts[0][0]} {s.contacts[0][1].link} "
                              f"{s.contacts[0][1].other}" if s.contacts else None),
        }

    def close(self) -> None:
        self.scene.close()
