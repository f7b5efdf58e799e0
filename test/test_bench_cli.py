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
