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
(constant velocity) up to ``obstacle_timeout`` and then holds them at those last predicted
positions (:meth:`SafetyConfig.prediction_age`); :class:`InputHealth` reports
``obstacles_stale``.

- :func:`receiver_stamp` and :class:`StampGate`: a message's header stamp judged on the
  receiver's clock (a zero stamp is "not received"; stamps from the future or older than the
  last accepted sample are rejected), moved onto the receiver's local clock (steady time, or
  sim time under ``use_sim_time``) so a stopped stream ages even if the wall clock jumps.
- :func:`check_measured_state`: a joint state outside what the robot can do (position far
  beyond its limits, velocity far above ``v_max``) is a sender fault and is rejected.
- :class:`Supervisor`: the controller's per-tick rule that ties them together: the mode, the
  temperatures to use, the policy's request or a brake, and the limiter (see its docstring).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, NamedTuple, Optional

import numpy as np

from hipbi_ros.core.exceptions import LimitError, ShapeError, StampError, check_range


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
        # An unbounded joint (planar point mass: +-inf) stays unbounded; inf - inf must not
        # turn into NaN bounds.
        finite = np.isfinite(self.q_min) & np.isfinite(self.q_max)
        lo = np.where(finite, self.q_min, 0.0)
        hi = np.where(finite, self.q_max, 0.0)
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * (1.0 - margin)
        k = 1.0 - margin
        return Limits(np.where(finite, mid - half, self.q_min),
                      np.where(finite, mid + half, self.q_max),
                      self.v_max * k, self.a_max * k, self.j_max * k)

    @classmethod
    def of_model(cls, model, jerk=None) -> "Limits":
        """The limits of a :class:`~hipbi_ros.core.models.base.RobotModel` (model units).

        Args:
            model: gives q_min, q_max, v_max, a_max (n,).
            jerk: jerk limit, scalar or (n,) [unit / time unit^3]; None or 0: the model's own
                (``model.j_max`` if it has one; the Panda: the official ``DDDQ_MAX``);
                otherwise no jerk limit (inf).
        """
        n = int(model.dof)
        if jerk is None or np.all(np.asarray(jerk) == 0):
            jerk = getattr(model, "j_max", None)
            if jerk is None:
                from hipbi_ros.core.models import panda  # constants only, no pinocchio

                jerk = panda.DDDQ_MAX if isinstance(model, panda.PandaModel) else np.inf
        j = np.broadcast_to(np.asarray(jerk, float), (n,)).copy()
        if np.any(j <= 0) or np.any(np.isnan(j)):
            raise ShapeError(f"jerk: expected positive limits, got {j.tolist()}")
        return cls(*(np.broadcast_to(np.asarray(v, float), (n,)).copy() for v in (
            model.q_min, model.q_max, model.v_max, model.a_max)), j)


@dataclass
class CommandLimiter:
    """Turns a requested acceleration into one that keeps every limit (see module docstring).

    Args:
        limits: the hard limits; margin: share of each limit kept in reserve.
        fast: use the compiled port (:mod:`hipbi_ros.core.fast.limiter`, equal to this numpy
            code to the bit; ahead-of-time compiled when built, :mod:`hipbi_ros.core.fast.aot`):
            None = when it is available and ``HIPBI_FAST`` does not say 0; False = always
            numpy.
    """

    limits: Limits
    margin: float = 0.0
    fast: Optional[bool] = None

    def __post_init__(self):
        self.lim = self.limits.shrunk(self.margin)
        self._kernel = None
        if self.fast is not False:
            from hipbi_ros.core import fast as fast_pkg

            if fast_pkg.tick_available() and (self.fast or fast_pkg.env_enabled()):
                from hipbi_ros.core.fast.aot import tick_kernel

                lim, hard = self.lim, self.limits
                self._kernel = tick_kernel("limit_into")  # ahead-of-time compiled when built
                self._consts = tuple(np.ascontiguousarray(v, dtype=float) for v in (
                    lim.q_min, lim.q_max, lim.v_max, lim.a_max, lim.j_max, hard.v_max,
                    hard.a_max))

    @property
    def kernel_constants(self) -> Optional[tuple]:
        """The compiled port's limit arrays (shrunk ``q_min``, ``q_max``, ``v_max``,
        ``a_max``, ``j_max``, hard ``v_max``, ``a_max``), or None when this limiter runs the
        numpy reference (a fused tick may then not stand in for it)."""
        return self._consts if self._kernel is not None else None

    def limit(self, q, qd, a_prev, a_req, dt: float) -> np.ndarray:
        """Limited acceleration for one control period.

        Args:
            q, qd: (n,) current position and velocity; a_prev: (n,) last commanded acceleration.
            a_req: (n,) requested acceleration (may hold NaN: then brake).
            dt: control period [s].

        Returns:
            (n,) acceleration; integrating it over dt keeps position, velocity and acceleration
            within the (shrunk) limits and its change within ``j_max * dt``. The velocity
            limit is approached so the acceleration can still ramp down to zero at the jerk
            limit (no jerk needed to stop at it); a velocity already inside the margin band
            (a measured state above the shrunk limit) is brought back within the jerk limit.
            Only the hard velocity limit and the position limits override the jerk limit
            (safety first).
        """
        if self._kernel is not None:
            n = self.lim.a_max.shape[0]
            args = tuple(np.ascontiguousarray(x, dtype=float) for x in (q, qd, a_prev, a_req))
            if all(x.shape == (n,) for x in args):
                out = np.empty(n)
                self._kernel(*args, float(dt), *self._consts, out)
                return out
        return self.limit_reference(q, qd, a_prev, a_req, dt)

    def limit_reference(self, q, qd, a_prev, a_req, dt: float) -> np.ndarray:
        """:meth:`limit` in numpy (the reference of the compiled port)."""
        lim = self.lim
        q, qd, a_prev, a_req = (np.asarray(x, dtype=float) for x in (q, qd, a_prev, a_req))
        if q.shape != lim.a_max.shape or a_req.shape != q.shape:
            raise ShapeError(f"limit: expected (n,) = {lim.a_max.shape} arrays, got {q.shape}")
        if not np.all(np.isfinite(a_req)):
            a_req = brake_acceleration(qd, a_prev, lim, dt)
        # Jerk: the acceleration moves at most j_max dt from the previous command.
        lo = a_prev - lim.j_max * dt
        hi = a_prev + lim.j_max * dt
        a = _clip(a_req, lo, hi)
        # Acceleration.
        a = _clip(a, -lim.a_max, lim.a_max)
        # Velocity (shrunk limit): qd + a dt + a^2 / (2 j) <= v_max, i.e. after this step the
        # acceleration can still ramp to zero at the jerk limit before reaching v_max; then
        # the jerk limit again, so a velocity in the margin band comes back smoothly.
        a = _clip(a, -_ramp(lim.v_max + qd, lim.j_max, dt),
                    _ramp(lim.v_max - qd, lim.j_max, dt))
        a = _clip(a, lo, hi)
        # Hard velocity limit after this step (overrides jerk: braking must happen).
        hard = self.limits.v_max
        a = _clip(a, (-hard - qd) / dt, (hard - qd) / dt)
        # Position: the velocity after the step must still allow stopping before the limit
        # with the available deceleration (v^2 <= 2 a_max d), d measured after the step.
        qn = q + dt * (qd + dt * a)
        up = np.sqrt(2.0 * lim.a_max * np.maximum(lim.q_max - qn, 0.0))
        dn = -np.sqrt(2.0 * lim.a_max * np.maximum(qn - lim.q_min, 0.0))
        a = _clip(a, (dn - qd) / dt, (up - qd) / dt)
        return _clip(a, -self.limits.a_max, self.limits.a_max)


def _clip(x, lo, hi):
    """``np.clip`` (``min(max(x, lo), hi)``) without its dispatch cost on (n,) arrays."""
    return np.minimum(np.maximum(x, lo), hi)


def _ramp(gap, j_max, dt: float):
    """Largest a with ``a dt + a^2 / (2 j_max) <= gap`` (velocity headroom ``gap``), (n,);
    ``gap / dt`` without a jerk limit or when there is no headroom left."""
    gap = np.asarray(gap, float)
    jdt = j_max * dt
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        a = 2.0 * j_max * gap / (jdt + np.sqrt(jdt * jdt + 2.0 * j_max * np.maximum(gap, 0.0)))
    return np.where(np.isfinite(j_max) & (gap > 0), a, gap / dt)


def brake_acceleration(qd, a_prev, lim: Limits, dt: float):
    """Acceleration that brings ``qd`` to rest smoothly within acceleration and jerk limits.

    The jerk-limited time-optimal stop: decelerate at ``min(a_max, a_r)`` with ``a_r`` the
    deceleration that a ramp down to zero at ``j_max`` (in steps of ``j_max dt``) ends on
    exactly as the velocity does, ``a_r^2 / (2 j_max) + a_r dt / 2 = |qd|`` (the discrete
    square-root law: no crossing through zero), moving from ``a_prev`` by at most
    ``j_max dt``; the last step lands on zero velocity.
    """
    qd = np.asarray(qd, float)
    v = np.abs(qd)
    # Stable root of a^2 / (2 j) + a dt / 2 - v = 0 (j = inf: 2 v / dt; v = 0: 0).
    with np.errstate(divide="ignore", invalid="ignore"):
        ramp = 2.0 * v / (0.5 * dt + np.sqrt(0.25 * dt * dt + 2.0 * v / lim.j_max))
    mag = np.where(v == 0, 0.0, np.minimum(lim.a_max, ramp))
    target = -np.sign(qd) * mag
    lo, hi = a_prev - lim.j_max * dt, a_prev + lim.j_max * dt
    a = _clip(target, lo, hi)
    # Land on zero velocity instead of crossing it, as far as the jerk limit allows.
    land = np.abs(qd) <= np.abs(a) * dt
    return np.where(land, _clip(-qd / dt, lo, hi), a)


class Mode(str, Enum):
    """Controller mode reported on /diagnostics."""

    WAITING = "waiting"  # no joint state yet: hold (zero command)
    NORMAL = "normal"  # fresh state and fresh temperatures
    DEGRADED = "degraded"  # fresh state, planner lost: fallback temperatures
    BRAKING = "braking"  # stale state: bring the arm to rest
    STOPPING = "stopping"  # shutdown requested (SIGINT / SIGTERM): brake to rest, then exit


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
        clock_tolerance: stamps further than this ahead of the receiver's clock are
            rejected (clock offset between hosts allowed) [s].
    """

    state_timeout: float = 0.05
    planner_period: float = 0.1
    temperature_periods: float = 3.0
    obstacle_timeout: float = 0.5
    decay_time: float = 0.5
    margin: float = 0.02
    clock_tolerance: float = 0.5

    def __post_init__(self):
        check_range("state_timeout", self.state_timeout, 0.0, low_open=True)
        check_range("planner_period", self.planner_period, 0.0, low_open=True)
        check_range("temperature_periods", self.temperature_periods, 0.0, low_open=True)
        check_range("obstacle_timeout", self.obstacle_timeout, 0.0, low_open=True)
        check_range("decay_time", self.decay_time, 0.0, low_open=True)
        check_range("margin", self.margin, 0.0, 0.5, high_open=True)
        check_range("clock_tolerance", self.clock_tolerance, 0.0)

    @property
    def temperature_timeout(self) -> float:
        """Temperatures older than this are stale [s]."""
        return self.temperature_periods * self.planner_period

    def prediction_age(self, age_s: float) -> float:
        """How far [s] to predict a world snapshot of age ``age_s``: up to
        ``obstacle_timeout``, then held there (stale obstacles stay at their last predicted
        positions instead of drifting on at constant velocity or vanishing)."""
        return float(min(max(age_s, 0.0), self.obstacle_timeout))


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


def receiver_stamp(header: float, ros_now: float, local_now: float) -> Optional[float]:
    """A message's header stamp moved onto the receiver's local clock [s].

    Args:
        header: the header stamp [s] on the ROS clock of the sender (0: never stamped).
        ros_now: the receiver's ROS clock at arrival [s] (the stamps' time base).
        local_now: the receiver's local clock at arrival [s] (steady time; sim time under
            ``use_sim_time``, then the same as ``ros_now``).

    Returns:
        ``local_now - max(0, ros_now - header)``: a message that was already late when it
        arrived ages from when it was sent; a stamp ahead of the receiver's clock (clock offset)
        ages from its arrival. None for a zero stamp.
    """
    if not header:
        return None
    return local_now - max(0.0, ros_now - header)


@dataclass
class StampGate:
    """Header stamps of one input, accepted in order (see :meth:`check`).

    Args:
        topic: named in the error messages.
        tolerance: how far [s] a stamp may be ahead of the receiver's clock.
    """

    topic: str
    tolerance: float = 0.5
    last: Optional[float] = None

    def check(self, stamp: float, now: float) -> None:
        """Accept ``stamp`` [s] at receiver time ``now`` [s] or raise :class:`StampError`.

        Rejected: a zero stamp ("not stamped": its age cannot be judged), a stamp more than
        ``tolerance`` ahead of ``now``, a stamp older than the last accepted one (a replayed or
        reordered sample must never replace the newest). A receiver clock that went back below
        the last accepted stamp (a restarted simulation under ``use_sim_time``) resets the gate.
        """
        if not stamp:
            raise StampError(f"{self.topic}.header.stamp: expected a non-zero stamp, got 0")
        if self.last is not None and now < self.last - self.tolerance:
            self.last = None
        if stamp > now + self.tolerance:
            raise StampError(
                f"{self.topic}.header.stamp: expected at most {self.tolerance:g} s ahead of "
                f"the receiver's clock, got {stamp - now:.3g} s ahead")
        if self.last is not None and stamp < self.last:
            raise StampError(
                f"{self.topic}.header.stamp: expected >= the last accepted stamp, got "
                f"{self.last - stamp:.3g} s older")
        self.last = stamp


def check_measured_state(topic: str, q, qd, limits: Limits, velocity_tolerance: float = 0.5,
                         position_tolerance: float = 0.1) -> None:
    """Raise :class:`LimitError` unless a measured state is physically possible.

    Args:
        topic: named in the message.
        q, qd: (n,) position and velocity in model units.
        limits: the robot's hard limits.
        velocity_tolerance: share above ``v_max`` a measurement may show (sensor noise).
        position_tolerance: distance beyond finite position limits a measurement may show.
    """
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    vmax = limits.v_max * (1.0 + velocity_tolerance)
    if np.any(np.abs(qd) > vmax):
        j = int(np.argmax(np.abs(qd) / vmax))
        raise LimitError(f"{topic}.velocity[{j}]: expected |v| <= {vmax[j]:.4g} (1 + "
                         f"{velocity_tolerance:g}) v_max, got {qd[j]:.4g}")
    lo, hi = limits.q_min - position_tolerance, limits.q_max + position_tolerance
    if np.any(q < lo) or np.any(q > hi):
        j = int(np.argmax((q < lo) | (q > hi)))
        raise LimitError(f"{topic}.position[{j}]: expected a value in [{lo[j]:.4g}, "
                         f"{hi[j]:.4g}], got {q[j]:.4g}")


class Decision(NamedTuple):
    """What :meth:`Supervisor.step` decided for one tick.

    Attributes:
        mode: the controller mode of this tick.
        a: (n,) limited acceleration to integrate [model units].
        beta: (E,) temperatures used, or None when braking.
        reason: why the policy's request was replaced by a brake ('' if it was not).
        changed: the mode differs from the previous tick's.
        integrated: ``(q_next (1, n), qd_next (1, n), a_applied (1, n))``, the model's
            integration of ``a`` when the fused tick computed it (:meth:`Supervisor.step`'s
            ``fused``); None: the caller integrates.
    """

    mode: Mode
    a: np.ndarray
    beta: Optional[np.ndarray]
    reason: str
    changed: bool
    integrated: Optional[tuple] = None


@dataclass
class Supervisor:
    """The controller's fail-safe rule for one tick, in synthetic time (no clock, no ROS).

    Per tick (:meth:`step`): the mode from the input ages (:class:`InputHealth`); in NORMAL /
    DEGRADED the policy is asked for an acceleration with the temperatures of
    :class:`TemperatureFallback`; a policy that raises or returns non-finite values, and the
    modes BRAKING / STOPPING / WAITING, get :func:`brake_acceleration` instead; whatever it is
    goes through the :class:`CommandLimiter`. Counts of mode entries and replaced requests are
    kept for /diagnostics.

    Args:
        limits: the hard limits (model units); config: timeouts and margin.
        fallback_weights: (E,) RMPflow weights (the fallback temperatures).
    """

    limits: Limits
    config: SafetyConfig
    fallback_weights: np.ndarray
    entered: Counter = field(default_factory=Counter)
    replaced: Counter = field(default_factory=Counter)

    def __post_init__(self):
        self.health = InputHealth(self.config)
        self.fallback = TemperatureFallback(self.fallback_weights, self.config)
        self.limiter = CommandLimiter(self.limits, self.config.margin)
        self.a_prev = np.zeros_like(self.limits.a_max, dtype=float)
        self.fused_errors, self.last_fused_error = 0, ""  # a fused tick that raised
        self.stopping = False
        self.current: Optional[Mode] = None
        self.since: Optional[float] = None

    def state(self, stamp: Optional[float]) -> None:
        """A joint state with local stamp ``stamp`` [s] was accepted."""
        self.health.state_stamp = stamp

    def temperatures(self, beta, stamp: Optional[float]) -> None:
        """Temperatures (E,) on the simplex with local stamp ``stamp`` [s] were accepted."""
        self.health.temperature_stamp = stamp
        self.fallback.update(beta, stamp)

    def obstacles(self, stamp: Optional[float]) -> None:
        self.health.obstacle_stamp = stamp

    def stop(self) -> None:
        """Shutdown requested: from now on brake to rest (mode STOPPING)."""
        self.stopping = True

    def mode(self, now: float) -> Mode:
        m = self.health.mode(now)
        return Mode.STOPPING if self.stopping and m is not Mode.WAITING else m

    def at_rest(self, qd, rel: float = 1e-9) -> bool:
        """Velocity (n,) below ``rel`` v_max on every joint and no acceleration commanded."""
        qd = np.asarray(qd, float).reshape(-1)
        vmax = np.where(np.isfinite(self.limits.v_max), self.limits.v_max, 1.0)
        return bool(np.all(np.abs(qd) <= rel * vmax)
                    and np.all(np.abs(self.a_prev) <= rel * self.limits.a_max))

    def step(self, now: float, q, qd, dt: float,
             policy: Callable[[np.ndarray], np.ndarray],
             fused: Optional[Callable] = None) -> Decision:
        """One tick.

        Args:
            now: the receiver's local clock [s] (same clock as the stamps).
            q, qd: (n,) state the command starts from (the controller's reference).
            dt: tick [model time units].
            policy: beta (E,) -> requested acceleration (n,); only called in NORMAL /
                DEGRADED. If it raises or returns non-finite values, the tick brakes.
            fused: optional ``(beta, a_prev) -> (a, q_next, qd_next, a_applied)`` or None:
                the policy, :attr:`limiter` and the model's integration in one call (e.g.
                :meth:`PandaFastPath.tick <hipbi_ros.core.fast.panda.PandaFastPath.tick>`),
                tried first in NORMAL / DEGRADED. It must give what ``policy``, the limiter
                and ``integrate`` give; None hands the tick to ``policy`` (anything it
                would refuse, or that could fail, goes there).
        """
        q, qd = np.asarray(q, float).reshape(-1), np.asarray(qd, float).reshape(-1)
        mode = self.mode(now)
        changed = mode is not self.current
        if changed:
            self.current, self.since = mode, now
            self.entered[mode.value] += 1
        beta, reason, a_req = None, "", None
        if mode in (Mode.NORMAL, Mode.DEGRADED):
            beta, _ = self.fallback.beta(now)
            out = None
            if fused is not None:
                try:
                    out = fused(beta, self.a_prev)
                except Exception as e:  # noqa: BLE001 - the policy's own path decides then
                    out = None
                    self.fused_errors += 1  # counted and kept: a bug, not a brake
                    self.last_fused_error = f"{type(e).__name__}: {e}"[:160]
            if out is not None:
                self.a_prev = out[0]
                return Decision(mode, out[0], beta, "", changed, out[1:])
            try:
                a_req = np.asarray(policy(beta), float).reshape(q.shape)
            except Exception as e:  # noqa: BLE001 - a failing policy must brake, not stop
                reason = f"policy failed ({type(e).__name__}: {e})"
            if a_req is not None and not np.all(np.isfinite(a_req)):
                a_req, reason = None, "policy returned non-finite acceleration"
            if a_req is None:
                self.replaced["policy_failed" if "failed" in reason else "non_finite"] += 1
        if a_req is None:
            a_req = brake_acceleration(qd, self.a_prev, self.limiter.lim, dt)
        a = self.limiter.limit(q, qd, self.a_prev, a_req, dt)
        self.a_prev = a
        return Decision(mode, a, beta, reason, changed)

    def applied(self, a) -> None:
        """The acceleration (n,) actually integrated (after the model's own clipping)."""
        self.a_prev = np.asarray(a, float).reshape(self.a_prev.shape).copy()
