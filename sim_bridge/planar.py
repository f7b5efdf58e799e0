"""The paper's planar worlds (Sec. V, "Toy Environments"), in pixel units, one step = one tick.

- **Box** (:class:`BoxWorld`): a box open on top (+y), made of three walls, with the goal at
  its centre. The box moves horizontally at constant speed ``speed`` [px/step] and reverses at
  the ends of its travel ``[x0 - travel, x0 + travel]`` (documented rule; the speed ablation
  sweeps 0..30 px/step). The particle starts left or right of the box (chosen at random), so a
  myopic policy gets trapped in front of a side wall (or under the floor wall).
- **Maze** (:class:`MazeWorld`): random start and goal ``>= min_separation`` apart; ``m``
  circles placed in the rectangle between them (away from start and goal); a fraction
  ``moving_fraction`` of them moves at constant velocity and bounces off that rectangle.

Collision (particle disc overlapping an obstacle) and goal (distance below ``goal_tolerance``)
are exact geometry (:mod:`hipbi_ros.core.geometry`), independent of the experts. An episode
ends at the goal or after ``max_steps`` (500) steps; a collision is recorded (SAFE metric) but
does not end the episode, as in the paper, where SUC and SAFE are separate rates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hipbi_ros.core.exceptions import check_range
from hipbi_ros.core.geometry import min_clearance
from hipbi_ros.core.models.point_mass import PointMass
from hipbi_ros.core.types import Boxes, Context, Spheres


@dataclass(frozen=True)
class BoxWorldConfig:
    """Box world geometry [px] and motion [px/step].

    Attributes:
        center: initial box centre; half_size: outer half size; wall: wall thickness.
        speed: box speed; travel: half range of its horizontal travel.
        start_offset: range of the start's horizontal distance from the box centre.
        start_height: range of the start's vertical offset from the box centre.
        goal_tolerance: success radius; max_steps: episode length.
    """

    center: tuple = (500.0, 500.0)
    half_size: float = 160.0
    wall: float = 20.0
    speed: float = 5.0
    travel: float = 100.0
    start_offset: tuple = (380.0, 450.0)
    start_height: tuple = (-120.0, 60.0)
    goal_tolerance: float = 15.0
    max_steps: int = 500

    def __post_init__(self):
        check_range("speed", self.speed, 0.0)
        check_range("travel", self.travel, 0.0)
        check_range("half_size", self.half_size, self.wall, low_open=True)
        check_range("goal_tolerance", self.goal_tolerance, 0.0, low_open=True)
        check_range("max_steps", self.max_steps, 1)


@dataclass(frozen=True)
class MazeWorldConfig:
    """Maze world [px, px/step].

    Attributes:
        size: side of the square in which start and goal are drawn.
        obstacles: number m of circles; radius: their radius range.
        moving_fraction: share of moving circles; speed: their speed range.
        min_separation: minimum start-goal distance; clearance: free radius around start/goal.
        goal_tolerance: success radius; max_steps: episode length.
    """

    size: float = 1000.0
    obstacles: int = 20
    radius: tuple = (25.0, 45.0)
    moving_fraction: float = 0.5
    speed: tuple = (1.0, 3.0)
    min_separation: float = 600.0
    clearance: float = 80.0
    goal_tolerance: float = 15.0
    max_steps: int = 500

    def __post_init__(self):
        check_range("obstacles", self.obstacles, 0)
        check_range("moving_fraction", self.moving_fraction, 0.0, 1.0)
        check_range("goal_tolerance", self.goal_tolerance, 0.0, low_open=True)
        check_range("max_steps", self.max_steps, 1)


class PlanarWorld:
    """Shared episode logic of the planar worlds: particle dynamics, collision, goal."""

    dt = 1.0

    def __init__(self, model: PointMass, goal_tolerance: float, max_steps: int):
        self.model = model
        self.goal_tolerance = goal_tolerance
        self.max_steps = max_steps

    def _start(self, q0):
        self.q = np.asarray(q0, float)[None].copy()
        self.qd = np.zeros((1, 2))
        self.t = 0
        self.collided = False
        self.collisions = 0
        self.reached = False
        self.path = [self.q[0].copy()]

    @property
    def done(self) -> bool:
        return self.reached or self.t >= self.max_steps

    def goal_distance(self) -> float:
        return float(np.linalg.norm(self.q[0] - self.context().goal))

    def clearance(self) -> float:
        kin = self.model.kinematics(self.q, self.qd)
        return float(min_clearance(kin.points[0], kin.radii, self.context()))

    def step(self, a) -> None:
        """Apply acceleration ``a`` (2,) [px/step^2] for one step; move the obstacles.

        The collision test is swept: the particle and the obstacles are checked at sub-step
        points no further apart than half the particle radius (at least 1 px), so a fast
        particle cannot tunnel through a thin wall between two ticks unnoticed.
        """
        a = np.reshape(np.asarray(a, dtype=float), (1, 2))
        q0, ctx0 = self.q[0].copy(), self.context()
        self.q, self.qd, _ = self.model.integrate(self.q, self.qd, a, self.dt)
        self._move_obstacles()
        self.t += 1
        self.path.append(self.q[0].copy())
        if self._swept_clearance(q0, ctx0) < 0:
            self.collided = True
            self.collisions += 1
        if self.goal_distance() < self.goal_tolerance:
            self.reached = True

    def _swept_clearance(self, q0: np.ndarray, ctx0) -> float:
        """Smallest clearance over the tick, particle and obstacles interpolated linearly
        between their positions before (``q0``, ``ctx0``) and after the step (so a box that
        reversed at the end of its travel is never checked beyond it). Sub-steps are no
        further apart than half the particle radius (at least 1 px) in relative motion."""
        ctx1 = self.context()
        dq = self.q[0] - q0
        dsph = ctx1.spheres.centers - ctx0.spheres.centers
        dbox = ctx1.boxes.centers - ctx0.boxes.centers
        rel = [np.linalg.norm(dq)]
        if dsph.shape[0]:
            rel.append(np.linalg.norm(dq - dsph, axis=-1).max())
        if dbox.shape[0]:
            rel.append(np.linalg.norm(dq - dbox, axis=-1).max())
        n = max(1, int(np.ceil(max(rel) / max(0.5 * self.model.radius, 1.0))))
        radii = np.array([self.model.radius])
        worst = np.inf
        for si in np.linspace(1.0 / n, 1.0, n):
            ctx = replace(
                ctx0,
                spheres=replace(ctx0.spheres, centers=ctx0.spheres.centers + si * dsph),
                boxes=replace(ctx0.boxes, centers=ctx0.boxes.centers + si * dbox),
            )
            worst = min(worst, float(min_clearance((q0 + si * dq)[None], radii, ctx)))
        return worst


class BoxWorld(PlanarWorld):
    """The moving box with the goal at its centre (see module docstring)."""

    name = "box"

    def __init__(self, config: BoxWorldConfig = BoxWorldConfig(), model: PointMass = None):
        super().__init__(model or PointMass(), config.goal_tolerance, config.max_steps)
        self.config = config
        c, h, w = config, config.half_size, config.wall
        # Wall boxes relative to the box centre: left, right, bottom (open on top).
        self._offsets = np.array([[-h + w / 2, 0.0], [h - w / 2, 0.0], [0.0, -h + w / 2]])
        self._halves = np.array([[w / 2, h], [w / 2, h], [h, w / 2]])
        self._x0 = float(c.center[0])

    def reset(self, seed: int) -> None:
        rng = np.random.default_rng(seed)
        c = self.config
        self.center = np.array(c.center, float)
        self.vx = c.speed * (1.0 if rng.random() < 0.5 else -1.0)
        side = -1.0 if rng.random() < 0.5 else 1.0
        dx = rng.uniform(*c.start_offset)
        dy = rng.uniform(*c.start_height)
        self._start(self.center + np.array([side * dx, dy]))

    def _move_obstacles(self):
        c = self.config
        x = self.center[0] + self.vx
        lo, hi = self._x0 - c.travel, self._x0 + c.travel
        if x > hi or x < lo:
            self.vx = -self.vx
            x = np.clip(x, lo, hi) if c.travel > 0 else self._x0
        self.center = np.array([x, self.center[1]])

    def context(self) -> Context:
        v = np.array([self.vx, 0.0])
        n = self._offsets.shape[0]
        boxes = Boxes(self.center + self._offsets, self._halves, np.tile(v, (n, 1)))
        return Context(goal=self.center.copy(), goal_velocity=v, boxes=boxes, time=float(self.t))


class MazeWorld(PlanarWorld):
    """Static and moving circles between a random start and goal (see module docstring)."""

    name = "maze"

    def __init__(self, config: MazeWorldConfig = MazeWorldConfig(), model: PointMass = None):
        super().__init__(model or PointMass(), config.goal_tolerance, config.max_steps)
        self.config = config

    def reset(self, seed: int) -> None:
        rng = np.random.default_rng(seed)
        c = self.config
        while True:
            start = rng.uniform(0.05 * c.size, 0.95 * c.size, 2)
            goal = rng.uniform(0.05 * c.size, 0.95 * c.size, 2)
            if np.linalg.norm(goal - start) >= c.min_separation:
                break
        self.goal = goal
        lo = np.minimum(start, goal)
        hi = np.maximum(start, goal)
        # The region between start and goal, at least 300 px wide in both directions.
        mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 150.0)
        self.region = (mid - half, mid + half)
        centers, radii = [], []
        while len(centers) < c.obstacles:
            r = rng.uniform(*c.radius)
            p = rng.uniform(self.region[0], self.region[1])
            if min(np.linalg.norm(p - start), np.linalg.norm(p - goal)) > r + c.clearance:
                centers.append(p)
                radii.append(r)
        self.centers = np.array(centers).reshape(-1, 2)
        self.radii = np.array(radii)
        n_moving = int(round(c.moving_fraction * c.obstacles))
        ang = rng.uniform(0, 2 * np.pi, c.obstacles)
        spd = rng.uniform(*c.speed, c.obstacles)
        spd[n_moving:] = 0.0
        self.vel = np.stack([np.cos(ang), np.sin(ang)], axis=1) * spd[:, None]
        self._start(start)

    def _move_obstacles(self):
        p = self.centers + self.vel
        lo, hi = self.region
        out = (p < lo) | (p > hi)
        self.vel = np.where(out, -self.vel, self.vel)
        self.centers = np.clip(p, lo, hi)

    def context(self) -> Context:
        return Context(
            goal=self.goal.copy(),
            spheres=Spheres(self.centers.copy(), self.radii.copy(), self.vel.copy()),
            time=float(self.t),
        )


WORLDS = {"box": BoxWorld, "maze": MazeWorld}
