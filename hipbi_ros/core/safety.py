"""Fail-safe rules of the controller, pure and testable in synthetic time (no ROS, no clock).

Anchors: MoveIt Servo halts smoothly on stale commands and rejects non-finite input;
ros2_control clamps commands to limits; Nav2's collision monitor stops on stale data;
libfranka enforces the limits of ``shared/panda-limits.md`` and rejects NaN.

- :class:`CommandLimiter`: whatever the experts or the planner produce, the command respects
  the position, velocity, acceleration and jerk limits (shrunk by ``margin``). Order of
  precedence (safety first): position (stop before the limit with the acceleration we have),
  velocity, acceleration, jerk. A non-finite request becomes a brake request.
- :func:`brake_acceleration`: the smooth stop used when the state is stale: decelerate towards
  rest within the acceleration and jerk limits (it goes through the limiter too).
- :class:`InputHealth`: ages of the joint state, temperatures and obstacles judged on the
  receiver's clock; a zero stamp means "not yet received". Yields the controller mode.
- :class:`TemperatureFallback`: fresh temperatures are used as they are; stale ones (older than
  ``temperature_periods`` planner periods, or none yet) decay towards the configured RMPflow
  weights with time constant ``decay_time``; fresh ones again restore normal mode at once.
Obstacles are never dropped when stale: the caller keeps predicting the last snapshot
(constant velocity), which is what :class:`InputHealth` reports as ``obstacles_stale``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Optional

import numpy as np

from hipbi_ros.core.exceptions import ShapeError, check_range


@dataclass(frozen=True)
class Limits:
    """Joint limits; all (n,) arrays in model units.

    Attributes:
        q_min, q_max: position [rad]; v_max: velocity [rad/s]; a_max: acceleration [rad/s^2];
        j_max: jerk [rad/s^3] (inf = no jerk limit).
    """

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray

    def shrunk(self, margin: float) -> "Limits":
        """Limits with ``margin`` (fraction, e.g. 0.05) kept in reserve on every bound."""
        check_range("margin", margin, 0.0, 0.5, high_open=True)
        mid = 0.5 * (self.q_min + self.q_max)
        half = 0.5 * (self.q_max - self.q_min) * (1.0 - margin)
        half = np.where(np.isfinite(half), half, np.inf)
        k = 1.0 - margin
        return Limits(mid - half, mid + half, self.v_max * k, self.a_max * k, self.j_max * k)


@dataclass
class CommandLimiter:
    """Turns a requested acceleration into one that keeps every limit (see module docstring).

    Args:
        limits: the hard limits; margin: share of each limit kept in reserve.
    """

    limits: Limits
    margin: float = 0.0

    def __post_init__(self):
        self.lim = self.limits.shrunk(self.margin)

    def limit(self, q, qd, a_prev, a_req, dt: float) -> np.ndarray:
        """Limited acceleration for one control period.

        Args:
            q, qd: (n,) current position and velocity; a_prev: (n,) last commanded acceleration.
            a_req: (n,) requested acceleration (may hold NaN: then brake).
            dt: control period [s].

        Returns:
            (n,) acceleration; integrating it over dt keeps position, velocity and acceleration
            within the (shrunk) limits and its change within ``j_max * dt``, unless braking
            for a position or velocity limit needs more than the jerk limit allows (safety
            first).
        """
        lim = self.lim
        q, qd, a_prev, a_req = (np.asarray(x, dtype=float) for x in (q, qd, a_prev, a_req))
        if q.shape != lim.a_max.shape or a_req.shape != q.shape:
            raise ShapeError(f"limit: expected (n,) = {lim.a_max.shape} arrays, got {q.shape}")
        if not np.all(np.isfinite(a_req)):
            a_req = brake_acceleration(qd, a_prev, lim, dt)
        # Jerk: the acceleration moves at most j_max dt from the previous command.
        lo = a_prev - lim.j_max * dt
        hi = a_prev + lim.j_max * dt
        a = np.clip(a_req, lo, hi)
        # Acceleration.
        a = np.clip(a, -lim.a_max, lim.a_max)
        # Velocity after this step within v_max (overrides jerk: braking must happen).
        a = np.clip(a, (-lim.v_max - qd) / dt, (lim.v_max - qd) / dt)
        # Position: the velocity after the step must still allow stopping before the limit
        # with the available deceleration (v^2 <= 2 a_max d), d measured after the step.
        qn = q + dt * (qd + dt * a)
        up = np.sqrt(2.0 * lim.a_max * np.maximum(lim.q_max - qn, 0.0))
        dn = -np.sqrt(2.0 * lim.a_max * np.maximum(qn - lim.q_min, 0.0))
        a = np.clip(a, (dn - qd) / dt, (up - qd) / dt)
        return np.clip(a, -self.limits.a_max, self.limits.a_max)


def brake_acceleration(qd, a_prev, lim: Limits, dt: float):
    """Acceleration that brings ``qd`` to rest smoothly within acceleration and jerk limits.

    The jerk-limited time-optimal stop: decelerate at ``min(a_max, sqrt(2 j_max |qd|))`` (the
    square-root law ramps the deceleration down to zero exactly as the velocity reaches zero),
    moving from ``a_prev`` by at most ``j_max dt``; the last step lands on zero velocity.
    """
    qd = np.asarray(qd, float)
    mag = np.minimum(lim.a_max, np.sqrt(2.0 * lim.j_max * np.abs(qd)))
    target = -np.sign(qd) * mag
    lo, hi = a_prev - lim.j_max * dt, a_prev + lim.j_max * dt
    a = np.clip(target, lo, hi)
    # Land on zero velocity instead of crossing it, as far as the jerk limit allows.
    land = np.abs(qd) <= np.abs(a) * dt
    return np.where(land, np.clip(-qd / dt, lo, hi), a)


class Mode(str, Enum):
    """Controller mode reported on /diagnostics."""

    WAITING = "waiting"  # no joint state yet: hold (zero command)
    NORMAL = "normal"  # fresh state and fresh temperatures
    DEGRADED = "degraded"  # fresh state, planner lost: fallback temperatures
    BRAKING = "braking"  # stale state: bring the arm to rest


@dataclass(frozen=True)
class SafetyConfig:
    """Timeouts of the fail-safe rules.

    Attributes:
        state_timeout: joint states older than this brake the arm [s] (MoveIt Servo: 0.1).
        planner_period: the planner's nominal period [s].
        temperature_periods: temperatures older than this many planner periods are stale.
        obstacle_timeout: obstacles older than this are reported stale (still used) [s].
        decay_time: time constant of the decay towards the fallback weights [s].
        margin: share of every joint limit kept in reserve.
    """

    state_timeout: float = 0.05
    planner_period: float = 0.1
    temperature_periods: float = 3.0
    obstacle_timeout: float = 0.5
    decay_time: float = 0.5
    margin: float = 0.02

    def __post_init__(self):
        check_range("state_timeout", self.state_timeout, 0.0, low_open=True)
        check_range("planner_period", self.planner_period, 0.0, low_open=True)
        check_range("temperature_periods", self.temperature_periods, 0.0, low_open=True)
        check_range("obstacle_timeout", self.obstacle_timeout, 0.0, low_open=True)
        check_range("decay_time", self.decay_time, 0.0, low_open=True)
        check_range("margin", self.margin, 0.0, 0.5, high_open=True)


def age(now: float, stamp: Optional[float]) -> float:
    """Age [s] of a stamp on the receiver's clock; inf when never received (None or 0)."""
    if stamp is None or stamp == 0:
        return np.inf
    return max(0.0, now - stamp)


@dataclass
class InputHealth:
    """Judges input ages and gives the controller mode (all times in seconds, one clock)."""

    config: SafetyConfig
    state_stamp: Optional[float] = None
    temperature_stamp: Optional[float] = None
    obstacle_stamp: Optional[float] = None

    def mode(self, now: float) -> Mode:
        if self.state_stamp is None or self.state_stamp == 0:
            return Mode.WAITING
        if age(now, self.state_stamp) > self.config.state_timeout:
            return Mode.BRAKING
        if self.temperatures_stale(now):
            return Mode.DEGRADED
        return Mode.NORMAL

    def temperatures_stale(self, now: float) -> bool:
        c = self.config
        return age(now, self.temperature_stamp) > c.temperature_periods * c.planner_period

    def obstacles_stale(self, now: float) -> bool:
        return age(now, self.obstacle_stamp) > self.config.obstacle_timeout


@dataclass
class TemperatureFallback:
    """Temperatures to use now (see module docstring).

    Args:
        fallback: (E,) RMPflow weights (any positive scale; normalised to the simplex).
        config: timeouts.
    """

    fallback: np.ndarray
    config: SafetyConfig

    def __post_init__(self):
        f = np.asarray(self.fallback, float)
        if f.ndim != 1 or np.any(f < 0) or not np.all(np.isfinite(f)) or f.sum() <= 0:
            raise ShapeError(f"fallback: expected (E,) non-negative weights, got {f.tolist()}")
        self.fallback = f / f.sum()
        self.last: Optional[np.ndarray] = None
        self.last_stamp: Optional[float] = None

    def update(self, beta: np.ndarray, stamp: float) -> None:
        """A validated temperature message arrived (beta on the simplex)."""
        self.last = np.asarray(beta, float).copy()
        self.last_stamp = stamp

    def beta(self, now: float) -> tuple:
        """(beta (E,), degraded: bool) for time ``now``."""
        c = self.config
        stale_after = c.temperature_periods * c.planner_period
        a = age(now, self.last_stamp)
        if self.last is None:
            return self.fallback.copy(), True
        if a <= stale_after:
            return self.last.copy(), False
        w = float(np.exp(-(a - stale_after) / c.decay_time))
        b = w * self.last + (1.0 - w) * self.fallback
        return b / b.sum(), True
