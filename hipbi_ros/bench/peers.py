"""Peer methods timed beside HiPBI by ``hipbi-perf``: geometric fabrics and pytorch_mppi.

Both are optional: they are imported lazily and, when absent, skipped with a message saying how
to install them. ``fabrics`` 0.10.0 pins ``numpy<2`` while this package's venv runs numpy 2, so
the peers normally live in their own venv (``build/peers-venv``, see ``bench-requirements.txt``)
and ``hipbi-perf`` runs this module there as a subprocess in the same invocation:

    build/peers-venv/bin/python -m hipbi_ros.bench.peers --states S.npz --urdf U --out P.json

Nothing here imports the rest of ``hipbi_ros`` (that needs numpy 2 and pinocchio).

What is timed (wall clock, ``time.perf_counter``, medians and p99 after a warm-up):

- ``fabrics``: ``ParameterizedFabricPlanner.compute_action`` for the Panda (FK from the same
  pybullet_data URDF, root ``panda_link0``, goal point ``panda_grasptarget``), with the official
  joint limits, a goal attractor, and 5 *dynamic* spheres (position, velocity, acceleration)
  against the link frames ``panda_link3 .. panda_link7, panda_hand`` (fabrics skips links 1-2,
  whose origins do not move), one body sphere each. The states are the ones HiPBI's controller
  tick was timed on (same scene, same moving spheres). Also the 2-D point with 5 circles.
- ``pytorch_mppi``: ``MPPI.command`` (one iteration per command, as the library does) on a
  7-DoF double integrator (joint accelerations, dt 0.1 s, the Panda's limits) whose running cost
  evaluates forward kinematics of 9 points (the 7 joint frames, flange and grasp point; Panda
  modified-DH parameters) against 5 moving spheres plus the goal distance; and on the 2-D point
  mass. torch runs on the CPU with 2 threads.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import time

import numpy as np

#: Official Panda limits (Franka "Limits for Panda"); see shared panda-limits notes.
Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
DQ_MAX = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]
DDQ_MAX = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
#: fabrics collision links (links 1 and 2 have constant origins: fabrics skips them).
FABRICS_LINKS = ("panda_link3", "panda_link4", "panda_link5", "panda_link6", "panda_link7",
                 "panda_hand")
FABRICS_BODY_RADIUS = 0.08  # [m], one sphere per link frame
INSTALL_HINT = ("install the peers: python3 -m venv build/peers-venv && "
                "build/peers-venv/bin/pip install torch==2.13.0 && "
                "build/peers-venv/bin/pip install -r bench-requirements.txt")


def available() -> dict:
    """Which peers import in this interpreter: ``{"fabrics": bool, "pytorch_mppi": bool}``."""
    return {
        "fabrics": importlib.util.find_spec("fabrics") is not None,
        "pytorch_mppi": (importlib.util.find_spec("pytorch_mppi") is not None
                         and importlib.util.find_spec("torch") is not None),
    }


def stats_us(samples_s) -> dict:
    """Median and p99 of durations [s] in microseconds, with the sample count."""
    a = np.asarray(samples_s, float) * 1e6
    return {"median": round(float(np.median(a)), 2), "p99": round(float(np.percentile(a, 99)), 2),
            "n": int(a.size)}


def stats_ms(samples_s) -> dict:
    """Median and p99 of durations [s] in milliseconds, with the sample count."""
    a = np.asarray(samples_s, float) * 1e3
    return {"median": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "n": int(a.size)}


# --------------------------------------------------------------------------------- fabrics

def _quiet_fabrics():
    import logging

    logging.getLogger().setLevel(logging.ERROR)


def fabrics_panda(states: dict, urdf_path: str, warmup: int = 50) -> dict:
    """Time fabrics' Panda ``compute_action`` on the recorded states.

    Args:
        states: arrays ``q`` (T, 7), ``qd`` (T, 7), ``goal`` (T, 3), ``sphere_centers``
            (T, 5, 3), ``sphere_vel`` (T, 5, 3), ``sphere_radii`` (5,) [m, s].
        urdf_path: the Panda URDF (pybullet_data's, the one the HiPBI model is built from).
    """
    import contextlib
    import io

    _quiet_fabrics()
    from forwardkinematics.urdfFks.generic_urdf_fk import GenericURDFFk
    from mpscenes.goals.goal_composition import GoalComposition
    from fabrics.planner.parameterized_planner import ParameterizedFabricPlanner

    M = states["sphere_centers"].shape[1]
    t0 = time.perf_counter()
    with open(urdf_path) as f:
        urdf = f.read()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        fk = GenericURDFFk(urdf, root_link="panda_link0", end_links=["panda_grasptarget"])
        planner = ParameterizedFabricPlanner(7, fk)
        goal = GoalComposition(name="goal", content_dict={"subgoal0": {
            "weight": 1.0, "is_primary_goal": True, "indices": [0, 1, 2],
            "parent_link": "panda_link0", "child_link": "panda_grasptarget",
            "desired_position": [0.4, 0.3, 0.4], "epsilon": 0.05, "type": "staticSubGoal"}})
        planner.set_components(collision_links=list(FABRICS_LINKS), goal=goal,
                               number_obstacles=0, number_dynamic_obstacles=M,
                               limits=[[lo, hi] for lo, hi in zip(Q_MIN, Q_MAX)])
        planner.concretize()
    build_s = time.perf_counter() - t0
    radius = np.array([FABRICS_BODY_RADIUS])
    T = states["q"].shape[0]

    def args(k):
        a = {"q": states["q"][k], "qdot": states["qd"][k], "x_goal_0": states["goal"][k],
             "weight_goal_0": np.array([1.0])}
        for i in range(M):
            a[f"x_obst_dynamic_{i}"] = states["sphere_centers"][k, i]
            a[f"xdot_obst_dynamic_{i}"] = states["sphere_vel"][k, i]
            a[f"xddot_obst_dynamic_{i}"] = np.zeros(3)
            a[f"radius_obst_dynamic_{i}"] = states["sphere_radii"][i:i + 1]
        for link in FABRICS_LINKS:
            a[f"radius_body_{link}"] = radius
        return a

    all_args = [args(k) for k in range(T)]
    for k in range(min(warmup, T)):
        planner.compute_action(**all_args[k])
    ts = []
    for a in all_args:
        t = time.perf_counter()
        planner.compute_action(**a)
        ts.append(time.perf_counter() - t)
    return {
        "compute_action_us": stats_us(ts),
        "build_s": round(build_s, 2),
        "scene": f"Panda, {M} dynamic spheres, {len(FABRICS_LINKS)} collision links "
                 f"{list(FABRICS_LINKS)} (r {FABRICS_BODY_RADIUS} m), 14 joint-limit leaves, "
                 "goal attractor on panda_grasptarget; the states of HiPBI's Panda tick",
    }


def fabrics_point(n_obstacles: int = 5, ticks: int = 2000, seed: int = 0) -> dict:
    """Time fabrics' 2-D point robot with ``n_obstacles`` static circles."""
    import contextlib
    import io

    _quiet_fabrics()
    from forwardkinematics.planarFks.point_fk import PointFk
    from mpscenes.goals.goal_composition import GoalComposition
    from fabrics.planner.parameterized_planner import ParameterizedFabricPlanner

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        planner = ParameterizedFabricPlanner(2, PointFk())
        goal = GoalComposition(name="goal", content_dict={"subgoal0": {
            "weight": 1.0, "is_primary_goal": True, "indices": [0, 1],
            "parent_link": 0, "child_link": 1, "desired_position": [3.0, 0.0],
            "epsilon": 0.1, "type": "staticSubGoal"}})
        planner.set_components(collision_links=[1], goal=goal,
                               number_obstacles=n_obstacles)
        planner.concretize()
    rng = np.random.default_rng(seed)
    obst = rng.uniform(-2.0, 2.0, (n_obstacles, 2))
    q = rng.uniform(-3.0, 3.0, (ticks, 2))
    qd = rng.uniform(-0.5, 0.5, (ticks, 2))
    base = {"x_goal_0": np.array([3.0, 0.0]), "weight_goal_0": np.array([1.0]),
            "radius_body_1": np.array([0.1])}
    for i in range(n_obstacles):
        base[f"x_obst_{i}"] = obst[i]
        base[f"radius_obst_{i}"] = np.array([0.3])
    ts = []
    for k in range(ticks):
        a = dict(base, q=q[k], qdot=qd[k])
        t = time.perf_counter()
        planner.compute_action(**a)
        ts.append(time.perf_counter() - t)
    return {"compute_action_us": stats_us(ts[100:]),
            "scene": f"2-D point, {n_obstacles} static circles, goal attractor"}


# ---------------------------------------------------------------------------- pytorch_mppi

#: Panda modified-DH parameters (Craig): a_{i-1} [m], d_i [m], alpha_{i-1} [rad]; then the
#: flange (d 0.107) and the grasp point (0.1034 further along z).
_DH = ((0.0, 0.333, 0.0), (0.0, 0.0, -math.pi / 2), (0.0, 0.316, math.pi / 2),
       (0.0825, 0.0, math.pi / 2), (-0.0825, 0.384, -math.pi / 2), (0.0, 0.0, math.pi / 2),
       (0.088, 0.0, math.pi / 2))


def _dh_constants(dtype):
    """Per joint: ``R_i = cos q C1 + sin q C2 + C3`` and the translation ``t_i`` (modified DH)."""
    import torch

    Ec = torch.tensor([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0]], dtype=dtype)
    Es = torch.tensor([[0, -1.0, 0], [1.0, 0, 0], [0, 0, 0]], dtype=dtype)
    Ez = torch.tensor([[0, 0, 0], [0, 0, 0], [0, 0, 1.0]], dtype=dtype)
    out = []
    for a, d, alpha in _DH:
        ca, sa = math.cos(alpha), math.sin(alpha)
        Rx = torch.tensor([[1.0, 0, 0], [0, ca, -sa], [0, sa, ca]], dtype=dtype)
        out.append((Rx @ Ec, Rx @ Es, Rx @ Ez, torch.tensor([a, -sa * d, ca * d], dtype=dtype)))
    return out


_DH_CACHE: dict = {}


def torch_panda_fk(q):
    """Positions of 9 Panda points (7 joint frames, flange, grasp point), (K, 9, 3) [m].

    Args:
        q: (K, 7) torch tensor [rad].
    """
    import torch

    consts = _DH_CACHE.setdefault(q.dtype, _dh_constants(q.dtype))
    K = q.shape[0]
    c, s = torch.cos(q)[:, :, None, None], torch.sin(q)[:, :, None, None]
    R = None
    p = torch.zeros(K, 3, dtype=q.dtype)
    pts = []
    for i, (C1, C2, C3, t) in enumerate(consts):
        Ri = c[:, i] * C1 + s[:, i] * C2 + C3
        if R is None:
            p = p + t
            R = Ri
        else:
            p = p + R @ t
            R = R @ Ri
        pts.append(p)
    z = R[:, :, 2]
    pts.append(p + 0.107 * z)
    pts.append(p + (0.107 + 0.1034) * z)
    return torch.stack(pts, dim=1)


def _time_commands(ctrl, x0, warmup: int, commands: int) -> dict:
    """Median / p99 [ms] of ``ctrl.command(x0)`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        ctrl.command(x0)
    ts = []
    for _ in range(commands):
        t = time.perf_counter()
        ctrl.command(x0)
        ts.append(time.perf_counter() - t)
    return stats_ms(ts)


def mppi_panda(samples: int, horizon: int, start: dict, commands: int = 30,
               warmup: int = 3, dt: float = 0.1, seed: int = 0) -> dict:
    """Time ``MPPI.command`` on the 7-DoF problem with FK in its cost.

    Args:
        samples, horizon: MPPI's K and T.
        start: ``q`` (7,), ``goal`` (3,), ``sphere_centers`` (M, 3), ``sphere_vel`` (M, 3),
            ``sphere_radii`` (M,) [m, m/s].
        commands: timed ``command`` calls (one MPPI iteration each).
    """
    import torch
    from pytorch_mppi import MPPI

    torch.set_num_threads(2)
    torch.manual_seed(seed)
    dtype = torch.float64
    qmin, qmax = torch.tensor(Q_MIN, dtype=dtype), torch.tensor(Q_MAX, dtype=dtype)
    vmax = torch.tensor(DQ_MAX, dtype=dtype)
    amax = torch.tensor(DDQ_MAX, dtype=dtype)
    goal = torch.tensor(start["goal"], dtype=dtype)
    c0 = torch.tensor(start["sphere_centers"], dtype=dtype)
    v0 = torch.tensor(start["sphere_vel"], dtype=dtype)
    rad = torch.tensor(start["sphere_radii"], dtype=dtype)
    point_r = 0.08

    def dynamics(x, u, t):
        q, qd = x[:, :7], x[:, 7:]
        qd = torch.clamp(qd + dt * u, -vmax, vmax)
        q = torch.clamp(q + dt * qd, qmin, qmax)
        return torch.cat((q, qd), dim=1)

    def running_cost(x, u, t):
        p = torch_panda_fk(x[:, :7])  # (K, 9, 3)
        centers = c0 + (t + 1) * dt * v0  # constant-velocity spheres
        d = torch.linalg.norm(p[:, :, None] - centers[None, None], dim=-1) - rad - point_r
        collide = (d < 0).any(dim=(1, 2)).to(dtype)
        return torch.linalg.norm(p[:, -1] - goal, dim=-1) + 1000.0 * collide

    ctrl = MPPI(dynamics, running_cost, 14, noise_sigma=torch.diag(amax * 0.3) ** 2,
                num_samples=samples, horizon=horizon, device="cpu", lambda_=1.0,
                u_min=-amax, u_max=amax, step_dependent_dynamics=True)
    x0 = torch.cat((torch.tensor(start["q"], dtype=dtype), torch.zeros(7, dtype=dtype)))
    ms = _time_commands(ctrl, x0, warmup, commands)
    return {
        "command_ms": ms,
        "samples": samples,
        "horizon": horizon,
        "iterations": 1,
        "us_per_sample_step": round(ms["median"] * 1e3 / (samples * horizon), 3),
        "problem": "7-DoF double integrator (dt 0.1 s, Panda limits), cost: FK of 9 points "
                   "vs 5 moving spheres + goal distance; float64, CPU, 2 threads",
    }


def mppi_point(samples: int = 100, horizon: int = 75, commands: int = 30, seed: int = 0) -> dict:
    """Time ``MPPI.command`` on the 2-D point mass (attractor + 5 circles)."""
    import torch
    from pytorch_mppi import MPPI

    torch.set_num_threads(2)
    torch.manual_seed(seed)
    dtype = torch.float64
    rng = np.random.default_rng(seed)
    circles = torch.tensor(rng.uniform(100, 900, (5, 2)), dtype=dtype)
    goal = torch.tensor([900.0, 900.0], dtype=dtype)

    def dynamics(x, u):
        qd = torch.clamp(x[:, 2:] + u, -10.0, 10.0)
        return torch.cat((x[:, :2] + qd, qd), dim=1)

    def running_cost(x, u):
        d = torch.linalg.norm(x[:, None, :2] - circles[None], dim=-1) - 35.0
        return 0.01 * torch.linalg.norm(x[:, :2] - goal, dim=-1) + 1000.0 * (d < 0).any(1)

    ctrl = MPPI(dynamics, running_cost, 4, noise_sigma=torch.eye(2, dtype=dtype) * 4.0,
                num_samples=samples, horizon=horizon, device="cpu",
                u_min=torch.tensor([-6.0, -6.0], dtype=dtype),
                u_max=torch.tensor([6.0, 6.0], dtype=dtype))
    x0 = torch.tensor([100.0, 100.0, 0.0, 0.0], dtype=dtype)
    ms = _time_commands(ctrl, x0, 3, commands)
    return {"command_ms": ms, "samples": samples, "horizon": horizon, "iterations": 1,
            "us_per_sample_step": round(ms["median"] * 1e3 / (samples * horizon), 3),
            "problem": "2-D point mass, goal + 5 circles"}


# ---------------------------------------------------------------------------------- driver

def run(states: dict, urdf_path: str, mppi_sizes, commands: int = 30) -> dict:
    """Time every available peer; a missing one is reported as skipped with the reason."""
    have = available()
    out: dict = {"python": sys.version.split()[0], "numpy": np.__version__}
    if have["fabrics"]:
        from importlib.metadata import version

        out["fabrics_version"] = version("fabrics")
        try:
            out["fabrics"] = {"panda": fabrics_panda(states, urdf_path),
                              "point_2d": fabrics_point()}
        except Exception as e:  # noqa: BLE001 - a peer's failure must not end the run
            out["fabrics"] = {"skipped": f"fabrics failed: {type(e).__name__}: {e}"}
    else:
        out["fabrics"] = {"skipped": f"fabrics not importable; {INSTALL_HINT}"}
    if have["pytorch_mppi"]:
        import torch
        from importlib.metadata import version

        out["pytorch_mppi_version"] = version("pytorch_mppi")
        out["torch_version"] = torch.__version__
        start = {k: states[k][0] for k in ("q", "goal", "sphere_centers", "sphere_vel")}
        start["sphere_radii"] = states["sphere_radii"]
        res = {}
        for K, H in mppi_sizes:
            res[f"panda_{K}x{H}"] = mppi_panda(K, H, start, commands)
        res["point_2d_100x75"] = mppi_point(100, 75, commands)
        out["pytorch_mppi"] = res
        out["torch_threads"] = torch.get_num_threads()
    else:
        out["pytorch_mppi"] = {"skipped": f"pytorch_mppi/torch not importable; {INSTALL_HINT}"}
    return out


def load_states(path: str) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="hipbi_ros.bench.peers", description=__doc__.split("\n")[0])
    p.add_argument("--states", required=True, help=".npz of the Panda tick states")
    p.add_argument("--urdf", required=True, help="Panda URDF (pybullet_data)")
    p.add_argument("--mppi", default="100x25,500x25", help="MPPI sizes KxH, comma separated")
    p.add_argument("--commands", type=int, default=30, help="timed MPPI commands per size")
    p.add_argument("--out", required=True, help="JSON output")
    a = p.parse_args(argv)
    sizes = [tuple(int(v) for v in s.split("x")) for s in a.mppi.split(",") if s]
    res = run(load_states(a.states), a.urdf, sizes, a.commands)
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
