"""Fault-injection tooling for ``test_fault_*.py``: the stack as real processes, a probe, a
fuzzer of malformed messages, bag read-back, and network namespaces.

Run as a script (``python test/faults.py probe|fuzz ...``) it is one of the helper processes:

- ``probe``: prints one JSON line per ``/sim/events`` message and per ``/diagnostics`` status
  (``{"t": monotonic [s], "kind": "event"|"diag", ...}``) so a test can follow an episode
  from outside (also from inside a network namespace, where the test process cannot look).
- ``fuzz``: publishes hypothesis-generated malformed messages into every input topic of the
  stack at a fixed rate per topic (see :func:`malformed`).

Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the test's fixed
``ROS_DOMAIN_ID`` (30-59), except inside the test's own network namespaces (SUBNET there).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Callable, Optional

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HERE = os.path.abspath(__file__)
PY = sys.executable
NODES = {
    "recorder": "hipbi_ros.nodes.recorder",
    "sim_bridge": "sim_bridge.bridge_node",
    "planner": "hipbi_ros.nodes.planner",
    "controller": "hipbi_ros.nodes.controller",
}
# Small rates for a loaded 2-core machine (like test_ros_stack.py), /diagnostics at 10 Hz. The
# planner keeps its scenario file's population (64 in the planar worlds): with 32 the box
# world at these rates collided in 4 of 26 seeded runs without any fault, with 64 in 1 of 25,
# each right after the box reversed at the end of its travel (README "Known gaps"); that was
# before the box's cost had the uncertainty band: with it, 0 of 60 runs at population 32.
RATES = ["controller.rate:=250.0", "planner.rate:=2.0", "sim.rate:=12.5",
         "diagnostics.period:=0.1"]
FUZZ_MARK = "fuzz"  # header.frame_id of every fuzzed message (to tell them apart in the bag)


def ros_env(domain: int, discovery: str = "LOCALHOST", **extra) -> dict:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE=discovery, ROS_DOMAIN_ID=str(domain),
               PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, env.get("PYTHONPATH", "")) if p)
    env.update({k: str(v) for k, v in extra.items()})
    return env


# ---------------------------------------------------------------------------------- the stack


class Probe:
    """The ``probe`` helper process and the records it printed (thread-safe list)."""

    def __init__(self, env: dict, prefix=(), log: Optional[str] = None):
        self.records = []
        self.lock = threading.Lock()
        self.proc = subprocess.Popen([*prefix, PY, HERE, "probe"], env=env, cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     text=True, process_group=0)
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()
        self.wait(lambda: any(r["kind"] == "ready" for r in self.snapshot()), 30.0,
                  "the probe to start")

    def _read(self):
        for line in self.proc.stdout:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            with self.lock:
                self.records.append(rec)

    def snapshot(self) -> list:
        with self.lock:
            return list(self.records)

    def events(self, name: Optional[str] = None) -> list:
        return [r for r in self.snapshot()
                if r["kind"] == "event" and (name is None or r["event"] == name)]

    def diags(self, status: str) -> list:
        return [r for r in self.snapshot() if r["kind"] == "diag" and r["name"] == status]

    def controller_modes(self) -> list:
        """(t, mode) of every controller /diagnostics message."""
        return [(r["t"], r["values"].get("mode")) for r in self.diags("hipbi_ros: controller")]

    def collisions(self, t0: float = -float("inf"), t1: float = float("inf")) -> list:
        """The collision events the probe received between monotonic times t0 and t1."""
        return [e for e in self.events("collision") if t0 <= e["t"] <= t1]

    def timeline(self, t0: float) -> str:
        """The events and the controller's mode changes, in seconds from ``t0`` (for the
        failure messages of the fault tests)."""
        out, last = [], None
        for r in self.snapshot():
            if r["kind"] == "event":
                extra = {k: r[k] for k in ("step", "clearance", "phase") if k in r}
                out.append(f"{r['t'] - t0:+.2f} s {r['event']} {extra}")
            elif r["kind"] == "diag" and r["name"] == "hipbi_ros: controller":
                mode = r["values"].get("mode")
                if mode != last:
                    out.append(f"{r['t'] - t0:+.2f} s mode {mode}")
                    last = mode
        return "; ".join(out)

    def wait(self, pred: Callable[[], object], timeout: float, what: str):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            v = pred()
            if v:
                return v
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")

    def wait_event(self, name: str, timeout: float) -> dict:
        return self.wait(lambda: (self.events(name) or [None])[0], timeout, f"event {name}")

    def wait_mode(self, mode: str, timeout: float, after: float = 0.0) -> float:
        """Monotonic time of the first controller diagnostics in ``mode`` after ``after``."""
        def found():
            ts = [t for t, m in self.controller_modes() if m == mode and t >= after]
            return ts[0] if ts else None
        return self.wait(found, timeout, f"controller mode {mode}")

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Stack:
    """The stack's nodes as separate processes (see :data:`NODES`), one log file each.

    Args:
        out: folder for logs and the bag (``out/bag``).
        scenario, seed: the episode; overrides: ``name:=value`` for every node.
        domain: ROS_DOMAIN_ID; prefix: per node, a command prefix (``ip netns exec NS``);
        env: per node, the environment (default :func:`ros_env` of ``domain``).
    """

    def __init__(self, out: str, scenario: str, seed: int, domain: int, overrides=(),
                 prefix: Optional[dict] = None, env: Optional[dict] = None):
        from hipbi_ros import scenario as scen

        self.out = str(out)
        os.makedirs(os.path.join(self.out, "logs"), exist_ok=True)
        self.bag = os.path.join(self.out, "bag")
        self.args = ["--params-file", scen.config_path(scenario), "-p", f"scenario:={scenario}",
                     "-p", f"seed:={seed}"]
        for o in overrides:
            self.args += ["-p", o]
        self.domain = domain
        self.prefix = prefix or {}
        self.envs = env or {}
        self.procs = {}
        self.codes = {}
        self.starts = {}
        self.node_args = {}  # per node, arguments after the common ones

    def env(self, name: str) -> dict:
        return self.envs.get(name) or ros_env(self.domain)

    def start(self, name: str) -> subprocess.Popen:
        args = ["-p", f"recorder.output:={self.bag}"] if name == "recorder" else self.args
        args = [*args, *self.node_args.get(name, ())]
        k = self.starts[name] = self.starts.get(name, 0) + 1
        log = open(os.path.join(self.out, "logs", f"{name}{'' if k == 1 else k}.log"), "w")
        # Like the bringup: the slow planner must not starve the fast loops on 2 cores.
        nice = (lambda: os.nice(5)) if name == "planner" else None
        p = subprocess.Popen([*self.prefix.get(name, ()), PY, "-m", NODES[name], "--ros-args",
                              *args], env=self.env(name), cwd=ROOT, stdout=log,
                             stderr=subprocess.STDOUT, process_group=0, preexec_fn=nice)
        self.procs[name] = p
        return p

    def log(self, name: str, k: int = 1) -> str:
        with open(os.path.join(self.out, "logs", f"{name}{'' if k == 1 else k}.log")) as f:
            return f.read()

    def send(self, name: str, sig) -> None:
        self.procs[name].send_signal(sig)

    def kill(self, name: str) -> int:
        p = self.procs[name]
        p.kill()
        return p.wait(10)

    def alive(self) -> dict:
        return {n: p.poll() is None for n, p in self.procs.items()}

    def stop(self, sig=signal.SIGINT, timeout: float = 15.0) -> dict:
        """Stop in order (controller first, recorder last); exit codes ('killed' after
        ``timeout``)."""
        for name in ("controller", "planner", "sim_bridge", "recorder"):
            p = self.procs.get(name)
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(sig)
            try:
                self.codes[name] = p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                self.codes[name] = "killed"
        return self.codes


def launch(stack: "Stack", record: bool = True, timeout: float = 40.0) -> None:
    """Start the stack so the bag holds the whole episode: recorder, then planner and
    controller, then - once the recorder has joined their topics - the bridge (whose episode
    starts with the first plan and reference and, when recording, once the recorder takes the
    joint states too, like ``hipbi-demo``: the bag then holds every state of the episode)."""
    if record:
        stack.node_args.setdefault("sim_bridge", ["-p", "sim.min_state_subscribers:=3"])
        stack.start("recorder")
        wait_for_node_log(stack, "recorder", "recording to", timeout)
    stack.start("planner")
    stack.start("controller")
    if record:
        for topic in ("/hipbi/temperatures", "/hipbi/reference", "/hipbi/command"):
            wait_for_node_log(stack, "recorder", f"recording {topic} ", timeout)
    stack.start("sim_bridge")


def wait_for_node_log(stack: Stack, name: str, text: str, timeout: float = 30.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if text in stack.log(name):
            return
        if stack.procs[name].poll() is not None:
            raise AssertionError(f"{name} exited: {stack.log(name)[-2000:]}")
        time.sleep(0.05)
    raise AssertionError(f"{name}: no {text!r} in its log within {timeout:g} s")


# ---------------------------------------------------------------------------------- the bag


def read_bag(path: str) -> dict:
    """The bag as plain lists: per topic [(log_time [s], msg)], fuzzed messages left out
    (``header.frame_id == 'fuzz'``), plus topic counts from metadata and from the messages."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {"msgs": {}, "counts": {}, "fuzzed": {}}
    with Reader(path) as r:
        out["meta_counts"] = {c.topic: c.msgcount for c in r.connections}
        for c, t, raw in r.messages():
            out["counts"][c.topic] = out["counts"].get(c.topic, 0) + 1
            m = ts.deserialize_cdr(raw, c.msgtype)
            if getattr(getattr(m, "header", None), "frame_id", "") == FUZZ_MARK:
                out["fuzzed"][c.topic] = out["fuzzed"].get(c.topic, 0) + 1
                continue
            out["msgs"].setdefault(c.topic, []).append((t / 1e9, m))
    return out


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def references(bag: dict) -> tuple:
    """(stamps (T,), qd (T, n), qdd (T, n)) of the controller's /hipbi/reference."""
    msgs = [m for _, m in bag["msgs"].get("/hipbi/reference", [])]
    t = np.array([stamp_s(m) for m in msgs])
    qd = np.array([m.points[0].velocities for m in msgs])
    a = np.array([m.points[0].accelerations for m in msgs])
    return t, qd, a


def diag_values(bag: dict, status: str) -> list:
    """[(stamp [s], {key: value})] of one /diagnostics status."""
    out = []
    for _, m in bag["msgs"].get("/diagnostics", []):
        for st in m.status:
            if st.name == status:
                out.append((stamp_s(m), {kv.key: kv.value for kv in st.values}))
    return out


def events(bag: dict) -> list:
    return [json.loads(m.data) for _, m in bag["msgs"].get("/sim/events", [])]


def check_bag_whole(path: str) -> dict:
    """Assert the bag is complete: metadata.yaml (version 9, mcap) with counts equal to what
    rosbags and the mcap reader (with summary) read back. Returns the rosbags read-back."""
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(os.path.join(path, "metadata.yaml")) as f:
        meta = yaml.safe_load(f)["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap", meta
    bag = read_bag(path)
    assert bag["meta_counts"] == bag["counts"], (bag["meta_counts"], bag["counts"])
    assert meta["message_count"] == sum(bag["counts"].values())
    (mcap_file,) = [f for f in os.listdir(path) if f.endswith(".mcap")]
    n = {}
    with open(os.path.join(path, mcap_file), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None, "mcap file has no summary (not closed)"
        for _s, channel, _m, _msg in reader.iter_decoded_messages():
            n[channel.topic] = n.get(channel.topic, 0) + 1
    assert n == bag["counts"], (n, bag["counts"])
    return bag


# ---------------------------------------------------------------------------------- netns


class Netns:
    """Two network namespaces joined by a veth pair, addresses only inside them.

    ``a`` (10.213.0.1/24 on its veth end) and ``b`` (10.213.0.2/24); loopback up and a
    multicast route on the veth in each (DDS discovery); nothing is connected to the host's
    namespace, so no traffic can leave. Removed by :meth:`close`.
    """

    def __init__(self, tag: str):
        self.a, self.b = f"hipbi-{tag}-a", f"hipbi-{tag}-b"
        self.va, self.vb = f"hv{tag}a"[:15], f"hv{tag}b"[:15]
        self.made = []

    def _ip(self, *args):
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)

    def create(self) -> None:
        for ns in (self.a, self.b):
            self._ip("netns", "add", ns)
            self.made.append(ns)
        self._ip("link", "add", self.va, "type", "veth", "peer", "name", self.vb)
        for ns, dev, addr in ((self.a, self.va, "10.213.0.1/24"),
                              (self.b, self.vb, "10.213.0.2/24")):
            self._ip("link", "set", dev, "netns", ns)
            self._ip("-n", ns, "addr", "add", addr, "dev", dev)
            self._ip("-n", ns, "link", "set", "lo", "up")
            self._ip("-n", ns, "link", "set", dev, "up")
            self._ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)

    def link(self, up: bool) -> None:
        self._ip("-n", self.a, "link", "set", self.va, "up" if up else "down")

    def prefix(self, ns: str) -> tuple:
        return ("ip", "netns", "exec", ns)

    def close(self) -> None:
        for ns in self.made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        self.made = []


def netns_unavailable() -> Optional[str]:
    """Why namespaces cannot be made here (None if they can)."""
    import shutil

    if shutil.which("ip") is None:
        return "iproute2 'ip' not installed (apt-get install -y iproute2)"
    if hasattr(os, "geteuid") and os.geteuid() != 0:
        return "not root: creating network namespaces needs CAP_NET_ADMIN"
    probe = Netns(f"p{os.getpid() % 10000}")
    try:
        probe._ip("netns", "add", probe.a)
        probe.made.append(probe.a)
    except (subprocess.CalledProcessError, OSError) as e:
        err = getattr(e, "stderr", "") or str(e)
        return f"cannot create a network namespace ({err.strip()[:120]})"
    finally:
        probe.close()
    return None


# ---------------------------------------------------------------------------------- fuzzing


def malformed(topic: str, joint_names, experts):
    """Hypothesis strategy of malformed messages for ``topic``, each with at least one
    defect the receiver must reject: ``(msg, stamp_mode)`` with stamp_mode one of ``now``
    (a current stamp, set at publish time), ``zero``, ``future`` (+100 s) or ``old`` (-30 s).
    """
    from hypothesis import strategies as st
    from sensor_msgs.msg import JointState, PointCloud2, PointField
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from hipbi_ros.nodes import conversions as conv

    bad_float = st.sampled_from([float("nan"), float("inf"), -float("inf")])
    fin = st.floats(-100.0, 100.0, allow_nan=False)
    n = len(joint_names)

    if topic in ("/joint_states", "/hipbi/temperatures"):
        names = list(joint_names) if topic == "/joint_states" else list(experts)
        vmax = 1e6 if topic == "/joint_states" else None

        @st.composite
        def js(draw):
            k = len(names)
            msg = JointState()
            msg.name = list(names)
            if topic == "/joint_states":
                msg.position = draw(st.lists(fin, min_size=k, max_size=k))
                msg.velocity = draw(st.lists(fin, min_size=k, max_size=k))
            else:
                w = np.asarray(draw(st.lists(st.floats(0.01, 1.0), min_size=k, max_size=k)))
                msg.position = [float(x) for x in w / w.sum()]
                msg.velocity = [1.0] * k
            defects = draw(st.sets(st.sampled_from(
                ["nonfinite", "size", "names", "duplicate", "stamp"]
                + (["implausible"] if vmax else ["simplex", "negative", "alpha"])),
                min_size=1, max_size=3))
            i = draw(st.integers(0, k - 1))
            if "nonfinite" in defects:
                field = draw(st.sampled_from(["position", "velocity"]))
                vals = list(getattr(msg, field))
                vals[i] = draw(bad_float)
                setattr(msg, field, vals)
            if "implausible" in defects:
                vals = list(msg.velocity)
                vals[i] = draw(st.sampled_from([1.0, -1.0])) * vmax
                msg.velocity = vals
            if "simplex" in defects:
                msg.position = [float(x) * draw(st.floats(1.2, 5.0)) for x in msg.position]
            if "negative" in defects:
                vals = list(msg.position)
                vals[i] = -draw(st.floats(0.01, 1.0))
                msg.position = vals
            if "alpha" in defects:
                vals = list(msg.velocity)
                vals[i] = draw(st.sampled_from([0.0, -1.0]))
                msg.velocity = vals
            if "size" in defects:
                msg.position = list(msg.position) + [0.0] * draw(st.integers(1, 3))
            if "names" in defects:
                msg.name = list(msg.name)
                msg.name[i] = draw(st.sampled_from(["bogus", "", "panda_joint9", "x2"]))
            if "duplicate" in defects:
                if k < 2:  # nothing to duplicate: the stamp is the defect then
                    defects.add("stamp")
                else:
                    msg.name = list(msg.name)
                    msg.name[i] = msg.name[(i + 1) % k]
            mode = draw(st.sampled_from(["zero", "future", "old"])) if "stamp" in defects \
                else "now"
            return msg, mode

        return js()

    if topic in ("/world/goal", "/world/spheres", "/world/boxes"):
        fields = {"/world/goal": conv.GOAL_FIELDS, "/world/spheres": conv.SPHERE_FIELDS,
                  "/world/boxes": conv.BOX_FIELDS}[topic]

        @st.composite
        def cloud(draw):
            rows_n = 1 if topic == "/world/goal" else draw(st.integers(1, 4))
            rows = np.array(draw(st.lists(st.lists(st.floats(0.5, 100.0), min_size=len(fields),
                                                   max_size=len(fields)),
                                          min_size=rows_n, max_size=rows_n)))
            options = ["field", "short", "nonfinite", "endian", "datatype", "offset", "stamp"]
            if topic == "/world/goal":
                options.append("points")
            elif topic == "/world/spheres":
                options.append("radius")
            else:
                options.append("extent")
            defects = draw(st.sets(st.sampled_from(options), min_size=1, max_size=3))
            if "nonfinite" in defects:
                rows[0, draw(st.integers(0, len(fields) - 1))] = draw(bad_float)
            if "radius" in defects:
                rows[:, 6] = -rows[:, 6]
            if "extent" in defects:
                rows[0, 6] = draw(st.sampled_from([0.0, -1.0]))
            if "points" in defects:
                rows = np.vstack([rows, rows]) if draw(st.booleans()) else rows[:0]
            msg = conv.cloud_msg(fields, rows, 0, FUZZ_MARK)
            f = list(msg.fields)
            j = draw(st.integers(0, len(f) - 1))
            if "field" in defects:
                f[j] = PointField(name="bogus", offset=f[j].offset, datatype=f[j].datatype,
                                  count=1)
            if "datatype" in defects:
                f[j] = PointField(name=f[j].name, offset=f[j].offset,
                                  datatype=PointField.INT32, count=1)
            if "offset" in defects:
                f[j] = PointField(name=f[j].name, offset=msg.point_step, datatype=f[j].datatype,
                                  count=1)
            msg.fields = f
            if "short" in defects:
                msg.width = msg.width + draw(st.integers(1, 1000))
            if "endian" in defects:
                msg.is_bigendian = True
            mode = draw(st.sampled_from(["zero", "future", "old"])) if "stamp" in defects \
                else "now"
            return msg, mode

        return cloud()

    if topic == "/hipbi/reference":
        @st.composite
        def ref(draw):
            msg = JointTrajectory()
            msg.joint_names = list(joint_names)
            pt = JointTrajectoryPoint()
            pt.positions = [0.0] * n
            pt.velocities = [0.0] * n
            pt.accelerations = draw(st.lists(fin, min_size=n, max_size=n))
            defects = draw(st.sets(st.sampled_from(["points", "names", "size", "nonfinite"]),
                                   min_size=1, max_size=3))
            if "nonfinite" in defects:
                acc = list(pt.accelerations)
                acc[draw(st.integers(0, n - 1))] = draw(bad_float)
                pt.accelerations = acc
            if "size" in defects:
                pt.accelerations = list(pt.accelerations)[: n - 1]
            if "names" in defects:
                msg.joint_names = ["bogus"] + list(joint_names)[1:]
            msg.points = [pt] * (1 if "points" not in defects else draw(st.sampled_from([0, 2])))
            return msg, "now"

        return ref()
    raise ValueError(f"no fuzzer for {topic}")


FUZZ_TOPICS = ("/joint_states", "/world/goal", "/world/spheres", "/world/boxes",
               "/hipbi/temperatures", "/hipbi/reference")


def set_stamp(msg, mode: str, now_ns: int):
    from hipbi_ros.nodes.conversions import to_stamp

    ns = {"now": now_ns, "zero": 0, "future": now_ns + 100 * 10**9,
          "old": now_ns - 30 * 10**9}[mode]
    msg.header.stamp = to_stamp(max(ns, 0))
    msg.header.frame_id = FUZZ_MARK
    return msg


def pool(topic: str, joint_names, experts, size: int, seed: int) -> list:
    """``size`` examples of :func:`malformed` (hypothesis, derandomised by ``seed``)."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hseed

    out = []

    @hseed(seed)
    @settings(max_examples=size, database=None, deadline=None, derandomize=False,
              suppress_health_check=list(HealthCheck))
    @given(malformed(topic, joint_names, experts))
    def collect(example):
        out.append(example)

    collect()
    return out[:size]


def _message_type(topic: str):
    from sensor_msgs.msg import JointState, PointCloud2
    from trajectory_msgs.msg import JointTrajectory

    return {"/joint_states": JointState, "/hipbi/temperatures": JointState,
            "/hipbi/reference": JointTrajectory}.get(topic, PointCloud2)


def run_fuzz(args) -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from hipbi_ros import scenario as scen

    s = scen.build(scen.scenario_params(args.scenario))
    joints, experts = s.policy.model.joint_names, s.policy.names
    pools = {t: pool(t, joints, experts, args.pool, args.seed) for t in FUZZ_TOPICS}
    rclpy.init()
    node = rclpy.create_node("fuzzer")
    # Reliable: matches every reader (the nodes ask best effort, the recorder reliable).
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: node.create_publisher(_message_type(t), t, qos) for t in FUZZ_TOPICS}
    sent = {t: 0 for t in FUZZ_TOPICS}
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(json.dumps({"ready": True, "pool": {t: len(p) for t, p in pools.items()}}),
          flush=True)
    if args.wait_go:  # start on the test's word (after the episode started)
        sys.stdin.readline()
    period = 1.0 / args.rate
    t_end = time.monotonic() + args.duration
    deadline = time.monotonic()
    k = 0
    while not stop.is_set() and time.monotonic() < t_end:
        now = node.get_clock().now().nanoseconds
        for t in FUZZ_TOPICS:
            msg, mode = pools[t][k % len(pools[t])]
            pubs[t].publish(set_stamp(msg, mode, now))
            sent[t] += 1
        k += 1
        deadline += period
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            deadline = time.monotonic()
    elapsed = time.monotonic() - (t_end - args.duration)
    print(json.dumps({"sent": sent, "seconds": round(elapsed, 2),
                      "rate_per_topic_hz": round(k / elapsed, 1)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def run_probe(_args) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from hipbi_ros.nodes import qos as q
    from hipbi_ros.nodes import topics

    rclpy.init()
    node = rclpy.create_node("fault_probe")

    def emit(rec):
        rec["t"] = time.monotonic()
        print(json.dumps(rec), flush=True)

    def event_callback(msg):
        emit(dict(json.loads(msg.data), kind="event"))

    def diag_callback(msg):
        for stt in msg.status:
            emit({"kind": "diag", "name": stt.name, "level": int.from_bytes(stt.level, "little")
                  if isinstance(stt.level, bytes) else int(stt.level),
                  "values": {kv.key: kv.value for kv in stt.values}})

    node.create_subscription(String, topics.EVENTS, event_callback, q.EVENT_SUB)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diag_callback,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    emit({"kind": "ready"})
    try:
        rclpy.spin(node)
    except Exception:  # noqa: BLE001 - SIGINT / shutdown: just end
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("probe")
    f = sub.add_parser("fuzz")
    f.add_argument("--scenario", default="box")
    f.add_argument("--rate", type=float, default=100.0, help="messages per second per topic")
    f.add_argument("--duration", type=float, default=60.0)
    f.add_argument("--pool", type=int, default=200, help="distinct messages per topic")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--wait-go", action="store_true", help="start after a line on stdin")
    a = ap.parse_args(argv)
    {"probe": run_probe, "fuzz": run_fuzz}[a.cmd](a)


if __name__ == "__main__":
    sys.path.insert(0, ROOT)
    main()
