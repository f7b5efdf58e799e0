"""Avoidance of spheres (3-D) or circles (2-D) moving at constant velocity.

Clearance ``s = |p - c| - r - rho``; normal ``n = (p - c) / |p - c|``; relative velocity
``w = pdot - v``; curvature ``(|w|^2 - (n.w)^2) / |p - c|`` (the rotation of ``n``).
See :mod:`hipbi_ros.core.experts.distance` for the Gaussian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipbi_ros.core.experts.distance import Clearance, DistanceExpert
from hipbi_ros.core.types import Context


@dataclass
class SphereAvoidance(DistanceExpert):
    """Keep robot points away from ``ctx.spheres``."""

    name: str = "spheres"

    def clearance(self, p, pv, radii, ctx: Context) -> Clearance:
        sph = ctx.spheres
        diff = p[:, :, None, :] - sph.centers[None, None]  # (K, P, M, d)
        dist = np.sqrt(np.einsum("kpmd,kpmd->kpm", diff, diff))
        safe = np.maximum(dist, 1e-9)
        n = diff / safe[..., None]
        w = pv[:, :, None, :] - sph.velocities[None, None]
        nw = np.einsum("kpmd,kpmd->kpm", n, w)
        curv = (np.einsum("kpmd,kpmd->kpm", w, w) - nw * nw) / safe
        s = dist - sph.radii[None, None] - radii[None, :, None]
        return Clearance(s, n, w, curv)

    def clearance_rows(self, p, pv, radii, ctx: Context):
        """:meth:`clearance` evaluated on the rows within ``r_w`` only (see the base class)."""
        sph = ctx.spheres
        diff = p[:, :, None, :] - sph.centers[None, None]  # (K, P, M, d)
        dist = np.sqrt(np.einsum("kpmd,kpmd->kpm", diff, diff))
        s = dist - sph.radii[None, None] - radii[None, :, None]
        k, i, j = np.nonzero(~(s >= self.r_w))
        safe = np.maximum(dist[k, i, j], 1e-9)
        n = diff[k, i, j] / safe[:, None]
        w = pv[k, i] - sph.velocities[j]
        nw = np.einsum("rd,rd->r", n, w)
        curv = (np.einsum("rd,rd->r", w, w) - nw * nw) / safe
        return (k, i, j), Clearance(s[k, i, j], n, w, curv)
