"""Compiled (numba) fast paths of the Panda and planar point-mass policies; the numpy code
stays the reference.

:mod:`~hipbi_ros.core.fast.kinematics`, :mod:`~hipbi_ros.core.fast.experts` and
:mod:`~hipbi_ros.core.fast.blend` port ``PandaModel.kinematics``, the eight experts' pull-backs
and ``blend_unchecked`` + ``clip_acceleration`` term by term (``@njit(cache=True,
fastmath=False)``); :mod:`~hipbi_ros.core.fast.panda` packs a model and its experts for them.
:class:`~hipbi_ros.core.policy.BlendedPolicy` uses it by itself when it applies (see its
``fast`` field and the ``HIPBI_FAST`` environment variable).
:mod:`~hipbi_ros.core.fast.rollout` integrates a whole population over the planner's look-ahead
in one call and computes the task cost's clearance (used by
:class:`~hipbi_ros.core.rollout.PolicyRollout`, hence by the HiPBI planner).
:mod:`~hipbi_ros.core.fast.planar`, :mod:`~hipbi_ros.core.fast.planar_experts` and
:mod:`~hipbi_ros.core.fast.planar_rollout` do the same for the 2-D point mass (box and maze
worlds).

The first call of a kernel in a fresh install compiles it (seconds); later processes load
it from numba's cache (``__pycache__``, or ``NUMBA_CACHE_DIR``). :func:`warm_up` does either
up front, so that the first control tick does not.
"""

from __future__ import annotations

import os
import time
from typing import Optional

#: Environment switch: ``HIPBI_FAST=0`` keeps every policy on the numpy reference.
ENV_SWITCH = "HIPBI_FAST"

_IMPORT: list = []  # [error or None], filled by the first available() (numba loads slowly)


def available() -> bool:
    """Whether numba imports (the fast path can be used at all); imports it once."""
    if not _IMPORT:
        try:
            import numba  # noqa: F401

            _IMPORT.append(None)
        except ImportError as e:  # pragma: no cover - depends on the install
            _IMPORT.append(f"{type(e).__name__}: {e}")
    return _IMPORT[0] is None


def import_error() -> Optional[str]:
    """Why numba did not import; None when it did."""
    available()
    return _IMPORT[0]


def env_enabled() -> bool:
    """False when the environment asks for the reference path (``HIPBI_FAST=0``/``false``)."""
    return os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "false", "no", "off")


def warm_up(parallel: bool = False, which: Optional[str] = None,
            rollout: bool = True) -> float:
    """Compile or load every kernel now, on tiny inputs; returns the seconds it took.

    A no-op returning 0.0 when numba is not importable. Nodes call it at start-up.

    Args:
        parallel: also the multi-threaded rollout (planners with ``threads > 1``).
        which: ``"panda"`` or ``"planar"``: only that robot's kernels; None: all.
        rollout: also the planner's rollout kernels (False: the controller's tick only).
    """
    if not available():
        return 0.0
    from hipbi_ros.core.fast.panda import warm_up_kernels
    from hipbi_ros.core.fast.planar import warm_up_planar_kernels

    if which not in (None, "panda", "planar"):
        raise ValueError(f"which: expected None, 'panda' or 'planar', got {which!r}")
    t0 = time.perf_counter()
    from hipbi_ros.core.fast.limiter import warm_up_limiter

    warm_up_limiter()  # every controller's command limiter
    if which in (None, "panda"):
        warm_up_kernels(parallel, rollout)
    if which in (None, "planar"):
        warm_up_planar_kernels(rollout)
    return time.perf_counter() - t0
