"""Simulations behind the bridge node, with one interface (no rclpy here).

A sim exposes ``joint_names``, ``model``, ``dt_model`` (model time of one bridge tick),
``reset(seed)``, ``step(a)`` (joint acceleration in model units), ``q``/``qd`` (n,) in model
units, ``context()``, ``collided_now`` (in collision after the last step), ``reached``,
``done``, ``steps`` and ``summary()`` (the paper's metrics).

Planar worlds (:class:`PlanarSim`): one bridge tick = one world step (``dt_model = 1`` step);
with ``sim.rate`` ticks per second, 1 step = 1/sim.rate s on the ROS side.
"""

from __future__ import annotations

import numpy as np

from hipbi_ros import scenario as scen


class PlanarSim:
    """The box / maze world of a scenario (see :mod:`sim_bridge.planar`)."""

    dt_model = 1.0

    def __init__(self, params: dict):
        self.world = scen.build_world(params)
        self.model = self.world.model
        self.joint_names = tuple(self.model.joint_names)

    def reset(self, seed: int) -> None:
        self.world.reset(seed)
        self._collisions_seen = 0

    def step(self, a: np.ndarray) -> None:
        self.world.step(np.asarray(a, float).reshape(1, -1))

    @property
    def q(self) -> np.ndarray:
        return self.world.q[0]

    @property
    def qd(self) -> np.ndarray:
        return self.world.qd[0]

    def context(self):
        return self.world.context()

    @property
    def collided_now(self) -> bool:
        new = self.world.collisions > self._collisions_seen
        self._collisions_seen = self.world.collisions
        return new

    @property
    def reached(self) -> bool:
        return bool(self.world.reached)

    @property
    def done(self) -> bool:
        return bool(self.world.done)

    @property
    def steps(self) -> int:
        return int(self.world.t)

    def clearance(self) -> float:
        return self.world.clearance()

    def robot_points(self) -> tuple:
        """(points (P, d), radii (P,)) of the robot, for markers."""
        return self.world.q[0][None], np.array([self.model.radius])

    def summary(self) -> dict:
        w = self.world
        return {
            "success": bool(w.reached),
            "safe": not bool(w.collided),
            "collisions": int(w.collisions),
            "steps": int(w.t),
            "l2d": float(w.goal_distance()),
        }


def make_sim(params: dict):
    """The simulation of ``params['scenario']``."""
    name = params["scenario"]
    if name in ("box", "maze"):
        return PlanarSim(params)
    from sim_bridge.panda_sim import PandaSim  # pybullet only where needed

    return PandaSim(params)
