"""``hipbi-bench``: reproduce the paper's Table I, the box-speed ablation and the Panda study.

Every cell (env, method, look-ahead, mode[, speed][, obstacles]) runs ``--episodes`` seeded
episodes; episode ``i`` uses seed ``--seed + i`` for the world and the planner, so all methods
see the same worlds. Episodes are spread over ``--jobs`` processes. Outputs in ``--out``:
``results.json`` / ``results.csv`` (one row per cell, rates in percent), ``episodes.csv``
(one row per episode: its seed, success, safety, L2D, TS, ...; written as each episode ends,
so an interrupted run keeps the episodes it finished), ``table1.md`` (our
numbers beside the paper's), ``ablation_speed.png`` when several ``--speed`` values are given,
``episodes_<env>.png`` (paths of each method on the first seed) and, for the Panda,
``panda_success.png`` and frame strips.

Example (one cell): ``hipbi-bench --env box --method hipbi --lookahead 75 --mode async
--episodes 20 --out runs/box_hipbi``.

The Panda's HiPBI plans asynchronously at the scenario's look-ahead (``hipbi.horizon``, 25
steps of 0.1 s as in the paper) unless ``--lookahead`` is given; RMPflow's rows carry that
look-ahead as a label.

``--set KEY=VALUE`` (repeatable) overrides one of the scenario files' parameters for the whole
run, for ablations beyond ``--speed``: a dotted name of ``config/<env>.yaml`` and a YAML value,
for example ``--set world.speed=[0.2,0.4]`` (the Panda's moving spheres). Every selected env
must have the parameter, and the scenarios are built with it before any episode runs, so a bad
name or value stops the run with one line naming it (exit code 2). The overrides are written
into every row of the results.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import json
import os
import sys
import time
from dataclasses import dataclass, asdict
from multiprocessing import get_context
from typing import Callable, Optional

import numpy as np
import yaml

from hipbi_ros.core.exceptions import ConfigError, HipbiError, UnknownNameError
from hipbi_ros.bench.episode import METHODS, MODES

PLANAR_ENVS = ("box", "maze")
PANDA_ENVS = ("panda_static", "panda_dynamic")
ENVS = PLANAR_ENVS + PANDA_ENVS
#: ``--lookahead``'s default in the planar worlds (Table I's columns).
PLANAR_LOOKAHEADS = "25,50,75"
#: Parameters that another option sets: ``--set`` may not override them.
SET_BY_OPTION = {"scenario": "--env", "world.setting": "--env",
                 "world.n_obstacles": "--obstacles", "hipbi.horizon": "--lookahead",
                 "icem_mpc.horizon": "--lookahead", "seed": "--seed"}


@dataclass(frozen=True)
class Cell:
    """One row of the results: a method on an env with its settings."""

    env: str
    method: str
    lookahead: int
    mode: str
    speed: Optional[float] = None
    obstacles: Optional[int] = None


def _list(value: str, cast, name: str, choices=None) -> list:
    out = []
    for tok in value.split(","):
        tok = tok.strip()
        if not tok:
            continue
        try:
            v = cast(tok)
        except ValueError:
            raise UnknownNameError(f"--{name}: cannot read {tok!r} as {cast.__name__}") from None
        if choices is not None and v not in choices:
            raise UnknownNameError(
                f"--{name}: unknown value {tok!r}; expected one of {', '.join(choices)}"
            )
        out.append(v)
    if not out:
        raise UnknownNameError(f"--{name}: expected at least one value")
    return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hipbi-bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="box,maze", help="box,maze,panda_static,panda_dynamic")
    p.add_argument("--method", default="rmpflow,icem,hipbi", help="rmpflow,icem,hipbi")
    p.add_argument("--lookahead", default=None,
                   help="look-ahead steps (planners; default 25,50,75 in the planar worlds, "
                        "the scenario's hipbi.horizon, 25, for the Panda)")
    p.add_argument("--mode", default="sync,async", help="sync,async (planners)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--speed", default=None, help="box speed(s) [px/step]; several = ablation")
    p.add_argument("--obstacles", default="0,1,2,3,4,5", help="Panda: sphere counts")
    p.add_argument("--out", default="runs/bench", help="output folder")
    p.add_argument("--jobs", type=int, default=max(1, os.cpu_count() or 1), help="processes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG outputs")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario parameter (dotted name, YAML value), e.g. "
                        "world.speed=[0.2,0.4]; repeatable")
    return p


def cells_from_args(a) -> list:
    envs = _list(a.env, str, "env", ENVS)
    methods = _list(a.method, str, "method", METHODS)
    las = _list(a.lookahead or PLANAR_LOOKAHEADS, int, "lookahead")
    modes = _list(a.mode, str, "mode", MODES)
    for la in las:
        if la < 1:
            raise HipbiError(f"--lookahead: expected look-aheads >= 1, got {la}")
    if a.episodes < 1:
        raise HipbiError(f"--episodes: expected >= 1, got {a.episodes}")
    if a.jobs < 1:
        raise HipbiError(f"--jobs: expected >= 1, got {a.jobs}")
    speeds = [None] if a.speed is None else _list(a.speed, float, "speed")
    for v in speeds:
        if v is not None and v < 0:
            raise HipbiError(f"--speed: expected speeds >= 0, got {v}")
    cells = []
    for env in envs:
        if env in PANDA_ENVS:
            from hipbi_ros.scenario import scenario_params

            obst = _list(a.obstacles, int, "obstacles")
            # RMPflow's row carries the scenario's look-ahead as its label (it plans nothing).
            own = int(scenario_params(env)["hipbi.horizon"])
            for m in methods:
                if m == "icem":
                    continue  # the paper runs no iCEM-MPC on the Panda (too slow, Sec. V)
                for la in (las if m == "hipbi" and a.lookahead else [own]):
                    for k in obst:
                        if env == "panda_dynamic" and k < 1:
                            continue
                        cells.append(Cell(env, m, la, "async" if m == "hipbi" else "-", None,
                                          k))
            continue
        for v in speeds if env == "box" else [None]:
            for m in methods:
                if m == "rmpflow":
                    cells.append(Cell(env, m, 0, "-", v))
                    continue
                for mode in modes:
                    for la in las:
                        cells.append(Cell(env, m, la, mode, v))
    return cells


def overrides_from_args(a, cells: list) -> dict:
    """The ``--set`` overrides, checked against every env of ``cells`` (see module docstring).

    Raises:
        ConfigError: not ``KEY=VALUE``, a key another option sets, a value that is not YAML
            or that a scenario rejects (naming the env).
        UnknownNameError: a key one of the envs does not have (with the closest names).
    """
    from hipbi_ros.scenario import scenario_params

    over: dict = {}
    for item in a.set:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set: expected KEY=VALUE, got {item!r}")
        if key in SET_BY_OPTION:
            raise ConfigError(f"--set {key}: set by {SET_BY_OPTION[key]}, not by --set")
        if key == "world.speed" and a.speed is not None:
            raise ConfigError("--set world.speed: the box speed is set by --speed; give one")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            why = getattr(e, "problem", None) or type(e).__name__
            raise ConfigError(f"--set {key}: {text!r} is not a YAML value ({why})") from None
        if value is None or isinstance(value, dict):
            raise ConfigError(f"--set {key}: expected a number, a string, a boolean or a "
                              f"list, got {text!r}")
        over[key] = value
    if not over:
        return over
    for env in dict.fromkeys(c.env for c in cells):
        known = scenario_params(env)
        for key in over:
            if key not in known:
                close = difflib.get_close_matches(key, list(known), n=3)
                hint = (f"; closest: {', '.join(close)}" if close
                        else f"; see config/{env}.yaml")
                raise UnknownNameError(f"--set {key}: not a parameter of the {env} "
                                       f"scenario{hint}")
            if _kind(over[key]) != _kind(known[key]):
                raise ConfigError(f"--set {key}: expected {_kind(known[key])} (config/{env}"
                                  f".yaml has {json.dumps(known[key])}), got "
                                  f"{json.dumps(over[key])}")
        _check_scenario(env, over)
    return over


def _kind(value) -> str:
    """What kind of YAML value this is (numbers of either type are one kind)."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    return "a list" if isinstance(value, list) else "a string"


def _check_scenario(env: str, over: dict) -> None:
    """Build ``env``'s scenario (and its world or Panda episode settings) with ``over``."""
    from hipbi_ros.scenario import build, build_world, scenario_params

    try:
        params = scenario_params(env, over)
        scen = build(params)
        if env in PANDA_ENVS:
            from hipbi_ros.bench.panda import episode_config

            episode_config(scen)
        else:
            build_world(params)
    except (HipbiError, TypeError, ValueError) as e:
        # TypeError: a value of the wrong kind (a string where a number goes) met a check.
        raise ConfigError(f"--set (env {env}): {e}") from None


# ---------------------------------------------------------------- workers

_CACHE: dict = {}
#: This run's ``--set`` overrides (set by :func:`main` before the workers fork).
_OVERRIDES: dict = {}


def _overrides_key() -> str:
    return json.dumps(_OVERRIDES, sort_keys=True)


def _planar(cell: Cell):
    from hipbi_ros.scenario import build, build_world, scenario_params

    key = (cell.env, cell.lookahead, cell.speed, _overrides_key())
    if key not in _CACHE:
        over = dict(_OVERRIDES)
        if cell.speed is not None:
            over["world.speed"] = float(cell.speed)
        params = scenario_params(cell.env, over)
        _CACHE[key] = (build(params, lookahead=max(cell.lookahead, 1)), build_world(params))
    return _CACHE[key]


def _panda(env: str, lookahead: Optional[int] = None):
    """Scenario, episode config and a PyBullet scene reused by this worker process, with
    HiPBI's look-ahead ``lookahead`` steps (None: the scenario's ``hipbi.horizon``)."""
    key = (env, lookahead, _overrides_key())
    if key not in _CACHE:
        from hipbi_ros.bench.panda import _make_scene, episode_config
        from hipbi_ros.scenario import build, scenario_params

        scen = build(scenario_params(env, dict(_OVERRIDES)), lookahead=lookahead)
        config = episode_config(scen)
        _CACHE[key] = (scen, config, _make_scene(config, scen.policy.model))
    return _CACHE[key]


def run_task(task) -> tuple:
    """Run one episode of a cell; returns (cell index, seed, metrics dict)."""
    idx, cell, seed = task
    t0 = time.perf_counter()
    if cell.env in PANDA_ENVS:
        from hipbi_ros.bench.panda import run_panda_episode

        scen, config, scene = _panda(cell.env, cell.lookahead)
        m = run_panda_episode(cell.method, cell.env.split("_")[1], cell.obstacles, seed,
                              config, policy=scen.policy, scene=scene)
        m = {k: m[k] for k in ("success", "safe", "l2d", "ts", "worst_joint_margin",
                                "max_speed_ratio", "collisions")}
    else:
        from hipbi_ros.bench.episode import run_episode

        scen, world = _planar(cell)
        mode = "sync" if cell.method == "rmpflow" else cell.mode
        r = run_episode(world, scen, cell.method, mode, seed)
        m = {"success": r.success, "safe": r.safe, "l2d": r.l2d, "ts": r.ts, "latency": r.latency}
    m["wall_s"] = time.perf_counter() - t0
    return idx, seed, m


def summarize(cell: Cell, metrics: list, seed0: int) -> dict:
    suc = np.array([m["success"] for m in metrics], float)
    safe = np.array([m["safe"] for m in metrics], float)
    l2d = np.array([m["l2d"] for m in metrics], float)
    ts = np.array([m["ts"] for m in metrics], float)
    row = asdict(cell)
    row.update(
        episodes=len(metrics),
        seed=seed0,
        suc=100.0 * suc.mean(),
        safe=100.0 * safe.mean(),
        l2d_mean=float(l2d.mean()),
        l2d_std=float(l2d.std()),
        ts_mean=float(ts.mean()),
        ts_std=float(ts.std()),
        latency=int(metrics[0].get("latency", 0)),
        **({} if "worst_joint_margin" not in metrics[0] else {
            "worst_joint_margin": float(min(m["worst_joint_margin"] for m in metrics)),
            "max_speed_ratio": float(max(m["max_speed_ratio"] for m in metrics)),
        }),
        wall_s=float(sum(m["wall_s"] for m in metrics)),
        overrides=dict(_OVERRIDES),
    )
    return row


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the main process, which stops them (no traceback from each)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_cells(cells: list, episodes: int, seed: int, jobs: int, progress: bool = True,
              on_episode: Optional[Callable[[int, Cell, int, dict], None]] = None) -> list:
    """Run every cell's episodes over ``jobs`` processes; one summary row per cell.

    ``on_episode(cell index, cell, seed, metrics)`` is called in this process as each
    episode ends (in the order they end). An exception (Ctrl-C) stops the workers at once.
    """
    tasks = [(i, c, seed + e) for i, c in enumerate(cells) for e in range(episodes)]
    # Long episodes first so the two cores stay busy until the end.
    tasks.sort(key=lambda t: (t[1].method != "hipbi", -t[1].lookahead))
    results: dict = {i: [] for i in range(len(cells))}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="episodes", unit="ep", file=sys.stderr)
    if jobs == 1:
        it = map(run_task, tasks)
        pool = None
    else:
        pool = get_context("fork").Pool(jobs, initializer=_ignore_sigint)
        it = pool.imap_unordered(run_task, tasks, chunksize=1)
    done = False
    try:
        for idx, s, m in it:
            results[idx].append((s, m))
            if on_episode is not None:
                on_episode(idx, cells[idx], s, m)
            if bar is not None:
                bar.update(1)
        done = True
    finally:
        if pool is not None:
            if done:
                pool.close()
            else:
                pool.terminate()  # do not wait for the queued episodes
            pool.join()
        if bar is not None:
            bar.close()
    rows = []
    for i, c in enumerate(cells):
        ms = [m for _, m in sorted(results[i], key=lambda x: x[0])]
        rows.append(summarize(c, ms, seed))
    return rows


# ---------------------------------------------------------------- outputs

FIELDS = [
    "env", "method", "lookahead", "mode", "speed", "obstacles", "episodes", "seed", "suc",
    "safe", "l2d_mean", "l2d_std", "ts_mean", "ts_std", "latency", "wall_s",
    "worst_joint_margin", "max_speed_ratio", "overrides",
]


EPISODE_FIELDS = [
    "env", "method", "lookahead", "mode", "speed", "obstacles", "seed", "success", "safe",
    "l2d", "ts", "collisions", "latency", "worst_joint_margin", "max_speed_ratio", "wall_s",
    "overrides",
]


class EpisodeLog:
    """``episodes.csv``: one row per episode (:data:`EPISODE_FIELDS`), written and flushed as
    each episode ends, so an interrupted run keeps every episode it finished; :meth:`close`
    sorts the rows by cell and seed (``sort=False`` leaves them in the order they ended)."""

    def __init__(self, path: str):
        self.path = path
        self.rows: list = []
        self._f = open(path, "w", newline="")
        self._w = self._writer(self._f)
        self._f.flush()

    @staticmethod
    def _writer(f) -> csv.DictWriter:
        w = csv.DictWriter(f, EPISODE_FIELDS, extrasaction="ignore")
        w.writeheader()
        return w

    def add(self, idx: int, cell: Cell, seed: int, metrics: dict) -> None:
        row = {**asdict(cell), "seed": seed, **metrics,
               "overrides": json.dumps(_OVERRIDES, sort_keys=True)}
        self.rows.append((idx, seed, row))
        self._w.writerow(row)
        self._f.flush()

    def close(self, sort: bool = True) -> None:
        self._f.close()
        if sort:
            with open(self.path, "w", newline="") as f:
                self._writer(f).writerows(r for _, _, r in sorted(self.rows,
                                                                  key=lambda t: t[:2]))


def write_outputs(rows: list, out: str) -> None:
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(rows, f, indent=1)
    with open(os.path.join(out, "results.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows({**r, "overrides": json.dumps(r.get("overrides") or {}, sort_keys=True)}
                    for r in rows)
    with open(os.path.join(out, "table1.md"), "w") as f:
        f.write(table_markdown(rows))


def _label(r) -> str:
    if r["method"] == "rmpflow":
        return "RMPflow"
    name = "iCEM" if r["method"] == "icem" else "HiPBI"
    return f"{name} (LA {r['lookahead']}, {'S' if r['mode'] == 'sync' else 'A'})"


def table_markdown(rows: list) -> str:
    from hipbi_ros.bench.paper import TABLE_I

    lines = []
    over = next((r["overrides"] for r in rows if r.get("overrides")), None)
    if over:
        lines.append("\nScenario overrides (--set): "
                     + ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(over.items())))
    for env in PLANAR_ENVS:
        sub = [r for r in rows if r["env"] == env and r.get("obstacles") is None]
        if not sub:
            continue
        lines.append(f"\n### 2D {env} (ours vs paper)\n")
        lines.append("| method | episodes | SUC % | SAFE % | L2D | TS | paper SUC | paper SAFE "
                     "| paper L2D | paper TS |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        for r in sub:
            key = (env, r["method"], r["lookahead"] if r["method"] != "rmpflow" else 0,
                   r["mode"] if r["method"] != "rmpflow" else "-")
            # The paper's numbers stand beside our default scenario only.
            p = TABLE_I.get(key) if r.get("speed") is None and not r.get("overrides") else None
            ps = ["-"] * 4 if p is None else [
                f"{p[0]}", f"{p[1]}", f"{p[2]} ± {p[3]}", f"{p[4]} ± {p[5]}"]
            sp = "" if r.get("speed") is None else f" @ {r['speed']:g} px/step"
            lines.append(
                f"| {_label(r)}{sp} | {r['episodes']} | {r['suc']:.0f} | {r['safe']:.0f} | "
                f"{r['l2d_mean']:.1f} ± {r['l2d_std']:.1f} | {r['ts_mean']:.1f} ± "
                f"{r['ts_std']:.1f} | " + " | ".join(ps) + " |"
            )
    pand = [r for r in rows if r.get("obstacles") is not None]
    if pand:
        lines.append("\n### Panda (success / safety vs number of spheres)\n")
        lines.append("| env | method | spheres | episodes | SUC % | SAFE % | L2D [m] | TS |")
        lines.append("|---|---|---|---|---|---|---|---|")
        several = len({r["lookahead"] for r in pand if r["method"] == "hipbi"}) > 1
        for r in pand:
            name = (f"{r['method']} (LA {r['lookahead']})" if several and r["method"] == "hipbi"
                    else r["method"])
            lines.append(
                f"| {r['env']} | {name} | {r['obstacles']} | {r['episodes']} | "
                f"{r['suc']:.0f} | {r['safe']:.0f} | {r['l2d_mean']:.3f} | {r['ts_mean']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    global _OVERRIDES
    a = parser().parse_args(argv)
    try:
        cells = cells_from_args(a)
        a.overrides = overrides_from_args(a, cells)
    except HipbiError as e:
        print(f"hipbi-bench: error: {e}", file=sys.stderr)
        return 2
    _OVERRIDES = a.overrides
    os.makedirs(a.out, exist_ok=True)
    log = EpisodeLog(os.path.join(a.out, "episodes.csv"))
    try:
        t0 = time.perf_counter()
        try:
            rows = run_cells(cells, a.episodes, a.seed, a.jobs, not a.no_progress, log.add)
        except BaseException as e:
            log.close(sort=False)
            print(f"hipbi-bench: {'interrupted' if isinstance(e, KeyboardInterrupt) else 'failed'}"
                  f"; the {len(log.rows)} finished episodes are in {log.path}", file=sys.stderr)
            if isinstance(e, KeyboardInterrupt):
                return 130
            raise
        log.close()
        write_outputs(rows, a.out)
        if not a.no_plots:
            from hipbi_ros.bench import plots

            plots.make_all(rows, cells, a)
    finally:
        _OVERRIDES = {}
    print(table_markdown(rows))
    print(f"{len(cells)} cells x {a.episodes} episodes in {time.perf_counter() - t0:.1f} s; "
          f"results in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
