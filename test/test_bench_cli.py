"""``hipbi-bench`` end to end with tiny sizes, and its argument errors (exit code 2)."""

from __future__ import annotations

import csv
import json

import pytest

import hipbi_ros.scenario
from hipbi_ros.bench import cli

REQUIRED = ("env", "method", "lookahead", "mode", "episodes", "seed", "suc", "safe",
            "l2d_mean", "l2d_std", "ts_mean", "ts_std")
MAX_STEPS = 30


@pytest.fixture
def small_worlds(monkeypatch):
    """Every scenario the bench builds gets ``world.max_steps = 30``."""
    original = hipbi_ros.scenario.scenario_params

    def small(scenario, overrides=None):
        return original(scenario, dict(overrides or {}, **{"world.max_steps": MAX_STEPS}))

    monkeypatch.setattr(hipbi_ros.scenario, "scenario_params", small)
    monkeypatch.setattr(cli, "_CACHE", {})  # no scenario built by another test


ARGS = ["--env", "box", "--method", "rmpflow,hipbi", "--lookahead", "5", "--mode", "sync,async",
        "--episodes", "1", "--jobs", "1", "--no-progress", "--speed", "0"]


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    """Run the bench once for the module (module-scoped monkeypatching by hand)."""
    mp = pytest.MonkeyPatch()
    original = hipbi_ros.scenario.scenario_params
    mp.setattr(hipbi_ros.scenario, "scenario_params",
               lambda s, o=None: original(s, dict(o or {}, **{"world.max_steps": MAX_STEPS})))
    mp.setattr(cli, "_CACHE", {})
    out = tmp_path_factory.mktemp("bench")
    try:
        code = cli.main(ARGS + ["--out", str(out)])
    finally:
        mp.undo()
    return code, out


def test_bench_writes_results_json_with_the_required_fields(bench_run):
    code, out = bench_run
    assert code == 0
    rows = json.loads((out / "results.json").read_text())
    assert [(r["method"], r["mode"], r["lookahead"]) for r in rows] == [
        ("rmpflow", "-", 0), ("hipbi", "sync", 5), ("hipbi", "async", 5)]
    for r in rows:
        missing = [k for k in REQUIRED if k not in r]
        assert not missing, missing
        assert r["env"] == "box" and r["episodes"] == 1 and r["seed"] == 0
        assert r["speed"] == 0.0
        assert 0.0 <= r["suc"] <= 100.0 and 0.0 <= r["safe"] <= 100.0
        assert 0 < r["ts_mean"] <= MAX_STEPS  # the small world was used
        assert r["l2d_mean"] >= 0 and r["l2d_std"] == 0.0 and r["ts_std"] == 0.0


def test_bench_writes_results_csv_matching_the_json(bench_run):
    _, out = bench_run
    rows = json.loads((out / "results.json").read_text())
    with open(out / "results.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows)
    assert set(REQUIRED) <= set(table[0])
    for r, c in zip(rows, table):
        assert c["method"] == r["method"] and c["mode"] == r["mode"]
        assert float(c["l2d_mean"]) == pytest.approx(r["l2d_mean"])
        assert float(c["suc"]) == pytest.approx(r["suc"])


def test_bench_writes_table1_markdown(bench_run):
    _, out = bench_run
    md = (out / "table1.md").read_text()
    assert "### 2D box" in md
    assert "| RMPflow @ 0 px/step | 1 |" in md
    assert "HiPBI (LA 5, S)" in md and "HiPBI (LA 5, A)" in md


def test_bench_same_seed_same_numbers(small_worlds, tmp_path, bench_run):
    _, out = bench_run
    code = cli.main(ARGS + ["--out", str(tmp_path), "--no-plots"])
    assert code == 0
    keys = ("suc", "safe", "l2d_mean", "ts_mean", "latency")
    a = json.loads((out / "results.json").read_text())
    b = json.loads((tmp_path / "results.json").read_text())
    assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b]


@pytest.mark.parametrize(
    "argv,match",
    [
        (["--env", "moon"], r"--env: unknown value 'moon'; expected one of box, maze"),
        (["--method", "rmpflow,mppi"], r"--method: unknown value 'mppi'"),
        (["--mode", "later"], r"--mode: unknown value 'later'"),
        (["--lookahead", "0"], r"--lookahead: expected look-aheads >= 1, got 0"),
        (["--lookahead", "5,x"], r"--lookahead: cannot read 'x' as int"),
        (["--episodes", "0"], r"--episodes: expected >= 1, got 0"),
        (["--jobs", "0"], r"--jobs: expected >= 1, got 0"),
        (["--speed", "-1"], r"--speed: expected speeds >= 0, got -1"),
        (["--set", "world.speed"], r"--set: expected KEY=VALUE, got 'world.speed'"),
        (["--set", "world.sped=3"],
         r"--set world.sped: not a parameter of the box scenario; closest: world.speed"),
        (["--set", "world.speed=fast"],
         r'--set world.speed: expected a number \(config/box.yaml has 5.0\), got "fast"'),
        (["--set", "world.speed=[1"], r"--set world.speed: '\[1' is not a YAML value"),
        (["--set", "world.speed={a: 1}"], r"--set world.speed: expected a number, a string"),
        (["--set", "seed=3"], r"--set seed: set by --seed, not by --set"),
        (["--set", "hipbi.horizon=10"], r"--set hipbi.horizon: set by --lookahead"),
        (["--set", "world.speed=1", "--speed", "2"],
         r"--set world.speed: the box speed is set by --speed"),
        (["--set", "model.v_max=-1"],
         r"--set \(env box\): v_max: expected a value in \(0.0, inf\], got -1"),
        (["--env", "box,panda_dynamic", "--set", "world.travel=[0.1]"],
         r"--set world.travel: expected a number \(config/box.yaml has 100.0\)"),
        (["--env", "panda_dynamic", "--set", "world.speed=[0.3,0.1]"],
         r"--set \(env panda_dynamic\): speed\[1\]: expected a value in \[0.3, inf\], got 0.1"),
        (["--env", "box,maze", "--set", "world.travel=50"],
         r"--set world.travel: not a parameter of the maze scenario"),
    ],
)
def test_bad_options_exit_with_code_2_naming_the_option(argv, match, capsys, tmp_path):
    import re

    code = cli.main(["--env", "box", "--episodes", "1", "--out", str(tmp_path / "x")] + argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("hipbi-bench: error: ")
    assert re.search(match, err), err
    assert not (tmp_path / "x").exists()  # nothing was run or written


def test_set_overrides_reach_the_episodes_the_rows_and_the_tables(small_worlds, tmp_path):
    """``--set model.v_max=2`` slows the particle: the same seed ends elsewhere, and every
    output says which parameter was overridden (and drops the paper's numbers)."""
    def argv(jobs=1):
        return ["--env", "box", "--method", "rmpflow", "--episodes", "1", "--jobs", str(jobs),
                "--no-progress", "--no-plots"]

    assert cli.main(argv() + ["--out", str(tmp_path / "base")]) == 0
    assert cli.main(argv() + ["--set", "model.v_max=2", "--out", str(tmp_path / "slow")]) == 0
    base = json.loads((tmp_path / "base" / "results.json").read_text())[0]
    slow = json.loads((tmp_path / "slow" / "results.json").read_text())[0]
    assert base["overrides"] == {} and slow["overrides"] == {"model.v_max": 2}
    assert slow["l2d_mean"] > base["l2d_mean"] + 1.0  # 30 steps at 2 px/step get less far
    with open(tmp_path / "slow" / "results.csv", newline="") as f:
        assert json.loads(next(csv.DictReader(f))["overrides"]) == {"model.v_max": 2}
    md = (tmp_path / "slow" / "table1.md").read_text()
    assert "Scenario overrides (--set): model.v_max=2" in md
    assert "| RMPflow | 1 |" in md and md.rstrip().endswith("| - | - | - | - |")
    assert "198.9" in (tmp_path / "base" / "table1.md").read_text()  # the paper's L2D
    assert cli._OVERRIDES == {}  # nothing left for the next run in this process
    # The forked workers plan with the overrides too.
    assert cli.main(argv(2) + ["--set", "model.v_max=2", "--out", str(tmp_path / "two")]) == 0
    forked = json.loads((tmp_path / "two" / "results.json").read_text())[0]
    assert forked["l2d_mean"] == slow["l2d_mean"] and forked["ts_mean"] == slow["ts_mean"]


def test_set_overrides_reach_the_panda_scene(monkeypatch):
    monkeypatch.setattr(cli, "_CACHE", {})
    monkeypatch.setattr(cli, "_OVERRIDES", {"world.travel": 0.3, "world.speed": [0.2, 0.4]})
    scen, config, scene = cli._panda("panda_dynamic")
    assert config.scene.travel == 0.3 and tuple(config.scene.speed) == (0.2, 0.4)
    assert scene.config.travel == 0.3


def _args(*argv):
    return cli.parser().parse_args(list(argv))


def test_panda_cells_plan_at_the_scenarios_lookahead_unless_told():
    cells = cli.cells_from_args(_args("--env", "panda_static", "--obstacles", "0,2"))
    assert [(c.method, c.lookahead, c.mode, c.obstacles) for c in cells] == [
        ("rmpflow", 25, "-", 0), ("rmpflow", 25, "-", 2), ("hipbi", 25, "async", 0),
        ("hipbi", 25, "async", 2)]
    cells = cli.cells_from_args(_args("--env", "panda_dynamic", "--obstacles", "0,3",
                                      "--lookahead", "25,50"))
    assert [(c.method, c.lookahead, c.obstacles) for c in cells] == [
        ("rmpflow", 25, 3), ("hipbi", 25, 3), ("hipbi", 50, 3)]  # dynamic: no 0 spheres
    # The planar worlds keep Table I's look-aheads by default.
    assert sorted({c.lookahead for c in cli.cells_from_args(_args("--env", "box"))}) == [
        0, 25, 50, 75]


def test_a_panda_cells_lookahead_reaches_its_planner(monkeypatch):
    monkeypatch.setattr(cli, "_CACHE", {})
    own = cli._panda("panda_static")[1]
    longer = cli._panda("panda_static", 50)[1]
    assert own.hipbi.horizon == 25 and longer.hipbi.horizon == 50
    assert cli._panda("panda_static", 25)[1].hipbi == own.hipbi  # the scenario's own


def test_panda_table_names_the_lookahead_when_several_run():
    rows = [dict(env="panda_static", method=m, lookahead=la, obstacles=1, episodes=1, suc=100.0,
                 safe=100.0, l2d_mean=0.05, ts_mean=300.0)
            for m, la in (("rmpflow", 25), ("hipbi", 25), ("hipbi", 50))]
    md = cli.table_markdown(rows)
    assert "| panda_static | rmpflow | 1 |" in md
    assert "| panda_static | hipbi (LA 25) | 1 |" in md and "| hipbi (LA 50) | 1 |" in md
    assert "| panda_static | hipbi | 1 |" in cli.table_markdown(rows[:2])


def test_bench_writes_every_episode_to_episodes_csv(bench_run):
    _, out = bench_run
    rows = json.loads((out / "results.json").read_text())
    with open(out / "episodes.csv", newline="") as f:
        eps = list(csv.DictReader(f))
    assert len(eps) == sum(r["episodes"] for r in rows)
    for r in rows:
        mine = [e for e in eps if (e["method"], e["mode"], int(e["lookahead"])) ==
                (r["method"], r["mode"], r["lookahead"])]
        assert [int(e["seed"]) for e in mine] == list(range(r["seed"], r["seed"] + r["episodes"]))
        assert 100.0 * sum(e["success"] == "True" for e in mine) / len(mine) == r["suc"]
        assert 100.0 * sum(e["safe"] == "True" for e in mine) / len(mine) == r["safe"]
        assert sum(float(e["l2d"]) for e in mine) / len(mine) == pytest.approx(r["l2d_mean"])
        assert sum(float(e["ts"]) for e in mine) / len(mine) == pytest.approx(r["ts_mean"])


def test_an_interrupted_run_keeps_the_episodes_it_finished(small_worlds, tmp_path, monkeypatch,
                                                          capsys):
    real, calls = cli.run_task, []

    def run_task(task):
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C during the third episode
        return real(task)

    monkeypatch.setattr(cli, "run_task", run_task)
    code = cli.main(["--env", "box", "--method", "rmpflow", "--episodes", "4", "--jobs", "1",
                     "--no-progress", "--no-plots", "--out", str(tmp_path)])
    assert code == 130
    with open(tmp_path / "episodes.csv", newline="") as f:
        eps = list(csv.DictReader(f))
    assert [int(e["seed"]) for e in eps] == [0, 1]
    assert all(e["method"] == "rmpflow" and float(e["l2d"]) > 0 for e in eps)
    assert "interrupted; the 2 finished episodes are in" in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()  # no summary of a partial run
