"""Shared shaping functions of the RMP experts (Cheng et al., RMPflow, 2018, App. D)."""

from __future__ import annotations

import numpy as np

from hipbi_ros.core.geometry import norm_last


def soft_norm(v: np.ndarray, c: float) -> np.ndarray:
    """Soft-normalised vector ``v / h(|v|)``, ``h(z) = z + log(1 + exp(-2 c z)) / c``.

    Unit length far from 0, linear (slope ``c / log 2``) near 0, smooth everywhere.

    Args:
        v: (..., d).
        c: sharpness [1/unit of v].
    """
    z = norm_last(v)[..., None]
    h = z + np.logaddexp(0.0, -2.0 * c * z) / c
    return v / h


def barrier_weight(s: np.ndarray, r_w: float, s_eps: float = 1e-3) -> np.ndarray:
    """Dimensionless barrier ``max(0, 1 - s/r_w)^2 / max(s/r_w, s_eps)``.

    Grows like ``r_w / s`` at the surface, vanishes (with zero slope) at ``s >= r_w``.
    """
    x = s / r_w
    return np.maximum(0.0, 1.0 - x) ** 2 / np.maximum(x, s_eps)


def approach_gate(sd: np.ndarray, sigma: float, eps: float) -> np.ndarray:
    """``eps + 1 - exp(-min(sd, 0)^2 / (2 sigma^2))``: ~1 when approaching, ``eps`` when leaving."""
    v = np.minimum(sd, 0.0)
    return eps + 1.0 - np.exp(-(v * v) / (2.0 * sigma * sigma))
