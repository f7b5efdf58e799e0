"""Exact signed distances used for collision tests and planning costs.

These are pure geometry: the worlds use them to decide collisions independently of how the
experts are tuned.
"""

from __future__ import annotations

import numpy as np

from hipbi_ros.core.types import Context


def sphere_sdf(p: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Signed distance from points (..., d) to spheres (M, d), (M,); returns (..., M)."""
    return np.linalg.norm(p[..., None, :] - centers, axis=-1) - radii


def box_sdf(p: np.ndarray, centers: np.ndarray, half: np.ndarray):
    """Signed distance and its gradient from points to axis-aligned boxes.

    Args:
        p: (..., d) points.
        centers, half: (M, d) box centres and half extents.

    Returns:
        (sdf (..., M), unit outward normal (..., M, d)).
    """
    rel = p[..., None, :] - centers
    sgn = np.where(rel >= 0, 1.0, -1.0)
    u = np.abs(rel) - half
    out = np.maximum(u, 0.0)
    out_norm = np.linalg.norm(out, axis=-1)
    umax = np.max(u, axis=-1)
    inside = umax < 0
    sdf = np.where(inside, umax, out_norm)
    n_out = sgn * out / np.maximum(out_norm, 1e-12)[..., None]
    k = np.argmax(u, axis=-1)
    n_in = sgn * (np.arange(p.shape[-1]) == k[..., None])
    n = np.where(inside[..., None] | (out_norm[..., None] < 1e-12), n_in, n_out)
    return sdf, n


def min_clearance(points: np.ndarray, radii: np.ndarray, ctx: Context) -> np.ndarray:
    """Smallest clearance of robot points (..., P, d) with radii (P,) to every obstacle of ctx.

    Returns:
        (...,) clearance; +inf when the context has no obstacles. Negative means collision.
    """
    out = np.full(points.shape[:-2], np.inf)
    sph = ctx.spheres
    if sph.radii.shape[0]:
        d = sphere_sdf(points, sph.centers, sph.radii) - radii[:, None]
        out = np.minimum(out, d.min(axis=(-1, -2)))
    bx = ctx.boxes
    if bx.centers.shape[0]:
        d, _ = box_sdf(points, bx.centers, bx.half_extents)
        out = np.minimum(out, (d - radii[:, None]).min(axis=(-1, -2)))
    if ctx.floor_height is not None and points.shape[-1] == 3:
        d = points[..., 2] - ctx.floor_height - radii
        out = np.minimum(out, d.min(axis=-1))
    return out
