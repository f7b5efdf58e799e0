"""Avoidance of axis-aligned boxes moving at constant velocity.

Clearance: the signed distance from ``p`` to the box minus ``rho``: with ``u = |p - c| - h``,
``sdf = |max(u, 0)| + min(max_i u_i, 0)``. The normal is the gradient of the signed distance
(outward, towards the nearest face from inside). The curvature term is that of a flat face
(zero); near edges and corners it is an approximation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipbi_ros.core.experts.distance import Clearance, DistanceExpert
from hipbi_ros.core.geometry import box_normal, box_parts, box_sdf
from hipbi_ros.core.types import Context


@dataclass
class BoxAvoidance(DistanceExpert):
    """Keep robot points away from ``ctx.boxes``."""

    name: str = "boxes"

    def clearance(self, p, pv, radii, ctx: Context) -> Clearance:
        bx = ctx.boxes
        sdf, n = box_sdf(p, bx.centers, bx.half_extents)
        w = pv[:, :, None, :] - bx.velocities[None, None]
        s = sdf - radii[None, :, None]
        return Clearance(s, n, w, np.zeros_like(s))

    def clearance_rows(self, p, pv, radii, ctx: Context):
        """:meth:`clearance` evaluated on the rows within ``r_w`` only (see the base class)."""
        bx = ctx.boxes
        rel, u, out, out_norm, umax = box_parts(p, bx.centers, bx.half_extents)
        s = np.where(umax < 0, umax, out_norm) - radii[None, :, None]
        r = np.nonzero(~(s >= self.r_w))
        n = box_normal(rel[r], u[r], out[r], out_norm[r], umax[r])
        w = pv[r[0], r[1]] - bx.velocities[r[2]]
        sr = s[r]
        return r, Clearance(sr, n, w, np.zeros_like(sr))
