"""Fail-safe rules step by step in synthetic time (hipbi_ros.core.safety)."""

import numpy as np
import pytest

from hipbi_ros.core.exceptions import LimitError, ShapeError, StampError
from hipbi_ros.core.safety import (
    CommandLimiter,
    InputHealth,
    Limits,
    Mode,
    SafetyConfig,
    StampGate,
    Supervisor,
    TemperatureFallback,
    check_measured_state,
    receiver_stamp,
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


# ------------------------------------------------------------------ issue 5: the full rule

PLANAR = Limits(q_min=np.full(2, -np.inf), q_max=np.full(2, np.inf), v_max=np.full(2, 10.0),
                a_max=np.full(2, 6.0), j_max=np.full(2, np.inf))


def test_unbounded_joints_and_no_jerk_limit_give_finite_commands():
    lim = CommandLimiter(PLANAR, margin=0.02)
    assert np.all(np.isinf(lim.lim.q_min)) and np.all(np.isinf(lim.lim.q_max)), "no NaN bounds"
    qs, qds, As = run_limited([np.full(2, 1e9)] * 50 + [np.full(2, np.nan)] * 50,
                              np.zeros(2), np.zeros(2), lim, dt=0.05)
    assert np.all(np.isfinite(As)) and np.all(np.abs(qds) <= 0.98 * 10.0 + 1e-9)
    a = brake_acceleration(np.zeros(2), np.zeros(2), lim.lim, 0.05)
    assert np.all(a == 0.0), "at rest with an infinite jerk limit: zero, not NaN"
    assert np.allclose(brake_acceleration(np.array([5.0, -5.0]), np.zeros(2), lim.lim, 0.05),
                       [-5.88, 5.88])


def test_velocity_in_the_margin_band_comes_back_within_the_jerk_limit():
    lim = CommandLimiter(PANDA, margin=0.05)
    q0 = 0.5 * (PANDA.q_min + PANDA.q_max)
    qd0 = 0.99 * PANDA.v_max  # measured above the shrunk limit, below the hard one
    _, qds, As = run_limited([np.full(7, 1e3)] * 400, q0, qd0, lim)
    jerk = np.abs(np.diff(As, axis=0)) / DT
    assert np.all(jerk <= PANDA.j_max * (1 + 1e-9)), "the margin band needs no jerk violation"
    assert np.all(np.abs(qds) <= PANDA.v_max + 1e-9)
    assert np.all(np.abs(qds[-1]) <= 0.95 * PANDA.v_max + 1e-9), "back inside the margin"


def test_limits_of_models():
    from hipbi_ros.core.models.point_mass import PointMass

    pm = Limits.of_model(PointMass(a_max=6.0, v_max=10.0))
    assert np.all(np.isinf(pm.j_max)) and np.all(np.isinf(pm.q_max))
    assert np.allclose(Limits.of_model(PointMass(), jerk=2.0).j_max, 2.0)
    with pytest.raises(ShapeError, match="jerk"):
        Limits.of_model(PointMass(), jerk=-1.0)


def test_panda_limits_are_the_official_ones():
    pytest.importorskip("pinocchio")
    from hipbi_ros.core.models import panda

    lim = Limits.of_model(panda.PandaModel())
    for got, want in ((lim.q_min, PANDA.q_min), (lim.q_max, PANDA.q_max),
                      (lim.v_max, PANDA.v_max), (lim.a_max, PANDA.a_max),
                      (lim.j_max, PANDA.j_max)):
        assert np.allclose(got, want)


def test_receiver_stamp_ages_late_messages_from_sending_and_future_ones_from_arrival():
    assert receiver_stamp(0, 100.0, 5.0) is None, "zero stamp: not received"
    assert receiver_stamp(99.0, 100.0, 5.0) == pytest.approx(4.0), "1 s late on arrival"
    assert receiver_stamp(100.3, 100.0, 5.0) == pytest.approx(5.0), "clock offset: arrival"


def test_stamp_gate_rejects_zero_future_and_reordered_stamps_and_survives_clock_reset():
    g = StampGate("/joint_states", tolerance=0.5)
    with pytest.raises(StampError, match="non-zero"):
        g.check(0.0, 10.0)
    g.check(10.0, 10.0)
    with pytest.raises(StampError, match="ahead"):
        g.check(11.0, 10.2)
    with pytest.raises(StampError, match="older"):
        g.check(9.9, 10.2)
    g.check(10.1, 10.2)
    g.check(0.5, 0.6)  # sim restarted (use_sim_time): the clock went back, the gate resets
    assert g.last == 0.5


def test_implausible_joint_states_are_rejected():
    check_measured_state("js", np.zeros(7) + 0.1 * PANDA.q_min, PANDA.v_max * 1.2, PANDA)
    with pytest.raises(LimitError, match=r"velocity\[2\]"):
        check_measured_state("js", np.zeros(7) - 0.5, np.array([0, 0, 9.0, 0, 0, 0, 0]), PANDA)
    with pytest.raises(LimitError, match=r"position\[3\]"):
        check_measured_state("js", np.array([0, 0, 0, 1.0, 0, 0, 0.0]), np.zeros(7), PANDA)


def test_stale_obstacles_are_held_at_their_last_predicted_positions():
    cfg = SafetyConfig(obstacle_timeout=0.5)
    assert cfg.prediction_age(0.1) == pytest.approx(0.1)
    assert cfg.prediction_age(7.0) == pytest.approx(0.5)
    assert cfg.prediction_age(-1.0) == 0.0


T0 = 10.0  # synthetic receiver time of the first message (0 would mean "never stamped")


def supervised_run(sup, ticks, dt, state_fresh_until, policy, t0=0.0, qd0=None):
    """Tick a Supervisor in synthetic time with Euler integration; joint states arrive every
    tick until ``state_fresh_until`` [s]. Returns times, modes, velocities, accelerations."""
    n = sup.limits.a_max.shape[0]
    q, qd = np.zeros(n), (np.zeros(n) if qd0 is None else qd0.copy())
    out = []
    for k in range(ticks):
        t = t0 + k * dt
        if t <= state_fresh_until:
            sup.state(t)
        d = sup.step(t, q, qd, dt, policy)
        qd = qd + dt * d.a
        q = q + dt * qd
        out.append((t, d.mode, qd.copy(), d.a.copy(), d.reason))
    return out


def test_supervisor_brakes_on_stale_state_within_limits_and_resumes_on_fresh_state():
    cfg = SafetyConfig(state_timeout=0.05, planner_period=0.1, margin=0.02)
    sup = Supervisor(PANDA, cfg, np.ones(3))
    sup.temperatures(np.array([0.6, 0.2, 0.2]), T0)
    push = lambda beta: np.full(7, 1e3)  # noqa: E731 - the policy pushes as hard as it can
    run = supervised_run(sup, 1500, DT, state_fresh_until=T0 + 0.4, policy=push, t0=T0)
    modes = [m for _, m, *_ in run]
    assert modes[0] is Mode.NORMAL
    t_stale = next(t for t, m, *_ in run if m is Mode.BRAKING)
    assert t_stale - T0 == pytest.approx(0.4 + 0.05, abs=2 * DT), "stale after 50 ms"
    braking = [(t, qd, a) for t, m, qd, a, _ in run if m is Mode.BRAKING]
    t_rest = next(t for t, qd, a in braking if np.max(np.abs(qd)) <= 1e-9)
    v0 = np.abs(run[int(0.45 / DT)][2])
    bound = np.max(v0 / (0.98 * PANDA.a_max) + 0.98 * PANDA.a_max / (0.98 * PANDA.j_max))
    assert t_rest - t_stale <= bound + 0.02, (t_rest - t_stale, bound)
    A = np.array([a for _, _, a in braking])
    assert np.all(np.abs(A) <= 0.98 * PANDA.a_max + 1e-9), "peak deceleration within limits"
    assert np.all(np.abs(np.diff(A, axis=0)) <= 0.98 * PANDA.j_max * DT * (1 + 1e-9))
    assert all(np.max(np.abs(qd)) <= 1e-9 for t, qd, _ in braking if t >= t_rest), "holds"
    # Fresh state again: NORMAL at once, the policy is used again.
    sup.state(T0 + 2.0)
    sup.temperatures(np.array([0.6, 0.2, 0.2]), T0 + 2.0)
    assert sup.step(T0 + 2.0, np.zeros(7), np.zeros(7), DT, push).mode is Mode.NORMAL
    assert sup.entered["braking"] == 1 and sup.entered["normal"] == 2


def test_supervisor_degrades_to_rmpflow_and_recovers_when_the_planner_returns():
    cfg = SafetyConfig(state_timeout=0.05, planner_period=0.1, temperature_periods=3,
                       decay_time=0.2)
    sup = Supervisor(PLANAR, cfg, np.ones(4))
    seen = []
    policy = lambda beta: seen.append(beta.copy()) or np.zeros(2)  # noqa: E731
    plan = np.array([0.7, 0.1, 0.1, 0.1])
    sup.state(T0)
    assert sup.step(T0, np.zeros(2), np.zeros(2), 0.01, policy).mode is Mode.DEGRADED
    assert np.allclose(seen[-1], 0.25), "no plan yet: RMPflow weights"
    sup.temperatures(plan, T0)
    for t, want in ((0.29, Mode.NORMAL), (0.31, Mode.DEGRADED), (2.0, Mode.DEGRADED)):
        sup.state(T0 + t)
        assert sup.step(T0 + t, np.zeros(2), np.zeros(2), 0.01, policy).mode is want, t
    assert np.allclose(seen[-1], 0.25, atol=1e-3), "long lost planner: RMPflow weights"
    sup.temperatures(plan, T0 + 2.0)
    sup.state(T0 + 2.01)
    assert sup.step(T0 + 2.01, np.zeros(2), np.zeros(2), 0.01, policy).mode is Mode.NORMAL
    assert np.allclose(seen[-1], plan), "recovers at once"


@pytest.mark.parametrize("policy, reason", [
    (lambda beta: np.array([np.nan, 1.0]), "non-finite"),
    (lambda beta: 1 / 0, "policy failed (ZeroDivisionError"),
])
def test_failing_or_nonfinite_policy_brakes_and_is_counted(policy, reason):
    sup = Supervisor(PLANAR, SafetyConfig(), np.ones(2))
    sup.state(T0)
    d = sup.step(T0, np.zeros(2), np.array([5.0, -5.0]), 0.05, policy)
    assert reason in d.reason and np.all(np.isfinite(d.a))
    assert np.allclose(d.a, [-5.88, 5.88]), "brakes"
    assert sum(sup.replaced.values()) == 1


def test_stop_request_brakes_to_rest():
    sup = Supervisor(PANDA, SafetyConfig(), np.ones(2))
    qd0 = 0.5 * PANDA.v_max
    sup.stop()
    run = supervised_run(sup, 600, DT, state_fresh_until=T0 + 10, policy=None, qd0=qd0, t0=T0)
    assert all(m is Mode.STOPPING for _, m, *_ in run)
    assert sup.at_rest(run[-1][2])
