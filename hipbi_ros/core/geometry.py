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


def norm_last(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=-1)`` for a short last axis (d = 2, 3), summed component by
    component in the same order: numpy's reductions over a length-3 axis are slow."""
    acc = x[..., 0] * x[..., 0]
    for i in range(1, x.shape[-1]):
        acc = acc + x[..., i] * x[..., i]
    return np.sqrt(acc)


def max_last(x: np.ndarray) -> np.ndarray:
    """``np.max(x, axis=-1)`` for a short last axis, component by component (see norm_last)."""
    acc = x[..., 0]
    for i in range(1, x.shape[-1]):
        acc = np.maximum(acc, x[..., i])
    return acc


def box_parts(p: np.ndarray, centers: np.ndarray, half: np.ndarray):
    """The pieces of the box distance (see :func:`box_sdf`), for points (..., d), boxes (M, d).

    Returns:
        ``(rel, u, out, out_norm, umax)``: ``rel = p - c`` and ``u = |rel| - h``, ``out =
        max(u, 0)`` (..., M, d); ``out_norm = |out|`` and ``umax = max_i u_i`` (..., M). The
        signed distance is ``where(umax < 0, umax, out_norm)``.
    """
    rel = p[..., None, :] - centers
    u = np.abs(rel) - half
    out = np.maximum(u, 0.0)
    return rel, u, out, norm_last(out), max_last(u)


def box_normal(rel, u, out, out_norm, umax) -> np.ndarray:
    """Unit outward normal (the distance's gradient) from :func:`box_parts`; any leading axes,
    so it can be evaluated on a subset of the rows."""
    sgn = np.where(rel >= 0, 1.0, -1.0)
    inside = umax < 0
    n_out = sgn * out / np.maximum(out_norm, 1e-12)[..., None]
    k = np.argmax(u, axis=-1)
    n_in = sgn * (np.arange(u.shape[-1]) == k[..., None])
    return np.where(inside[..., None] | (out_norm[..., None] < 1e-12), n_in, n_out)


def box_sdf(p: np.ndarray, centers: np.ndarray, half: np.ndarray):
    """Signed distance and its gradient from points to axis-aligned boxes.

    Args:
        p: (..., d) points.
        centers, half: (M, d) box centres and half extents.

    Returns:
        (sdf (..., M), unit outward normal (..., M, d)).
    """
    rel, u, out, out_norm, umax = box_parts(p, centers, half)
    sdf = np.where(umax < 0, umax, out_norm)
    return sdf, box_normal(rel, u, out, out_norm, umax)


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
