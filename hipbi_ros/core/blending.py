"""Closed-form weighted product of Gaussian experts (paper, Eq. 1).

    pi(a | s, beta)  ∝  prod_i  N(a; mu_i, Lambda_i^-1)^{beta_i}

In joint space each pulled-back expert is ``(A_i, b_i)`` (natural form), so the product is the
Gaussian with precision ``A = sum_i beta_i A_i`` and information vector ``b = sum_i beta_i b_i``,
and the most likely action is ``a* = A^-1 b`` - one linear solve per state.

Numerical safety: a relative ridge ``ridge * (tr(A)/n) * I`` (``ridge * I`` when ``A = 0``)
keeps ``A`` positive definite when experts are inactive (an all-zero ``A`` gives ``a = 0``),
and any state whose solve is not finite gets the zero action (hold) instead of NaN.
"""

from __future__ import annotations

import numpy as np

from hipbi_ros.core.exceptions import ShapeError, check_finite
from hipbi_ros.core.types import Pullback


def stack_pullbacks(pullbacks: list[Pullback]) -> Pullback:
    """Stack E pullbacks into arrays ``A`` (K, E, n, n) and ``b`` (K, E, n)."""
    return Pullback(
        np.stack([p.A for p in pullbacks], axis=1), np.stack([p.b for p in pullbacks], axis=1)
    )


def check_beta(beta, num_experts: int, batch: int, name: str = "beta") -> np.ndarray:
    """Validate temperatures and broadcast them to (K, E).

    Args:
        beta: (E,) or (K, E) non-negative finite temperatures.
        num_experts: E.
        batch: K.
        name: parameter name for the messages.
    """
    beta = np.asarray(beta, dtype=float)
    E = num_experts
    if beta.shape == (E,) or (beta.ndim == 2 and beta.shape[1] == E
                              and beta.shape[0] in (1, batch)):
        # The valid shapes, checked without building a broadcast view first (the
        # controller checks its temperatures at every tick).
        check_finite(name, beta)
        if (beta < 0).any():
            raise ShapeError(f"{name}: temperatures must be >= 0, got min {beta.min():.3g}")
        if beta.ndim == 1:
            beta = beta[None]
        return beta if beta.shape[0] == batch else np.broadcast_to(beta, (batch, E))
    if beta.ndim == 1:
        beta = np.broadcast_to(beta, (batch, beta.shape[0]))
    if beta.ndim != 2 or beta.shape[1] != num_experts or beta.shape[0] not in (1, batch):
        raise ShapeError(
            f"{name}: expected shape ({num_experts},) or ({batch}, {num_experts}), got "
            f"{np.shape(beta)}"
        )
    check_finite(name, beta)
    if np.any(beta < 0):
        raise ShapeError(f"{name}: temperatures must be >= 0, got min {beta.min():.3g}")
    return np.broadcast_to(beta, (batch, num_experts))


def blend(stacked: Pullback, beta, ridge: float = 1e-6) -> np.ndarray:
    """Most likely action of the weighted product of experts.

    Args:
        stacked: pullbacks stacked by :func:`stack_pullbacks`: A (K, E, n, n), b (K, E, n).
        beta: temperatures, (E,) or (K, E), >= 0.
        ridge: relative Tikhonov term that keeps the solve well posed (dimensionless).

    Returns:
        Joint accelerations ``a*``, (K, n); always finite.
    """
    K, E, n, _ = stacked.A.shape
    beta = check_beta(beta, E, K)
    return blend_unchecked(stacked, beta, ridge)


def blend_unchecked(stacked: Pullback, beta: np.ndarray, ridge: float = 1e-6) -> np.ndarray:
    """:func:`blend` for temperatures already validated as (K, E) (the planner's hot path)."""
    A = np.einsum("ke,kenm->knm", beta, stacked.A)
    b = np.einsum("ke,ken->kn", beta, stacked.b)
    return solve_spd(A, b, ridge)


def solve_spd(A: np.ndarray, b: np.ndarray, ridge: float = 1e-6) -> np.ndarray:
    """Solve ``(A + ridge (tr A / n) I) a = b`` for a batch; non-finite rows give 0.

    Args:
        A: (K, n, n) symmetric positive semi-definite.
        b: (K, n).
        ridge: relative ridge (dimensionless).
    """
    n = A.shape[-1]
    A = 0.5 * (A + np.swapaxes(A, -1, -2))
    tr = np.trace(A, axis1=-2, axis2=-1)
    # Relative to the mean eigenvalue, so scaling every temperature leaves a* unchanged;
    # an all-zero A (every expert inactive) gets an absolute ridge and a* = 0.
    scale = ridge * np.where(np.isfinite(tr) & (tr > 0), tr / n, 1.0)
    A = A + scale[:, None, None] * _eye(n)
    with np.errstate(all="ignore"):
        try:
            a = np.linalg.solve(A, b[..., None])[..., 0]
        except np.linalg.LinAlgError:
            a = np.stack([_solve_one(Ak, bk) for Ak, bk in zip(A, b)])
    finite = np.isfinite(a)
    if not finite.all():
        a[~np.all(finite, axis=-1)] = 0.0
    return a


_EYES: dict = {}


def _eye(n: int) -> np.ndarray:
    """A shared read-only identity (n, n): the controller's tick calls solve_spd every tick."""
    e = _EYES.get(n)
    if e is None:
        e = np.eye(n)
        e.flags.writeable = False
        _EYES[n] = e
    return e


def _solve_one(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0] if np.all(np.isfinite(A)) else 0.0 * b


def blend_experts(experts, kin, ctx, beta, ridge: float = 1e-6) -> np.ndarray:
    """Pull back every expert at ``kin`` and blend them with ``beta``; returns (K, n)."""
    check_finite("state q", kin.q)
    check_finite("state qd", kin.qd)
    return blend(stack_pullbacks([e.pullback(kin, ctx) for e in experts]), beta, ridge)
