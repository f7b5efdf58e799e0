"""Named exceptions of hipbi_ros.

Every check at a boundary raises one of these with a message that names the parameter, what
was expected and what was received. They derive from ``ValueError`` so callers that only know
Python's built-ins still catch them.
"""

from __future__ import annotations

import numpy as np


class HipbiError(ValueError):
    """Base class of every error hipbi_ros raises on bad input."""


class ShapeError(HipbiError):
    """An array has the wrong shape."""


class NonFiniteError(HipbiError):
    """An array holds NaN or infinity where finite values are required."""


class ConcentrationError(HipbiError):
    """A Dirichlet concentration is not strictly positive and finite."""


class SimplexError(HipbiError):
    """A weight vector is not on the probability simplex."""


class ConfigError(HipbiError):
    """A configuration value is out of its accepted range or of the wrong type."""


class UnknownNameError(HipbiError):
    """A world, method, expert or joint name is not one of the known names."""


def check_shape(name: str, array, shape: tuple) -> np.ndarray:
    """Return ``array`` as float ndarray, raising ShapeError unless it matches ``shape``.

    Args:
        name: parameter name used in the message.
        array: the value to check.
        shape: expected shape; ``None`` entries match any size.
    """
    arr = np.asarray(array, dtype=float)
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {arr.shape}")
    return arr


def check_finite(name: str, array) -> np.ndarray:
    """Return ``array`` as float ndarray, raising NonFiniteError if any entry is NaN/inf."""
    arr = np.asarray(array, dtype=float)
    if not np.isfinite(arr).all():  # the method: half the cost of np.all() on tiny arrays
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise NonFiniteError(f"{name}: expected finite values, got {bad} NaN/inf entries")
    return arr


def check_range(name: str, value, low=None, high=None, *, low_open=False, high_open=False):
    """Raise ConfigError unless ``low <= value <= high`` (or open bounds); return value."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {value!r}") from None
    bad = not np.isfinite(v)
    if low is not None:
        bad |= v <= low if low_open else v < low
    if high is not None:
        bad |= v >= high if high_open else v > high
    if bad:
        lo = "-inf" if low is None else f"{low}"
        hi = "inf" if high is None else f"{high}"
        rng = ("(" if low_open else "[") + f"{lo}, {hi}" + (")" if high_open else "]")
        raise ConfigError(f"{name}: expected a value in {rng}, got {value!r}")
    return value


def check_choice(name: str, value: str, choices) -> str:
    """Raise UnknownNameError unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise UnknownNameError(
            f"{name}: unknown value {value!r}; expected one of {', '.join(sorted(choices))}"
        )
    return value


class LimitError(HipbiError):
    """A measured value is outside what the robot can physically do (a sensor or sender fault)."""


class StampError(HipbiError):
    """A message stamp is missing (zero), from the future, or older than the last accepted one."""
