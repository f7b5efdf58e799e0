"""Message <-> core conversions, with the input checks of every subscription.

Units on the wire are ROS units per **second**; the core works in model time units (seconds
for the Panda, world steps for the planar worlds). ``time_scale`` = model time units per
second converts: ``v_model = v_ros / time_scale``, ``a_ros = a_model * time_scale**2``.

Every ``*_from_msg`` function raises a :class:`~hipbi_ros.core.exceptions.HipbiError` naming
the topic field on malformed input (wrong names or sizes, NaN/inf, negative radii, weights off
the simplex); the nodes count and log those and never pass the message on.
"""

from __future__ import annotations

import array
import importlib
from typing import NamedTuple, Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from sensor_msgs.msg import JointState, PointCloud2, PointField
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hipbi_ros.core.exceptions import (
    ConcentrationError,
    ShapeError,
    SimplexError,
    UnknownNameError,
    check_finite,
)
from hipbi_ros.core.types import Boxes, Context, Spheres

AXES = ("x", "y", "z")
GOAL_FIELDS = ("x", "y", "z", "vx", "vy", "vz")
SPHERE_FIELDS = GOAL_FIELDS + ("radius",)
BOX_FIELDS = GOAL_FIELDS + ("hx", "hy", "hz")
SIMPLEX_TOL = 1e-3


def message_class(type_name: str):
    """``pkg/msg/Name`` -> the Python message class."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def stamp_ns(stamp: Time) -> int:
    """Header stamp as integer nanoseconds (0 = never stamped)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def to_duration(seconds: float) -> Duration:
    ns = int(round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class JointSample(NamedTuple):
    """A joint state in the model's joint order: q (n,), qd (n,) [ROS units, per s], stamp."""

    q: np.ndarray
    qd: np.ndarray
    stamp_ns: int


def joint_state_msg(names: Sequence[str], q, qd, stamp: int, frame: str = "") -> JointState:
    msg = JointState()
    msg.header.stamp = to_stamp(stamp)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.position = [float(v) for v in q]
    msg.velocity = [float(v) for v in qd]
    return msg


def check_joint_lengths(names: int, positions: int, velocities: int) -> None:
    """ShapeError unless a JointState has a position and a velocity per name."""
    if positions != names or velocities != names:
        raise ShapeError(
            f"joint_states: expected position and velocity of len(name)={names}, got "
            f"{positions} and {velocities}"
        )


def joint_state_from_msg(msg: JointState, joint_names: Sequence[str]) -> JointSample:
    """Pick the model's joints (by name, any order, extra joints ignored) from a JointState."""
    name = list(msg.name)
    check_joint_lengths(len(name), len(msg.position), len(msg.velocity))
    if len(set(name)) != len(name):
        raise UnknownNameError(f"joint_states.name: expected unique joint names, got {name}")
    index = {n: i for i, n in enumerate(name)}
    missing = [j for j in joint_names if j not in index]
    if missing:
        raise UnknownNameError(f"joint_states.name: missing joints {missing}; got {name}")
    idx = [index[j] for j in joint_names]
    q = check_finite("joint_states.position", np.asarray(msg.position, float)[idx])
    qd = check_finite("joint_states.velocity", np.asarray(msg.velocity, float)[idx])
    return JointSample(q, qd, stamp_ns(msg.header.stamp))


# ---------------------------------------------------------------- PointCloud2 world snapshots


def cloud_msg(fields: Sequence[str], rows, stamp: int, frame: str = "world") -> PointCloud2:
    """A PointCloud2 of float64 fields named ``fields``, one point per row (N, F)."""
    rows = np.asarray(rows, dtype="<f8").reshape(-1, len(fields))
    msg = PointCloud2()
    msg.header.stamp = to_stamp(stamp)
    msg.header.frame_id = frame
    msg.height = 1
    msg.width = rows.shape[0]
    msg.fields = [
        PointField(name=f, offset=8 * i, datatype=PointField.FLOAT64, count=1)
        for i, f in enumerate(fields)
    ]
    msg.is_bigendian = False
    msg.point_step = 8 * len(fields)
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = True
    msg.data = rows.tobytes()
    return msg


def cloud_from_msg(msg: PointCloud2, fields: Sequence[str], topic: str) -> np.ndarray:
    """Rows (N, F) of the named float64 fields of a PointCloud2 (any field order)."""
    offsets = {f.name: f for f in msg.fields}
    missing = [f for f in fields if f not in offsets]
    if missing:
        raise UnknownNameError(f"{topic}.fields: missing {missing}; got {sorted(offsets)}")
    n = int(msg.width) * int(msg.height)
    step = int(msg.point_step)
    data = bytes(msg.data)
    if msg.is_bigendian or len(data) < n * step:
        raise ShapeError(f"{topic}.data: expected {n * step} little-endian bytes, got {len(data)}")
    out = np.empty((n, len(fields)))
    raw = np.frombuffer(data[: n * step], dtype=np.uint8).reshape(n, step)
    for j, f in enumerate(fields):
        pf = offsets[f]
        if pf.datatype not in (PointField.FLOAT64, PointField.FLOAT32):
            raise ShapeError(f"{topic}.fields[{f}]: expected FLOAT64 or FLOAT32")
        size = 8 if pf.datatype == PointField.FLOAT64 else 4
        if pf.offset + size > step:
            raise ShapeError(f"{topic}.fields[{f}]: offset {pf.offset} beyond point_step {step}")
        col = raw[:, pf.offset : pf.offset + size].copy().view("<f8" if size == 8 else "<f4")
        out[:, j] = col[:, 0]
    return check_finite(f"{topic}.data", out)


def _pad(a: np.ndarray, width: int) -> np.ndarray:
    a = np.asarray(a, float)
    a = a.reshape(a.shape[0], -1) if a.size else np.zeros((a.shape[0], 0))
    return np.hstack([a, np.zeros((a.shape[0], width - a.shape[1]))])


def goal_rows(ctx: Context) -> np.ndarray:
    return np.hstack([_pad(ctx.goal[None], 3), _pad(ctx.goal_velocity[None], 3)])


def sphere_rows(ctx: Context) -> np.ndarray:
    s = ctx.spheres
    return np.hstack([_pad(s.centers, 3), _pad(s.velocities, 3), s.radii[:, None]])


def box_rows(ctx: Context) -> np.ndarray:
    b = ctx.boxes
    return np.hstack([_pad(b.centers, 3), _pad(b.velocities, 3), _pad(b.half_extents, 3)])


def goal_from_rows(rows: np.ndarray, d: int):
    """(goal (d,), goal_velocity (d,)) from the goal cloud's single row."""
    if rows.shape[0] != 1:
        raise ShapeError(f"goal: expected exactly 1 point, got {rows.shape[0]}")
    return rows[0, :d].copy(), rows[0, 3 : 3 + d].copy()


def spheres_from_rows(rows: np.ndarray, d: int) -> Spheres:
    if np.any(rows[:, 6] < 0):
        raise ShapeError("obstacles/spheres.radius: expected values >= 0, got negative radii")
    return Spheres(rows[:, :d].copy(), rows[:, 6].copy(), rows[:, 3 : 3 + d].copy())


def boxes_from_rows(rows: np.ndarray, d: int) -> Boxes:
    if np.any(rows[:, 6 : 6 + d] <= 0):
        raise ShapeError("obstacles/boxes.h*: expected half extents > 0")
    return Boxes(rows[:, :d].copy(), rows[:, 6 : 6 + d].copy(), rows[:, 3 : 3 + d].copy())


def context_to_ros(ctx: Context, time_scale: float) -> Context:
    """Velocities from per model time unit to per second (for publishing)."""
    return _scale_velocities(ctx, time_scale)


def context_to_model(ctx: Context, time_scale: float) -> Context:
    """Velocities from per second (as received) to per model time unit."""
    return _scale_velocities(ctx, 1.0 / time_scale)


def _scale_velocities(ctx: Context, f: float) -> Context:
    from dataclasses import replace

    return replace(
        ctx,
        goal_velocity=ctx.goal_velocity * f,
        spheres=replace(ctx.spheres, velocities=ctx.spheres.velocities * f),
        boxes=replace(ctx.boxes, velocities=ctx.boxes.velocities * f),
    )


# ---------------------------------------------------------------------------- temperatures


class Temperatures(NamedTuple):
    """A plan as the controller uses it: beta (E,) on the simplex, in the policy's order."""

    beta: np.ndarray
    alpha: np.ndarray
    stamp_ns: int


def temperatures_msg(names, beta, alpha, stamp: int) -> JointState:
    """Temperatures as a JointState: name = experts, position = beta, velocity = alpha,
    effort = Dirichlet mean alpha / sum(alpha) (first segment of the schedule)."""
    alpha = np.asarray(alpha, float).reshape(-1, len(names))[0]
    msg = JointState()
    msg.header.stamp = to_stamp(stamp)
    msg.header.frame_id = "hipbi/temperatures"
    msg.name = list(names)
    msg.position = [float(b) for b in beta]
    msg.velocity = [float(a) for a in alpha]
    msg.effort = [float(a) for a in alpha / alpha.sum()]
    return msg


def temperatures_from_msg(msg: JointState, expert_names: Sequence[str],
                          beta_floor: float = 0.0) -> Temperatures:
    """Reorder by expert name and check: finite, >= 0, on the simplex (renormalised within
    1e-3), no weight below ``beta_floor`` (the scenario's ``hipbi.beta_floor``: a planner of
    this scenario never sends less, so a lower weight - e.g. an expert switched off - comes
    from elsewhere and must not reach the controller); the concentration (velocity) finite and
    > 0 when present."""
    name = list(msg.name)
    if sorted(name) != sorted(expert_names):
        raise UnknownNameError(
            f"temperatures.name: expected the experts {list(expert_names)}, got {name}"
        )
    if len(msg.position) != len(name):
        raise ShapeError(
            f"temperatures.position: expected {len(name)} values, got {len(msg.position)}"
        )
    idx = [name.index(e) for e in expert_names]
    beta = check_finite("temperatures.position", np.asarray(msg.position, float)[idx])
    if np.any(beta < 0) or abs(beta.sum() - 1.0) > SIMPLEX_TOL:
        raise SimplexError(
            f"temperatures.position: expected weights >= 0 summing to 1, got sum {beta.sum():.6g}"
            f" and min {beta.min():.3g}"
        )
    low = beta / beta.sum() < beta_floor - 1e-6
    if np.any(low):
        k = int(np.argmax(low))
        raise SimplexError(
            f"temperatures.position: weight of expert {expert_names[k]!r} is "
            f"{beta[k] / beta.sum():.3g}, below hipbi.beta_floor {beta_floor:g}"
        )
    alpha = np.full(len(name), np.nan)
    if len(msg.velocity) == len(name):
        alpha = check_finite("temperatures.velocity", np.asarray(msg.velocity, float)[idx])
        if np.any(alpha <= 0):
            raise ConcentrationError("temperatures.velocity: concentration must be > 0")
    return Temperatures(beta / beta.sum(), alpha, stamp_ns(msg.header.stamp))


# ------------------------------------------------------------------------- reference command


def reference_msg(names, q, qd, a, stamp: int, dt: float) -> JointTrajectory:
    """The controller's output as a one-point JointTrajectory (positions, velocities,
    accelerations after one tick ``dt`` [s])."""
    msg = JointTrajectory()
    msg.header.stamp = to_stamp(stamp)
    msg.joint_names = list(names)
    pt = JointTrajectoryPoint()
    pt.positions = float64_array(q)
    pt.velocities = float64_array(qd)
    pt.accelerations = float64_array(a)
    pt.time_from_start = to_duration(dt)
    msg.points = [pt]
    return msg


def float64_array(x) -> array.array:
    """``x`` as ``array('d')``: what a ``float64[]`` message field stores, taken without the
    per-element checks a list gets (the controller publishes two such messages per tick)."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(x, dtype=np.float64).tobytes())
    return out


def acceleration_from_reference(msg: JointTrajectory, joint_names) -> tuple:
    """(a (n,) [ROS units/s^2], stamp_ns) from the controller's reference."""
    if len(msg.points) != 1:
        raise ShapeError(f"reference.points: expected 1 point, got {len(msg.points)}")
    name = list(msg.joint_names)
    missing = [j for j in joint_names if j not in name]
    if missing:
        raise UnknownNameError(f"reference.joint_names: missing {missing}; got {name}")
    acc = msg.points[0].accelerations
    if len(acc) != len(name):
        raise ShapeError(f"reference.accelerations: expected {len(name)} values, got {len(acc)}")
    a = np.asarray(acc, float)[[name.index(j) for j in joint_names]]
    return check_finite("reference.accelerations", a), stamp_ns(msg.header.stamp)


def world_context(
    goal: Optional[tuple], spheres: Optional[Spheres], boxes: Optional[Boxes],
    floor_height: Optional[float], time: float,
) -> Context:
    g, gv = goal
    return Context(goal=g, goal_velocity=gv, spheres=spheres, boxes=boxes,
                   floor_height=floor_height, time=time)
