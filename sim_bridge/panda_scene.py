"""The paper's manipulation environment (Sec. V, "Manipulation Environment") in PyBullet.

A Panda stands on a table (top at ``z = 0``, the robot base at the origin) surrounded by four
boxes at the corners of a square around the base (angles -135, -45, 45, 135 deg, distance
``box_distance``). Each episode, seeded with ``np.random.default_rng(seed)``, picks an
intermediate box and a distinct goal box; the arm first has to bring its end effector (the
``panda_grasptarget`` point) to ``goal_height`` above the intermediate box's top, then to the
same point above the goal box. A target counts as reached within ``goal_tolerance``.

Obstacles (``n_obstacles`` spheres) block the arm's way from the intermediate to the goal box
("placed between them ... obstruct the path of the 7DoF manipulator", paper). Their anchors
lie on a way between the two targets, at a fraction in ``path_fraction`` of it, within
``lateral`` of it horizontally and at a height in ``path_height``, away from both targets, the
boxes, the base's vertical axis and the arm's start pose (rejection sampling). ``path`` says
what the way is:

- ``hand`` (default): where the arm actually sweeps. Between neighbouring boxes the hand swings
  around the base on an arc (radius ~0.5-0.6 m, at 0.29-0.33 m height) with the forearm inside
  and above it, so the way is the horizontal arc of radius ``arc_radius`` about the base's
  axis, the short way from one target's bearing to the other's (lateral = radial offset).
  Between opposite boxes the hand cuts across, passing the base column at ~0.12 m, so the way
  is the straight segment between the targets, the part clear of the column by
  ``axis_clearance``.
- ``segment``: always the straight segment between the targets (where a myopic attractor
  pulls the hand); for opposite boxes most of it is the base column, so the spheres end up
  near the targets.

With ``cluster > 0`` the anchors crowd on one seeded stretch of the way (``+-cluster`` of its
length around a point drawn in ``path_fraction``; a new stretch after 200 rejected draws), a
wall across the hand's way in front of which a fixed blend of attractor and repulsors stalls
(a local minimum of several links against several spheres), as in the paper's Fig. 4.

- ``static``: 0..5 spheres at rest at the anchors.
- ``dynamic``: 1..5 spheres moving at constant velocity (speed in ``speed``), each bouncing
  (velocity reversed) at the ends of a segment of half length ``travel`` through its anchor,
  across the way (a random direction in the plane of the vertical and the way's horizontal
  normal), so it stays in the path between the boxes.

Control: every ``step(acc)`` integrates the commanded joint acceleration (7,) [rad/s^2] for
``1 / control_hz`` seconds with :meth:`PandaModel.integrate` (the official Panda limits) and
writes the state into PyBullet with ``resetJointState`` (no dynamics: the arm is kinematically
driven, as a position-controlled Panda). Collisions are PyBullet's own: ``getClosestPoints``
at distance 0 between the robot's links and the boxes, spheres, table and floor, and between
robot links on non-neighbouring bodies (self-collision); never the experts' sphere geometry.
A collision is recorded (``collided``, ``collisions``) and the episode goes on, as in the paper
where success and safety are separate rates. The episode ends at the final target (success) or
after ``max_time``.

The scene runs in ``DIRECT`` mode (headless); :meth:`PandaScene.render` uses the TinyRenderer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np
import pybullet as pb
import pybullet_data

from hipbi_ros.core.exceptions import (
    ConfigError,
    ShapeError,
    check_choice,
    check_finite,
    check_range,
)
from hipbi_ros.core.models.panda import ARM_JOINTS, BODIES, FINGER_OPENING, Q_HOME, PandaModel
from hipbi_ros.core.types import Boxes, Context, Spheres

SETTINGS = ("static", "dynamic")
PHASES = ("intermediate", "final")
PATHS = ("hand", "segment")
#: Box placements around the base [deg].
BOX_ANGLES = (-135.0, -45.0, 45.0, 135.0)


@dataclass(frozen=True)
class PandaSceneConfig:
    """Scene geometry [m], motion [m/s] and episode timing [s].

    Attributes:
        control_hz: control (and simulation) rate [Hz].
        max_time: episode length [s].
        goal_tolerance: target radius [m]; goal_height: target above a box's top [m].
        box_distance: horizontal distance of the box centres from the base [m].
        box_half: half extents of the boxes [m].
        table_half: half extents of the table top (its top face at z = 0) [m].
        floor_depth: floor plane below the table top [m].
        sphere_radius: range of obstacle radii [m].
        path: the way the anchors lie on, ``hand`` or ``segment`` (module docstring).
        arc_radius: radius of the way around the base between neighbouring boxes [m].
        path_fraction: where along the way from the intermediate to the goal target the
            anchors lie; cluster: if > 0, the anchors crowd within this fraction of one
            seeded point of that range (a wall across the way), else they spread over it
            (module docstring);
            lateral: their horizontal offset across it [m]; path_height: range of their
            height [m]; axis_clearance: minimum gap to the base's vertical axis [m].
        target_clearance: minimum gap between a sphere and either target [m].
        speed: range of the dynamic spheres' speeds [m/s]; travel: half length of the segment
            each bounces along [m].
        start: start configuration (7,) [rad].
    """

    control_hz: float = 100.0
    max_time: float = 20.0
    goal_tolerance: float = 0.05
    goal_height: float = 0.12
    box_distance: float = 0.6
    box_half: tuple = (0.1, 0.1, 0.1)
    table_half: tuple = (0.9, 0.9, 0.02)
    floor_depth: float = 0.75
    sphere_radius: tuple = (0.04, 0.07)
    path: str = "hand"
    arc_radius: float = 0.54
    path_fraction: tuple = (0.3, 0.7)
    cluster: float = 0.08
    lateral: float = 0.12
    path_height: tuple = (0.2, 0.42)
    axis_clearance: float = 0.15
    target_clearance: float = 0.12
    speed: tuple = (0.05, 0.2)
    travel: float = 0.15
    start: tuple = tuple(Q_HOME)

    def __post_init__(self):
        check_range("control_hz", self.control_hz, 0.0, low_open=True)
        check_range("max_time", self.max_time, 0.0, low_open=True)
        check_range("goal_tolerance", self.goal_tolerance, 0.0, low_open=True)
        check_range("box_distance", self.box_distance, 0.2, 0.85)
        check_choice("path", self.path, PATHS)
        check_range("arc_radius", self.arc_radius, 0.2, 0.85)
        check_range("lateral", self.lateral, 0.0)
        check_range("cluster", self.cluster, 0.0, 1.0)
        check_range("axis_clearance", self.axis_clearance, 0.0)
        check_range("target_clearance", self.target_clearance, 0.0)
        check_range("travel", self.travel, 0.0)
        check_range("path_fraction[1]", self.path_fraction[1], 0.0, 1.0)
        for name in ("sphere_radius", "path_height", "path_fraction", "speed"):
            lo, hi = getattr(self, name)
            check_range(f"{name}[0]", lo, 0.0)
            check_range(f"{name}[1]", hi, lo)
        if len(self.start) != 7:
            raise ShapeError(f"start: expected 7 joint positions, got {len(self.start)}")


class Contact(NamedTuple):
    """One PyBullet contact: robot link name, what it touched, penetration depth [m] (<= 0)."""

    link: str
    other: str
    distance: float


class PandaScene:
    """The manipulation environment (see module docstring).

    Args:
        config: scene configuration.
        model: the kinematic model used for integration (default: a new :class:`PandaModel`).
    """

    def __init__(self, config: Optional[PandaSceneConfig] = None, model=None):
        self.config = config or PandaSceneConfig()
        self.model = model or PandaModel()
        self.dt = 1.0 / self.config.control_hz
        self._cid = pb.connect(pb.DIRECT)
        self._build_static()
        self._spheres_ids: list = []
        self.reset(0, "static", 0)

    # -- PyBullet world ------------------------------------------------------------------------
    def _build_static(self):
        c = self.config
        cid = self._cid
        urdf = f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf"
        self.robot = pb.loadURDF(urdf, [0, 0, 0], useFixedBase=True, physicsClientId=cid)
        names = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=cid)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=cid)
            names[info[1].decode()] = i
            names[info[12].decode()] = i
        self._joint_ids = [names[j] for j in ARM_JOINTS]
        self._finger_ids = [names["panda_finger_joint1"], names["panda_finger_joint2"]]
        self._ee_link = names["panda_grasptarget"]
        self._link_names = {-1: "panda_link0"}
        for name, i in names.items():
            if name.startswith("panda_") and "joint" not in name:
                self._link_names[i] = name
        self._self_pairs = self._self_collision_link_pairs()

        half_t = np.asarray(c.table_half, float)
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half_t, physicsClientId=cid)
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half_t, rgbaColor=[0.55, 0.42, 0.3, 1], physicsClientId=cid
        )
        self.table = pb.createMultiBody(0, shape, vis, [0, 0, -half_t[2]], physicsClientId=cid)
        floor_shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        self.floor = pb.createMultiBody(0, floor_shape, -1, [0, 0, -c.floor_depth],
                                        physicsClientId=cid)
        half_b = np.asarray(c.box_half, float)
        ang = np.deg2rad(BOX_ANGLES)
        self.box_centers = np.stack(
            [c.box_distance * np.cos(ang), c.box_distance * np.sin(ang), np.full(4, half_b[2])],
            axis=1,
        )
        self.box_half = np.tile(half_b, (4, 1))
        self.targets = self.box_centers + [0.0, 0.0, half_b[2] + c.goal_height]
        self.boxes = []
        for center in self.box_centers:
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half_b, physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half_b, rgbaColor=[0.6] * 3 + [1],
                                       physicsClientId=cid)
            self.boxes.append(pb.createMultiBody(0, shape, vis, center, physicsClientId=cid))
        self._obstacle_names = {self.table: "table", self.floor: "floor"}
        self._obstacle_names.update({b: f"box{i}" for i, b in enumerate(self.boxes)})

    def _self_collision_link_pairs(self) -> list:
        """PyBullet link pairs on non-neighbouring bodies (rigidly joined links excluded)."""
        body_of = {}
        for idx, name in self._link_names.items():
            for b, group in enumerate(BODIES):
                if name in group:
                    body_of[idx] = b
        shaped = [
            i for i in body_of
            if pb.getCollisionShapeData(self.robot, i, physicsClientId=self._cid)
        ]
        return [
            (i, j) for i in shaped for j in shaped
            if i < j and abs(body_of[i] - body_of[j]) >= 2
        ]

    def close(self):
        """Disconnect from PyBullet."""
        if self._cid is not None and pb.isConnected(self._cid):
            pb.disconnect(self._cid)
        self._cid = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: pybullet may be gone.
            pass

    # -- episode -------------------------------------------------------------------------------
    def reset(self, seed: int, setting: str = "static", n_obstacles: int = 0):
        """Start a seeded episode.

        Args:
            seed: episode seed (boxes, sphere placement and motion).
            setting: ``static`` or ``dynamic``.
            n_obstacles: number of spheres, 0..5 (static) or 1..5 (dynamic).

        Raises:
            UnknownNameError: unknown setting. ConfigError: n_obstacles out of range.
        """
        check_choice("setting", setting, SETTINGS)
        check_range("n_obstacles", n_obstacles, 1 if setting == "dynamic" else 0, 5)
        if int(n_obstacles) != n_obstacles:
            raise ConfigError(f"n_obstacles: expected an integer, got {n_obstacles!r}")
        c = self.config
        rng = np.random.default_rng(seed)
        self.seed, self.setting = seed, setting
        self.intermediate_box, self.goal_box = (int(i) for i in rng.choice(4, 2, replace=False))
        self.q = np.asarray(c.start, float)[None].copy()
        self.qd = np.zeros((1, 7))
        self.t = 0.0
        self.steps = 0
        self.phase = "intermediate"
        self.collided = False
        self.collisions = 0
        self.contacts: list = []
        self.success = False
        self.reached_intermediate_at: Optional[int] = None
        self.min_joint_margin = np.full(7, np.inf)
        self._apply_state()
        self._place_spheres(rng, int(n_obstacles))
        self._color_boxes()
        self.ee_path = [self.ee_position()]
        self._check_collisions()

    def _place_spheres(self, rng: np.random.Generator, n: int):
        c = self.config
        for b in self._spheres_ids:
            pb.removeBody(b, physicsClientId=self._cid)
        self._spheres_ids = []
        way = self._way()
        centers, radii, axes, amps, offs, rates = [], [], [], [], [], []
        dynamic = self.setting == "dynamic"
        lo, hi = c.path_fraction
        tries = 0
        while len(centers) < n:
            if c.cluster > 0.0 and tries % 200 == 0:
                # One stretch of the way, where the spheres crowd into a wall (a new stretch
                # when this one is full or blocked, e.g. by the base column).
                mid = rng.uniform(*c.path_fraction)
                lo = max(c.path_fraction[0], mid - c.cluster)
                hi = min(c.path_fraction[1], mid + c.cluster)
            tries += 1
            if tries > 5000:
                raise RuntimeError(f"could not place {n} spheres (seed {self.seed})")
            p, side = way(rng.uniform(lo, hi))
            p = p + rng.uniform(-c.lateral, c.lateral) * side
            p[2] = rng.uniform(*c.path_height)
            r = rng.uniform(*c.sphere_radius)
            u, amp = np.zeros(3), 0.0
            if dynamic:
                phi = rng.uniform(0.0, 2 * np.pi)
                u = np.cos(phi) * side + np.sin(phi) * np.array([0.0, 0.0, 1.0])
                amp = c.travel
            sweep = p + np.linspace(-amp, amp, 9)[:, None] * u
            if not self._free(sweep, r, centers, radii):
                continue
            centers.append(p)
            radii.append(r)
            axes.append(u)
            amps.append(amp)
            offs.append(rng.uniform(-amp, amp) if dynamic else 0.0)
            rates.append(rng.choice([-1.0, 1.0]) * rng.uniform(*c.speed) if dynamic else 0.0)
        self._anchor = np.array(centers).reshape(-1, 3)
        self._axis = np.array(axes).reshape(-1, 3)
        self._amp = np.array(amps)
        self._off = np.array(offs)
        self._rate = np.array(rates)
        self.sphere_radii = np.array(radii)
        self._update_sphere_state()
        for p, r in zip(self.sphere_centers, self.sphere_radii):
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=self._cid)
            vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=r, rgbaColor=[0.35, 0.35, 0.4, 1],
                                       physicsClientId=self._cid)
            body = pb.createMultiBody(0, shape, vis, p, physicsClientId=self._cid)
            self._spheres_ids.append(body)

    def _way(self):
        """The anchors' way (``config.path``): ``f -> (point (3,) [m], horizontal normal (3,))``.

        ``f`` in [0, 1] runs from the intermediate (0) to the goal target (1).
        """
        c = self.config
        t0 = self.targets[self.intermediate_box]
        t1 = self.targets[self.goal_box]
        a0, a1 = np.arctan2(t0[1], t0[0]), np.arctan2(t1[1], t1[0])
        turn = np.angle(np.exp(1j * (a1 - a0)))  # the short way, in (-pi, pi]
        if c.path == "hand" and abs(turn) < 0.75 * np.pi:  # neighbouring boxes: the arc

            def arc(f):
                a = a0 + f * turn
                radial = np.array([np.cos(a), np.sin(a), 0.0])
                p = c.arc_radius * radial
                p[2] = (1 - f) * t0[2] + f * t1[2]
                return p, radial

            return arc
        along = t1 - t0
        side = np.cross([0.0, 0.0, 1.0], along)
        side /= np.linalg.norm(side)
        return lambda f: (t0 + f * along, side)

    def _free(self, sweep, r, centers, radii) -> bool:
        """Whether a sphere of radius r at any of the ``sweep`` centres (N, 3) is out of the way.

        Checks the gap to both targets, the table, the boxes, the base's axis, the arm's start
        pose, and that the anchor (the middle centre) is clear of the anchors placed before.
        """
        c = self.config
        for t in (self.targets[self.intermediate_box], self.targets[self.goal_box]):
            if np.min(np.linalg.norm(sweep - t, axis=1)) - r < c.target_clearance:
                return False
        if np.min(sweep[:, 2]) - r < 0.05:  # above the table
            return False
        if np.min(np.linalg.norm(sweep[:, :2], axis=1)) - r < c.axis_clearance:
            return False  # off the robot's column
        for bc, bh in zip(self.box_centers, self.box_half):
            u = np.maximum(np.abs(sweep - bc) - bh, 0.0)
            if np.min(np.linalg.norm(u, axis=1)) < r + 0.03:
                return False
        # Anchors apart (static spheres do not overlap; moving ones may pass through each other).
        anchor = sweep[sweep.shape[0] // 2]
        for q, rq in zip(centers, radii):
            if np.linalg.norm(anchor - q) < r + rq + 0.02:
                return False
        kin = self.model.kinematics(self.q, self.qd)
        pts, rad = kin.points[0, 1:], kin.radii[1:]
        near = np.linalg.norm(sweep[:, None] - pts[None], axis=-1) - rad
        return bool(np.all(near > r + 0.05))

    def _color_boxes(self):
        for i, b in enumerate(self.boxes):
            color = [0.6, 0.6, 0.6, 1]
            if i == self.intermediate_box:
                color = [1.0, 0.55, 0.0, 1]
            elif i == self.goal_box:
                color = [0.1, 0.75, 0.2, 1]
            pb.changeVisualShape(b, -1, rgbaColor=color, physicsClientId=self._cid)

    # -- state ---------------------------------------------------------------------------------
    def _apply_state(self):
        for k, j in enumerate(self._joint_ids):
            pb.resetJointState(self.robot, j, self.q[0, k], self.qd[0, k],
                               physicsClientId=self._cid)
        for j in self._finger_ids:
            pb.resetJointState(self.robot, j, FINGER_OPENING, 0.0, physicsClientId=self._cid)

    def state(self):
        """Joint state ``(q (7,) [rad], qd (7,) [rad/s])`` (copies)."""
        return self.q[0].copy(), self.qd[0].copy()

    @property
    def target(self) -> np.ndarray:
        """The current target point, (3,) [m]."""
        box = self.intermediate_box if self.phase == "intermediate" else self.goal_box
        return self.targets[box].copy()

    @property
    def final_target(self) -> np.ndarray:
        """The goal box's target point, (3,) [m]."""
        return self.targets[self.goal_box].copy()

    @property
    def done(self) -> bool:
        """Final target reached, or time is up."""
        return self.success or self.steps >= self.max_steps

    @property
    def max_steps(self) -> int:
        return int(round(self.config.max_time * self.config.control_hz))

    def ee_position(self) -> np.ndarray:
        """End-effector point from PyBullet (``panda_grasptarget``), (3,) [m]."""
        ls = pb.getLinkState(self.robot, self._ee_link, computeForwardKinematics=True,
                             physicsClientId=self._cid)
        return np.array(ls[4])

    def goal_distance(self) -> float:
        """Distance of the end effector to the current target [m]."""
        return float(np.linalg.norm(self.ee_position() - self.target))

    def final_distance(self) -> float:
        """Distance of the end effector to the final target [m] (L2D)."""
        return float(np.linalg.norm(self.ee_position() - self.final_target))

    def context(self) -> Context:
        """What the experts and the planner see now (the targets and boxes do not move)."""
        return Context(
            goal=self.target,
            goal_velocity=np.zeros(3),
            spheres=Spheres(self.sphere_centers.copy(), self.sphere_radii.copy(),
                            self.sphere_vel.copy()),
            boxes=Boxes(self.box_centers.copy(), self.box_half.copy(), np.zeros((4, 3))),
            floor_height=0.0,
            time=self.t,
        )

    # -- stepping ------------------------------------------------------------------------------
    def step(self, acc) -> None:
        """Apply joint accelerations ``acc`` (7,) [rad/s^2] for one control period.

        Raises:
            ShapeError: acc is not (7,). NonFiniteError: NaN / inf in acc.
        """
        acc = np.asarray(acc, dtype=float)
        if acc.shape not in ((7,), (1, 7)):
            raise ShapeError(f"acc: expected shape (7,), got {acc.shape}")
        check_finite("acc", acc)
        self.q, self.qd, _ = self.model.integrate(self.q, self.qd, acc.reshape(1, 7), self.dt)
        margin = np.minimum(self.q[0] - self.model.q_min, self.model.q_max - self.q[0])
        self.min_joint_margin = np.minimum(self.min_joint_margin, margin)
        self._move_spheres()
        self._apply_state()
        self.t += self.dt
        self.steps += 1
        self._check_collisions()
        ee = self.ee_position()
        self.ee_path.append(ee)
        if np.linalg.norm(ee - self.target) < self.config.goal_tolerance:
            if self.phase == "intermediate":
                self.phase = "final"
                self.reached_intermediate_at = self.steps
            else:
                self.success = True

    def _update_sphere_state(self):
        self.sphere_centers = self._anchor + self._off[:, None] * self._axis
        self.sphere_vel = self._rate[:, None] * self._axis

    def _move_spheres(self):
        """Constant velocity along each sphere's axis, reflected at +-travel (a bounce)."""
        if not np.any(self._rate):
            return
        off = self._off + self.dt * self._rate
        over = np.abs(off) > self._amp
        self._off = np.where(over, np.sign(off) * 2 * self._amp - off, off)
        self._rate = np.where(over, -self._rate, self._rate)
        self._update_sphere_state()
        for b, c in zip(self._spheres_ids, self.sphere_centers):
            pb.resetBasePositionAndOrientation(b, c, [0, 0, 0, 1], physicsClientId=self._cid)

    def contacts_now(self) -> list:
        """PyBullet contacts of the robot now: obstacles, table, floor and itself."""
        cid, out = self._cid, []
        others = [self.table, self.floor, *self.boxes, *self._spheres_ids]
        for body in others:
            for cp in pb.getClosestPoints(self.robot, body, 0.0, physicsClientId=cid):
                if cp[8] > 0.0 or (body == self.table and cp[3] == -1):
                    continue  # the base stands on the table
                name = self._obstacle_names.get(body) or f"sphere{self._spheres_ids.index(body)}"
                out.append(Contact(self._link_names.get(cp[3], str(cp[3])), name, cp[8]))
        for i, j in self._self_pairs:
            for cp in pb.getClosestPoints(self.robot, self.robot, 0.0, linkIndexA=i,
                                          linkIndexB=j, physicsClientId=cid):
                if cp[8] <= 0.0:
                    out.append(Contact(self._link_names[i], self._link_names[j], cp[8]))
                    break
        return out

    def _check_collisions(self):
        found = self.contacts_now()
        if found:
            self.collided = True
            self.collisions += 1
            if len(self.contacts) < 20:
                self.contacts.append((self.steps, found[0]))

    # -- rendering -----------------------------------------------------------------------------
    def show(self, q, sphere_centers=None):
        """Pose the arm at ``q`` (7,) [rad] at rest and the spheres at ``sphere_centers``.

        For replaying recorded states (rendering); the episode's bookkeeping (time, phase,
        collisions) is left as it is.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise ShapeError(f"q: expected shape (7,), got {q.shape}")
        check_finite("q", q)
        self.q, self.qd = q[None].copy(), np.zeros((1, 7))
        self._apply_state()
        if sphere_centers is not None:
            c = np.asarray(sphere_centers, dtype=float)
            if c.shape != self.sphere_centers.shape:
                raise ShapeError(
                    f"sphere_centers: expected shape {self.sphere_centers.shape}, got {c.shape}"
                )
            self.sphere_centers = c.copy()
            for b, x in zip(self._spheres_ids, c):
                pb.resetBasePositionAndOrientation(b, x, [0, 0, 0, 1], physicsClientId=self._cid)

    def camera(self, width: int, height: int):
        """View and projection matrices of the render camera (column-major 4x4 lists)."""
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[0.0, 0.0, 0.25], distance=1.9, yaw=30.0, pitch=-40.0, roll=0.0,
            upAxisIndex=2, physicsClientId=self._cid,
        )
        proj = pb.computeProjectionMatrixFOV(fov=50.0, aspect=width / height, nearVal=0.05,
                                             farVal=6.0, physicsClientId=self._cid)
        return view, proj

    def render(self, width: int = 320, height: int = 240) -> np.ndarray:
        """An RGB image of the scene, (height, width, 3) uint8, from the TinyRenderer."""
        check_range("width", width, 16, 4096)
        check_range("height", height, 16, 4096)
        view, proj = self.camera(width, height)
        img = pb.getCameraImage(int(width), int(height), view, proj,
                                renderer=pb.ER_TINY_RENDERER, physicsClientId=self._cid)
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (int(height), int(width), 4))
        return rgba[..., :3].copy()

    def project(self, points, width: int, height: int) -> np.ndarray:
        """Pixel coordinates (u, v) of world points (N, 3) in :meth:`render`'s image, (N, 2)."""
        view, proj = self.camera(width, height)
        V = np.asarray(view).reshape(4, 4).T
        Pm = np.asarray(proj).reshape(4, 4).T
        pts = np.asarray(points, float).reshape(-1, 3)
        h = np.c_[pts, np.ones(len(pts))] @ (Pm @ V).T
        ndc = h[:, :3] / h[:, 3:4]
        return np.stack([(ndc[:, 0] + 1) * 0.5 * width, (1 - ndc[:, 1]) * 0.5 * height], axis=1)
