"""Fault: bad parameters. Each node refuses to start with ONE line naming the parameter (or
the file) and what is accepted, and exit code 2: a missing or malformed ``--params-file``, an
unknown parameter, a value out of range. The processes run in parallel (start-up is import
time); no DDS traffic is involved before the refusal.
"""

import subprocess

import pytest

import faults as F

DOMAIN = 38
BAD_YAML = "/**:\n  ros__parameters:\n    controller: [rate: 5\n"
CASES = [
    # (node, args, words the one line must contain)
    ("controller", ["--params-file", "{missing}"], ["--params-file", "{missing}", "expected"]),
    ("controller", ["--params-file", "{bad}"], ["--params-file", "{bad}", "malformed YAML"]),
    ("controller", ["-p", "controller.bogus_rate:=5.0"],
     ["controller.bogus_rate", "unknown parameter", "accepted"]),
    ("controller", ["-p", "controller.state_timeout:=-1.0"],
     ["controller.state_timeout", "[0.001, 10.0]", "-1.0"]),
    ("controller", ["-p", "controller.limit_margin:=0.7"],
     ["controller.limit_margin", "[0.0, 0.45]", "0.7"]),
    ("planner", ["--params-file", "{missing}"], ["--params-file", "{missing}"]),
    ("planner", ["-p", "planner.rate:=0.0"], ["planner.rate", "[0.1, 1000.0]"]),
    ("sim_bridge", ["--params-file", "{bad}"], ["--params-file", "malformed YAML"]),
    ("sim_bridge", ["-p", "sim.rate:=1e6"], ["sim.rate", "[1.0, 5000.0]"]),
    ("recorder", ["--params-file", "{missing}"], ["--params-file", "{missing}"]),
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("params")
    bad = d / "bad.yaml"
    bad.write_text(BAD_YAML)
    paths = {"missing": str(d / "missing.yaml"), "bad": str(bad)}
    procs = []
    for node, args, _ in CASES:
        extra = [a.format(**paths) for a in args]
        if node == "recorder":
            extra += ["-p", f"recorder.output:={d / 'bag'}"]
        procs.append(subprocess.Popen(
            [F.PY, "-m", F.NODES[node], "--ros-args", *extra], env=F.ros_env(DOMAIN),
            cwd=F.ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    out = [(p.communicate(timeout=60)[0], p.returncode) for p in procs]
    return out, paths


@pytest.mark.parametrize("k", range(len(CASES)), ids=[f"{c[0]}:{' '.join(c[1])}"
                                                      for c in CASES])
def test_bad_parameter_is_refused_with_one_line_naming_it(runs, k):
    (text, rc), paths = runs[0][k], runs[1]
    node, _, words = CASES[k]
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert rc == 2, (rc, text)
    assert len(lines) == 1, text
    assert lines[0].startswith(f"{node}: refusing to start: "), lines[0]
    for w in words:
        assert w.format(**paths) in lines[0], (w, lines[0])


def test_live_changes_of_the_fail_safe_parameters_are_checked_and_applied():
    import rclpy
    from rclpy.parameter import Parameter

    from hipbi_ros.nodes.controller import Controller

    rclpy.init(args=["--ros-args", "-p", "scenario:=box"], domain_id=DOMAIN)
    node = Controller()
    try:
        (res,) = node.set_parameters([Parameter("controller.limit_margin", value=0.6)])
        assert not res.successful and "controller.limit_margin" in res.reason, res.reason
        (res,) = node.set_parameters([Parameter("controller.state_timeout", value=0.2)])
        assert res.successful
        assert node.supervisor.config.state_timeout == 0.2
        (res,) = node.set_parameters([Parameter("controller.jerk_limit", value=3.0)])
        assert res.successful and node.supervisor.limits.j_max[0] == 3.0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def test_the_bringup_refuses_a_bad_parameter_with_one_line_naming_it(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([F.PY, "-m", "hipbi_ros.demo", "--scenario", "box", "--out", str(out),
                        "-p", "hipbi.population:=32"], env=F.ros_env(DOMAIN), cwd=F.ROOT,
                       capture_output=True, text=True, timeout=120)
    lines = [ln for ln in (p.stdout + p.stderr).splitlines()
             if ln.strip() and "pybullet build time" not in ln]
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert len(lines) == 1 and "Traceback" not in p.stderr, lines
    assert lines[0].startswith("hipbi-demo: ") and "exited with code 2" in lines[0], lines[0]
    assert "hipbi.population: unknown parameter" in lines[0], lines[0]
    assert "did you mean hipbi.icem.population" in lines[0], lines[0]
    # An out folder that already holds a bag: refused the same way, before any node starts.
    (tmp_path / "old" / "bag").mkdir(parents=True)
    p = subprocess.run([F.PY, "-m", "hipbi_ros.demo", "--scenario", "box", "--out",
                        str(tmp_path / "old")],
                       env=F.ros_env(DOMAIN), cwd=F.ROOT, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and p.stdout.startswith("hipbi-demo: out: "), (p.stdout, p.stderr)
    assert "exists; choose a new --out" in p.stdout and "Traceback" not in p.stderr
