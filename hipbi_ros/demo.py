"""One-command bringup (``hipbi-demo``): the stack as separate processes, one seeded episode.

Starts the recorder, planner, controller and sim_bridge as separate processes
(``python -m ...``; no ``ros2`` CLI or launch needed) over DDS on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a fixed ``ROS_DOMAIN_ID`` are set for every
process) - the bridge last, once the recorder has joined the planner's and the controller's
topics, so that the bag holds the whole episode - waits for the bridge's ``done`` event (or ``--duration`` seconds), stops every
process with SIGINT (SIGKILL only after a timeout, reported), reads the bag back and writes
the files below. Interrupted (Ctrl-C or SIGTERM to the bringup), it stops the nodes the same
way - controller first (it brakes to rest), recorder last (it drains and closes the bag) -
and exits 130 with a complete, readable bag; the nodes run in their own process group and
get SIGTERM if the bringup itself dies.

- ``OUT/bag/``: the rosbag2 bag (MCAP), ``OUT/logs/<node>.log``;
- ``OUT/summary.json``: success, safety, collisions, L2D, time steps, achieved controller /
  planner / bridge rates (from the bag's log times), latencies (from ``/diagnostics``),
  exit codes;
- ``OUT/temperatures.png``: temperatures over time and the robot's path;
- ``OUT/frame.png``: a rendered frame of the scene (Panda scenes, when the bridge renders).

Usage: ``hipbi-demo --scenario panda_dynamic --seed 0 --out runs/demo [-p name:=value ...]``.
:func:`run` is the same as a function (the tests call it).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from typing import Optional

from hipbi_ros.core.exceptions import HipbiError

# Start order: the recorder first; the planner and the controller; the bridge (whose episode
# starts with the first plan and reference) only once the recorder has joined their topics, so
# that the bag holds the whole episode even when discovery is slow under load.
NODES = (
    ("recorder", "hipbi_ros.nodes.recorder"),
    ("planner", "hipbi_ros.nodes.planner"),
    ("controller", "hipbi_ros.nodes.controller"),
    ("sim_bridge", "sim_bridge.bridge_node"),
)
# The slow planner must never starve the fast loops (on a robot: RT priority for the
# controller); on a shared 2-core machine a lower priority for the planner does that.
NICE = {"planner": 5}
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def ros_env(domain_id: Optional[int] = None) -> dict:
    """The environment of every process: DDS discovery on this host, a fixed domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    from hipbi_ros.nodes.lifecycle import dds_defaults

    return dds_defaults(env)


def _child_setup(n: int):
    """Run in each child before exec: its own process group (a Ctrl-C in the terminal reaches
    only the bringup, which then stops the nodes in order), SIGTERM when the bringup dies
    (even by SIGKILL: the recorder still closes its bag), and the nice level ``n``."""

    def setup():
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # not Linux: no parent-death signal
            pass
        if n:
            os.nice(n)

    return setup


def _command_topic(params_file: str, overrides: Optional[list]) -> str:
    from hipbi_ros import scenario as scen
    from hipbi_ros.nodes.params import NODE_PARAMETERS

    name = "controller.command_topic"
    for o in reversed(overrides or []):
        if o.startswith(name + ":="):
            return o.split(":=", 1)[1]
    return str(scen.load_params(params_file).get(name, NODE_PARAMETERS[name].default))


class StartError(RuntimeError):
    """A node exited, or did not get ready, before the episode began (most often: it refused
    a parameter; the message carries its one-line reason)."""


def _exit_reason(log_dir: str, name: str) -> str:
    """Why node ``name`` exited: its refusal line, else its log's last line."""
    try:
        with open(os.path.join(log_dir, f"{name}.log"), errors="replace") as f:
            lines = [ln.strip() for ln in f if ln.strip()]
    except OSError:
        return "no log"
    refusals = [ln for ln in lines if "refusing to start:" in ln]
    return (refusals or lines or ["empty log"])[-1]


def _wait_log(path: str, texts: list, procs: dict, timeout: float = 40.0) -> None:
    """Wait until every one of ``texts`` is in the log file ``path``.

    Raises:
        StartError: a process exited (naming it, its exit code and its reason), or the texts
            did not appear within ``timeout`` [s].
    """
    log_dir = os.path.dirname(path)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with open(path, errors="replace") as f:
            log = f.read()
        if all(t in log for t in texts):
            return
        dead = {n: p.poll() for n, p in procs.items() if p.poll() is not None}
        if dead:
            raise StartError("; ".join(
                f"{n} exited with code {c} before the episode began: {_exit_reason(log_dir, n)}"
                for n, c in dead.items()) + f" (logs in {log_dir})")
        time.sleep(0.05)
    missing = [t for t in texts if t not in log]
    raise StartError(f"{path}: no {missing} within {timeout:g} s")


class _Interrupted(KeyboardInterrupt):
    """SIGTERM to the bringup: handled like Ctrl-C (stop every node in order)."""


def _on_sigterm(*_):
    raise _Interrupted("SIGTERM")


def _stop(procs: dict, timeout: float = 10.0) -> dict:
    """SIGINT each process (in the given order), wait; SIGKILL after ``timeout``."""
    codes = {}
    for name, p in procs.items():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            codes[name] = p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = f"killed after {timeout:g} s"
            p.wait()
    return codes


def _float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def run(scenario: str = "box", seed: int = 0, out: str = "runs/demo",
        duration: float = 120.0, overrides: Optional[list] = None,
        params_file: Optional[str] = None, domain_id: Optional[int] = None) -> dict:
    """Run one episode (see module docstring) and return the summary dict.

    Args:
        scenario: a scenario name (config/<scenario>.yaml).
        seed: episode seed (``-p seed:=S`` for every node).
        out: output folder (created; OUT/bag must not exist).
        duration: wall-clock limit [s] for the episode.
        overrides: extra ``name:=value`` parameter overrides for every node.
        params_file: parameter file instead of the scenario's.
        domain_id: ROS_DOMAIN_ID (default: the environment's, else 60 + pid % 30).
    """
    from hipbi_ros import scenario as scen

    os.makedirs(os.path.join(out, "logs"), exist_ok=True)
    bag_dir = os.path.join(out, "bag")
    if os.path.exists(bag_dir):
        raise FileExistsError(f"out: {bag_dir} exists; choose a new --out")
    env = ros_env(domain_id)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                          "RMW_FASTRTPS_PUBLICATION_MODE")})
    params_file = params_file or scen.config_path(scenario)
    args = ["--params-file", params_file, "-p", f"scenario:={scenario}", "-p", f"seed:={seed}"]
    for o in overrides or []:
        args += ["-p", o]
    from hipbi_ros.nodes import topics

    command_topic = _command_topic(params_file, overrides)
    frame = os.path.abspath(os.path.join(out, "frame.png"))
    bridge_args = ["-p", f"sim.render_file:={frame}"] if scenario.startswith("panda") else []
    # The episode starts only once the recorder (with the controller and the planner) takes
    # the joint states: every state of the episode is in the bag.
    bridge_args += ["-p", "sim.min_state_subscribers:=3"]
    procs = {}
    t_launch = time.monotonic()
    import threading

    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    monitor = _Monitor()
    try:
        for name, module in NODES:
            extra = ["-p", f"recorder.output:={bag_dir}"] if name == "recorder" else args
            if name == "sim_bridge":
                extra = extra + bridge_args
            log = open(os.path.join(out, "logs", f"{name}.log"), "w")
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", module, "--ros-args", *extra],
                env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, process_group=0,
                preexec_fn=_child_setup(NICE.get(name, 0)))
            if name == "recorder":
                _wait_log(os.path.join(out, "logs", "recorder.log"), ["recording to"], procs)
            elif name == "controller":
                _wait_log(os.path.join(out, "logs", "recorder.log"),
                          [f"recording {t} " for t in (topics.TEMPERATURES, topics.REFERENCE,
                                                       command_topic)], procs)
        _, reason = monitor.wait_for_done(procs, duration)
        time.sleep(0.3)  # let the recorder receive the last messages
    finally:
        monitor.close()
        # The controller first (its last command is the final one), the recorder last.
        order = ["controller", "planner", "sim_bridge", "recorder"]
        try:  # a second Ctrl-C / SIGTERM must not cut the orderly stop short
            sigint = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
            if main_thread:
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
            codes = _stop({n: procs[n] for n in order if n in procs})
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, sigint)
                signal.signal(signal.SIGTERM, old_term)
    wall = time.monotonic() - t_launch
    from hipbi_ros import bag

    data = bag.read_bag(bag_dir)
    m = bag.metrics(data)
    bag.plot(data, os.path.join(out, "temperatures.png"), f"{scenario} seed {seed}")
    diag = m.pop("diagnostics")
    ctrl = diag.get("hipbi_ros: controller", {})
    plan = diag.get("hipbi_ros: planner", {})
    sim = diag.get("hipbi_ros: sim_bridge", {})
    rates = dict(m["rates_hz"], **m["stamp_rates_hz"])
    from hipbi_ros.nodes.params import NODE_PARAMETERS

    def conf(name):
        for o in overrides or []:
            if o.startswith(name + ":="):
                return float(o.split(":=")[1])
        p = scen.load_params(params_file)
        return float(p.get(name, NODE_PARAMETERS[name].default))

    summary = {
        "scenario": scenario,
        "seed": seed,
        "finished": m["finished"],
        "stop_reason": reason,
        "success": m["success"],
        "safe": m["safe"],
        "collisions": m["collisions"],
        "l2d": m["l2d"],
        "time_steps": m["time_steps"],
        "episode_s": m["episode_s"],
        "wall_s": wall,
        "rates_hz": {
            "controller": rates.get("/hipbi/reference", 0.0),
            "controller_configured": conf("controller.rate"),
            "planner": rates.get("/hipbi/temperatures", 0.0),
            "planner_configured": conf("planner.rate"),
            "sim_bridge": rates.get("/joint_states", 0.0),
            "sim_bridge_configured": conf("sim.rate"),
        },
        "latency_ms": {
            "state_to_command_mean": _float(ctrl.get("state_to_command_ms_mean")),
            "state_to_command_p99": _float(ctrl.get("state_to_command_ms_p99")),
            "controller_compute_mean": _float(ctrl.get("compute_ms_mean")),
            "controller_compute_max": _float(ctrl.get("compute_ms_max")),
            "planner_compute_mean": _float(plan.get("compute_ms_mean")),
            "command_age_at_bridge_mean": _float(sim.get("command_age_ms_mean")),
        },
        "temperatures": m.get("temperatures"),
        "topics": m["topics"],
        "exit_codes": codes,
        "bag": bag_dir,
    }
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    return summary


class _Monitor:
    """A small rclpy node in the demo process: graph checks and the bridge's events."""

    def __init__(self):
        import rclpy
        from std_msgs.msg import String

        from hipbi_ros.nodes import qos, topics

        self.rclpy = rclpy
        from rclpy.signals import SignalHandlerOptions

        # Plain Python signals here: Ctrl-C is a KeyboardInterrupt that run() turns into an
        # orderly stop of the nodes (rclpy's handler would only shut this monitor down).
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("hipbi_demo_monitor")
        self.done = False
        self.node.create_subscription(String, topics.EVENTS, self.events_callback,
                                      qos.EVENT_SUB)

    def events_callback(self, msg):
        if json.loads(msg.data).get("event") == "done":
            self.done = True

    def _dead(self, procs):
        return [n for n, p in procs.items() if p.poll() is not None]

    def wait_for_done(self, procs: dict, duration: float) -> tuple:
        """Spin until the bridge's ``done`` event, ``duration`` [s] or a process exits."""
        t_end = time.monotonic() + duration
        while time.monotonic() < t_end:
            self.rclpy.spin_once(self.node, timeout_sec=0.1)
            if self.done:
                return True, "done"
            dead = self._dead(procs)
            if dead:
                return False, f"exited early: {dead}"
        return False, "timeout"

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def main(argv=None):
    ap = argparse.ArgumentParser(prog="hipbi-demo", description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="panda_dynamic")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/demo")
    ap.add_argument("--duration", type=float, default=120.0, help="wall-clock limit [s]")
    ap.add_argument("--params-file", default=None)
    ap.add_argument("-p", dest="overrides", action="append", default=[],
                    metavar="NAME:=VALUE", help="parameter override for every node")
    args = ap.parse_args(argv)
    try:
        s = run(args.scenario, args.seed, args.out, args.duration, args.overrides,
                args.params_file)
    except KeyboardInterrupt as e:
        print(f"interrupted ({e or 'SIGINT'}): every node stopped; the bag "
              f"{os.path.join(args.out, 'bag')} is closed and readable", flush=True)
        return 130
    except (StartError, FileExistsError, HipbiError) as e:  # one line, no traceback
        print(f"hipbi-demo: {e}", flush=True)
        return 2
    print(json.dumps({k: s[k] for k in ("scenario", "seed", "success", "safe", "collisions",
                                        "l2d", "time_steps", "rates_hz", "latency_ms")},
                     indent=2))
    print(f"wrote {args.out}/summary.json, {args.out}/bag/, {args.out}/temperatures.png")
    return 0 if s["finished"] else 1


if __name__ == "__main__":
    sys.exit(main())
