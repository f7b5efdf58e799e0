"""Read a run's rosbag2 bag back into the paper's metrics and a picture (``hipbi-bag``).

Reads with the pure-Python ``rosbags`` reader (MCAP or SQLite3, any bag ``ros2 bag record``
or the stack's recorder wrote). Metrics (paper Sec. V): SUC (goal reached), SAFE (no
collision), L2D (final goal distance), TS (time steps) from the bridge's ``done`` event on
``/sim/events``; topic counts and achieved rates over the episode window ``start``..``done``
(log times; header stamps for the stamped streams); controller latencies from the last
``/diagnostics``. The picture shows
the temperatures over time (``/hipbi/temperatures``) and the robot's path (the first robot
marker on ``/world/markers``: the particle, or the Panda's end effector) with the final goal
and obstacles.

Usage: ``hipbi-bag BAG_DIR [--png temperatures.png]`` prints the metrics as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from hipbi_ros.nodes import topics

# Topics whose rate is measured from header stamps (publish time): the recorder's log time
# includes its own lag on a loaded machine.
STAMPED = (topics.JOINT_STATES, topics.TEMPERATURES, topics.REFERENCE)


@dataclass
class BagData:
    """What the metrics and plots need from a bag.

    Attributes:
        topics: topic -> (msgtype, count).
        times: topic -> log times [s] (every message).
        events: decoded ``/sim/events`` JSON dicts (with ``log_time`` [s]).
        temperatures: (times [s] (T,), names, beta (T, E), alpha (T, E)).
        skipped: topic -> messages not used (another sender's expert names or sizes).
        path: (N, d) robot positions; goal (d,), spheres/boxes of the last marker snapshot.
        diagnostics: status name -> {key: value} of the last message per status.
    """

    topics: dict = field(default_factory=dict)
    times: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    temperatures: Optional[tuple] = None
    skipped: dict = field(default_factory=dict)
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    last_markers: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)
    stamps: dict = field(default_factory=dict)


def read_bag(path: str) -> BagData:
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    data = BagData()
    t_names, t_beta, t_alpha, t_time = None, [], [], []
    path_pts = []
    with Reader(path) as reader:
        for c in reader.connections:
            data.topics[c.topic] = (c.msgtype, 0)
            data.times[c.topic] = []
        for conn, t_ns, raw in reader.messages():
            topic = conn.topic
            typ, n = data.topics[topic]
            data.topics[topic] = (typ, n + 1)
            t = t_ns / 1e9
            data.times[topic].append(t)
            if topic in STAMPED:
                h = ts.deserialize_cdr(raw, conn.msgtype).header.stamp
                data.stamps.setdefault(topic, []).append(h.sec + 1e-9 * h.nanosec)
            if topic == topics.EVENTS:
                ev = json.loads(ts.deserialize_cdr(raw, conn.msgtype).data)
                ev["log_time"] = t
                data.events.append(ev)
            elif topic == topics.TEMPERATURES:
                m = ts.deserialize_cdr(raw, conn.msgtype)
                names = list(m.name)
                if t_names is None:
                    t_names = names
                beta = np.asarray(m.position, float)
                alpha = np.asarray(m.velocity, float)
                if alpha.size == 0:
                    alpha = np.full(len(names), np.nan)  # a sender without alpha
                if names != t_names or beta.shape != (len(names),) or alpha.shape != beta.shape:
                    # Another publisher's (or a malformed) message: counted, not plotted.
                    data.skipped[topic] = data.skipped.get(topic, 0) + 1
                    continue
                t_beta.append(beta)
                t_alpha.append(alpha)
                t_time.append(t)
            elif topic == topics.MARKERS:
                m = ts.deserialize_cdr(raw, conn.msgtype)
                robot = [k for k in m.markers if k.ns == "robot" and k.id == 0]
                if robot:
                    p = robot[0].pose.position
                    path_pts.append((p.x, p.y, p.z))
                data.last_markers = [
                    (k.ns, (k.pose.position.x, k.pose.position.y, k.pose.position.z),
                     (k.scale.x, k.scale.y, k.scale.z)) for k in m.markers if k.ns]
            elif topic == topics.DIAGNOSTICS:
                m = ts.deserialize_cdr(raw, conn.msgtype)
                for st in m.status:
                    data.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}
    if t_names is not None:
        data.temperatures = (np.array(t_time), t_names, np.array(t_beta), np.array(t_alpha))
    data.path = np.array(path_pts).reshape(-1, 3)
    return data


def _event(data: BagData, name: str) -> Optional[dict]:
    found = [e for e in data.events if e.get("event") == name]
    return found[-1] if found else None


def rate(times, start: Optional[float] = None, end: Optional[float] = None) -> float:
    """Achieved rate [Hz] of log times within [start, end]."""
    t = np.asarray(times, float)
    if start is not None:
        t = t[t >= start]
    if end is not None:
        t = t[t <= end]
    if t.size < 2 or t[-1] <= t[0]:
        return 0.0
    return float((t.size - 1) / (t[-1] - t[0]))


def metrics(data: BagData) -> dict:
    """The paper's metrics and the stack's rates from a read bag."""
    done, start = _event(data, "done"), _event(data, "start")
    t0 = start["log_time"] if start else None
    t1 = done["log_time"] if done else None
    s0 = start["stamp"] / 1e9 if start else None
    s1 = done["stamp"] / 1e9 if done else None
    out = {
        "finished": done is not None,
        "success": bool(done and done.get("success")),
        "safe": bool(done and done.get("safe")),
        "collisions": int(done["collisions"]) if done else None,
        "l2d": float(done["l2d"]) if done else None,
        "time_steps": int(done["steps"]) if done else None,
        "episode_s": (t1 - t0) if (t0 is not None and t1 is not None) else None,
        "topics": {k: {"type": v[0], "count": v[1]} for k, v in sorted(data.topics.items())},
        "rates_hz": {k: rate(v, t0, t1) for k, v in sorted(data.times.items())},
        "stamp_rates_hz": {k: rate(v, s0, s1) for k, v in sorted(data.stamps.items())},
    }
    if data.temperatures is not None:
        _, names, beta, _ = data.temperatures
        out["temperatures"] = {
            "names": names,
            "count": int(beta.shape[0]),
            "finite": bool(np.all(np.isfinite(beta))),
            "max_simplex_error": float(np.max(np.abs(beta.sum(axis=1) - 1.0))),
            "min": float(beta.min()),
        }
    out["diagnostics"] = data.diagnostics
    return out


def plot(data: BagData, png: str, title: str = "") -> None:
    """Temperatures over time (left) and the robot path with the final world (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.5))
    start = _event(data, "start")
    t0 = start["log_time"] if start else None
    if data.temperatures is not None:
        t, names, beta, _ = data.temperatures
        t0 = t[0] if t0 is None else t0
        for i, n in enumerate(names):
            ax0.step(t - t0, beta[:, i], where="post", label=n)
        ax0.legend(loc="upper right", fontsize=8)
    for ev in data.events:
        if ev.get("event") in ("collision", "goal_reached") and t0 is not None:
            ax0.axvline(ev["log_time"] - t0, color="r" if ev["event"] == "collision" else "g",
                        lw=0.8, ls="--")
    ax0.set(xlabel="time since episode start [s]", ylabel="temperature beta",
            title="HiPBI temperatures", ylim=(0, 1))
    from matplotlib.patches import Circle, Rectangle

    for ns, c, s in data.last_markers:
        if ns == "spheres":
            ax1.add_patch(Circle(c[:2], s[0] / 2, color="tab:red", alpha=0.5))
        elif ns == "boxes":
            ax1.add_patch(Rectangle((c[0] - s[0] / 2, c[1] - s[1] / 2), s[0], s[1],
                                    color="tab:brown", alpha=0.5))
        elif ns == "goal":
            ax1.plot(c[0], c[1], "g*", ms=14, label="goal")
    if data.path.shape[0]:
        ax1.plot(data.path[:, 0], data.path[:, 1], "b-", lw=1.5, label="robot path (x, y)")
        ax1.plot(data.path[0, 0], data.path[0, 1], "bo")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(loc="best", fontsize=8)
    ax1.set(title="path (top view)", xlabel="x", ylabel="y")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="hipbi-bag", description=__doc__.split("\n")[0])
    ap.add_argument("bag", help="rosbag2 directory")
    ap.add_argument("--png", help="write the temperature / path plot here")
    args = ap.parse_args(argv)
    data = read_bag(args.bag)
    m = metrics(data)
    if args.png:
        plot(data, args.png, args.bag)
    json.dump(m, sys.stdout, indent=2)
    print()
    return 0 if m["finished"] else 1


if __name__ == "__main__":
    sys.exit(main())
