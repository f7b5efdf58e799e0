"""The stack as separate processes over DDS, checked from outside (bag read back with rosbags
and with mcap). One seeded episode per planar world and one Panda episode with five moving
spheres, through :func:`hipbi_ros.demo.run` (the ``hipbi-demo`` bringup): it reaches the goal
without collision (PyBullet's contacts for the Panda), the command and temperature
topics run at their configured rates (within 10%), the temperatures are finite and on the
simplex, the bag holds every topic with the expected types and counts, every node exits 0
on SIGINT.

Rates are kept low enough for a loaded, shared 2-core machine (planar: controller 250 Hz,
planner 1 Hz, 12.5 world steps per second; Panda: controller 200 Hz, planner 4 Hz, physics
100 Hz; the demo's measured numbers are in the README).
"""

import json
import os

import numpy as np
import pytest
import yaml

from hipbi_ros.demo import run

EXPECTED_TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/world/goal": "sensor_msgs/msg/PointCloud2",
    "/world/spheres": "sensor_msgs/msg/PointCloud2",
    "/world/boxes": "sensor_msgs/msg/PointCloud2",
    "/world/markers": "visualization_msgs/msg/MarkerArray",
    "/sim/events": "std_msgs/msg/String",
    "/hipbi/temperatures": "sensor_msgs/msg/JointState",
    "/hipbi/reference": "trajectory_msgs/msg/JointTrajectory",
    "/hipbi/command": "std_msgs/msg/Float64MultiArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
# Planar: 12.5 world steps per plan; a planning cycle (~0.2 s alone, up to ~0.6 s on a loaded
# 2-core machine) fits the planner period with room to spare. Panda: the scenario file's
# physics and controller rates; 4 plans per second (a compiled cycle takes ~45 ms alone,
# up to ~200 ms on a loaded machine at the planner's nice level).
RATES = {"controller.rate": 250.0, "planner.rate": 1.0, "sim.rate": 12.5}
PANDA_RATES = {"controller.rate": 200.0, "planner.rate": 4.0, "sim.rate": 100.0}
# Every scenario plans with its file's iCEM population (the Table I benchmark's, 64 in the
# planar worlds: a cycle of ~15-30 ms here). With half of it, the box world at the fault
# tests' rates (planner 2 Hz) collided in 4 of 26 seeded stack runs with no fault, with 64 in
# 1 of 25; at this test's 1 Hz with 64 in 0 of 12 (README "Known gaps").
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
STAMPED = {"/hipbi/reference": "controller.rate", "/hipbi/temperatures": "planner.rate",
           "/joint_states": "sim.rate"}


def _window_rate(times, t0, t1):
    t = np.asarray([x for x in times if t0 <= x <= t1])
    return (t.size - 1) / (t[-1] - t[0])


@pytest.mark.parametrize("scenario, seed", [("box", 0), ("maze", 3), ("panda_dynamic", 0)])
def test_seeded_episode_over_dds_reaches_goal_and_bag_reads_back(tmp_path, scenario, seed):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    panda = scenario.startswith("panda")
    rates = PANDA_RATES if panda else RATES
    out = str(tmp_path / "run")
    s = run(scenario, seed, out, duration=90.0,
            overrides=[f"{k}:={v}" for k, v in rates.items()])
    assert s["finished"], s["stop_reason"]
    assert s["success"] and s["safe"] and s["collisions"] == 0, s
    assert all(c == 0 for c in s["exit_codes"].values()), s["exit_codes"]
    assert os.path.isfile(os.path.join(out, "summary.json"))
    assert os.path.getsize(os.path.join(out, "temperatures.png")) > 1000

    # Independent read-back with rosbags.
    ts = get_typestore(Stores.ROS2_JAZZY)
    times, log_times, counts, betas, events, names = {}, {}, {}, [], [], None
    controller_diag = {}
    with open(os.path.join(s["bag"], "metadata.yaml")) as f:
        meta = yaml.safe_load(f)["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    with Reader(s["bag"]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        for c, t, raw in r.messages():
            counts[c.topic] = counts.get(c.topic, 0) + 1
            log_times.setdefault(c.topic, []).append(t / 1e9)
            if c.topic in STAMPED:  # publish times (header stamps), not the recorder's
                m = ts.deserialize_cdr(raw, c.msgtype)
                times.setdefault(c.topic, []).append(
                    m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
            if c.topic == "/hipbi/temperatures":
                m = ts.deserialize_cdr(raw, c.msgtype)
                names = list(m.name)
                betas.append(m.position)
            elif c.topic == "/sim/events":
                ev = json.loads(ts.deserialize_cdr(raw, c.msgtype).data)
                events.append((ev["event"], ev["stamp"] / 1e9, ev, t / 1e9))
            elif c.topic == "/diagnostics":
                for st in ts.deserialize_cdr(raw, c.msgtype).status:
                    if st.name == "hipbi_ros: controller":
                        controller_diag = {kv.key: kv.value for kv in st.values}
    for topic, typ in EXPECTED_TYPES.items():
        assert types.get(topic) == typ, (topic, types.get(topic))
        assert counts.get(topic, 0) > 0, topic
    ev = {e[0]: e for e in events}
    assert {"ready", "start", "goal_reached", "done"} <= set(ev), events
    assert "collision" not in ev
    t0, t1 = ev["start"][1], ev["done"][1]
    steps = ev["done"][2]["steps"]
    # One joint state per bridge tick (including the held ticks before the start).
    assert counts["/joint_states"] >= steps
    for topic, key in STAMPED.items():
        achieved = _window_rate(times[topic], t0, t1)
        assert abs(achieved - rates[key]) <= 0.1 * rates[key], (topic, achieved)
    # The command goes out in the same tick as the reference: equal counts over the episode
    # (recorder log times; both topics go through the same recorder).
    l0, l1 = ev["start"][3], ev["done"][3]
    n_cmd, n_ref = (sum(l0 <= x <= l1 for x in log_times[t])
                    for t in ("/hipbi/command", "/hipbi/reference"))
    assert abs(n_cmd - n_ref) <= max(5, 0.02 * n_ref), (n_cmd, n_ref)
    # The NORMAL ticks went through the fused compiled call (the compiled path serves).
    assert 0 < int(controller_diag["ticks_fused"]) <= int(controller_diag["ticks"]), \
        controller_diag
    beta = np.array(betas)
    assert names and len(names) == beta.shape[1] == (8 if panda else 5)
    assert np.all(np.isfinite(beta)) and np.all(beta >= 0)
    assert np.allclose(beta.sum(axis=1), 1.0, atol=1e-6)

    # And with the mcap reader + ROS 2 decoder (what Foxglove uses).
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = [f for f in os.listdir(s["bag"]) if f.endswith(".mcap")]
    n = 0
    with open(os.path.join(s["bag"], mcap_file), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, _message, msg in reader.iter_decoded_messages(
                topics=["/joint_states"]):
            assert list(msg.name) == (PANDA_JOINTS if panda else ["x", "y"])
            n += 1
    assert n == counts["/joint_states"]
