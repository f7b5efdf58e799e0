"""PNG outputs of hipbi-bench: episode paths, the box-speed ablation, the Panda study."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


COLORS = {"rmpflow": "tab:blue", "icem": "tab:red", "hipbi": "tab:green"}


def draw_world(ax, ctx) -> None:
    for c, h in zip(ctx.boxes.centers, ctx.boxes.half_extents):
        ax.add_patch(plt.Rectangle(c - h, *(2 * h), color="0.5"))
    for c, r in zip(ctx.spheres.centers, ctx.spheres.radii):
        ax.add_patch(plt.Circle(c, r, color="0.6"))


def episode_paths(env: str, cells: list, seed: int, path: str,
                  overrides: dict = None) -> None:
    """Paths of each method of ``env`` on one seed (the world drawn at its final state), with
    the run's ``--set`` ``overrides``."""
    from hipbi_ros.bench.episode import run_episode
    from hipbi_ros.scenario import build, build_world, scenario_params

    chosen = {}
    for c in cells:  # the longest look-ahead of each method, sync before async
        if c.env == env and c.speed is None:
            k = (c.method, c.mode)
            if k not in chosen or c.lookahead > chosen[k].lookahead:
                chosen[k] = c
    if not chosen:
        return
    fig, ax = plt.subplots(figsize=(6, 6))
    params = scenario_params(env, dict(overrides or {}))
    ctx = None
    for (m, mode), c in sorted(chosen.items()):
        scen = build(params, lookahead=max(c.lookahead, 1))
        world = build_world(params)
        r = run_episode(world, scen, m, "sync" if m == "rmpflow" else mode, seed)
        ctx = world.context()
        ls = "-" if mode in ("sync", "-") else "--"
        lab = m if m == "rmpflow" else f"{m} LA{c.lookahead} {mode}"
        ax.plot(r.path[:, 0], r.path[:, 1], ls, color=COLORS[m], lw=1.2,
                label=f"{lab}: {'reached' if r.success else 'failed'}, "
                      f"{'safe' if r.safe else 'collision'}")
        ax.plot(*r.path[0], "o", color="orange", ms=8)
    draw_world(ax, ctx)
    ax.plot(*ctx.goal, "o", color="green", ms=8)
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{env}, seed {seed} (final obstacle positions)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def ablation_speed(rows: list, path: str) -> None:
    """Success and safety vs box speed (paper's ablation figure)."""
    sub = [r for r in rows if r["env"] == "box" and r.get("speed") is not None]
    if len({r["speed"] for r in sub}) < 2:
        return
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    keys = sorted({(r["method"], r["lookahead"], r["mode"]) for r in sub})
    for m, la, mode in keys:
        rs = sorted((r for r in sub if (r["method"], r["lookahead"], r["mode"]) == (m, la, mode)),
                    key=lambda r: r["speed"])
        v = [r["speed"] for r in rs]
        lab = m if m == "rmpflow" else f"{m} LA{la} {mode}"
        ls = "--" if mode == "async" else "-"
        axes[0].plot(v, [r["suc"] for r in rs], ls, marker="o", color=COLORS[m], label=lab)
        axes[1].plot(v, [r["safe"] for r in rs], ls, marker="o", color=COLORS[m], label=lab)
    for ax, t in zip(axes, ("success rate [%]", "safety rate [%]")):
        ax.set_xlabel("box speed [px/step]")
        ax.set_ylabel(t)
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def panda_success(rows: list, path: str) -> None:
    """Success (and safety) vs number of spheres, static and dynamic (paper's Panda figure)."""
    sub = [r for r in rows if r.get("obstacles") is not None]
    if not sub:
        return
    envs = sorted({r["env"] for r in sub}, reverse=True)
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 4), squeeze=False)
    for ax, env in zip(axes[0], envs):
        lines = sorted({(r["method"], r["lookahead"]) for r in sub if r["env"] == env},
                       key=lambda ml: (ml[0] != "rmpflow", ml[1]))
        several = len({la for m, la in lines if m == "hipbi"}) > 1
        for m, la in lines:
            rs = sorted((r for r in sub if r["env"] == env and r["method"] == m
                         and r["lookahead"] == la), key=lambda r: r["obstacles"])
            k = [r["obstacles"] for r in rs]
            name = f"{m} LA {la}" if m == "hipbi" and several else m
            color = COLORS.get(m, "k")
            alpha = 1.0 if m != "hipbi" or not several else 0.45 + 0.55 * (
                la / max(l for mm, l in lines if mm == "hipbi"))
            ax.plot(k, [r["suc"] for r in rs], "-o", color=color, alpha=alpha,
                    label=f"{name} success")
            ax.plot(k, [r["safe"] for r in rs], ":x", color=color, alpha=alpha,
                    label=f"{name} safety")
        ax.set_title(env)
        ax.set_xlabel("number of spheres")
        ax.set_ylabel("rate [%]")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def make_all(rows: list, cells: list, args) -> None:
    out = args.out
    os.makedirs(out, exist_ok=True)
    for env in ("box", "maze"):
        if any(c.env == env for c in cells):
            episode_paths(env, cells, args.seed, os.path.join(out, f"episodes_{env}.png"),
                          getattr(args, "overrides", None))
    ablation_speed(rows, os.path.join(out, "ablation_speed.png"))
    panda_success(rows, os.path.join(out, "panda_success.png"))
    if any(c.env.startswith("panda") for c in cells):
        try:
            from hipbi_ros.bench.panda import render_episode_strip
        except ImportError:
            return
        from hipbi_ros.bench.cli import _panda

        for m in ("rmpflow", "hipbi"):
            mine = [c for c in cells if c.method == m and c.env.startswith("panda")]
            if not mine:
                continue
            # The first Panda env's most crowded cell, at its longest look-ahead.
            env = mine[0].env
            k = max(c.obstacles for c in mine if c.env == env)
            la = max(c.lookahead for c in mine if c.env == env)
            _, config, _ = _panda(env, la)
            render_episode_strip(m, env.split("_")[1], k, args.seed,
                                 os.path.join(out, f"panda_{m}_frames.png"), config=config)
