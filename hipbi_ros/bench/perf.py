"""``hipbi-perf``: how fast HiPBI runs, beside its peers, written to ``DIR/perf.json``.

A benchmark script, not a test: every number is wall-clock time on this machine, under whatever
else it is doing (``machine.loadavg_1min`` is recorded at the start). Medians and p99 only.

Sections of ``perf.json`` (durations in the unit the key names):

- ``controller_tick_us``: one controller tick as the controller node runs it (world predicted to
  now, ``BlendedPolicy.action``, one ``integrate`` step of the reference), timed along a closed
  loop: the Panda with its eight experts and 5 moving spheres (PyBullet scene ``dynamic``,
  100 Hz, temperatures at the uniform prior mean), and the 2-D point mass in the maze with 20
  circles (RMPflow weights).
- ``planner_cycle_ms``: one ``HiPBIPlanner.command`` (warm-started, along the same closed-loop
  states): the Panda at look-ahead 25 with the benchmark's iCEM settings and with the target's
  population (128), and the maze at look-ahead 75 (``config/maze.yaml``). Each entry names its
  population, elites, iterations, substeps and samples scored.
- ``rollout_us_per_sample_step``: planner time per sample per look-ahead step (and per
  integration step when ``substeps`` > 1).
- ``ros``: the real controller and planner nodes as processes over DDS (maze scenario; the Panda
  nodes need ``config/panda_dynamic.yaml``), driven by a minimal bridge (a process of its own)
  that publishes ``/joint_states`` at 1 kHz; state-to-command latency (publish to the arrival
  of the command that answers it), the controller's achieved rate, period jitter, a
  histogram of its periods and the longest hold of delivery at the monitor
  (``arrival_gap_ms``), and each node's peak resident memory (``VmHWM``, i.e.
  ``ru_maxrss``). The controller runs on the first CPU and the planner on the second
  (``controller.cpus`` / ``planner.cpus``; ``--no-pin``: wherever the OS puts them).
- ``peers``: geometric fabrics and pytorch_mppi (:mod:`hipbi_ros.bench.peers`) run in the same
  invocation on the same states, and ``ratios`` against them.
- ``table1_minutes``: the full Table I run (read from ``runs/table1``, or a measured fraction,
  extrapolated; ``method`` says which).
- ``targets``: each target of issue 6 with the measured value and whether it holds;
  ``profiles``: cProfile top entries of the Panda tick and planner cycle, and
  ``panda_rollout_breakdown`` (:func:`rollout_breakdown`: each compiled stage of a rollout
  step timed alone, ns per state, with the rows counted). ``DIR/perf.md`` holds the same as
  tables for the README.

Usage: ``hipbi-perf --out runs/perf`` (about 5 minutes on 2 idle cores); ``--quick`` for a short
run at tiny sizes (the smoke test).
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import json
import multiprocessing
import os
import platform
import pstats
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PEERS_VENV_PYTHON = os.path.join(ROOT, "build", "peers-venv", "bin", "python")
SECTIONS = ("tick", "planner", "ros", "peers", "table1", "memory")
#: Issue 6 targets.
TICK_P99_US = 300.0
FABRICS_FACTOR = 2.0
LOOP_JITTER_P99_MS = 1.0
LATENCY_P50_MS, LATENCY_P99_MS = 1.0, 3.0
PLANNER_MEDIAN_MS = 50.0
TABLE1_MINUTES = 30.0
PLANNER_MB, CONTROLLER_MB = 400.0, 200.0


def stats(samples, scale: float, digits: int = 2) -> dict:
    """``{"median", "p99", "n"}`` of ``samples`` [s] times ``scale`` (1e6: us, 1e3: ms)."""
    a = np.asarray(samples, float) * scale
    return {"median": round(float(np.median(a)), digits),
            "p99": round(float(np.percentile(a, 99)), digits), "n": int(a.size)}


def not_measured(reason: str) -> str:
    return f"not measured: {reason}"


def profile_top(fn, calls: int, top: int = 15) -> list:
    """cProfile ``fn()`` ``calls`` times; the ``top`` entries by own time, per call of fn."""
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(calls):
        fn()
    pr.disable()
    st = pstats.Stats(pr).stats
    rows = sorted(st.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    out = []
    for (path, line, name), (_cc, nc, tt, ct, _callers) in rows:
        path = os.path.relpath(path, ROOT) if path.startswith(ROOT) else os.path.basename(path)
        out.append({"function": f"{path}:{line}({name})", "calls": round(nc / calls, 1),
                    "own_us": round(tt / calls * 1e6, 1), "cum_us": round(ct / calls * 1e6, 1)})
    return out


# ------------------------------------------------------------------------------ scenarios

def panda_setup():
    """The Panda policy, HiPBI configuration and cost; from config/panda_dynamic.yaml if it
    builds, else in code from :mod:`hipbi_ros.bench.panda` (the benchmark's own defaults)."""
    from hipbi_ros import scenario as scen

    path = os.path.join(scen.CONFIG_DIR, "panda_dynamic.yaml")
    if os.path.isfile(path):
        try:
            s = scen.build(scen.scenario_params("panda_dynamic"), lookahead=25)
            return s.policy, s.hipbi, s.cost, "config/panda_dynamic.yaml"
        except Exception as e:  # noqa: BLE001 - the file is being written; say so and go on
            why = f"config/panda_dynamic.yaml did not build ({type(e).__name__}: {e})"
    else:
        why = "config/panda_dynamic.yaml absent"
    from hipbi_ros.bench.panda import PandaEpisodeConfig, panda_experts
    from hipbi_ros.core.models.panda import PandaModel
    from hipbi_ros.core.policy import BlendedPolicy

    model = PandaModel()
    cfg = PandaEpisodeConfig()
    policy = BlendedPolicy(model, panda_experts(model))
    return policy, cfg.hipbi, cfg.cost, f"code: hipbi_ros.bench.panda defaults ({why})"


def panda_loop(policy, ticks: int, seed: int = 0) -> dict:
    """Closed-loop Panda ticks in the PyBullet scene (dynamic, 5 spheres).

    Returns the tick durations [s], and the states / contexts the ticks saw.
    """
    from sim_bridge.panda_scene import PandaScene

    model = policy.model
    E = policy.num_experts
    beta = np.full(E, 1.0 / E)
    rec = {k: [] for k in ("q", "qd", "goal", "sphere_centers", "sphere_vel")}
    ctxs, times = [], []
    with PandaScene(model=model) as scene:
        scene.reset(seed, "dynamic", 5)
        dt = scene.dt
        radii = scene.sphere_radii.copy()
        while len(times) < ticks:
            if scene.done:
                seed += 1
                scene.reset(seed, "dynamic", 5)
            q, qd = scene.state()
            ctx = scene.context()
            t0 = time.perf_counter()
            now = ctx.predict(0.5 * dt)  # the node predicts the world to the tick's time
            a = policy.action(q, qd, now, beta)
            model.integrate(q[None], qd[None], a, dt)
            times.append(time.perf_counter() - t0)
            scene.step(a[0])
            ctxs.append(ctx)
            rec["q"].append(q)
            rec["qd"].append(qd)
            rec["goal"].append(ctx.goal)
            rec["sphere_centers"].append(ctx.spheres.centers)
            rec["sphere_vel"].append(ctx.spheres.velocities)
            if ctx.spheres.radii.shape != radii.shape:
                radii = ctx.spheres.radii.copy()
    states = {k: np.array(v) for k, v in rec.items()}
    states["sphere_radii"] = radii
    return {"times": times, "states": states, "contexts": ctxs, "beta": beta}


def replay_ticks(policy, states: list, beta, dt: float) -> list:
    """The same ticks again, back to back on the recorded ``(q, qd, ctx)`` (no simulator
    between them: what a controller process does, and how the peers are timed)."""
    model = policy.model
    times = []
    for q, qd, ctx in states:
        q2, qd2 = np.atleast_2d(q), np.atleast_2d(qd)
        t0 = time.perf_counter()
        now = ctx.predict(0.5 * dt)
        a = policy.action(q2, qd2, now, beta)
        model.integrate(q2, qd2, a, dt)
        times.append(time.perf_counter() - t0)
    return times


def replay_node_ticks(policy, states: list, beta, dt: float) -> dict:
    """The Panda ticks as the controller node runs them in NORMAL mode (``Supervisor.step``
    with the fused tick of ``PandaFastPath.tick``: world predicted, action, command limiter,
    integration in one compiled call), back to back on the recorded states. Each recorded
    context is a new snapshot, so its arrays are packed on every tick (the node packs a
    snapshot once for the ticks until the next obstacle message)."""
    from hipbi_ros.core.safety import Limits, SafetyConfig, Supervisor

    model = policy.model
    path = policy.fast_path()
    beta = np.asarray(beta, float)
    sup = Supervisor(Limits.of_model(model), SafetyConfig(), beta)
    consts = sup.limiter.kernel_constants
    fused_ok = path is not None and hasattr(path, "tick") and consts is not None
    times, fused = [], 0
    for k, (q, qd, ctx) in enumerate(states):
        q2, qd2 = np.atleast_2d(q), np.atleast_2d(qd)
        now = 1.0 + k * dt
        sup.state(now)
        sup.temperatures(beta, now)
        t0 = time.perf_counter()

        def act(b, q2=q2, qd2=qd2, ctx=ctx):
            return policy.action(q2, qd2, ctx.predict(0.5 * dt), b)[0]

        def one_call(b, a_prev, q2=q2, qd2=qd2, ctx=ctx):
            return path.tick(q2, qd2, ctx, 0.5 * dt, b, policy.ridge, consts, a_prev, dt)

        d = sup.step(now, q2[0], qd2[0], dt, act, one_call if fused_ok else None)
        out = d.integrated if d.integrated is not None else model.integrate(q2, qd2,
                                                                            d.a[None], dt)
        sup.applied(out[2][0])
        times.append(time.perf_counter() - t0)
        fused += d.integrated is not None
    return {"times": times, "fused": fused}


def maze_setup(seed: int = 0, lookahead: Optional[int] = None):
    from hipbi_ros import scenario as scen

    params = scen.scenario_params("maze", {"seed": seed})
    return scen.build(params, lookahead=lookahead), scen.build_world(params)


def maze_loop(s, world, ticks: int, seed: int = 0) -> dict:
    """Closed-loop RMPflow ticks of the 2-D point mass in the maze (20 circles)."""
    policy, model = s.policy, s.policy.model
    w = np.asarray(s.rmpflow_weights, float)
    beta = w / w.sum()
    world.reset(seed)
    times, states = [], []
    while len(times) < ticks:
        if world.done:
            seed += 1
            world.reset(seed)
        q, qd, ctx = world.q, world.qd, world.context()
        t0 = time.perf_counter()
        now = ctx.predict(0.5)
        a = policy.action(q, qd, now, beta)
        model.integrate(q, qd, a, 1.0)
        times.append(time.perf_counter() - t0)
        states.append((q.copy(), qd.copy(), ctx))
        world.step(a[0])
    return {"times": times, "states": states, "circles": int(ctx.spheres.radii.shape[0])}


def planner_cycles(policy, cost, cfg, states: list, cycles: int, every: int) -> dict:
    """Time warm-started planning cycles from every ``every``-th of ``states``."""
    from hipbi_ros.core.planners.hipbi import HiPBIPlanner

    pl = HiPBIPlanner(policy, cost, cfg)
    pl.reset(cfg.seed)
    pick = [states[(i * every) % len(states)] for i in range(cycles + 1)]
    pl.command(*pick[0])  # first cycle: caches, imports
    times, evaluated = [], []
    for q, qd, ctx in pick[1:]:
        t0 = time.perf_counter()
        plan = pl.command(q, qd, ctx)
        times.append(time.perf_counter() - t0)
        evaluated.append(plan.evaluated)
    ms = stats(times, 1e3, 3)
    n_eval = float(np.mean(evaluated))
    per_step = ms["median"] * 1e3 / (n_eval * cfg.horizon)
    return {
        **ms,
        "population": cfg.icem.population, "elites": cfg.icem.elites,
        "iterations": cfg.icem.iterations, "population_decay": cfg.icem.population_decay,
        "horizon": cfg.horizon, "dt": cfg.dt, "substeps": cfg.substeps,
        "experts": policy.num_experts, "samples_per_cycle": n_eval,
        "us_per_sample_step": round(per_step, 3),
        "us_per_sample_integration_step": round(per_step / cfg.substeps, 3),
        "_planner": pl, "_pick": pick,
    }


def rollout_breakdown(policy, ctx, horizon: int, states: int = 64, block: int = 16,
                      reps: int = 200, seed: int = 0) -> dict:
    """Where a Panda rollout step's time goes: each compiled stage timed alone [ns per state].

    The states are ``states`` of those the planner's last rollout visited (the fast path
    keeps its buffers), drawn with ``seed``, in batches of ``block`` as the rollout runs
    them (its work arrays stay in cache), against the world of ``ctx``: kinematics, each
    expert's pull-back (the others masked out of the table; "frame": zeroing and the
    table loop with no expert), the blend and solve. Also the rows each distance expert
    counted per state (clearance below its ``r_w``), since a row's cost is what the
    pull-backs spend. None when the policy has no Panda fast path or no rollout ran.
    """
    from hipbi_ros.core.fast.blend import blend_solve_ws
    from hipbi_ros.core.fast.experts import EXP_WS, body_scratch, pullbacks_ws
    from hipbi_ros.core.fast.kinematics import KIN_WS, kinematics_ws
    from hipbi_ros.core.fast.layout import SELF_COLLISION, SPHERES
    from hipbi_ros.core.fast.panda import PandaFastPath, context_arrays

    path = policy.fast_path()
    arrs = context_arrays(ctx) if isinstance(path, PandaFastPath) else None
    keys = [k for k in getattr(path, "_buffers", {}) if k[0] != "tick" and k[1] == horizon]
    if arrs is None or not keys:
        return None
    buf = path._buffers[max(keys)]
    qs, qds = buf.qs.reshape(-1, 7), buf.qds.reshape(-1, 7)
    pick = np.random.default_rng(seed).choice(qs.shape[0], min(states, qs.shape[0]),
                                              replace=False)
    c, t = path.consts, path.table
    E, P, K = t.kinds.shape[0], path.num_points, min(block, pick.size)
    batches = [(np.ascontiguousarray(qs[pick[i:i + K]]), np.ascontiguousarray(qds[pick[i:i + K]]))
               for i in range(0, pick.size - K + 1, K)]
    pts, pv, jac, acc = (np.empty((K, P, 3)), np.empty((K, P, 3)), np.empty((K, P, 3, 7)),
                         np.empty((K, P, 3)))
    A, b = np.empty((K, E, 7, 7)), np.empty((K, E, 7))
    kws, ews = np.empty(KIN_WS), np.empty(EXP_WS)
    bws = body_scratch(c.anchor.shape[0], arrs[3].shape[0], arrs[6].shape[0])

    def kin(q, qd):
        kinematics_ws(q, qd, c.w_a, c.w_b, c.w_c, c.w_t, c.axis, c.parents, c.support,
                      c.point_joint, c.point_offset, pts, pv, jac, acc, kws)

    def pull(kinds, q, qd):
        pullbacks_ws(kinds, t.fpar, t.vpar, t.span, t.idx, pts, pv, jac, acc, q, qd, c.radii,
                     *arrs, c.point_joint, c.anchor, c.reach, A, b, ews, bws)

    beta = np.full((K, E), 1.0 / E)
    a_max = np.asarray(policy.model.a_max, float)
    out_a, ld, st = np.empty((K, 7)), np.zeros(K), np.zeros(K, dtype=np.int64)
    A_sum, b_sum, sws, perm = (np.empty((K, 7, 7)), np.empty((K, 7)), np.empty(56),
                               np.empty(7, dtype=np.int64))

    none = np.full_like(t.kinds, -1)
    stages = {"kinematics": kin, "pullbacks_frame": lambda q, qd: pull(none, q, qd)}
    for e, name in enumerate(policy.names):
        one = none.copy()
        one[e] = t.kinds[e]
        stages[name] = lambda q, qd, k=one: pull(k, q, qd)

    def blend(q, qd):
        blend_solve_ws(A, b, beta, float(policy.ridge), a_max, False, out_a, ld, st, A_sum,
                       b_sum, sws, perm)

    # Rounds over every stage in turn, so that a drift of the machine's speed reaches them
    # all alike; per stage the median over rounds. An expert's own time is its pull-back's
    # minus the frame's, in the same round.
    rounds = max(3, reps // 20)
    per = max(1, reps // rounds)
    laps = {name: [] for name in [*stages, "blend_solve"]}
    for _ in range(rounds):
        lap = dict.fromkeys(laps, 0.0)
        for q, qd in batches:
            kin(q, qd)
            for name, stage in stages.items():
                stage(q, qd)  # warm
                t0 = time.perf_counter()
                for _ in range(per):
                    stage(q, qd)
                lap[name] += time.perf_counter() - t0
            pull(t.kinds, q, qd)  # every expert's A and b, then the blend alone
            blend(q, qd)
            t0 = time.perf_counter()
            for _ in range(per):
                blend(q, qd)
            lap["blend_solve"] += time.perf_counter() - t0
        for name in laps:
            own = lap[name] - (lap["pullbacks_frame"] if name in policy.names else 0.0)
            laps[name].append(1e9 * own / (per * K * len(batches)))
    ns = {name: max(0.0, float(np.median(v))) for name, v in laps.items()}
    # Rows counted per state (the kernels' test: clearance below r_w), of the candidates
    # (points x spheres, pairs).
    rows, cand = {}, {}
    for q, qd in batches:
        kin(q, qd)
        for e, name in enumerate(policy.names):
            sel = t.idx[t.span[e, 0]:t.span[e, 1]]
            r_w = t.fpar[e, 1]
            if t.kinds[e] == SPHERES and arrs[3].size:
                d = (np.linalg.norm(pts[:, sel, None, :] - arrs[2][None, None], axis=-1)
                     - arrs[3][None, None] - c.radii[sel][None, :, None])
                cand[name] = int(sel.size * arrs[3].size)
            elif t.kinds[e] == SELF_COLLISION:
                pa, pb = sel[0::2], sel[1::2]
                d = (np.linalg.norm(pts[:, pa] - pts[:, pb], axis=-1) - c.radii[pa]
                     - c.radii[pb])
                cand[name] = int(pa.size)
            else:
                continue
            rows.setdefault(name, []).append(float((d < r_w).sum()) / K)
    return {"ns_per_state": {k: round(v, 1) for k, v in ns.items()},
            "sum_ns_per_state": round(sum(ns.values()), 1),
            "rows_per_state": {k: round(float(np.mean(v)), 1) for k, v in rows.items()},
            "candidate_rows": cand,
            "states": int(K * len(batches)), "block": int(K), "reps": int(reps),
            "source": "states of the planner's last rollout, world of its last cycle"}


# ------------------------------------------------------------------------------------ ROS

#: Edges of :func:`period_histogram`, in periods of the target rate.
PERIOD_BINS = (0.0, 0.25, 0.75, 1.25, 1.75, 2.5, 5.0, np.inf)


def period_histogram(periods) -> dict:
    """Counts of tick periods (in periods of the target rate) between :data:`PERIOD_BINS`,
    and the ticks missing against one per period over the span (sum of ``round(p) - 1``
    over the periods of at least 1.5)."""
    periods = np.asarray(periods, dtype=float)
    counts, _ = np.histogram(periods, bins=PERIOD_BINS)
    names = [f"{lo:g}-{hi:g}" for lo, hi in zip(PERIOD_BINS[:-1], PERIOD_BINS[1:])]
    long = periods[periods >= 1.5]
    return {**{n: int(c) for n, c in zip(names, counts)},
            "missing_ticks": int(np.sum(np.round(long) - 1))}


def _vm_hwm_mb(pid: int) -> Optional[float]:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024.0, 1)
    except OSError:
        return None
    return None


def _cpu_seconds(pid: int) -> Optional[float]:
    """User + system CPU time [s] of process ``pid`` so far (all its threads)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: How far [s] the harness's state stream may fall behind its 1 kHz schedule and still
#: publish the states it owes (at once, one after the other), as a robot's driver would
#: deliver the states its hardware sampled while the publishing process was descheduled.
#: Further behind, it restarts the schedule (those states are lost).
STREAM_CATCH_UP = 0.02


def _state_stream(env, rate, names, q_base, qd_const, spacing, tags, ctx_ros, sent, sent_wall,
                  seq, stop):
    """The measurement's joint-state stream (a child process of :func:`ros_measure`): states
    at ``rate`` with the tag ``q_0 = base + spacing * (k % tags)``, the goal and obstacles at
    50 Hz; ``sent[k]`` is state k's publish time (perf_counter_ns), ``sent_wall[k]`` the same
    on the system clock (time_ns, the clock of DDS's receive timestamps), ``seq`` the last
    k."""
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                          "RMW_FASTRTPS_PUBLICATION_MODE")})
    import rclpy
    from sensor_msgs.msg import JointState, PointCloud2

    from hipbi_ros.nodes import conversions as conv
    from hipbi_ros.nodes import qos, topics

    rclpy.init()
    node = rclpy.create_node("hipbi_perf_bridge")
    state_pub = node.create_publisher(JointState, topics.JOINT_STATES, qos.STREAM_PUB)
    goal_pub = node.create_publisher(PointCloud2, topics.GOAL, qos.WORLD_PUB)
    sph_pub = node.create_publisher(PointCloud2, topics.SPHERES, qos.WORLD_PUB)
    box_pub = node.create_publisher(PointCloud2, topics.BOXES, qos.WORLD_PUB)
    period = 1.0 / rate
    deadline = time.monotonic()
    k = 0
    try:
        while not stop.is_set() and k < len(sent):
            now = node.get_clock().now().nanoseconds
            q = q_base.copy()
            q[0] += spacing * (k % tags)
            msg = conv.joint_state_msg(names, q, qd_const, now)
            sent[k] = time.perf_counter_ns()
            sent_wall[k] = time.time_ns()
            state_pub.publish(msg)
            seq.value = k
            if k % int(rate / 50) == 0:
                goal_pub.publish(conv.cloud_msg(conv.GOAL_FIELDS, conv.goal_rows(ctx_ros), now))
                sph_pub.publish(conv.cloud_msg(conv.SPHERE_FIELDS, conv.sphere_rows(ctx_ros), now))
                box_pub.publish(conv.cloud_msg(conv.BOX_FIELDS, conv.box_rows(ctx_ros), now))
            k += 1
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -STREAM_CATCH_UP:
                deadline = time.monotonic()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def default_pinning() -> Optional[dict]:
    """The deployment the targets describe ("the planner ... with the controller running on
    the other core"): the controller on the first CPU this process may use, the planner on
    the second; None with fewer than two."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(cpus) < 2:
        return None
    return {"controller": str(cpus[0]), "planner": str(cpus[1])}


def ros_measure(duration: float, domain_id: int, log_dir: str, scenario: str = "maze",
                world_ctx=None, rate: float = 1000.0, with_planner: bool = True,
                controller_args: Sequence[str] = (), cpus: Optional[dict] = None,
                settle: float = 5.0) -> dict:
    """Real controller (+ planner) node processes around a minimal 1 kHz bridge (its own
    process, :func:`_state_stream`) and a monitor node in this process.

    The bridge publishes ``/joint_states`` at ``rate`` whose first joint carries a tag,
    ``q_0 = base + spacing * (seq % tags)``, with a small constant velocity, and the goal and
    obstacles at 50 Hz. One controller tick moves the first joint by 0.05 ``spacing`` (planar:
    the nodes run with ``sim.rate:=1``, so a tick integrates 1e-3 world steps; Panda: 1e-3 s at
    0.05 rad/s), so the commanded position (``position`` command mode) keeps the tag of the
    state it answers. Latency = arrival of the first ``/hipbi/command`` carrying a new tag -
    publish time of the state with that tag, on one clock.

    Args:
        scenario: ``maze`` (the point mass, 20 circles) or a Panda scenario with a config file.
        world_ctx: the world to publish (model units); planar: the maze world's own.
        cpus: ``{"controller": "0", "planner": "1"}``: the nodes' ``*.cpus`` parameters
            (see :func:`default_pinning`); None: the OS places them.
        settle: seconds from the first command to the start of the recording.
    """
    from hipbi_ros import scenario as scen
    from hipbi_ros.demo import _child_setup, _stop, ros_env

    env = ros_env(domain_id)
    for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "RMW_FASTRTPS_PUBLICATION_MODE"):
        os.environ[k] = env[k]
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory
    from diagnostic_msgs.msg import DiagnosticArray

    from hipbi_ros.nodes import conversions as conv
    from hipbi_ros.nodes import qos, topics

    planar = scenario in ("box", "maze")
    built = scen.build(scen.scenario_params(scenario))
    names = list(built.policy.model.joint_names)
    if planar:
        world = scen.build_world(scen.scenario_params(scenario))
        world.reset(0)
        world_ctx = world.context()
        q_base, qd_const = world.q[0].copy(), np.array([0.5, 0.25])
        spacing, tags, extra_common = 0.01, 1000, ["-p", "sim.rate:=1.0"]
    else:
        from hipbi_ros.core.models.panda import Q_HOME

        q_base, qd_const = Q_HOME.copy(), np.zeros(7)
        q_base[0] -= 0.25
        qd_const[0] = 0.05
        spacing, tags, extra_common = 1e-3, 500, []
    ctx_ros = conv.context_to_ros(world_ctx, 1.0)
    params_file = scen.config_path(scenario)
    common = ["--ros-args", "--params-file", params_file, "-p", f"scenario:={scenario}",
              "-p", "diagnostics.period:=1.0", *extra_common]
    specs = {"controller": ("hipbi_ros.nodes.controller",
                            ["-p", f"controller.rate:={rate}",
                             "-p", "controller.command_mode:=position",
                             *controller_args], 0)}
    if with_planner:
        specs["planner"] = ("hipbi_ros.nodes.planner", ["-p", "planner.rate:=10.0"], 5)
    for name, spec in (cpus or {}).items():
        if name in specs:
            specs[name][1].extend(["-p", f"{name}.cpus:={spec}"])
    os.makedirs(log_dir, exist_ok=True)
    procs, logs = {}, []
    for name, (module, extra, nice) in specs.items():
        log = open(os.path.join(log_dir, f"{scenario}_{name}.log"), "w")
        logs.append(log)
        procs[name] = subprocess.Popen(
            [sys.executable, "-m", module, *common, *extra], env=env, stdout=log,
            stderr=subprocess.STDOUT, cwd=ROOT,
            preexec_fn=_child_setup(nice))  # nice level; SIGTERM if this process dies
    rclpy.init()
    node = Node("hipbi_perf_monitor")
    commands, references, diags = [], [], {}
    recording = threading.Event()

    def command_callback(data, info):
        if recording.is_set():
            commands.append((time.perf_counter_ns(), info["received_timestamp"], data))

    def reference_callback(data):
        references.append((time.perf_counter_ns(), data))

    def diagnostics_callback(msg):
        for st in msg.status:
            diags[st.name] = {kv.key: kv.value for kv in st.values}

    # The command and reference streams are taken by a thread of their own (InputNode's
    # wait set, which hands a callback the message info): a command's arrival is its DDS
    # receive timestamp, taken by the middleware when the sample arrives, so the monitor's
    # own Python scheduling stays out of the latency (the callback's time is kept beside).
    from hipbi_ros.nodes.lifecycle import InputNode

    # Their queues hold 10 s of the stream, so that a pause of this (large) process loses
    # no sample: the DDS receive thread keeps taking and stamping them meanwhile.
    from rclpy.qos import QoSProfile

    deep = QoSProfile(depth=10000, reliability=qos.STREAM_SUB.reliability,
                      durability=qos.STREAM_SUB.durability, history=qos.STREAM_SUB.history)
    monitor_input = InputNode(node, "waitset")
    monitor_input.subscribe(Float64MultiArray, "/hipbi/command", command_callback, deep,
                            raw=True)
    monitor_input.subscribe(JointTrajectory, topics.REFERENCE, reference_callback, deep,
                            raw=True)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diagnostics_callback, 10)
    # The state stream comes from a process of its own (as a robot driver would), so that
    # the monitor's callbacks do not delay it; it records each state's publish time on the
    # monotonic clock this process reads too (perf_counter_ns).
    n_sent = int(rate * (duration + 120)) + 10
    mp = multiprocessing.get_context("spawn")
    sent_shared = mp.RawArray("q", n_sent)
    sent_wall_shared = mp.RawArray("q", n_sent)
    seq_shared = mp.RawValue("q", 0)
    stop = mp.Event()
    pub_proc = mp.Process(target=_state_stream, daemon=True, args=(
        env, rate, names, q_base, qd_const, spacing, tags, ctx_ros, sent_shared,
        sent_wall_shared, seq_shared, stop))
    sent = np.frombuffer(sent_shared, dtype=np.int64)
    sent_wall = np.frombuffer(sent_wall_shared, dtype=np.int64)

    # The measuring side dispatches from C++ too, so that its own queueing stays out of the
    # latency it measures (the controller runs with its default executor).
    from hipbi_ros.nodes.lifecycle import make_executor

    executor = make_executor("events")
    executor.add_node(node)
    monitor_input.start()
    pub_proc.start()
    out: dict = {"scenario": scenario, "rate_hz_target": rate,
                 "nodes": sorted(procs), "duration_s": duration, "settle_s": settle,
                 "cpus": {n: c for n, c in (cpus or {}).items() if n in procs} or "any"}
    mem = {}
    try:
        t_wait = time.monotonic()
        while not references and time.monotonic() - t_wait < 60.0:
            executor.spin_once(timeout_sec=0.05)
            if any(p.poll() is not None for p in procs.values()):
                break
        if not references:
            codes = {n: p.poll() for n, p in procs.items()}
            raise RuntimeError(f"no controller command within 60 s (exit codes {codes}; logs "
                               f"in {log_dir})")
        out["discovery_s"] = round(time.monotonic() - t_wait, 2)
        t_settle = time.monotonic()
        # Let the planner's first cycles land, and DDS's start-up pass: in 5 of 34 runs with
        # a 2 s settle, delivery to the monitor held for 333 ms once, 2.8-3.1 s after the
        # controller started (README "Speed"); never with 5 s (6 runs).
        while time.monotonic() - t_settle < settle:
            executor.spin_once(timeout_sec=0.05)
        # No garbage collection pause while recording (this process holds the tick
        # section's states, and the message lists grow).
        gc.freeze()
        gc.disable()
        cpu0 = {name: _cpu_seconds(p.pid) for name, p in procs.items()}
        references.clear()
        first_seq = seq_shared.value
        recording.set()
        t0_ns = time.perf_counter_ns()  # the clock the reference arrivals are stamped on
        while time.perf_counter_ns() - t0_ns < duration * 1e9:
            executor.spin_once(timeout_sec=0.05)
        recording.clear()
        t1_ns = time.perf_counter_ns()
        n_refs = len(references)  # the loop's numbers end here (not in the teardown)
        last_seq = seq_shared.value
        t_rec = (t1_ns - t0_ns) / 1e9
        cpu = {}
        for name, p in procs.items():
            mem[name] = _vm_hwm_mb(p.pid)
            c1 = _cpu_seconds(p.pid)
            if c1 is not None and cpu0.get(name) is not None:
                cpu[name] = c1 - cpu0[name]
    finally:
        gc.enable()
        gc.unfreeze()
        stop.set()
        pub_proc.join(5.0)
        if pub_proc.is_alive():
            pub_proc.kill()
        codes = _stop(procs)
        for log in logs:
            log.close()
        monitor_input.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    out["exit_codes"] = codes
    out["peak_rss_mb"] = mem
    # Latency: the first command carrying each new tag answers the state with that tag.
    lat, lat_cb, prev_tag, answered = [], [], None, 0
    for t_cb, t_arr, data in commands:
        x = deserialize_message(data, Float64MultiArray).data[0]
        tag = int(np.floor((x - q_base[0]) / spacing + 0.2)) % tags
        if tag == prev_tag:
            continue
        prev_tag = tag
        last = int(np.searchsorted(sent_wall[: last_seq + 1], t_arr, side="right")) - 1
        if last < 0:
            continue
        seq = last - ((last - tag) % tags)
        if seq < first_seq:
            continue
        lat.append((t_arr - sent_wall[seq]) / 1e9)
        lat_cb.append((t_cb - sent[seq]) / 1e9)
        answered += 1
    published = max(1, last_seq - first_seq)
    out["state_to_command_ms"] = (dict(stats(lat, 1e3, 3),
                                       arrival="DDS receive timestamp of the command")
                                  if lat else not_measured("no command"))
    out["state_to_callback_ms"] = stats(lat_cb, 1e3, 3) if lat_cb else not_measured(
        "no command")  # arrival = when the monitor's Python callback ran
    out["states_published"] = int(published)
    out["states_answered"] = int(answered)
    # Each node's CPU while recording (all its threads; /proc, in clock ticks of 10 ms), as
    # a share of one CPU and, for the controller, per joint state published.
    out["cpu_share"] = {n: round(c / t_rec, 3) for n, c in cpu.items()}
    if "controller" in cpu:
        out["controller_cpu_ms_per_state"] = round(1e3 * cpu["controller"] / published, 4)
    # Controller loop: the reference's stamp is the tick time on the controller's clock.
    # Only the references that arrived inside the recording window (the waitset thread may
    # hand over one stamped just before it opened, and the last spin overruns `duration`).
    window = [(t, d) for t, d in references[:n_refs] if t0_ns <= t <= t1_ns]
    out["recorded_s"] = round(t_rec, 3)
    stamps = np.array([conv.stamp_ns(deserialize_message(d, JointTrajectory).header.stamp)
                       for _, d in window], dtype=np.int64)
    arrivals = np.array([t for t, _ in window], dtype=np.int64)
    if stamps.size > 10:
        per = np.diff(stamps) / 1e6
        arr = np.diff(arrivals) / 1e6
        span = (stamps[-1] - stamps[0]) / 1e9
        out["controller_loop"] = {
            "rate_hz": round((stamps.size - 1) / span, 2),
            "period_ms": {"median": round(float(np.median(per)), 4),
                          "p99": round(float(np.percentile(per, 99)), 4)},
            "jitter_ms": {"median": round(float(np.median(np.abs(per - 1e3 / rate))), 4),
                          "p99": round(float(np.percentile(np.abs(per - 1e3 / rate), 99)), 4),
                          "max": round(float(np.max(np.abs(per - 1e3 / rate))), 3)},
            "arrival_jitter_ms": {
                "p99": round(float(np.percentile(np.abs(arr - 1e3 / rate), 99)), 4)},
            # The longest wait between two references at the monitor (a hold of delivery,
            # where the tick stamps have none) and when it began, counted from the opening
            # of the recording window (so at most recorded_s).
            "arrival_gap_ms": {"max": round(float(np.max(arr)), 3),
                               "at_s": round(float((arrivals[int(np.argmax(arr))]
                                                    - t0_ns) / 1e9), 3)},
            "ticks": int(stamps.size),
            # How the periods spread, in periods of the target rate: where the ticks go.
            "periods_histogram": period_histogram(per * rate / 1e3),
        }
    else:
        out["controller_loop"] = not_measured("fewer than 10 controller ticks received")
    diag = diags.get("hipbi_ros: controller")
    if diag:
        out["controller_diagnostics"] = {k: diag.get(k) for k in (
            "rate_hz", "overruns", "compute_ms_mean", "compute_ms_max",
            "state_to_command_ms_mean", "state_to_command_ms_p99", "ticks", "ticks_fused")}
    pdiag = diags.get("hipbi_ros: planner")
    if pdiag:
        out["planner_diagnostics"] = {k: pdiag.get(k) for k in (
            "rate_hz", "cycles", "compute_ms_mean", "compute_ms_max")}
    return out


# --------------------------------------------------------------------------------- memory

def _panda_process_memory(population: int, cycles: int, ticks: int) -> dict:
    """Peak RSS of a process doing the Panda controller's or planner's work (no ROS node for
    the Panda exists yet): imports rclpy like a node, builds the policy, runs the work."""
    import rclpy  # noqa: F401 - a node's import footprint

    policy, hcfg, cost, _ = panda_setup()
    loop = panda_loop(policy, ticks)
    res = {"controller_like_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                                       / 1024.0, 1)}
    cfg = replace(hcfg, icem=replace(hcfg.icem, population=population))
    states = [(s[0], s[1], c) for s, c in zip(zip(loop["states"]["q"], loop["states"]["qd"]),
                                              loop["contexts"])]
    planner_cycles(policy, cost, cfg, states, cycles, 10)
    res["planner_like_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                                   / 1024.0, 1)
    return res


def panda_memory(population: int, cycles: int, ticks: int) -> dict:
    """Run :func:`_panda_process_memory` in a fresh process (its own ru_maxrss)."""
    code = ("import json,sys; from hipbi_ros.bench.perf import _panda_process_memory as f; "
            f"print(json.dumps(f({population}, {cycles}, {ticks})))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (ROOT, os.environ.get("PYTHONPATH", "")) if p))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=900)
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1:] or [f"exit {r.returncode}"]}
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["note"] = ("one process each step: rclpy imported, Panda policy built, closed-loop "
                   f"ticks, then {cycles} planner cycles at population {population}; "
                   "controller_like = peak before planning, planner_like = peak after")
    return out


# ---------------------------------------------------------------------------------- peers

def peers_python(explicit: Optional[str]) -> Optional[str]:
    """Interpreter that has the peers: --peers-python, $HIPBI_PEERS_PYTHON, build/peers-venv,
    else this one if it imports them; None when none has them."""
    for cand in (explicit, os.environ.get("HIPBI_PEERS_PYTHON"), PEERS_VENV_PYTHON):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    from hipbi_ros.bench import peers

    have = peers.available()
    return sys.executable if any(have.values()) else None


def run_peers(states: dict, mppi_sizes: list, python: Optional[str], commands: int,
              tmp: str) -> dict:
    """The peers in a subprocess of ``python`` on the Panda tick's states."""
    from hipbi_ros.core.models.panda import default_urdf_path

    if python is None:
        from hipbi_ros.bench.peers import INSTALL_HINT

        return {"skipped": f"fabrics and pytorch_mppi are not installed; {INSTALL_HINT}"}
    path = os.path.join(tmp, "panda_states.npz")
    np.savez(path, **states)
    out = os.path.join(tmp, "peers.json")
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="2")
    cmd = [python, "-m", "hipbi_ros.bench.peers", "--states", path, "--urdf",
           default_urdf_path(), "--out", out, "--commands", str(commands),
           "--mppi", ",".join(f"{k}x{h}" for k, h in mppi_sizes)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=1800)
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
        return {"skipped": f"peers run failed (exit {r.returncode}): {' | '.join(tail)}",
                "python": python}
    with open(out) as f:
        res = json.load(f)
    res["python_executable"] = python
    return res


# --------------------------------------------------------------------------------- table1

def table1_fraction(episodes: int, jobs: int) -> dict:
    """Table I on ``episodes`` per cell (box, maze; all 26 cells) with this code, timed and
    extrapolated to 100 episodes per cell."""
    from hipbi_ros.bench.cli import cells_from_args, parser as bench_parser, run_cells

    a = bench_parser().parse_args(["--env", "box,maze", "--episodes", str(episodes),
                                   "--jobs", str(jobs)])
    cells = cells_from_args(a)
    t0 = time.perf_counter()
    run_cells(cells, episodes, 0, jobs, progress=False)
    el = time.perf_counter() - t0
    return {"minutes": round(el * 100.0 / episodes / 60.0, 1), "cells": len(cells),
            "method": f"extrapolated: {episodes} episodes per cell (seeds 0..{episodes - 1}) "
                      f"measured ({el:.1f} s on {jobs} jobs) x {100 / episodes:g}"}


def table1_minutes(path: str, fraction_episodes: int, jobs: int) -> dict:
    """Full Table I wall time: from ``path/results.json`` (+ the run's log), else measured on
    ``fraction_episodes`` episodes per cell and extrapolated to 100; else not measured. With
    both, ``this_code`` holds the extrapolation (the full run may predate the code)."""
    res = os.path.join(path, "results.json")
    if os.path.isfile(res):
        with open(res) as f:
            rows = json.load(f)
        wall = float(sum(r.get("wall_s", 0.0) for r in rows))
        out = {"cells": len(rows), "episodes": int(sum(r.get("episodes", 0) for r in rows)),
               "episode_wall_s_sum": round(wall, 1), "source": res}
        log = path.rstrip("/") + ".log"
        elapsed = None
        if os.path.isfile(log):
            with open(log, errors="replace") as f:
                m = re.findall(r"(\d+) cells x (\d+) episodes in ([\d.]+) s", f.read())
            if m:
                elapsed = float(m[-1][2])
        if elapsed is not None:
            out.update(minutes=round(elapsed / 60.0, 1),
                       method=f"measured: elapsed time of the full run ({log})")
        else:
            out.update(minutes=round(wall / max(jobs, 1) / 60.0, 1),
                       method=f"sum of the per-episode wall_s / {jobs} jobs (no elapsed line "
                              f"in {log})")
        out["run_finished_utc"] = time.strftime("%Y-%m-%d %H:%M:%S",
                                                time.gmtime(os.path.getmtime(res)))
        if fraction_episodes > 0:
            out["this_code"] = table1_fraction(fraction_episodes, jobs)
        return out
    if fraction_episodes <= 0:
        return {"minutes": not_measured(f"{res} absent; pass --table1-episodes N to measure "
                                        "N episodes per cell and extrapolate")}
    return table1_fraction(fraction_episodes, jobs)


# ----------------------------------------------------------------------------------- main

def machine_info() -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=ROOT).stdout.strip()
    except OSError:
        commit = ""
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "platform": platform.platform(), "git_commit": commit,
            "loadavg_1min_at_start": round(os.getloadavg()[0], 2),
            "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hipbi-perf", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (perf.json, logs)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: a smoke run, not numbers")
    p.add_argument("--skip", default="", help=f"comma-separated sections to skip: {SECTIONS}")
    p.add_argument("--ticks", type=int, default=3000, help="controller ticks per scene")
    p.add_argument("--cycles", type=int, default=20, help="planning cycles per setting")
    p.add_argument("--population", type=int, default=128, help="Panda target population")
    p.add_argument("--ros-duration", type=float, default=20.0, help="ROS measurement [s]")
    p.add_argument("--domain-id", type=int, default=93, help="ROS_DOMAIN_ID of the ROS run")
    p.add_argument("--settle", type=float, default=5.0,
                   help="ROS runs: seconds from the first command to the recording's start")
    p.add_argument("--no-pin", action="store_true",
                   help="ROS runs: leave the controller and the planner to the OS scheduler "
                        "(default: controller on the first CPU, planner on the second)")
    p.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE",
                   help="extra parameter of the ROS run's controller nodes (repeatable), "
                        "e.g. controller.executor:=single for an A/B")
    p.add_argument("--peers-python", default=None, help="interpreter that has the peers")
    p.add_argument("--table1", default=os.path.join(ROOT, "runs", "table1"),
                   help="folder of the Table I run (results.json)")
    p.add_argument("--table1-episodes", type=int, default=0,
                   help="also measure N episodes per cell with this code and extrapolate")
    p.add_argument("--jobs", type=int, default=2, help="processes of the Table I run")
    return p


def _ratio(a, b) -> Optional[float]:
    try:
        return round(float(a) / float(b), 3)
    except (TypeError, ValueError, ZeroDivisionError):
        return None


def run(a) -> dict:
    skip = {s.strip() for s in a.skip.split(",") if s.strip()}
    unknown = skip - set(SECTIONS)
    if unknown:
        raise SystemExit(f"hipbi-perf: --skip: unknown section(s) {sorted(unknown)}; "
                         f"expected {SECTIONS}")
    if a.quick:
        a.ticks, a.cycles, a.ros_duration = min(a.ticks, 60), min(a.cycles, 2), 3.0
        a.settle = min(a.settle, 2.0)
    os.makedirs(a.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="perf-", dir=a.out)
    res: dict = {"command": " ".join(["hipbi-perf", *sys.argv[1:]]), "machine": machine_info(),
                 "quick": bool(a.quick)}
    profiles: dict = {}
    t_start = time.perf_counter()

    # -- controller tick ----------------------------------------------------------------------
    policy, hcfg, cost, source = panda_setup()
    loop = panda_loop(policy, a.ticks)
    s_maze, world = maze_setup()
    mloop = maze_loop(s_maze, world, a.ticks)
    warm = min(100, a.ticks // 5)
    ctx_states = [(q, qd, c) for q, qd, c in zip(loop["states"]["q"], loop["states"]["qd"],
                                                 loop["contexts"])]
    rep = replay_ticks(policy, ctx_states[warm:], loop["beta"], 0.01)
    node_rep = replay_node_ticks(policy, ctx_states[warm:], loop["beta"], 0.01)
    w = np.asarray(s_maze.rmpflow_weights, float)
    mrep = replay_ticks(s_maze.policy, mloop["states"][warm:], w / w.sum(), 1.0)
    res["controller_tick_us"] = {
        "panda": {**stats(rep, 1e6), "experts": policy.names,
                  "spheres": int(loop["states"]["sphere_radii"].shape[0]),
                  "robot_points": int(policy.model.num_points), "scene": "dynamic, 100 Hz",
                  "source": source,
                  "closed_loop": stats(loop["times"][warm:], 1e6),
                  "node_path": {**stats(node_rep["times"], 1e6),
                                "fused_ticks": node_rep["fused"],
                                "measures": "Supervisor.step + integration as the controller "
                                            "node runs a NORMAL tick: the fused compiled tick "
                                            "(world predicted, action, command limiter, "
                                            "integration), limiter included"}},
        "point_2d_maze": {**stats(mrep, 1e6), "experts": s_maze.policy.names,
                          "circles": mloop["circles"],
                          "closed_loop": stats(mloop["times"][warm:], 1e6)},
        "measures": "ctx.predict + BlendedPolicy.action + model.integrate (state in, command "
                    "out) on the states of a closed-loop episode, replayed back to back as the "
                    "peers are timed; closed_loop: the same ticks timed inside the loop, "
                    "between simulator steps (colder caches)",
    }
    q0, qd0, c0 = ctx_states[len(ctx_states) // 2]
    beta = loop["beta"]
    profiles["panda_tick"] = profile_top(
        lambda: policy.action(q0, qd0, c0, beta), 200 if a.quick else 2000)

    # -- planner ------------------------------------------------------------------------------
    if "planner" not in skip:
        bench_cfg = hcfg
        target_cfg = replace(hcfg, icem=replace(hcfg.icem, population=a.population))
        maze_scen, _ = maze_setup(lookahead=75)
        mcfg = maze_scen.hipbi
        if a.quick:  # tiny: structure only
            bench_cfg = replace(bench_cfg, horizon=3, icem=replace(bench_cfg.icem, population=8,
                                                                   elites=2, iterations=2))
            target_cfg = replace(bench_cfg, icem=replace(bench_cfg.icem, population=12))
            mcfg = replace(mcfg, horizon=5, icem=replace(mcfg.icem, population=8, elites=2,
                                                         iterations=2))
        pb = planner_cycles(policy, cost, bench_cfg, ctx_states, a.cycles, 10)
        pt = planner_cycles(policy, cost, target_cfg, ctx_states, a.cycles, 10)
        pm = planner_cycles(maze_scen.policy, maze_scen.cost, mcfg, mloop["states"], a.cycles,
                            max(1, mcfg.replan_every))
        pl, pick = pt.pop("_planner"), pt.pop("_pick")
        for d in (pb, pm):
            d.pop("_planner"), d.pop("_pick")
        res["planner_cycle_ms"] = {
            "panda_la25_benchmark": {**pb, "settings": "hipbi_ros.bench.panda defaults (the "
                                                       "Panda benchmark's)"},
            "panda_la25_target": {**pt, "settings": f"benchmark settings, population "
                                                    f"{target_cfg.icem.population}"},
            "maze_la75": {**pm, "settings": "config/maze.yaml (the Table I benchmark's)"},
        }
        res["rollout_us_per_sample_step"] = {
            "panda_la25_target": pt["us_per_sample_step"],
            "panda_la25_target_per_integration_step": pt["us_per_sample_integration_step"],
            "panda_la25_benchmark": pb["us_per_sample_step"],
            "maze_la75": pm["us_per_sample_step"],
            "definition": "median cycle time / (samples scored x look-ahead steps); per "
                          "integration step also divides by substeps",
        }
        q1, qd1, c1 = pick[-1]
        profiles["panda_planner_cycle"] = profile_top(lambda: pl.command(q1, qd1, c1), 1 if
                                                      a.quick else 3)
        profiles["panda_rollout_breakdown"] = rollout_breakdown(
            policy, c1, target_cfg.horizon, reps=5 if a.quick else 200)
    else:
        res["planner_cycle_ms"] = not_measured("skipped (--skip planner)")
        res["rollout_us_per_sample_step"] = not_measured("skipped (--skip planner)")

    # -- peers --------------------------------------------------------------------------------
    if "peers" not in skip:
        n_same = int(round(res["planner_cycle_ms"]["panda_la25_target"]["samples_per_cycle"])) \
            if isinstance(res["planner_cycle_ms"], dict) else 318
        h = target_cfg.horizon if "planner" not in skip else 25
        sizes = [(10, 3)] if a.quick else [(100, 25), (500, 25), (n_same, h)]
        sub = {k: v[warm:] for k, v in loop["states"].items() if k != "sphere_radii"}
        sub["sphere_radii"] = loop["states"]["sphere_radii"]
        py = peers_python(a.peers_python)
        res["peers"] = run_peers(sub, sizes, py, 3 if a.quick else 30, tmp)
        res["peers"]["mppi_same_as_hipbi"] = f"{n_same}x{h}"
    else:
        res["peers"] = {"skipped": "skipped (--skip peers)"}
    res["ratios"] = ratios(res)

    # -- ROS ----------------------------------------------------------------------------------
    ros: dict = {}
    if "ros" not in skip:
        runs = [("maze", None)]
        if source.startswith("config/"):
            runs.insert(0, ("panda_dynamic", loop["contexts"][0]))
        else:
            ros["panda_dynamic"] = not_measured(f"Panda nodes need a Panda config ({source})")
        for i, (name, wctx) in enumerate(runs):
            try:
                ros[name] = ros_measure(
                    a.ros_duration, a.domain_id + i, os.path.join(a.out, "logs"), name, wctx,
                    controller_args=[x for v in a.controller_param for x in ("-p", v)],
                    cpus=None if a.no_pin else default_pinning(), settle=a.settle)
            except Exception as e:  # noqa: BLE001 - report and go on with the rest
                ros[name] = not_measured(f"{type(e).__name__}: {e}")
        main_run = next((ros[k] for k in ("panda_dynamic", "maze")
                         if isinstance(ros.get(k), dict)), None)
        res["ros_latency_ms"] = (main_run["state_to_command_ms"] if main_run else
                                 not_measured("no ROS run succeeded: " + str(ros)))
        res["ros_latency_scenario"] = main_run["scenario"] if main_run else None
    else:
        ros = {"skipped": not_measured("skipped (--skip ros)")}
        res["ros_latency_ms"] = not_measured("skipped (--skip ros)")
    res["ros"] = ros

    # -- memory -------------------------------------------------------------------------------
    mem = {"perf_process_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                                    / 1024.0, 1)}
    for name in ("panda_dynamic", "maze"):
        run_ = ros.get(name)
        mem[f"nodes_{name}"] = (run_["peak_rss_mb"] if isinstance(run_, dict) and
                                "peak_rss_mb" in run_ else not_measured("no ROS run"))
    if "memory" not in skip and not isinstance(mem["nodes_panda_dynamic"], dict):
        # No Panda node ran: a process doing its work instead (it also holds a PyBullet scene).
        mem["panda_processes"] = panda_memory(
            12 if a.quick else a.population, 1 if a.quick else 3, 30 if a.quick else 300)
    res["peak_memory_mb"] = mem

    # -- Table I ------------------------------------------------------------------------------
    if "table1" not in skip:
        res["table1_minutes"] = table1_minutes(a.table1, a.table1_episodes, a.jobs)
    else:
        res["table1_minutes"] = {"minutes": not_measured("skipped (--skip table1)")}

    res["targets"] = targets(res)
    res["profiles"] = profiles
    res["total_s"] = round(time.perf_counter() - t_start, 1)
    return res


def ratios(res: dict) -> dict:
    """HiPBI against the peers measured in this run (> 1: HiPBI is slower)."""
    out = {}
    tick = res["controller_tick_us"]["panda"]
    fab = res.get("peers", {}).get("fabrics", {})
    fp = fab.get("panda", {}).get("compute_action_us") if isinstance(fab, dict) else None
    if fp:
        out["panda_tick_vs_fabrics_median"] = _ratio(tick["median"], fp["median"])
        out["panda_tick_vs_fabrics_p99"] = _ratio(tick["p99"], fp["p99"])
    f2 = fab.get("point_2d", {}).get("compute_action_us") if isinstance(fab, dict) else None
    if f2:
        out["point_2d_tick_vs_fabrics_median"] = _ratio(
            res["controller_tick_us"]["point_2d_maze"]["median"], f2["median"])
    mppi = res.get("peers", {}).get("pytorch_mppi", {})
    same = res.get("peers", {}).get("mppi_same_as_hipbi")
    pc = res.get("planner_cycle_ms")
    if isinstance(mppi, dict) and same and f"panda_{same}" in mppi and isinstance(pc, dict):
        m = mppi[f"panda_{same}"]
        pt = pc["panda_la25_target"]
        out["panda_planner_cycle_vs_mppi_median"] = _ratio(pt["median"], m["command_ms"]["median"])
        out["panda_us_per_sample_step_vs_mppi"] = _ratio(pt["us_per_sample_step"],
                                                         m["us_per_sample_step"])
        out["mppi_compared"] = f"panda_{same} (1 MPPI iteration vs {pt['iterations']} iCEM)"
    return out


def targets(res: dict) -> list:
    """Each issue-6 target with its measured value and whether it holds (None: not measured)."""
    out = []

    def add(name, value, ok, target):
        out.append({"target": name, "goal": target, "measured": value,
                    "met": None if ok is None else bool(ok)})

    tick = res["controller_tick_us"]["panda"]
    add("Panda controller tick p99 [us]", tick["p99"], tick["p99"] <= TICK_P99_US,
        f"<= {TICK_P99_US:g}")
    r = res.get("ratios", {}).get("panda_tick_vs_fabrics_p99")
    add("Panda tick p99 / fabrics p99", r, None if r is None else r <= 1 / FABRICS_FACTOR,
        f"<= {1 / FABRICS_FACTOR:g} (2x faster)")
    ros = res.get("ros", {})
    run_ = next((ros[k] for k in ("panda_dynamic", "maze") if isinstance(ros.get(k), dict)),
                None)
    loop = run_.get("controller_loop") if run_ else None
    where = f" ({run_['scenario']} controller node)" if run_ else ""
    if isinstance(loop, dict):
        add(f"controller loop rate [Hz]{where}", loop["rate_hz"],
            abs(loop["rate_hz"] - 1000.0) <= 10.0, "1000 +- 1%")
        add(f"controller period jitter p99 [ms]{where}", loop["jitter_ms"]["p99"],
            loop["jitter_ms"]["p99"] <= LOOP_JITTER_P99_MS, f"<= {LOOP_JITTER_P99_MS:g}")
    else:
        add("controller loop at 1 kHz", loop or "not measured", None, "1 kHz, jitter p99 <= 1 ms")
    lat = res.get("ros_latency_ms")
    if isinstance(lat, dict):
        add(f"state-to-command latency p50 [ms]{where}", lat["median"],
            lat["median"] <= LATENCY_P50_MS, f"<= {LATENCY_P50_MS:g}")
        add(f"state-to-command latency p99 [ms]{where}", lat["p99"], lat["p99"] <= LATENCY_P99_MS,
            f"<= {LATENCY_P99_MS:g}")
    else:
        add("state-to-command latency", lat, None, "p50 <= 1 ms, p99 <= 3 ms")
    pc = res.get("planner_cycle_ms")
    if isinstance(pc, dict):
        pt = pc["panda_la25_target"]
        add(f"Panda planner cycle median [ms] (population {pt['population']}, "
            f"{pt['iterations']} iterations, LA {pt['horizon']})", pt["median"],
            pt["median"] <= PLANNER_MEDIAN_MS, f"<= {PLANNER_MEDIAN_MS:g}")
        r = res.get("ratios", {}).get("panda_us_per_sample_step_vs_mppi")
        add("Panda planner us per sample-step / pytorch_mppi's", r,
            None if r is None else r <= 1.0, "<= 1")
    t1 = res.get("table1_minutes", {}).get("minutes")
    add("Table I wall time [min] (2 cores)", t1,
        t1 <= TABLE1_MINUTES if isinstance(t1, (int, float)) else None, f"<= {TABLE1_MINUTES:g}")
    mem = res.get("peak_memory_mb", {})
    for who, limit in (("planner", PLANNER_MB), ("controller", CONTROLLER_MB)):
        vals = {k: mem[k][who] for k in ("nodes_panda_dynamic", "nodes_maze")
                if isinstance(mem.get(k), dict) and mem[k].get(who) is not None}
        worst = max(vals.values()) if vals else None
        add(f"{who} node peak memory [MB] (max over {sorted(vals) or 'no run'})", worst,
            None if worst is None else worst <= limit, f"<= {limit:g}")
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def markdown(res: dict) -> str:
    """The README table: each target, what was measured, and the peers of the same run."""
    m = res["machine"]
    lines = [f"Measured {m['date_utc']} UTC on {m['cpu']} ({m['cores']} cores, load "
             f"{m['loadavg_1min_at_start']} at start), Python {m['python']}, numpy {m['numpy']}, "
             f"commit {m['git_commit']}: `{res['command']}`.", "",
             "| target | goal | measured | met |", "|---|---|---|---|"]
    for t in res["targets"]:
        met = {True: "yes", False: "**no**", None: "-"}[t["met"]]
        lines.append(f"| {t['target']} | {t['goal']} | {_fmt(t['measured'])} | {met} |")
    tick = res["controller_tick_us"]
    lines += ["", "| timing | median | p99 |", "|---|---|---|",
              f"| HiPBI controller tick, Panda, 8 experts, 5 moving spheres [us] | "
              f"{_fmt(tick['panda']['median'])} | {_fmt(tick['panda']['p99'])} |",
              *([f"| the same ticks as the controller node runs them (one fused call, command "
                 f"limiter included) [us] | {_fmt(tick['panda']['node_path']['median'])} | "
                 f"{_fmt(tick['panda']['node_path']['p99'])} |"]
                if "node_path" in tick["panda"] else []),
              f"| HiPBI controller tick, 2-D point, 20 circles [us] | "
              f"{_fmt(tick['point_2d_maze']['median'])} | {_fmt(tick['point_2d_maze']['p99'])} |"]
    fab = res.get("peers", {}).get("fabrics", {})
    if isinstance(fab, dict) and "panda" in fab:
        f = fab["panda"]["compute_action_us"]
        lines.append(f"| fabrics {res['peers'].get('fabrics_version', '')} compute_action, "
                     f"Panda, 5 moving spheres [us] | {_fmt(f['median'])} | {_fmt(f['p99'])} |")
        f = fab["point_2d"]["compute_action_us"]
        lines.append(f"| fabrics compute_action, 2-D point, 5 circles [us] | {_fmt(f['median'])} "
                     f"| {_fmt(f['p99'])} |")
    pc = res.get("planner_cycle_ms")
    if isinstance(pc, dict):
        for key, d in pc.items():
            lines.append(f"| HiPBI planning cycle {key} (population {d['population']}, elites "
                         f"{d['elites']}, {d['iterations']} iterations, {d['substeps']} substeps; "
                         f"{_fmt(d['us_per_sample_step'])} us per sample-step) [ms] | "
                         f"{_fmt(d['median'])} | {_fmt(d['p99'])} |")
    mppi = res.get("peers", {}).get("pytorch_mppi", {})
    if isinstance(mppi, dict):
        for key, d in mppi.items():
            if isinstance(d, dict) and "command_ms" in d:
                lines.append(f"| pytorch_mppi {res['peers'].get('pytorch_mppi_version', '')} "
                             f"{key} (1 iteration; {_fmt(d['us_per_sample_step'])} us per "
                             f"sample-step) [ms] | {_fmt(d['command_ms']['median'])} | "
                             f"{_fmt(d['command_ms']['p99'])} |")
    for name, run_ in res.get("ros", {}).items():
        if isinstance(run_, dict) and isinstance(run_.get("state_to_command_ms"), dict):
            lat = run_["state_to_command_ms"]
            lines.append(f"| ROS state-to-command latency, {name} controller node at 1 kHz "
                         f"[ms] | {_fmt(lat['median'])} | {_fmt(lat['p99'])} |")
    bd = res.get("profiles", {}).get("panda_rollout_breakdown")
    if isinstance(bd, dict):
        ns = bd["ns_per_state"]
        rows = ", ".join(f"{k} {v} of {bd['candidate_rows'].get(k)}"
                         for k, v in bd["rows_per_state"].items())
        lines += ["", "Panda rollout step, each compiled stage alone [ns per state; "
                  f"{bd['states']} states of the last rollout]: "
                  + ", ".join(f"{k} {_fmt(v)}" for k, v in ns.items())
                  + f" (sum {_fmt(bd['sum_ns_per_state'])}); rows counted per state: {rows}."]
    t1 = res.get("table1_minutes", {})
    tc = t1.get("this_code")
    extra = f"; with this code: {tc['minutes']} min ({tc['method']})" if tc else ""
    lines += ["", f"Table I: {_fmt(t1.get('minutes'))} min ({t1.get('method', '')}{extra}). "
              "Peak memory "
              f"[MB]: {json.dumps({k: v for k, v in res['peak_memory_mb'].items()})}."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    res = run(a)
    path = os.path.join(a.out, "perf.json")
    with open(path, "w") as f:
        json.dump(res, f, indent=1)
    with open(os.path.join(a.out, "perf.md"), "w") as f:
        f.write(markdown(res))
    brief = {k: res[k] for k in ("controller_tick_us", "planner_cycle_ms", "ros_latency_ms",
                                 "ratios", "table1_minutes", "peak_memory_mb")}
    print(json.dumps(brief, indent=1))
    print("\ntargets:")
    for t in res["targets"]:
        mark = {True: "MET   ", False: "MISSED", None: "n/a   "}[t["met"]]
        print(f"  {mark} {t['target']}: {t['measured']} (goal {t['goal']})")
    print(f"\nwritten {path} in {res['total_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
