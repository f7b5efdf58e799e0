"""Franka Emika Panda: batched kinematics of the end effector and of collision spheres.

The model is built with pinocchio from the URDF shipped in ``pybullet_data``
(``franka_panda/panda.urdf``), reduced to the seven arm joints: the two finger joints are locked
with ``pin.buildReducedModel`` at ``finger_opening`` (so the fingers become fixed frames on
joint 7). The URDF is located through ``importlib.util.find_spec("pybullet_data")``; the core
never imports pybullet.

Robot points (the ``P`` axis of :class:`~hipbi_ros.core.types.Kinematics`):

- index 0: the end effector, the origin of the URDF frame ``panda_grasptarget`` - 0.105 m
  along the hand's z axis from ``panda_hand``, i.e. 0.212 m from the joint-7 flange, the point
  between the finger tips. Radius 0.
- indices 1..: the collision spheres of :data:`COLLISION_SPHERES` (link, centre in the link
  frame [m], radius [m]), fitted to the URDF's convex collision meshes (covering every mesh
  surface point to within 1.3 cm and sticking out of the hull by at most 1.5 cm). The base
  ``panda_link0`` is covered to within 5 cm (its bottom rim), its spheres lifted 1 cm clear
  of the table it stands on (no clearance to the table top is negative at rest); they do not
  move (zero Jacobian) and serve self-collision only: :attr:`PandaModel.arm_points` lists the
  points that move.

Kinematics is evaluated for a whole batch of K configurations in numpy: pinocchio supplies the
joint placements, axes and frame placements once; the forward kinematics is then seven batched
rotations, the position Jacobian of point ``p`` on the body of joint ``j`` has the columns
``z_i x (p - o_i)`` for the joints ``i`` supporting ``j`` (``z_i`` world axis, ``o_i`` world
origin of joint ``i``; frame LOCAL_WORLD_ALIGNED, position rows), and ``Jdot qdot`` is the
classical acceleration of the point at ``qdd = 0``,

    Jdot qdot = sum_i  qd_i (Omega_i x z_i) x (p - o_i) + (qd_i z_i) x (pdot - odot_i),

with ``Omega_i`` the angular velocity of body ``i``. :meth:`PandaModel.kinematics_reference`
computes the same with pinocchio's own ``forwardKinematics`` / ``getFrameJacobian`` /
``getFrameClassicalAcceleration``, one configuration at a time; the tests hold the two equal.

Limits are Franka's official "Limits for Panda" (libfranka 0.9.x), not the URDF's wider hard
limits: see :data:`Q_MIN` ... :data:`DDDQ_MAX`.
"""

from __future__ import annotations

import importlib.util
import os
from typing import NamedTuple, Optional, Sequence

import numpy as np

from hipbi_ros.core.exceptions import ConfigError, ShapeError, check_finite, check_range
from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.types import Kinematics

#: Arm joint names, in the order of ``q``.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Official position limits [rad] (Franka "Limits for Panda"; the URDF's are wider).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: Official velocity limits [rad/s].
DQ_MAX = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
#: Official acceleration limits [rad/s^2].
DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: Official jerk limits [rad/s^3] (for reference; :meth:`PandaModel.integrate` limits up to
#: acceleration, the controller's 100 Hz acceleration steps stay far below these).
DDDQ_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
#: Official torque limits [Nm] (for reference only; the model is kinematic).
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: A comfortable ready pose inside the limits [rad] (franka_ros ``ready`` pose).
Q_HOME = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
#: Opening of each finger [m] at which the finger joints are locked (URDF range [0, 0.04]).
FINGER_OPENING = 0.04
#: URDF frame whose origin is the end-effector point.
EE_FRAME = "panda_grasptarget"


class SphereSpec(NamedTuple):
    """One collision sphere.

    Attributes:
        link: URDF link the sphere is attached to.
        center: centre in the link frame, (3,) [m].
        radius: [m].
    """

    link: str
    center: tuple
    radius: float


def _mirror(specs: Sequence[SphereSpec], link: str) -> tuple:
    # The right finger's collision mesh is the left one turned by pi about z.
    return tuple(SphereSpec(link, (-c[0], -c[1], c[2]), r) for _, c, r in specs)


_FINGER = (
    SphereSpec("panda_leftfinger", (0.0, 0.008, 0.043), 0.015),
    SphereSpec("panda_leftfinger", (0.0, 0.015, 0.016), 0.022),
)

#: Collision spheres (link, centre in the link frame [m], radius [m]): 3 per link on links 0-4,
#: 4 on link 5, 3 on links 6 and 7, 4 on the hand and 2 per finger (33).
COLLISION_SPHERES = (
    SphereSpec("panda_link0", (-0.009, 0.0, 0.095), 0.085),
    SphereSpec("panda_link0", (-0.093, -0.031, 0.058), 0.048),
    SphereSpec("panda_link0", (-0.094, 0.032, 0.058), 0.048),
    SphereSpec("panda_link1", (0.0, -0.054, -0.002), 0.070),
    SphereSpec("panda_link1", (0.0, -0.032, -0.066), 0.070),
    SphereSpec("panda_link1", (0.0, -0.003, -0.137), 0.070),
    SphereSpec("panda_link2", (0.0, -0.002, 0.054), 0.070),
    SphereSpec("panda_link2", (0.0, -0.064, 0.033), 0.070),
    SphereSpec("panda_link2", (0.0, -0.138, 0.004), 0.070),
    SphereSpec("panda_link3", (0.0, 0.0, -0.071), 0.065),
    SphereSpec("panda_link3", (0.036, 0.021, -0.052), 0.072),
    SphereSpec("panda_link3", (0.080, 0.043, -0.002), 0.068),
    SphereSpec("panda_link4", (-0.003, 0.003, 0.043), 0.068),
    SphereSpec("panda_link4", (-0.047, 0.054, 0.021), 0.072),
    SphereSpec("panda_link4", (-0.082, 0.073, 0.0), 0.065),
    SphereSpec("panda_link5", (0.0, 0.065, -0.003), 0.064),
    SphereSpec("panda_link5", (0.0, 0.049, -0.069), 0.067),
    SphereSpec("panda_link5", (0.0, 0.035, -0.141), 0.068),
    SphereSpec("panda_link5", (0.0, 0.006, -0.208), 0.068),
    SphereSpec("panda_link6", (0.005, 0.0, 0.015), 0.055),
    SphereSpec("panda_link6", (0.074, 0.038, 0.003), 0.055),
    SphereSpec("panda_link6", (0.086, -0.007, 0.001), 0.058),
    SphereSpec("panda_link7", (0.035, 0.035, 0.081), 0.037),
    SphereSpec("panda_link7", (0.007, -0.015, 0.079), 0.042),
    SphereSpec("panda_link7", (-0.014, 0.008, 0.079), 0.042),
    SphereSpec("panda_hand", (0.0, 0.001, 0.021), 0.043),
    SphereSpec("panda_hand", (0.0, 0.064, 0.027), 0.040),
    SphereSpec("panda_hand", (0.0, -0.065, 0.044), 0.036),
    SphereSpec("panda_hand", (0.0, -0.066, 0.005), 0.035),
    *_FINGER,
    *_mirror(_FINGER, "panda_rightfinger"),
)

#: Rigid bodies of the reduced model, base to tip; links on one body never collide with each
#: other, and neither do neighbours (they touch at the joint).
BODIES = (
    ("panda_link0",),
    ("panda_link1",),
    ("panda_link2",),
    ("panda_link3",),
    ("panda_link4",),
    ("panda_link5",),
    ("panda_link6",),
    ("panda_link7", "panda_link8", "panda_hand", "panda_leftfinger", "panda_rightfinger"),
)

#: Body pairs the self-collision expert watches (indices into :data:`BODIES`): the
#: non-neighbouring pairs whose sphere clearance drops below 3 cm somewhere within the official
#: limits (minimum over 20000 seeded uniform configurations). Left out, as the "Never" entries
#: of franka_description's SRDF: base-link2/3/4 (>= 3.9 cm), link1-link3/4 (>= 9.5 cm),
#: link2-link4 (4.1 cm), link3-link5/6/hand (>= 4.1 cm), link4-link6 (12 cm).
SELF_COLLISION_BODY_PAIRS = (
    (0, 5), (0, 6), (0, 7),
    (1, 5), (1, 6), (1, 7),
    (2, 5), (2, 6), (2, 7),
    (4, 7),
    (5, 7),
)


def point_bodies(spheres: Sequence[SphereSpec] = COLLISION_SPHERES) -> np.ndarray:
    """Body index (into :data:`BODIES`) of every robot point: end effector, then ``spheres``."""
    body_of = {link: b for b, group in enumerate(BODIES) for link in group}
    links = [EE_FRAME] + [s.link for s in spheres]
    bad = [link for link in links[1:] if link not in body_of]
    if bad:
        raise ConfigError(f"spheres: links {bad} belong to none of the bodies {BODIES}")
    return np.array([body_of.get(link, body_of["panda_hand"]) for link in links])


def self_collision_pairs(
    spheres: Sequence[SphereSpec] = COLLISION_SPHERES, body_pairs=SELF_COLLISION_BODY_PAIRS
) -> np.ndarray:
    """Robot-point index pairs ``(i, j)``, ``i < j``, of spheres on watched body pairs, (Q, 2).

    Indices count the end effector as point 0, as in :meth:`PandaModel.kinematics`.
    """
    b = point_bodies(spheres)
    watched = {tuple(sorted(bp)) for bp in body_pairs}
    P = b.shape[0]
    out = [(i, j) for i in range(1, P) for j in range(i + 1, P)
           if tuple(sorted((b[i], b[j]))) in watched]
    return np.array(out, dtype=int).reshape(-1, 2)


def default_urdf_path() -> str:
    """Path of ``franka_panda/panda.urdf`` inside the installed ``pybullet_data`` package.

    Raises:
        ConfigError: pybullet_data is not installed or has no Panda URDF.
    """
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("urdf_path: pybullet_data is not installed; pass the Panda URDF path")
    root = list(spec.submodule_search_locations)[0]
    path = os.path.join(root, "franka_panda", "panda.urdf")
    if not os.path.isfile(path):
        raise ConfigError(f"urdf_path: no Panda URDF at {path}")
    return path


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over axis 1 of (K, 3, N) arrays (faster than np.cross at these sizes)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


class PandaModel(RobotModel):
    """The Panda arm (7 joints) as the experts see it.

    Args:
        urdf_path: Panda URDF; default :func:`default_urdf_path`.
        spheres: collision-sphere table; default :data:`COLLISION_SPHERES`.
        finger_opening: opening of each locked finger [m], in [0, 0.04].
        margin: distance kept from the official position limits by :meth:`integrate` [rad]
            (``q_min = Q_MIN + margin``, ``q_max = Q_MAX - margin``), >= 0.

    Attributes:
        dof: 7.
        q_min, q_max: enforced position bounds, (7,) [rad].
        v_max: (7,) [rad/s] (:data:`DQ_MAX`); a_max: (7,) [rad/s^2] (:data:`DDQ_MAX`).
        radii: radius of each robot point, (P,) [m] (0 for the end effector).
        point_links: URDF link of each robot point, P names.
        point_bodies: index into :data:`BODIES` of each robot point, (P,).
        arm_points: indices of the points that move with the joints (all but the base).
        pin_model: the reduced pinocchio model (7 joints; frames for every robot point).
    """

    def __init__(
        self,
        urdf_path: Optional[str] = None,
        spheres: Sequence[SphereSpec] = COLLISION_SPHERES,
        finger_opening: float = FINGER_OPENING,
        margin: float = 0.0,
    ):
        from hipbi_ros.core.models.urdf import UrdfChain

        check_range("finger_opening", finger_opening, 0.0, 0.04)
        check_range("margin", margin, 0.0, 0.5)
        path = default_urdf_path() if urdf_path is None else str(urdf_path)
        if not os.path.isfile(path):
            raise ConfigError(f"urdf_path: no such file {path!r}")
        # Every other non-fixed joint (the two fingers) is locked at finger_opening.
        chain = UrdfChain(path, ARM_JOINTS, float(finger_opening))

        self.dof = 7
        self.joint_names = ARM_JOINTS
        self.margin = float(margin)
        self.q_min = Q_MIN + self.margin
        self.q_max = Q_MAX - self.margin
        self.v_max = DQ_MAX.copy()
        self.a_max = DDQ_MAX.copy()
        self.finger_opening = float(finger_opening)
        self.urdf_path = path
        self._chain = chain

        # Per joint (1..7): its parent and W = [R_place (a a^T) | R_place (I - a a^T) |
        # R_place [a]x | t_place], so that a joint's world frame is one product with its
        # parent's rotation, affine in (cos q, sin q) (see _frames_flat).
        parents, R_place, t_place, axes = chain.chain()
        self._parents = parents
        self._W = np.empty((7, 3, 10))
        self._axis = axes.copy()
        for i in range(7):
            a, R, t = axes[i], R_place[i], t_place[i]
            aa = np.outer(a, a)
            self._W[i] = np.hstack((R @ aa, R @ (np.eye(3) - aa), R @ _skew(a), t[:, None]))
        # support[j, i]: joint i moves body j (joint index 0 = universe, not a column).
        support = np.zeros((8, 7))
        for j in range(1, 8):
            k = j
            while k > 0:
                support[j, k - 1] = 1.0
                k = parents[k - 1]
        self._support = support

        # Robot points: the end effector, then the spheres (offsets in their joint's frame).
        if not chain.has_link(EE_FRAME):
            raise ConfigError(f"urdf_path: {path} has no frame {EE_FRAME!r}")
        j_ee, _, t_ee = chain.link_frame(EE_FRAME)
        names, offsets, parents_p, radii, links = ["ee"], [t_ee], [j_ee], [0.0], [EE_FRAME]
        for k, s in enumerate(spheres):
            if not chain.has_link(s.link):
                raise ConfigError(f"spheres[{k}]: unknown link {s.link!r}")
            check_range(f"spheres[{k}].radius", s.radius, 0.0, low_open=True)
            j, R, t = chain.link_frame(s.link)
            parents_p.append(j)
            offsets.append(R @ np.asarray(s.center, dtype=float) + t)
            names.append(f"sphere_{k}")
            radii.append(float(s.radius))
            links.append(s.link)
        self._pin = None  # (model, data, frame ids): built by pin_model on first use
        self._point_joint = np.array(parents_p, dtype=int)
        self._point_offset = np.array(offsets)
        self._point_support = support[self._point_joint]  # (P, 7)
        self.point_names = tuple(names)
        self.point_links = tuple(links)
        self.radii = np.array(radii)
        self._spheres = tuple(spheres)
        self.point_bodies = point_bodies(self._spheres)
        self.arm_points = np.flatnonzero(self._point_joint > 0)
        # Selectors on the flat frame blocks of _frames_flat: point positions and joint axes /
        # origins are single matrix products.
        P = len(names)
        self._G_points = np.zeros((32, P))
        for k, (j, off) in enumerate(zip(self._point_joint, self._point_offset)):
            self._G_points[4 * j : 4 * j + 3, k] = off
            self._G_points[4 * j + 3, k] = 1.0
        self._G_axes = np.zeros((32, 14))
        for i in range(7):
            self._G_axes[4 * (i + 1) : 4 * (i + 1) + 3, i] = self._axis[i]
            self._G_axes[4 * (i + 1) + 3, 7 + i] = 1.0

    # ------------------------------------------------------------------------------------------
    @property
    def pin_model(self):
        """The reduced pinocchio model (7 joints; a frame ``sphere_k`` per sphere), built on
        first use: the reference of :meth:`kinematics_reference` and of the tests. Nothing
        else needs pinocchio (the constants come from :class:`~hipbi_ros.core.models.urdf.\
UrdfChain`)."""
        return self._pinocchio()[0]

    def _pinocchio(self):
        if self._pin is None:
            import pinocchio as pin

            full = pin.buildModelFromUrdf(self.urdf_path)
            lock = [full.getJointId(n) for n in full.names[1:] if n not in ARM_JOINTS]
            q_ref = pin.neutral(full)
            for jid in lock:
                q_ref[full.joints[jid].idx_q] = self.finger_opening
            model = pin.buildReducedModel(full, lock, q_ref)
            frames = [model.getFrameId(EE_FRAME)]
            for k, s in enumerate(self._spheres):
                link = model.frames[model.getFrameId(s.link)]
                place = link.placement * pin.SE3(np.eye(3), np.asarray(s.center, dtype=float))
                frames.append(model.addFrame(pin.Frame(
                    f"sphere_{k}", link.parentJoint, place, pin.FrameType.OP_FRAME), False))
            self._pin = (model, model.createData(), frames)
        return self._pin

    @property
    def num_points(self) -> int:
        """Number of robot points P (end effector + spheres)."""
        return self.radii.shape[0]

    def check_state(self, q, qd):
        """Return (q, qd) as (K, 7) float arrays; raise ShapeError / NonFiniteError."""
        q, qd = super().check_state(q, qd)
        check_finite("q", q)
        check_finite("qd", qd)
        return q, qd

    def check_finite_state(self, q, qd):
        """:meth:`check_state` (which checks finiteness here too)."""
        return self.check_state(q, qd)

    def _frames_flat(self, q: np.ndarray) -> np.ndarray:
        """Joint frames as one (K, 3, 32) array of blocks ``[R_0 o_0 | R_1 o_1 | ...]``.

        Block ``j`` (columns ``4j .. 4j+3``) holds the world rotation and origin of joint ``j``
        (0 = base). Each joint costs one (3K, 3) x (3, 10) product: with ``W_i = R_place
        [a a^T | I - a a^T | [a]x | t]``, ``R_i = R_p W_i[0] + cos q_i R_p W_i[1] + sin q_i R_p
        W_i[2]`` and ``o_i = o_p + R_p t``.
        """
        K = q.shape[0]
        c = np.repeat(np.cos(q), 3, axis=0)  # (3K, 7), one row per rotation row
        s = np.repeat(np.sin(q), 3, axis=0)
        blocks = [np.tile(np.eye(3), (K, 1)), np.zeros((3 * K, 1))]
        for i in range(7):
            p = self._parents[i]
            X = blocks[2 * p] @ self._W[i]
            blocks.append(X[:, 0:3] + c[:, i : i + 1] * X[:, 3:6] + s[:, i : i + 1] * X[:, 6:9])
            blocks.append(blocks[2 * p + 1] + X[:, 9:10])
        return np.concatenate(blocks, axis=1).reshape(K, 3, 32)

    def joint_frames(self, q: np.ndarray):
        """World placement of every joint frame.

        Args:
            q: (K, 7) [rad].

        Returns:
            (R (K, 8, 3, 3), o (K, 8, 3) [m]); index 0 is the base (universe), i the frame of
            joint i (= URDF ``panda_link{i}``).
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        T = self._frames_flat(q).reshape(q.shape[0], 3, 8, 4)
        return np.moveaxis(T[..., :3], 2, 1), np.swapaxes(T[..., 3], 1, 2)

    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        """Batched kinematics of every robot point.

        Args:
            q: joint positions, (K, 7) or (7,) [rad].
            qd: joint velocities, same shape [rad/s].

        Returns:
            Kinematics with points (K, P, 3) [m], point_vel (K, P, 3) [m/s], J (K, P, 3, 7)
            [m/rad], Jdot_qdot (K, P, 3) [m/s^2], radii (P,) [m].

        Raises:
            ShapeError: q or qd is not (K, 7). NonFiniteError: NaN / inf in q or qd.
        """
        q, qd = self.check_state(q, qd)
        K, P = q.shape[0], self.num_points
        T = self._frames_flat(q)
        # Work with the xyz axis second, (K, 3, .), so that every product is a plain matmul.
        p = T @ self._G_points  # (K, 3, P) point positions
        zo = T @ self._G_axes
        z, o = zo[:, :, :7], zo[:, :, 7:]  # world joint axes and origins, (K, 3, 7)
        # Jacobian column i of point p: z_i x p + o_i x z_i, as one (P, 4) x (4, 21) product.
        M = np.zeros((K, 4, 3, 7))
        M[:, 0, 1], M[:, 0, 2] = z[:, 2], -z[:, 1]
        M[:, 1, 0], M[:, 1, 2] = -z[:, 2], z[:, 0]
        M[:, 2, 0], M[:, 2, 1] = z[:, 1], -z[:, 0]
        M[:, 3] = _cross3(o, z)
        p_aug = np.empty((K, P, 4))
        p_aug[:, :, :3] = np.swapaxes(p, 1, 2)
        p_aug[:, :, 3] = 1.0
        J = (p_aug @ M.reshape(K, 4, 21)).reshape(K, P, 3, 7)
        J *= self._point_support[None, :, None, :]
        pv = (J.reshape(K, P * 3, 7) @ qd[:, :, None]).reshape(K, P, 3)
        # Sums over the supporting joints of each body (S^T), then the classical acceleration.
        St = self._support.T  # (7, 8)
        w = qd[:, None, :] * z  # qd_i z_i
        omega = w @ St  # body angular velocities, (K, 3, 8)
        v_o = _cross3(omega[:, :, 1:], o) - _cross3(w, o) @ St[:, 1:]  # joint-origin velocities
        wz = qd[:, None, :] * _cross3(omega[:, :, 1:], z)  # qd_i zdot_i
        alpha = wz @ St
        T2 = (_cross3(wz, o) + _cross3(w, v_o)) @ St
        jp = self._point_joint
        pvt = np.swapaxes(pv, 1, 2)
        acc = _cross3(alpha[:, :, jp], p) - T2[:, :, jp] + _cross3(omega[:, :, jp], pvt)
        return Kinematics(
            np.swapaxes(p, 1, 2), pv, J, np.swapaxes(acc, 1, 2), q, qd, self.radii
        )

    def kinematics_reference(self, q: np.ndarray, qd: np.ndarray) -> Kinematics:
        """The same as :meth:`kinematics`, computed by pinocchio one configuration at a time.

        Slow (a Python loop over K and P); for tests and cross-checks.
        """
        import pinocchio as pin

        q, qd = self.check_state(q, qd)
        model, data, frames = self._pinocchio()
        K, P = q.shape[0], self.num_points
        pts = np.empty((K, P, 3))
        J = np.empty((K, P, 3, 7))
        acc = np.empty((K, P, 3))
        zero = np.zeros(7)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for k in range(K):
            pin.forwardKinematics(model, data, q[k], qd[k], zero)
            pin.computeJointJacobians(model, data, q[k])
            pin.updateFramePlacements(model, data)
            for i, fid in enumerate(frames):
                pts[k, i] = data.oMf[fid].translation
                J[k, i] = pin.getFrameJacobian(model, data, fid, lwa)[:3]
                acc[k, i] = pin.getFrameClassicalAcceleration(model, data, fid, lwa).linear
        pv = np.einsum("kpdi,ki->kpd", J, qd)
        return Kinematics(pts, pv, J, acc, q, qd, self.radii)

    def frame_poses(self, q: np.ndarray, frames: Sequence[str]):
        """World poses of URDF frames (links) of the reduced model.

        Args:
            q: (K, 7) [rad].
            frames: L frame names, e.g. ``("panda_link3", "panda_hand")``.

        Returns:
            (positions (K, L, 3) [m], rotations (K, L, 3, 3)).
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.ndim != 2 or q.shape[1] != 7:
            raise ShapeError(f"q: expected shape (K, 7), got {q.shape}")
        check_finite("q", q)
        placed = []
        for name in frames:
            if not self._chain.has_link(name):
                raise ConfigError(f"frames: unknown frame {name!r}")
            placed.append(self._chain.link_frame(name))
        jp = np.array([f[0] for f in placed], dtype=int)
        Rp = np.array([f[1] for f in placed])
        tp = np.array([f[2] for f in placed])
        R, o = self.joint_frames(q)
        pos = o[:, jp] + np.einsum("klij,lj->kli", R[:, jp], tp)
        rot = R[:, jp] @ Rp
        return pos, rot

    def self_collision_pairs(self, body_pairs=SELF_COLLISION_BODY_PAIRS) -> np.ndarray:
        """Index pairs (i, j) of this model's robot spheres on watched body pairs, (Q, 2)."""
        return self_collision_pairs(self._spheres, body_pairs)

    def integrate(self, q, qd, a, dt: float):
        """One semi-implicit Euler step of ``dt`` [s] within the official limits.

        Acceleration is clipped to :data:`DDQ_MAX`, velocity to :data:`DQ_MAX`, position to
        ``[Q_MIN + margin, Q_MAX - margin]`` with the velocity component that would leave the
        range set to 0 (never the URDF's wider limits).

        Args:
            q, qd: (K, 7) [rad], [rad/s]. a: (K, 7) commanded acceleration [rad/s^2].
            dt: step [s], > 0.

        Returns:
            (q_next (K, 7), qd_next (K, 7), a_applied (K, 7)).
        """
        check_range("dt", dt, 0.0, low_open=True)
        q, qd = self.check_state(q, qd)
        a = np.atleast_2d(np.asarray(a, dtype=float))
        if a.shape != q.shape:
            raise ShapeError(f"a: expected shape {q.shape}, got {a.shape}")
        return super().integrate(q, qd, a, dt)


def _joint_axis(joint) -> np.ndarray:
    """Unit rotation axis of a pinocchio revolute joint model, (3,)."""
    kind = joint.shortname()
    fixed = {"JointModelRX": (1.0, 0, 0), "JointModelRY": (0, 1.0, 0), "JointModelRZ": (0, 0, 1.0)}
    if kind in fixed:
        return np.array(fixed[kind])
    if kind == "JointModelRevoluteUnaligned":
        a = np.asarray(joint.extract().axis, dtype=float)
        return a / np.linalg.norm(a)
    raise ConfigError(f"urdf_path: joint type {kind} is not supported (revolute joints only)")
