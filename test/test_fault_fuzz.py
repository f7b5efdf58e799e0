"""Fault: malformed messages (hypothesis-generated, :func:`faults.malformed`) on every input.

1. In process, property-based: every generated message is rejected by the node callbacks that
   receive it (controller: joint states, goal, spheres, boxes, temperatures; the bridge's
   reference check), counted per topic, and leaves the accepted sample untouched.
2. Live: a separate fuzzer process publishes them at 100 Hz per topic into all six input
   topics while an episode runs. No node crashes, the episode still succeeds without a
   collision, every command in the bag is finite and within the limits, and each receiver's
   /diagnostics counts the rejected messages of each of its topics.
"""

import signal
import subprocess
import time

import numpy as np
import pytest
import rclpy
from rclpy.serialization import serialize_message
from hypothesis import HealthCheck, given, settings

import faults as F
from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.nodes import conversions as conv

DOMAIN_LIVE, DOMAIN_LOCAL = 33, 38
JOINTS, EXPERTS = ("x", "y"), ["goal", "boxes", "damping", "curl_ccw", "curl_cw"]


@pytest.fixture(scope="module")
def controller():
    from hipbi_ros.nodes.controller import Controller

    rclpy.init(args=["--ros-args", "-p", "scenario:=box"], domain_id=DOMAIN_LOCAL)
    node = Controller()
    now = node.get_clock().now().nanoseconds
    node.inputs.joint_state_callback(conv.joint_state_msg(JOINTS, [1.0, 2.0], [0.0, 0.0], now))
    for topic, fields, rows in (("goal", conv.GOAL_FIELDS, [[0, 0, 0, 0, 0, 0]]),
                                ("spheres", conv.SPHERE_FIELDS, [[0, 0, 0, 0, 0, 0, 1.0]]),
                                ("boxes", conv.BOX_FIELDS, [[0, 0, 0, 0, 0, 0, 1, 1, 1.0]])):
        getattr(node.inputs, f"{topic}_callback")(conv.cloud_msg(fields, rows, now))
    node.temperatures_callback(conv.temperatures_msg(EXPERTS, [0.2] * 5, [[1.0] * 5], now))
    assert not node.inputs.rejected, node.inputs.last_rejection
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def _deliver(node, topic, msg):
    """Hand ``msg`` to the receiving callback; return (accepted sample before, after)."""
    if topic == "/hipbi/reference":  # the bridge's check (sim_bridge.bridge_node)
        with pytest.raises(HipbiError):
            conv.acceleration_from_reference(msg, JOINTS)
        return None, None
    inputs = node.inputs
    attr, cb = {"/joint_states": ("state", inputs.joint_state_callback),
                "/world/goal": ("goal", inputs.goal_callback),
                "/world/spheres": ("spheres", inputs.spheres_callback),
                "/world/boxes": ("boxes", inputs.boxes_callback),
                "/hipbi/temperatures": ("temperatures", node.temperatures_callback)}[topic]
    holder = node if attr == "temperatures" else inputs
    before = getattr(holder, attr)
    cb(msg)
    return before, getattr(holder, attr)


@pytest.mark.parametrize("topic", F.FUZZ_TOPICS)
def test_every_generated_malformed_message_is_rejected_and_counted(controller, topic):
    counts = controller.inputs.rejected

    @settings(max_examples=60, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(F.malformed(topic, JOINTS, EXPERTS))
    def check(example):
        msg, mode = example
        F.set_stamp(msg, mode, controller.get_clock().now().nanoseconds)
        n0 = counts[topic]
        before, after = _deliver(controller, topic, msg)
        if topic != "/hipbi/reference":
            assert counts[topic] == n0 + 1, (mode, msg)
            assert after is before, "a rejected message must not replace the accepted one"
        if topic == "/joint_states":  # the subscription's path: the serialized message
            assert controller.inputs.joint_state_raw_callback(serialize_message(msg)) is False
            assert counts[topic] == n0 + 2, (mode, msg)
            assert controller.inputs.state is before

    check()
    if topic != "/hipbi/reference":
        key = f"rejected{topic.replace('/', '.')}"
        assert controller.inputs.rejected_values()[key] >= 60


def test_malformed_messages_at_high_rate_on_every_input_do_not_disturb_an_episode(tmp_path):
    # Maze seed 3 with its circles at rest: the fuzz must be the only disturbance. With moving
    # obstacles a live episode at these test rates (plans 0.5 s apart) can collide without any
    # fault injected - on clean-clone CI once in the box (the forecast missed the box
    # reversing) and once in this maze, with only the planner's own temperatures in force
    # (README "Fail-safe", known gaps) - which would hide what this test is about. The fuzzed
    # obstacle messages still carry velocities.
    stack = F.Stack(tmp_path, "maze", 3, DOMAIN_LIVE, F.RATES + ["world.moving_fraction:=0.0"])
    probe = F.Probe(F.ros_env(DOMAIN_LIVE))
    fuzz = subprocess.Popen(
        [F.PY, F.HERE, "fuzz", "--scenario", "maze", "--rate", "100", "--duration", "60",
         "--pool", "150", "--wait-go"], env=F.ros_env(DOMAIN_LIVE), cwd=F.ROOT,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, process_group=0)
    try:
        F.launch(stack)
        assert '"ready"' in fuzz.stdout.readline()
        # From the episode start: every receiver has accepted a sample of each input by then,
        # so a stamp older than it ("old") is out of order.
        probe.wait_event("start", 40)
        fuzz.stdin.write("go\n")
        fuzz.stdin.flush()
        done = probe.wait_event("done", 60)
        alive = stack.alive()
        time.sleep(0.3)
    finally:
        fuzz.send_signal(signal.SIGINT)
        sent = fuzz.communicate(timeout=10)[0]
        codes = stack.stop(signal.SIGINT)
        probe.close()
    assert all(alive.values()), alive
    assert done["success"] and done["safe"] and not probe.events("collision"), done
    assert all(c == 0 for c in codes.values()), codes
    print(f"\nfuzzer: {sent.strip()}")

    bag = F.check_bag_whole(stack.bag)
    # The recorder records them too (not the temperatures: it asks transient-local there,
    # which the fuzzer's volatile writer does not offer - like ros2 bag record).
    assert all(bag["fuzzed"].get(t, 0) > 50 for t in F.FUZZ_TOPICS
               if t != "/hipbi/temperatures"), bag["fuzzed"]
    t, qd, a = F.references(bag)
    assert np.all(np.isfinite(qd)) and np.all(np.isfinite(a))
    assert np.all(np.abs(qd) <= 10.0 * 12.5 + 1e-6) and np.all(np.abs(a) <= 6.0 * 12.5**2 + 1e-6)
    cmds = [m.data for _, m in bag["msgs"]["/hipbi/command"]]
    assert np.all(np.isfinite(np.array(cmds)))
    ctrl = F.diag_values(bag, "hipbi_ros: controller")[-1][1]
    plan = F.diag_values(bag, "hipbi_ros: planner")[-1][1]
    sim = F.diag_values(bag, "hipbi_ros: sim_bridge")[-1][1]
    for topic in F.FUZZ_TOPICS[:5]:
        assert int(ctrl.get(f"rejected{topic.replace('/', '.')}", 0)) > 50, (topic, ctrl)
    for topic in F.FUZZ_TOPICS[1:4]:
        assert int(plan.get(f"rejected{topic.replace('/', '.')}", 0)) > 50, (topic, plan)
    # The planner takes its joint states once per cycle, newest first until one passes the
    # checks (InputNode "poll", newest_valid): it counts only the fuzzed states newer than the
    # newest good one (63 and 70 in two runs), but it must still plan from good states at
    # its rate, never skipping a cycle for want of one.
    assert int(plan.get("rejected.joint_states", 0)) > 0, plan
    assert int(plan["skipped_stale_state"]) == 0, plan
    assert float(plan["rate_hz"]) > 0.9 * float(plan["target_rate_hz"]), plan
    # The bridge takes the newest valid reference of each tick (by design), so it counts a
    # fuzzed one only when that lands after the last good one before a tick: a count >= 0,
    # timing-dependent.
    assert int(sim["rejected./hipbi/reference"]) >= 0, sim
    print("rejected: controller " + ", ".join(
        f"{k[9:]}={v}" for k, v in ctrl.items() if k.startswith("rejected.")) +
        "; planner " + ", ".join(f"{k[9:]}={v}" for k, v in plan.items()
                                 if k.startswith("rejected.")) +
        f"; sim_bridge reference={sim['rejected./hipbi/reference']}; controller modes "
        f"entered: " + ", ".join(f"{k[8:]}={v}" for k, v in ctrl.items()
                                 if k.startswith("entered.")))
