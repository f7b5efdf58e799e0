"""RViz markers of a world snapshot (goal, spheres, boxes, robot points); no rclpy nodes."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray


def _marker(ns, i, kind, center, scale, rgba, frame, stamp) -> Marker:
    m = Marker()
    m.header.frame_id = frame
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, i, kind, Marker.ADD
    c = np.zeros(3)
    c[: len(center)] = center
    m.pose.position = Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
    m.pose.orientation.w = 1.0
    s = np.full(3, 1e-3 if len(scale) < 3 else 0.0)
    s[: len(scale)] = scale
    m.scale.x, m.scale.y, m.scale.z = (float(max(v, 1e-3)) for v in s)
    m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    return m


def world_markers(ctx, robot_points, robot_radii, frame: str, stamp) -> MarkerArray:
    """Markers in world units; planar worlds lie in the z = 0 plane (1 px = 1 unit)."""
    out = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    out.markers.append(clear)
    d = len(ctx.goal)
    out.markers.append(_marker("goal", 0, Marker.SPHERE, ctx.goal,
                               [0.05 if d == 3 else 10.0] * d, (0.1, 0.8, 0.1, 0.8), frame, stamp))
    s = ctx.spheres
    for i in range(len(s.radii)):
        out.markers.append(_marker("spheres", i, Marker.SPHERE, s.centers[i],
                                   [2 * s.radii[i]] * d, (0.9, 0.2, 0.2, 0.7), frame, stamp))
    b = ctx.boxes
    for i in range(b.centers.shape[0]):
        out.markers.append(_marker("boxes", i, Marker.CUBE, b.centers[i], 2 * b.half_extents[i],
                                   (0.6, 0.4, 0.2, 0.7), frame, stamp))
    for i, (p, r) in enumerate(zip(robot_points, robot_radii)):
        out.markers.append(_marker("robot", i, Marker.SPHERE, p, [max(2 * r, 1e-2)] * d,
                                   (0.2, 0.4, 0.9, 0.6), frame, stamp))
    return out
