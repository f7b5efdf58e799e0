"""Episode runner of the planar worlds: RMPflow, iCEM-MPC and HiPBI in sync and async modes.

Synchronous (``sync``): the world waits for every plan; HiPBI replans every
``hipbi.replan_every`` ticks (its controller acts at every tick), iCEM-MPC replans at every tick
and executes the first action of its best sequence.

Asynchronous (``async``): the world keeps moving while the planner computes. A plan started at
tick ``t`` from the state at ``t`` is ready at ``t + L``; the next plan starts from the state
then. In between, iCEM-MPC executes its previous sequence open loop (time-aligned: at tick
``t'`` the action planned for ``t'``), while HiPBI's reactive controller keeps acting on the
current state with the previous temperatures.

The latency ``L`` (world ticks) is deterministic by default (``latency.mode: work``):
``L = ceil(W / T)`` with ``W`` the cycle's rollout work (samples x look-ahead steps, an upper
bound from the iCEM sizes) and ``T = latency.sample_steps_per_world_step`` the planner's
assumed throughput per world tick - the same for both planners, so equal work means equal
latency. ``latency.mode: wallclock`` instead measures each plan's wall-clock time and converts
it with ``latency.world_step_ms``; that is not reproducible across machines.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hipbi_ros.core.exceptions import check_choice
from hipbi_ros.core.planners import HiPBIPlanner, ICEMMPCPlanner
from hipbi_ros.scenario import Scenario

METHODS = ("rmpflow", "icem", "hipbi")
MODES = ("sync", "async")


@dataclass
class EpisodeResult:
    """Metrics of one episode (paper: SUC, SAFE, L2D, TS).

    Attributes:
        success: goal reached; safe: no collision; l2d: final distance to the goal [px];
        ts: ticks until the goal (max_steps if never); collisions: ticks in collision;
        latency: planning latency used [ticks]; plans: planning cycles run;
        path: (T+1, 2) particle positions; betas: (plans, E) temperatures (HiPBI).
    """

    success: bool
    safe: bool
    l2d: float
    ts: int
    collisions: int
    latency: int
    plans: int
    path: np.ndarray = field(repr=False)
    betas: np.ndarray = field(repr=False)


def latency_ticks(planner, params: dict) -> int:
    """Deterministic planning latency in world ticks (see module docstring)."""
    thr = float(params.get("latency.sample_steps_per_world_step", 2000))
    return max(1, math.ceil(planner.work_per_cycle() / thr))


def run_episode(world, scen: Scenario, method: str, mode: str, seed: int) -> EpisodeResult:
    """Run one seeded episode; the same seed gives the same result (``latency.mode: work``)."""
    check_choice("method", method, METHODS)
    check_choice("mode", mode, MODES)
    world.reset(seed)
    policy = scen.policy
    params = scen.params
    lat_mode = params.get("latency.mode", "work")
    check_choice("latency.mode", lat_mode, ("work", "wallclock"))
    step_ms = float(params.get("latency.world_step_ms", 10.0))
    planner = None
    if method == "hipbi":
        planner = HiPBIPlanner(policy, scen.cost, scen.hipbi)
    elif method == "icem":
        planner = ICEMMPCPlanner(policy.model, scen.cost, scen.icem_mpc)
    if planner is not None:
        planner.reset(seed)
    L = latency_ticks(planner, params) if planner is not None and mode == "async" else 0

    beta = np.asarray(scen.rmpflow_weights, float)
    if method == "hipbi":
        beta = np.full(policy.num_experts, 1.0 / policy.num_experts)  # prior mean until a plan
    betas = []
    seq, seq_start = None, 0  # iCEM: active sequence and the tick it was planned for
    pending = None  # (ready_tick, plan, start_tick)
    plans = 0

    def plan_now():
        nonlocal plans
        plans += 1
        t0 = time.perf_counter()
        p = planner.command(world.q, world.qd, world.context())
        ms = (time.perf_counter() - t0) * 1e3
        lat = L if lat_mode == "work" else max(1, math.ceil(ms / step_ms))
        return p, (0 if mode == "sync" else lat)

    while not world.done:
        t = world.t
        if method == "hipbi":
            if mode == "sync" and t % scen.hipbi.replan_every == 0:
                beta = plan_now()[0].beta
                betas.append(beta)
            elif mode == "async":
                if pending is not None and t >= pending[0]:
                    beta = pending[1].beta
                    betas.append(beta)
                    pending = None
                if pending is None:
                    p, lat = plan_now()
                    pending = (t + lat, p, t)
        elif method == "icem":
            if mode == "sync":
                p, _ = plan_now()
                seq, seq_start = p.sequence, t
            else:
                if pending is not None and t >= pending[0]:
                    seq, seq_start = pending[1].sequence, pending[2]
                    pending = None
                if pending is None:
                    p, lat = plan_now()
                    pending = (t + lat, p, t)
        if method == "icem":
            k = t - seq_start
            a = seq[k] if seq is not None and k < seq.shape[0] else np.zeros(2)
        else:
            a = policy.action(world.q, world.qd, world.context(), beta)[0]
        world.step(a)

    return EpisodeResult(
        success=world.reached,
        safe=not world.collided,
        l2d=world.goal_distance(),
        ts=world.t,
        collisions=world.collisions,
        latency=L,
        plans=plans,
        path=np.array(world.path),
        betas=np.array(betas).reshape(-1, policy.num_experts),
    )
