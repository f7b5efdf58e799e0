"""Smoke test of ``hipbi-perf`` at tiny sizes: it runs end to end and writes ``perf.json`` with
every key issue 6 asks for. No timing is asserted (numbers depend on the machine and its load).
"""

import json
import os

import pytest

from hipbi_ros.bench import peers, perf

STAT = {"median", "p99", "n"}
PLANNER = STAT | {"population", "elites", "iterations", "horizon", "substeps",
                  "samples_per_cycle", "us_per_sample_step"}


def _run(tmp_path, *extra):
    out = str(tmp_path / "perf")
    assert perf.main(["--out", out, "--quick", "--table1", str(tmp_path / "no_table1"),
                      "--domain-id", os.environ.get("ROS_DOMAIN_ID", "97"), *extra]) == 0
    with open(os.path.join(out, "perf.json")) as f:
        return json.load(f)


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def test_quick_run_writes_every_section_with_medians_and_p99(tmp_path):
    r = _run(tmp_path, "--skip", "ros,peers")
    tick = r["controller_tick_us"]
    for scene in ("panda", "point_2d_maze"):
        assert STAT <= set(tick[scene]) and _is_number(tick[scene]["p99"])
    assert len(tick["panda"]["experts"]) == 8 and tick["panda"]["spheres"] == 5
    node = tick["panda"]["node_path"]  # the node's own tick: every replayed tick fused
    assert STAT <= set(node) and node["fused_ticks"] == node["n"] > 0
    assert tick["point_2d_maze"]["circles"] == 20
    for key in ("panda_la25_benchmark", "panda_la25_target", "maze_la75"):
        assert PLANNER <= set(r["planner_cycle_ms"][key]), key
    assert _is_number(r["rollout_us_per_sample_step"]["panda_la25_target"])
    assert r["ros_latency_ms"].startswith("not measured")
    assert "skipped" in r["ros"]
    assert "skipped" in r["peers"]
    assert r["table1_minutes"]["minutes"].startswith("not measured")
    mem = r["peak_memory_mb"]
    assert _is_number(mem["perf_process_mb"])
    assert _is_number(mem["panda_processes"]["planner_like_mb"])  # no node ran: a process did
    assert all({"target", "goal", "measured", "met"} <= set(t) for t in r["targets"])
    assert len(r["targets"]) >= 9
    assert r["profiles"]["panda_tick"] and {"function", "own_us"} <= set(
        r["profiles"]["panda_tick"][0])
    bd = r["profiles"]["panda_rollout_breakdown"]  # where a rollout step's time goes
    assert {"kinematics", "pullbacks_frame", "blend_solve", *tick["panda"]["experts"]} == set(
        bd["ns_per_state"]) and all(v >= 0 for v in bd["ns_per_state"].values())
    assert bd["ns_per_state"]["kinematics"] > 0 and bd["states"] > 0
    assert set(bd["rows_per_state"]) == {"spheres", "self_collision"}
    assert 0 <= bd["rows_per_state"]["self_collision"] <= bd["candidate_rows"]["self_collision"]
    assert {"cpu", "cores", "date_utc"} <= set(r["machine"])


def test_quick_ros_run_measures_latency_loop_rate_and_node_memory(tmp_path):
    pytest.importorskip("rclpy")
    r = _run(tmp_path, "--skip", "planner,peers,memory,table1")
    runs = {k: v for k, v in r["ros"].items() if isinstance(v, dict)}
    assert "maze" in runs, r["ros"]
    for name, ros in runs.items():
        assert ros.get("exit_codes") == {"controller": 0, "planner": 0}, (name, ros)
        assert STAT <= set(ros["state_to_command_ms"]), name
        loop = ros["controller_loop"]
        assert _is_number(loop["rate_hz"]) and {"median", "p99", "max"} <= set(loop["jitter_ms"])
        gap = loop["arrival_gap_ms"]  # the longest hold of delivery, and when
        assert gap["max"] >= loop["period_ms"]["median"] and 0 <= gap["at_s"] <= ros["recorded_s"]
        assert all(_is_number(v) for v in ros["peak_rss_mb"].values())
        assert r["peak_memory_mb"][f"nodes_{name}"] == ros["peak_rss_mb"]
        diag = ros["controller_diagnostics"]  # its NORMAL ticks went through the fused call
        assert 0 < int(diag["ticks_fused"]) <= int(diag["ticks"]), (name, diag)
    assert STAT <= set(r["ros_latency_ms"])


def test_absent_peers_are_skipped_with_an_install_hint(tmp_path):
    res = perf.run_peers({}, [(10, 3)], None, 1, str(tmp_path))
    assert "skipped" in res and "bench-requirements.txt" in res["skipped"]
    assert set(peers.available()) == {"fabrics", "pytorch_mppi"}
