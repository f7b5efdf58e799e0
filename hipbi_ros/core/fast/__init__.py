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
it from numba's cache. :func:`warm_up` does either up front, so that the first control tick
does not. numba keys a cached kernel on its own file only, and these kernels call each other
across files: a changed callee would leave its callers' stale machine code in the cache
(numba's documented limitation). :func:`use_kernel_cache` therefore keeps the cache in a
directory named by a hash of every source file of this package.
"""

from __future__ import annotations

import hashlib
import os
import time
from typing import Optional

import numpy as np

#: Environment switch: ``HIPBI_FAST=0`` keeps every policy on the numpy reference.
ENV_SWITCH = "HIPBI_FAST"

_IMPORT: list = []  # [error or None], filled by the first available() (numba loads slowly)


def source_hash(directory: str = os.path.dirname(os.path.abspath(__file__))) -> str:
    """16 hex digits of SHA-256 over the names and contents of the ``*.py`` files of
    ``directory`` (default: this package)."""
    h = hashlib.sha256()
    for name in sorted(os.listdir(directory)):
        if name.endswith(".py"):
            h.update(name.encode() + b"\0")
            with open(os.path.join(directory, name), "rb") as f:
                h.update(f.read() + b"\0")
    return h.hexdigest()[:16]


_CACHE_DIR: list = []


def kernel_cache_dir() -> str:
    """Where the kernels are cached: ``__pycache__/numba-<source_hash>`` beside these files,
    or ``$NUMBA_CACHE_DIR/hipbi_ros-<source_hash>`` when that variable is set."""
    if not _CACHE_DIR:
        _CACHE_DIR.append(cache_dir_for(os.path.dirname(os.path.abspath(__file__)),
                                        os.environ.get("NUMBA_CACHE_DIR", "")))
    return _CACHE_DIR[0]


def cache_dir_for(sources: str, user_dir: str = "") -> str:
    """:func:`kernel_cache_dir` for the kernel sources in ``sources`` and a user's
    ``NUMBA_CACHE_DIR`` (empty: none)."""
    tag = source_hash(sources)
    user_dir = user_dir.strip()
    if user_dir:
        return os.path.join(user_dir, f"hipbi_ros-{tag}")
    return os.path.join(sources, "__pycache__", f"numba-{tag}")


def use_kernel_cache() -> None:
    """Point numba's cache at :func:`kernel_cache_dir` for the kernels decorated after this
    call (each kernel module calls it first). numba reads the setting when a cached function
    is decorated; it is left set for the process. If the directory cannot be written (a
    read-only install), numba falls back to its own user-wide cache."""
    from numba.core import config

    config.CACHE_DIR = kernel_cache_dir()


def available() -> bool:
    """Whether numba imports (the fast path can be used at all); imports it once."""
    if not _IMPORT:
        try:
            import numba  # noqa: F401

            _IMPORT.append(None)
        except ImportError as e:  # pragma: no cover - depends on the install
            _IMPORT.append(f"{type(e).__name__}: {e}")
    return _IMPORT[0] is None


def tick_available() -> bool:
    """Whether the compiled path can serve: the controller's tick kernels ahead of time
    compiled and current (:mod:`~hipbi_ros.core.fast.aot`) with numba installed for the
    rest (found, not imported: a controller never needs it), or numba imports."""
    import importlib.util

    from hipbi_ros.core.fast import aot

    if aot.load() is not None and importlib.util.find_spec("numba") is not None:
        return True
    return available()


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
    from hipbi_ros.core.fast import aot

    if which not in (None, "panda", "planar"):
        raise ValueError(f"which: expected None, 'panda' or 'planar', got {which!r}")
    ahead = not rollout and aot.load() is not None  # the tick kernels need no numba
    if not ahead and not available():
        return 0.0
    from hipbi_ros.core.fast.panda import warm_up_kernels
    from hipbi_ros.core.fast.planar import warm_up_planar_kernels

    t0 = time.perf_counter()
    if ahead:
        from hipbi_ros.core.safety import CommandLimiter, Limits

        one = np.ones(2)
        CommandLimiter(Limits(-one, one, one, one, 10.0 * one)).limit(
            0.0 * one, 0.0 * one, 0.0 * one, np.full(2, np.nan), 0.01)
    else:
        from hipbi_ros.core.fast.integrator import warm_up_integrator
        from hipbi_ros.core.fast.limiter import warm_up_limiter

        warm_up_limiter()  # every controller's command limiter
        warm_up_integrator()  # and every model's integration step
    if which in (None, "panda"):
        warm_up_kernels(parallel, rollout, tick_only=ahead)
    if which in (None, "planar"):
        warm_up_planar_kernels(rollout, tick_only=ahead)
    return time.perf_counter() - t0
