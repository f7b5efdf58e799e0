"""Fail-safe rules step by step in synthetic time (hipbi_ros.core.safety)."""

import numpy as np
import pytest

from hipbi_ros.core.exceptions import ShapeError
from hipbi_ros.core.safety import (
    CommandLimiter,
    InputHealth,
    Limits,
    Mode,
    SafetyConfig,
    TemperatureFallback,
    brake_acceleration,
)

# Official Panda limits (shared/panda-limits.md).
PANDA = Limits(
    q_min=np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]),
    q_max=np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]),
    v_max=np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]),
    a_max=np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]),
    j_max=np.array([7500.0, 3750, 5000, 6250, 7500, 10000, 10000]),
)
DT = 1e-3


def run_limited(requests, q0, qd0, limiter, dt=DT):
    q, qd, a = q0.copy(), qd0.copy(), np.zeros_like(q0)
    qs, qds, As = [], [], [a]
    for req in requests:
        a = limiter.limit(q, qd, a, req, dt)
        qd = qd + dt * a
        q = q + dt * qd
        qs.append(q.copy()), qds.append(qd.copy()), As.append(a.copy())
    return np.array(qs), np.array(qds), np.array(As)


def test_limiter_keeps_every_official_limit_under_adversarial_requests():
    rng = np.random.default_rng(0)
    lim = CommandLimiter(PANDA, margin=0.0)
    q0 = 0.5 * (PANDA.q_min + PANDA.q_max)
    # Huge, random, NaN and constant-push requests.
    reqs = [rng.normal(0, 1e4, 7) for _ in range(1500)]
    reqs += [np.full(7, np.nan)] * 50 + [np.full(7, 1e9)] * 3000 + [np.full(7, -1e9)] * 3000
    qs, qds, As = run_limited(reqs, q0, np.zeros(7), lim)
    tol = 1e-9
    assert np.all(qs <= PANDA.q_max + tol) and np.all(qs >= PANDA.q_min - tol)
    assert np.all(np.abs(qds) <= PANDA.v_max + tol)
    assert np.all(np.abs(As) <= PANDA.a_max + tol)
    assert np.all(np.isfinite(As))


def test_limiter_respects_jerk_when_no_limit_forces_braking():
    lim = CommandLimiter(PANDA, margin=0.0)
    q0 = 0.5 * (PANDA.q_min + PANDA.q_max)
    reqs = [np.full(7, 1e3) * (-1) ** (k // 20) for k in range(200)]  # bang-bang far from limits
    _, _, As = run_limited(reqs, q0, np.zeros(7), lim)
    jerk = np.abs(np.diff(As, axis=0)) / DT
    assert np.all(jerk <= PANDA.j_max * (1 + 1e-9))


def test_margin_shrinks_the_limits():
    lim = CommandLimiter(PANDA, margin=0.1)
    q0 = 0.5 * (PANDA.q_min + PANDA.q_max)
    qs, qds, As = run_limited([np.full(7, 1e9)] * 3000, q0, np.zeros(7), lim)
    assert np.all(np.abs(qds) <= 0.9 * PANDA.v_max + 1e-9)
    assert np.all(np.abs(As) <= 0.9 * PANDA.a_max + 1e-9)
    span = PANDA.q_max - PANDA.q_min
    assert np.all(qs[-1] <= PANDA.q_max - 0.05 * span + 1e-9)


def test_limiter_rejects_mis_shaped_request():
    lim = CommandLimiter(PANDA)
    with pytest.raises(ShapeError, match="expected"):
        lim.limit(np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(6), DT)


def test_brake_reaches_rest_within_acceleration_and_jerk_limits():
    qd = PANDA.v_max * np.array([1, -1, 0.5, -0.5, 1, -1, 0.2])
    a = np.zeros(7)
    peak_dec = np.zeros(7)
    t = 0.0
    As = [a]
    while (np.max(np.abs(qd)) > 1e-9 or np.max(np.abs(a)) > 0) and t < 2.0:
        a = brake_acceleration(qd, a, PANDA, DT)
        peak_dec = np.maximum(peak_dec, np.abs(a))
        qd = qd + DT * a
        As.append(a)
        t += DT
    assert np.max(np.abs(qd)) <= 1e-9, "arm must come to rest"
    # Time to rest: bounded by v/a_max plus the jerk ramp a_max/j_max.
    assert t <= np.max(PANDA.v_max / PANDA.a_max + PANDA.a_max / PANDA.j_max) + 0.06
    assert np.all(peak_dec <= PANDA.a_max + 1e-9)
    jerk = np.abs(np.diff(np.array(As), axis=0)) / DT
    assert np.all(jerk <= PANDA.j_max * (1 + 1e-9))


def test_modes_step_by_step_on_the_receivers_clock():
    cfg = SafetyConfig(state_timeout=0.05, planner_period=0.1, temperature_periods=3)
    h = InputHealth(cfg)
    assert h.mode(10.0) is Mode.WAITING  # no state yet
    h.state_stamp = 0.0
    assert h.mode(10.0) is Mode.WAITING, "a zero stamp is 'not yet received'"
    h.state_stamp = 10.0
    assert h.mode(10.01) is Mode.DEGRADED, "no temperatures yet: fallback weights"
    h.temperature_stamp = 10.0
    assert h.mode(10.01) is Mode.NORMAL
    assert h.mode(10.049) is Mode.NORMAL
    assert h.mode(10.051) is Mode.BRAKING, "state older than 50 ms: brake"
    h.state_stamp = 10.30
    assert h.mode(10.31) is Mode.DEGRADED, "temperatures older than 3 periods"
    h.temperature_stamp = 10.31
    assert h.mode(10.32) is Mode.NORMAL, "planner back: normal again"


def test_obstacles_stale_is_reported_not_dropped():
    h = InputHealth(SafetyConfig(obstacle_timeout=0.5), obstacle_stamp=1.0)
    assert not h.obstacles_stale(1.4)
    assert h.obstacles_stale(1.6)


def test_temperature_fallback_decays_to_rmpflow_and_recovers():
    cfg = SafetyConfig(planner_period=0.1, temperature_periods=3, decay_time=0.5)
    fb = TemperatureFallback(np.ones(4), cfg)
    b, degraded = fb.beta(0.0)
    assert degraded and np.allclose(b, 0.25), "no plan yet: RMPflow weights"
    plan = np.array([0.7, 0.1, 0.1, 0.1])
    fb.update(plan, stamp=1.0)
    b, degraded = fb.beta(1.2)
    assert not degraded and np.allclose(b, plan)
    b_early, _ = fb.beta(1.35)
    b_late, degraded = fb.beta(5.0)
    assert degraded
    assert np.isclose(b_early.sum(), 1) and np.isclose(b_late.sum(), 1)
    assert np.abs(b_early - plan).sum() < np.abs(b_late - plan).sum(), "decays over time"
    assert np.allclose(b_late, 0.25, atol=1e-3), "long lost planner: RMPflow weights"
    fb.update(plan, stamp=5.0)
    b, degraded = fb.beta(5.01)
    assert not degraded and np.allclose(b, plan), "recovers at once"


def test_fallback_rejects_bad_weights():
    with pytest.raises(ShapeError, match="fallback"):
        TemperatureFallback(np.array([1.0, -1.0]), SafetyConfig())
