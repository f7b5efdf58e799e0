"""Dirichlet distribution over temperatures: seeded sampling and Minka's maximum-likelihood fit.

HiPBI's variational distribution is ``q(beta; alpha) = Dir(beta; alpha)`` (paper, Sec. "Sampling-
based online planner"). After each iCEM iteration the Dirichlet is refit to the elites
"estimating mean and precision separately": write ``alpha = s * m`` with mean ``m`` on the
simplex and precision ``s > 0``; the mean is updated by Minka's fixed-point iteration (T. Minka,
"Estimating a Dirichlet distribution", 2000/2012, Sec. 3.2),

    m_k  <-  Psi^-1( logp_k - sum_j m_j (logp_j - Psi(s m_j)) ),   then normalise,

and the precision by Minka's generalised Newton step on the log-likelihood in ``s`` (Sec. 3.3),

    f'(s)  = Psi(s) - sum_k m_k Psi(s m_k) + sum_k m_k logp_k
    f''(s) = Psi'(s) - sum_k m_k^2 Psi'(s m_k)
    1/s   <-  1/s + f'(s) / (s^2 f''(s)),

where ``logp_k`` is the mean of ``log beta_k`` over the elites. Components near 0 are handled by
flooring ``beta`` at ``eps`` before the log (no ``log(0)``), the precision is kept in
``[s_min, s_max]`` (a floor so the distribution never collapses, a cap so identical elites do not
diverge) and every iterate is checked for finiteness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import digamma, zeta

from hipbi_ros.core.exceptions import ConcentrationError, ShapeError, SimplexError


def check_concentration(alpha, name: str = "alpha") -> np.ndarray:
    """Return ``alpha`` (E,) as float array; raise ConcentrationError unless all > 0, finite."""
    alpha = np.asarray(alpha, dtype=float)
    if alpha.ndim != 1 or alpha.shape[0] < 2:
        raise ShapeError(f"{name}: expected shape (E,) with E >= 2, got {alpha.shape}")
    if not np.all(np.isfinite(alpha)) or np.any(alpha <= 0):
        raise ConcentrationError(
            f"{name}: Dirichlet concentrations must be finite and > 0, got {alpha.tolist()}"
        )
    return alpha


def check_simplex(beta, name: str = "beta", atol: float = 1e-6) -> np.ndarray:
    """Raise SimplexError unless every row of ``beta`` (..., E) is >= 0 and sums to 1."""
    beta = np.asarray(beta, dtype=float)
    if not np.all(np.isfinite(beta)):
        raise SimplexError(f"{name}: expected finite weights, got NaN/inf")
    if np.any(beta < -atol) or np.any(np.abs(beta.sum(axis=-1) - 1.0) > atol):
        raise SimplexError(
            f"{name}: expected non-negative weights that sum to 1, got min {beta.min():.3g}, "
            f"sums in [{beta.sum(-1).min():.6g}, {beta.sum(-1).max():.6g}]"
        )
    return beta


def sample(alpha, size: int, rng: np.random.Generator, eps: float = 1e-12) -> np.ndarray:
    """Draw ``size`` temperature vectors from ``Dir(alpha)``.

    Gamma draws are floored at ``eps`` so that tiny concentrations never give 0/0.

    Returns:
        (size, E) rows on the simplex, every entry > 0.
    """
    alpha = check_concentration(alpha)
    g = np.maximum(rng.standard_gamma(alpha, size=(size, alpha.shape[0])), eps)
    return g / g.sum(axis=1, keepdims=True)


def trigamma(x):
    """``Psi'(x)`` = ``polygamma(1, x)`` = ``zeta(2, x)`` (scipy's own identity, to the bit),
    called as the ufunc: ``polygamma``'s Python wrapper costs ~5 us per call."""
    return zeta(2.0, x)


def inv_digamma(y: np.ndarray, iters: int = 5) -> np.ndarray:
    """Inverse of the digamma function by Newton's method (Minka 2000, Appendix C)."""
    y = np.asarray(y, dtype=float)
    x = np.empty_like(y)
    big = y >= -2.22
    x[big] = np.exp(y[big]) + 0.5
    x[~big] = -1.0 / (y[~big] + 0.5772156649015329)
    for _ in range(iters):
        x = x - (digamma(x) - y) / trigamma(x)
        x = np.maximum(x, 1e-12)
    return x


@dataclass(frozen=True)
class FitResult:
    """Result of a Dirichlet fit.

    Attributes:
        alpha: concentration ``s * m``, (E,).
        mean: ``m``, (E,).
        precision: ``s``.
        iterations: outer iterations used.
    """

    alpha: np.ndarray
    mean: np.ndarray
    precision: float
    iterations: int


def fit(
    samples,
    init_alpha=None,
    *,
    weights=None,
    eps: float = 1e-6,
    s_min: float = 1.0,
    s_max: float = 1e4,
    max_iter: int = 50,
    tol: float = 1e-6,
) -> FitResult:
    """Maximum-likelihood Dirichlet fit to points on the simplex (Minka, see module docstring).

    Args:
        samples: (N, E) rows on the simplex (the elites).
        init_alpha: (E,) starting concentration (warm start); moment estimate if None.
        weights: optional (N,) non-negative sample weights.
        eps: floor on ``beta`` before taking logs.
        s_min: precision floor (the distribution never collapses below this spread).
        s_max: precision cap (identical elites would otherwise push ``s`` to infinity).
        max_iter: outer iterations (each: one mean fixed-point step + Newton on ``s``).
        tol: stop when the concentration changes by less than this (relative).

    Returns:
        FitResult.

    Raises:
        ShapeError, SimplexError, ConcentrationError: on bad input.
    """
    p = np.asarray(samples, dtype=float)
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] < 2:
        raise ShapeError(f"samples: expected shape (N, E) with N >= 1, E >= 2, got {p.shape}")
    check_simplex(p, "samples")
    if not (0 < s_min <= s_max):
        raise ConcentrationError(f"s_min, s_max: expected 0 < s_min <= s_max, got {s_min}, {s_max}")
    N, E = p.shape
    if weights is None:
        w = np.full(N, 1.0 / N)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (N,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ShapeError(f"weights: expected ({N},) non-negative with positive sum")
        w = w / w.sum()
    pc = np.maximum(p, eps)
    pc = pc / pc.sum(axis=1, keepdims=True)
    logp = w @ np.log(pc)  # (E,)

    if init_alpha is None:
        m = w @ pc
        var = w @ (pc - m) ** 2
        # Moment estimate of s from the first component's variance: var = m(1-m)/(s+1).
        k = int(np.argmax(var))
        s = m[k] * (1 - m[k]) / max(var[k], 1e-12) - 1.0
    else:
        a0 = check_concentration(init_alpha, "init_alpha")
        if a0.shape[0] != E:
            raise ShapeError(f"init_alpha: expected shape ({E},), got {a0.shape}")
        s = a0.sum()
        m = a0 / s
    s = float(np.clip(s, s_min, s_max))
    m = np.maximum(m, 1e-12)
    m = m / m.sum()

    it = 0
    for it in range(1, max_iter + 1):
        alpha_old = s * m
        # Mean: fixed point with s held.
        m = inv_digamma(logp - np.sum(m * (logp - digamma(s * m))))
        m = np.maximum(m, 1e-12)
        m = m / m.sum()
        # Precision: a few generalised Newton steps with m held.
        for _ in range(10):
            g = digamma(s) - np.sum(m * digamma(s * m)) + np.sum(m * logp)
            h = trigamma(s) - np.sum(m**2 * trigamma(s * m))
            if not (np.isfinite(g) and np.isfinite(h)) or h >= 0:
                break
            inv = 1.0 / s + g / (s * s * h)
            s_new = s_max if inv <= 1.0 / s_max else 1.0 / inv
            s_new = float(np.clip(s_new, s_min, s_max))
            done = abs(s_new - s) <= 1e-9 * s
            s = s_new
            if done:
                break
        alpha = s * m
        if not np.all(np.isfinite(alpha)):
            raise ConcentrationError(f"fit diverged: alpha = {alpha.tolist()}")
        if np.max(np.abs(alpha - alpha_old) / alpha_old) < tol:
            break
    return FitResult(alpha=s * m, mean=m, precision=s, iterations=it)


def mean(alpha) -> np.ndarray:
    """Mean ``alpha / sum(alpha)`` of a Dirichlet; (E,)."""
    alpha = check_concentration(alpha)
    return alpha / alpha.sum()
