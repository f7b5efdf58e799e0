"""Fault: the bringup (``hipbi-demo``) is interrupted mid-episode while recording.

Ctrl-C (SIGINT to the bringup's process group, as a terminal sends it) and SIGTERM: the
bringup stops the nodes in order - the controller first, which brakes its reference to rest
and publishes a final zero-velocity command, the recorder last - and exits 130. SIGKILL of the
bringup: every node gets SIGTERM from the kernel (parent-death signal) and stops by itself.
In all three cases the bag reads back whole: ``metadata.yaml`` written, message counts equal
in the metadata, the rosbags reader and the mcap reader (whose summary section proves the
file was closed), and no node is left running.
"""

import os
import signal
import subprocess
import time
import warnings

import numpy as np
import pytest

import faults as F

CASES = {"sigint": (signal.SIGINT, 34), "sigterm": (signal.SIGTERM, 35),
         "sigkill": (signal.SIGKILL, 37)}


def _children(pid: int) -> list:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()[-120:]
    except OSError:
        return "?"


def _log_tails(out: str, lines: int = 15) -> str:
    """The last lines of each node's log (which node hung, and where it was)."""
    logs = os.path.join(out, "logs")
    parts = []
    for name in sorted(os.listdir(logs)) if os.path.isdir(logs) else []:
        with open(os.path.join(logs, name), errors="replace") as f:
            parts.append(f"--- {name}\n" + "".join(f.readlines()[-lines:]))
    return "\n".join(parts)


@pytest.mark.parametrize("case", list(CASES))
def test_interrupted_bringup_leaves_a_whole_bag_and_no_process(tmp_path, case):
    sig, domain = CASES[case]
    out = str(tmp_path / "run")
    probe = F.Probe(F.ros_env(domain))
    cmd = [F.PY, "-m", "hipbi_ros.demo", "--scenario", "box", "--seed", "0", "--out", out,
           "--duration", "60"]
    for o in F.RATES:
        cmd += ["-p", o]
    demo = subprocess.Popen(cmd, env=F.ros_env(domain), cwd=F.ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, process_group=0)
    try:
        probe.wait_event("start", 40)
        time.sleep(1.5)
        kids = _children(demo.pid)
        assert len(kids) == 4, kids
        names = {k: _cmdline(k) for k in kids}
        os.killpg(demo.pid, sig)  # the bringup's group only: the nodes have their own
        rc = demo.wait(30)
        t_end = time.monotonic() + 20
        while any(_running(k) for k in kids) and time.monotonic() < t_end:
            time.sleep(0.1)
        left = [k for k in kids if _running(k)]
    finally:
        if demo.poll() is None:
            demo.kill()
        for k in _children(demo.pid):
            os.kill(k, signal.SIGKILL)
        probe.close()
    text = demo.stdout.read()
    assert not left, (f"nodes still running 20 s after the bringup's {case}: "
                      + "; ".join(f"{k} ({names[k]})" for k in left) + "\n" + _log_tails(out))
    # A node that needed its stop deadline (lifecycle.arm_stop_deadline) did stop, but hung
    # first: say so, with where it hung, in the run's warnings summary.
    for name in sorted(os.listdir(os.path.join(out, "logs"))):
        log = open(os.path.join(out, "logs", name), errors="replace").read()
        if "Timeout (" in log and "most recent call first" in log:
            warnings.warn(f"{case}: {name} hung in its stop and was ended by the stop deadline:"
                          f"\n{log[log.index('Timeout ('):][:3000]}")
    assert rc == (-signal.SIGKILL if sig == signal.SIGKILL else 130), (rc, text[-2000:])
    bag = F.check_bag_whole(os.path.join(out, "bag"))
    evs = [e["event"] for e in F.events(bag)]
    assert "start" in evs and "done" not in evs, evs
    for name in ("controller", "planner", "sim_bridge", "recorder"):
        log = open(os.path.join(out, "logs", f"{name}.log")).read()
        assert "Traceback" not in log, (name, log[-3000:])
    assert "bag closed" in open(os.path.join(out, "logs", "recorder.log")).read()
    if sig != signal.SIGKILL:
        assert "interrupted" in text and "readable" in text, text[-1000:]
        log = open(os.path.join(out, "logs", "controller.log")).read()
        assert "stopped: final command published" in log, log[-2000:]
        cmds = [m.data for _, m in bag["msgs"]["/hipbi/command"]]
        assert np.all(np.array(cmds[-1]) == 0.0), f"last command {cmds[-1]}"
        t, qd, a = F.references(bag)
        assert np.all(qd[-1] == 0.0)
        assert np.all(np.abs(a) <= 6.0 * 12.5**2 + 1e-6), "braked within the limits"
        print(f"\n{case}: last commands {np.round(np.abs(np.array(cmds[-6:])).max(axis=1), 2)}"
              f", bag {sum(bag['counts'].values())} messages, whole")


# The last resort behind every node's stop (lifecycle.arm_stop_deadline): a process stuck in
# its teardown ends after the deadline, with every thread's stack in its log.
STUCK = """
import os, signal, sys, time
from hipbi_ros.nodes import lifecycle
lifecycle.STOP_DEADLINE_S = 1.0
def stuck_in_teardown():
    time.sleep(60)
if sys.argv[1] == "signal":  # a node with its own stop handler (controller, recorder)
    lifecycle.install_stop_handlers(lambda: print("on_stop ran", flush=True))
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.01)  # the handler runs here
else:  # a node stopped by rclpy's handler (planner, bridge): the context shuts down
    import rclpy
    rclpy.init()
    lifecycle.watch_for_shutdown(period=0.02)
    rclpy.shutdown()
stuck_in_teardown()
"""


@pytest.mark.parametrize("how", ["signal", "shutdown"])
def test_a_stop_stuck_in_teardown_ends_after_the_deadline_naming_where(how):
    t0 = time.monotonic()
    p = subprocess.run([F.PY, "-c", STUCK, how], env=F.ros_env(39), cwd=F.ROOT,
                       capture_output=True, text=True, timeout=30)
    took = time.monotonic() - t0
    assert p.returncode == 1, (p.returncode, p.stdout, p.stderr[-2000:])
    assert "Timeout (0:00:01)!" in p.stderr and "stuck_in_teardown" in p.stderr, p.stderr
    assert took < 25, took  # 1 s deadline (plus the interpreter's and rclpy's start)
    if how == "signal":
        assert "on_stop ran" in p.stdout, p.stdout


def test_the_stop_deadline_is_armed_once_and_leaves_a_quick_stop_alone():
    script = ("from hipbi_ros.nodes import lifecycle\n"
              "lifecycle.arm_stop_deadline(2.0)\n"
              "lifecycle.arm_stop_deadline(0.1)  # kept: the first deadline\n"
              "import time; time.sleep(0.5); print('exited normally')\n")
    p = subprocess.run([F.PY, "-c", script], cwd=F.ROOT, capture_output=True, text=True,
                       timeout=30, env=F.ros_env(39))
    assert p.returncode == 0 and "exited normally" in p.stdout, (p.stdout, p.stderr)
    assert "Timeout" not in p.stderr, p.stderr
