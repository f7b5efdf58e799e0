"""Small named result types shared across the core.

Shapes follow the house convention: a leading batch axis ``K`` (population of states; 1 for the
controller), ``n`` joint-space dimension, ``P`` robot points (end effector, collision spheres),
``d`` workspace dimension (2 for the planar worlds, 3 for the Panda), ``m`` task-space dimension.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np


class TaskMap(NamedTuple):
    """Task map ``x = phi(q)`` evaluated on a batch.

    Attributes:
        x: task-space position, (K, m).
        xd: task-space velocity ``J qdot``, (K, m).
        J: Jacobian ``d phi / d q``, (K, m, n).
        Jdot_qdot: curvature term ``Jdot qdot``, (K, m).
    """

    x: np.ndarray
    xd: np.ndarray
    J: np.ndarray
    Jdot_qdot: np.ndarray


class TaskGaussian(NamedTuple):
    """Gaussian expert ``N(mu, precision^-1)`` over task-space accelerations.

    In RMP terms ``mu`` is the forcing term (desired acceleration) and ``precision`` the
    Riemannian metric.

    Attributes:
        mu: desired task acceleration, (K, m).
        precision: metric, (K, m, m); or its diagonal (K, m) when ``diagonal`` is True.
        diagonal: whether ``precision`` holds only the diagonal.
    """

    mu: np.ndarray
    precision: np.ndarray
    diagonal: bool = False


class Pullback(NamedTuple):
    """An expert pulled back to joint space, in natural (information) form.

    Attributes:
        A: ``J^T Lambda J``, (K, n, n), symmetric positive semi-definite.
        b: ``J^T Lambda (mu - Jdot qdot)``, (K, n).
    """

    A: np.ndarray
    b: np.ndarray


class Kinematics(NamedTuple):
    """Batched kinematics of the robot points that experts look at.

    Attributes:
        points: positions, (K, P, d) [m or px].
        point_vel: velocities ``J_p qdot``, (K, P, d).
        J: point Jacobians, (K, P, d, n).
        Jdot_qdot: ``Jdot_p qdot``, (K, P, d).
        q: joint positions the kinematics was evaluated at, (K, n).
        qd: joint velocities, (K, n).
        radii: radius of each point's collision sphere, (P,) (0 for a bare point).
    """

    points: np.ndarray
    point_vel: np.ndarray
    J: np.ndarray
    Jdot_qdot: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    radii: np.ndarray


@dataclass(frozen=True)
class Spheres:
    """Spheres (3-D) or circles (2-D) moving at constant velocity.

    Attributes:
        centers: (M, d) [m or px].
        radii: (M,).
        velocities: (M, d) [per s or per step].
    """

    centers: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray

    @staticmethod
    def empty(d: int) -> "Spheres":
        return Spheres(np.zeros((0, d)), np.zeros(0), np.zeros((0, d)))

    def predict(self, dt: float) -> "Spheres":
        """Constant-velocity prediction ``dt`` ahead."""
        # Built directly: dataclasses.replace re-reads the fields on every call (the
        # controller predicts its world at every tick).
        return type(self)(self.centers + dt * self.velocities, self.radii, self.velocities)


@dataclass(frozen=True)
class Boxes:
    """Axis-aligned boxes moving at constant velocity.

    Attributes:
        centers: (B, d).
        half_extents: (B, d), all > 0.
        velocities: (B, d).
    """

    centers: np.ndarray
    half_extents: np.ndarray
    velocities: np.ndarray

    @staticmethod
    def empty(d: int) -> "Boxes":
        return Boxes(np.zeros((0, d)), np.zeros((0, d)), np.zeros((0, d)))

    def predict(self, dt: float) -> "Boxes":
        """Constant-velocity prediction ``dt`` ahead."""
        return type(self)(self.centers + dt * self.velocities, self.half_extents,
                          self.velocities)


@dataclass(frozen=True)
class Context:
    """What the experts know of the world at one instant (shared by the whole batch).

    Attributes:
        goal: task-space goal position, (d,).
        goal_velocity: goal velocity, (d,) (the box world's goal moves with the box).
        spheres: spherical / circular obstacles.
        boxes: box obstacles.
        floor_height: height of the floor plane [m] (3-D scenes); None when there is no floor.
        time: time of this snapshot [s or steps].
    """

    goal: np.ndarray
    goal_velocity: Optional[np.ndarray] = None
    spheres: Optional[Spheres] = None
    boxes: Optional[Boxes] = None
    floor_height: Optional[float] = None
    time: float = 0.0
    extras: dict = field(default_factory=dict)

    def __post_init__(self):
        d = np.asarray(self.goal).shape[-1]
        object.__setattr__(self, "goal", np.asarray(self.goal, dtype=float))
        if self.goal_velocity is None:
            object.__setattr__(self, "goal_velocity", np.zeros(d))
        if self.spheres is None:
            object.__setattr__(self, "spheres", Spheres.empty(d))
        if self.boxes is None:
            object.__setattr__(self, "boxes", Boxes.empty(d))

    def predict(self, dt: float) -> "Context":
        """The world ``dt`` ahead under the constant-velocity model of every moving thing."""
        return type(self)(self.goal + dt * self.goal_velocity, self.goal_velocity,
                          self.spheres.predict(dt), self.boxes.predict(dt), self.floor_height,
                          self.time + dt, self.extras)
