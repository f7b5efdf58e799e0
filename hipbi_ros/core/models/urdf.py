"""The constants of a serial URDF chain (joint placements, axes, frame placements), read with
the standard library only.

:class:`~hipbi_ros.core.models.panda.PandaModel` evaluates its kinematics itself (numpy and
compiled kernels); all it needs from the URDF is, for each moving joint, its parent joint,
its placement in the parent joint's frame and its axis, and, for each link, its placement in
the frame of the joint that moves it. Reading these here instead of building a pinocchio
model keeps pinocchio (about 50 MB resident) out of the controller process; pinocchio stays
the reference the tests hold these constants, and the kinematics, equal to
(``test_urdf.py``, ``test_panda_kinematics.py``).

Conventions are URDF's (and pinocchio's): ``<origin xyz rpy>`` is ``T = (Rz(y) Ry(p) Rx(r),
xyz)`` from the parent link's frame to the joint's frame; a revolute joint rotates its child
about ``<axis>`` (in the joint frame) by ``q``; a locked prismatic joint translates it by
``value * axis``; fixed joints merge their child into the parent joint's body. The root
link's frame is the world frame (index 0).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, Mapping, Sequence, Tuple, Union

import numpy as np

from hipbi_ros.core.exceptions import ConfigError


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>``: its type, links, origin (R (3, 3), t (3,)) and unit axis (3,)."""

    name: str
    kind: str
    parent: str
    child: str
    R: np.ndarray
    t: np.ndarray
    axis: np.ndarray


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw, ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, (3, 3).

    Computed the way urdfdom (pinocchio's URDF reader) does, through the unit quaternion
    (``Rotation::setFromRPY``, normalised, then Eigen's ``toRotationMatrix``), so that the
    placements equal pinocchio's bit for bit and the model's kinematics, hence every
    benchmark episode, are the same as with the pinocchio-built constants."""
    phi, the, psi = (float(v) / 2.0 for v in rpy)
    sf, cf, st, ct, sp, cp = (math.sin(phi), math.cos(phi), math.sin(the), math.cos(the),
                              math.sin(psi), math.cos(psi))
    x = sf * ct * cp - cf * st * sp
    y = cf * st * cp + sf * ct * sp
    z = cf * ct * sp - sf * st * cp
    w = cf * ct * cp + sf * st * sp
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    return np.array([
        [1.0 - (tyy + tzz), txy - twz, txz + twy],
        [txy + twz, 1.0 - (txx + tzz), tyz - twx],
        [txz - twy, tyz + twx, 1.0 - (txx + tyy)],
    ])


def _floats(text, n: int, what: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in (text or "").split()])
    except ValueError:
        raise ConfigError(f"{what}: expected {n} numbers, got {text!r}") from None
    if v.shape != (n,) or not np.isfinite(v).all():
        raise ConfigError(f"{what}: expected {n} finite numbers, got {text!r}")
    return v


class UrdfChain:
    """The kinematic tree of a URDF file, for a chain of moving joints.

    Args:
        path: the URDF file.
        joints: the moving (revolute) joints, in the order of ``q``.
        locked: values of the other non-fixed joints (prismatic or revolute), each made a
            fixed joint at that value; a number: every other non-fixed joint at it.

    Raises:
        ConfigError: unreadable or malformed file, a missing joint, a joint type that is not
            supported, a non-fixed joint without a value in ``locked``.
    """

    def __init__(self, path: str, joints: Sequence[str],
                 locked: Union[float, Mapping[str, float]]):
        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as e:
            raise ConfigError(f"urdf_path: {path} is not a readable URDF ({e})") from None
        self.path = path
        self.joints: Dict[str, UrdfJoint] = {}
        for el in root.findall("joint"):
            name, kind = el.get("name"), el.get("type")
            parent, child = el.find("parent"), el.find("child")
            if not name or parent is None or child is None:
                raise ConfigError(f"urdf_path: {path}: a <joint> lacks name, parent or child")
            origin, axis = el.find("origin"), el.find("axis")
            xyz = _floats(origin.get("xyz", "0 0 0") if origin is not None else "0 0 0", 3,
                          f"urdf_path: joint {name} origin xyz")
            rpy = _floats(origin.get("rpy", "0 0 0") if origin is not None else "0 0 0", 3,
                          f"urdf_path: joint {name} origin rpy")
            a = _floats(axis.get("xyz", "1 0 0") if axis is not None else "1 0 0", 3,
                        f"urdf_path: joint {name} axis")
            n = np.linalg.norm(a)
            self.joints[name] = UrdfJoint(name, kind, parent.get("link"), child.get("link"),
                                          rpy_matrix(rpy), xyz, a / n if n > 0 else a)
        self.by_child = {j.child: j for j in self.joints.values()}
        missing = [n for n in joints if n not in self.joints]
        if missing:
            raise ConfigError(f"urdf_path: {path} lacks the joints {missing}")
        bad = [n for n in joints if self.joints[n].kind not in ("revolute", "continuous")]
        if bad:
            raise ConfigError(f"urdf_path: joints {bad} are not revolute (revolute joints only)")
        self.moving = tuple(joints)
        if isinstance(locked, Mapping):
            self.locked = {k: float(v) for k, v in locked.items()}
        else:
            self.locked = {n: float(locked) for n, j in self.joints.items()
                           if n not in self.moving and j.kind != "fixed"}
        for j in self.joints.values():
            if j.name in self.moving or j.kind == "fixed":
                continue
            if j.kind not in ("prismatic", "revolute", "continuous"):
                raise ConfigError(f"urdf_path: joint {j.name} of type {j.kind!r} is not "
                                  f"supported")
            if j.name not in self.locked:
                raise ConfigError(f"urdf_path: joint {j.name} ({j.kind}) is neither moving "
                                  f"nor locked")

    def _fixed_transform(self, j: UrdfJoint) -> Tuple[np.ndarray, np.ndarray]:
        """Parent link frame -> child link frame of a fixed or locked joint."""
        if j.kind == "fixed":
            return j.R, j.t
        v = float(self.locked[j.name])
        if j.kind == "prismatic":
            return j.R, j.t + j.R @ (v * j.axis)
        return j.R @ _axis_angle(j.axis, v), j.t

    def link_frame(self, link: str) -> Tuple[int, np.ndarray, np.ndarray]:
        """(index of the moving joint whose body holds ``link`` (0: the root), R (3, 3),
        t (3,)): the link's frame in that joint's frame.

        Raises: ConfigError: no such link."""
        if not self.has_link(link):
            raise ConfigError(f"urdf_path: {self.path} has no link {link!r}")
        R, t = np.eye(3), np.zeros(3)
        name = link
        while name in self.by_child:
            j = self.by_child[name]
            if j.name in self.moving:
                return self.moving.index(j.name) + 1, R, t
            Rj, tj = self._fixed_transform(j)
            R, t = Rj @ R, Rj @ t + tj
            name = j.parent
        return 0, R, t

    def has_link(self, link: str) -> bool:
        """Whether ``link`` is a link of the tree (a joint's parent or child)."""
        return link in self.by_child or any(j.parent == link for j in self.joints.values())

    def chain(self):
        """(parents (n,) int, placements R (n, 3, 3), t (n, 3), axes (n, 3)) of the moving
        joints: joint i's frame in its parent moving joint's frame (0: the root) at q_i = 0."""
        n = len(self.moving)
        parents = np.zeros(n, dtype=int)
        R, t, axes = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
        for i, name in enumerate(self.moving):
            j = self.joints[name]
            p, Rl, tl = self.link_frame(j.parent)
            parents[i] = p
            R[i], t[i] = Rl @ j.R, Rl @ j.t + tl
            axes[i] = j.axis
        return parents, R, t, axes


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation about the unit ``axis`` by ``angle`` [rad] (Rodrigues), (3, 3)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)
