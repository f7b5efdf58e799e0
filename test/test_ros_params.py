"""Node parameters and message conversions, in process (no subprocesses, no sleeps).

Parameters: invalid values are refused at start and on live set_parameters with a reason that
names the parameter; an accepted change is applied. Conversions: what the nodes put on the
wire reads back identically, and malformed input is rejected with a named error.
"""

import contextlib

import numpy as np
import pytest
import rclpy
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter

from hipbi_ros.core.exceptions import ConfigError, HipbiError
from hipbi_ros.core.types import Boxes, Context, Spheres
from hipbi_ros.nodes import conversions as conv


@pytest.fixture
def ros():
    def start(*overrides):
        args = ["--ros-args"]
        for o in overrides:
            args += ["-p", o]
        rclpy.init(args=args)

    yield start
    rclpy.try_shutdown()


@pytest.mark.parametrize("override, name", [
    ("controller.rate:=-5.0", "controller.rate"),
    ("controller.command_mode:=torque", "controller.command_mode"),
    ("world.bogus:=1.0", "world.bogus"),
    ("rmpflow.weights:=[1.0, 2.0]", "rmpflow.weights"),
    ("hipbi.horizon:=0", "horizon"),
])
def test_invalid_parameter_at_start_is_refused_naming_it(ros, override, name):
    from hipbi_ros.nodes.controller import Controller

    ros(override)
    with pytest.raises(ConfigError, match=name):
        Controller()


def test_live_set_parameters_refuses_bad_values_with_a_reason_and_applies_good_ones(ros):
    from hipbi_ros.nodes.controller import Controller

    ros("scenario:=maze")
    node = Controller()
    try:
        bad = [
            Parameter("controller.rate", value=0.0),
            Parameter("controller.command_mode", value="torque"),
            Parameter("rmpflow.weights", value=[1.0, 1.0]),
            Parameter("world.goal_tolerance", value=-1.0),
            Parameter("experts.spheres.max_damping", value=-1.0),
        ]
        for p in bad:
            (res,) = node.set_parameters([p])
            assert not res.successful
            assert p.name.split(".")[-1] in res.reason, res.reason
        (res,) = node.set_parameters([Parameter("controller.rate", value=400.0)])
        assert res.successful
        assert node.loop.period == pytest.approx(1 / 400.0)
        assert node.params["controller.rate"] == 400.0
    finally:
        node.destroy_node()


@pytest.mark.parametrize("node_class", ["controller", "planner"])
def test_a_live_floor_height_reaches_the_nodes_world(ros, node_class):
    """world.floor_height set at run time is the floor the experts see from then on (it
    was accepted and then ignored: the inputs kept the start value)."""
    import importlib

    from hipbi_ros.nodes import conversions as conv

    ros("scenario:=panda_dynamic")
    module = importlib.import_module(f"hipbi_ros.nodes.{node_class}")
    node = getattr(module, node_class.capitalize())()
    try:
        now = node.get_clock().now().nanoseconds
        node.inputs.goal_callback(conv.cloud_msg(conv.GOAL_FIELDS, [[0.5, 0.0, 0.4, 0, 0, 0]],
                                                 now))
        assert node.inputs.context(now).floor_height == 0.0
        (res,) = node.set_parameters([Parameter("world.floor_height", value=0.12)])
        assert res.successful, res.reason
        assert node.inputs.context(now).floor_height == pytest.approx(0.12)
        assert node.inputs.context_at(now)[0].floor_height == pytest.approx(0.12)
    finally:
        node.destroy_node()


def test_what_a_node_reads_only_at_start_is_refused_live_not_accepted_and_ignored(ros):
    from hipbi_ros.nodes.controller import Controller
    from hipbi_ros.nodes.planner import Planner

    ros("scenario:=maze")
    for cls, fixed in ((Controller, [Parameter("controller.command_topic", value="/other"),
                                     Parameter("controller.executor", value="events"),
                                     Parameter("diagnostics.period", value=0.5)]),
                       (Planner, [Parameter("diagnostics.period", value=0.5)])):
        node = cls()
        try:
            for p in fixed:
                (res,) = node.set_parameters([p])
                assert not res.successful and p.name in res.reason, (cls, p.name)
                assert "restart" in res.reason
                (res,) = node.set_parameters([Parameter(p.name, value=node.params[p.name])])
                assert res.successful  # setting the value it has is no change
        finally:
            node.destroy_node()


def test_the_bridge_applies_its_parameters_at_start_only(ros):
    from sim_bridge.bridge_node import SimBridge

    ros("scenario:=maze")
    node = SimBridge()
    try:
        for p in (Parameter("sim.rate", value=20.0), Parameter("world.obstacles", value=3)):
            (res,) = node.set_parameters([p])
            assert not res.successful and "start only" in res.reason, res.reason
    finally:
        node.destroy_node()


def test_temperatures_message_is_self_describing_and_round_trips():
    names = ["goal", "spheres", "damping"]
    msg = conv.temperatures_msg(names, [0.5, 0.3, 0.2], [[5.0, 3.0, 2.0]], 123)
    assert list(msg.name) == names
    assert np.allclose(msg.effort, [0.5, 0.3, 0.2])
    # Any order on the wire, the policy's order out.
    t = conv.temperatures_from_msg(msg, ["damping", "goal", "spheres"])
    assert np.allclose(t.beta, [0.2, 0.5, 0.3]) and t.stamp_ns == 123


@pytest.mark.parametrize("beta, names, match", [
    ([0.5, 0.6, 0.2], ["a", "b", "c"], "summing to 1"),
    ([1.2, -0.2, 0.0], ["a", "b", "c"], ">= 0"),
    ([np.nan, 0.5, 0.5], ["a", "b", "c"], "finite"),
    ([0.5, 0.3, 0.2], ["a", "b", "x"], "expected the experts"),
])
def test_malformed_temperatures_are_rejected_with_a_named_error(beta, names, match):
    msg = conv.temperatures_msg(names, beta, [[1.0, 1.0, 1.0]], 1)
    with pytest.raises(HipbiError, match=match):
        conv.temperatures_from_msg(msg, ["a", "b", "c"])


def test_joint_state_is_read_by_name_and_rejects_missing_or_nonfinite_joints():
    msg = conv.joint_state_msg(["y", "x", "extra"], [2.0, 1.0, 9.0], [20.0, 10.0, 0.0], 5)
    s = conv.joint_state_from_msg(msg, ["x", "y"])
    assert np.allclose(s.q, [1, 2]) and np.allclose(s.qd, [10, 20])
    with pytest.raises(HipbiError, match="missing joints"):
        conv.joint_state_from_msg(msg, ["x", "z"])
    msg.position[1] = float("inf")
    with pytest.raises(HipbiError, match="finite"):
        conv.joint_state_from_msg(msg, ["x", "y"])


coord = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord, st.floats(0, 100)), max_size=6))
def test_world_snapshot_round_trips_through_pointcloud2(spheres):
    rows = np.array(spheres, float).reshape(-1, 5)
    ctx = Context(goal=np.array([1.0, 2.0]), goal_velocity=np.array([0.5, 0.0]),
                  spheres=Spheres(rows[:, :2], rows[:, 4], rows[:, 2:4]),
                  boxes=Boxes(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2))))
    s = conv.cloud_from_msg(conv.cloud_msg(conv.SPHERE_FIELDS, conv.sphere_rows(ctx), 1),
                            conv.SPHERE_FIELDS, "spheres")
    back = conv.spheres_from_rows(s, 2)
    assert np.allclose(back.centers, ctx.spheres.centers)
    assert np.allclose(back.velocities, ctx.spheres.velocities)
    assert np.allclose(back.radii, ctx.spheres.radii)
    g = conv.cloud_from_msg(conv.cloud_msg(conv.GOAL_FIELDS, conv.goal_rows(ctx), 1),
                            conv.GOAL_FIELDS, "goal")
    goal, gv = conv.goal_from_rows(g, 2)
    assert np.allclose(goal, ctx.goal) and np.allclose(gv, ctx.goal_velocity)


def test_negative_radius_is_rejected():
    rows = np.array([[0, 0, 0, 0, 0, 0, -1.0]])
    with pytest.raises(HipbiError, match="radius"):
        conv.spheres_from_rows(rows, 2)


def test_temperatures_below_the_scenario_floor_are_rejected_naming_the_expert():
    """A well-formed message that switches an expert off (weight under hipbi.beta_floor) is
    not from this scenario's planner: found by the live fuzz test, where such a message
    turned box avoidance off and the particle hit the wall."""
    from sensor_msgs.msg import JointState

    from hipbi_ros.core.exceptions import SimplexError
    from hipbi_ros.nodes import conversions as conv

    names = ["goal", "boxes", "damping"]
    msg = JointState(name=names, position=[0.6, 0.004, 0.396], velocity=[1.0, 1.0, 1.0])
    with pytest.raises(SimplexError, match="'boxes'.*below hipbi.beta_floor 0.05"):
        conv.temperatures_from_msg(msg, names, beta_floor=0.05)
    ok = JointState(name=names, position=[0.6, 0.05, 0.35], velocity=[1.0, 1.0, 1.0])
    assert conv.temperatures_from_msg(ok, names, beta_floor=0.05).beta[1] == pytest.approx(0.05)



def test_the_controllers_inputs_come_through_its_input_thread_with_its_remapping():
    """Every subscription of the controller sits on its hidden input node (InputNode), taken
    by that node's own thread; a remapping given to the controller applies to them, and the
    helper has no services and no QoS event handlers (nothing else in its wait set)."""
    import time

    from sensor_msgs.msg import JointState

    from hipbi_ros.nodes.controller import Controller

    rclpy.init(args=["--ros-args", "-p", "scenario:=maze", "-r",
                     "controller:joint_states:=/arm/joint_states"])
    node = pub_node = None
    try:
        node = Controller()
        hidden = node.input.node
        assert hidden.get_name() == "_controller_input"
        topics = sorted(s.topic_name for s in hidden.subscriptions)
        assert topics == ["/arm/joint_states", "/hipbi/temperatures", "/world/boxes",
                          "/world/goal", "/world/spheres"], topics
        assert not list(node.subscriptions)  # the controller node keeps none of its own
        assert not list(hidden.services) and not list(hidden.waitables)
        pub_node = rclpy.create_node("test_arm_driver")
        pub = pub_node.create_publisher(JointState, "/arm/joint_states", 10)
        plain = pub_node.create_publisher(JointState, "/joint_states", 10)
        names = list(node.model.joint_names)
        t_end = time.monotonic() + 10.0
        while node.inputs.state_count == 0 and time.monotonic() < t_end:
            now = pub_node.get_clock().now().nanoseconds
            plain.publish(conv.joint_state_msg(names, np.zeros(2), np.zeros(2), now))
            pub.publish(conv.joint_state_msg(names, np.array([0.5, -0.25]), np.zeros(2), now))
            time.sleep(0.02)  # nobody spins the controller node: its input thread takes it
        assert node.inputs.state_count > 0
        np.testing.assert_array_equal(node.inputs.state.q, [0.5, -0.25])
    finally:
        if pub_node is not None:
            pub_node.destroy_node()
        if node is not None:
            node.destroy_node()
            assert node.input.node is None  # stopped and destroyed with the controller
        rclpy.try_shutdown()


@contextlib.contextmanager
def owner_and_talker(name: str):
    """rclpy up with an owner node and a talker node; the InputNodes appended to the yielded
    list are stopped, both nodes destroyed and rclpy shut down on the way out."""
    rclpy.init(args=[])
    nodes, inputs = [], []
    try:
        nodes.append(rclpy.create_node(f"test_owner_{name}"))
        nodes.append(rclpy.create_node(f"test_talker_{name}"))
        yield nodes[0], nodes[1], inputs
    finally:
        for inp in inputs:
            inp.stop()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.parametrize("kind", ["waitset", "single"])
def test_an_input_callback_that_raises_is_reported_and_the_input_thread_goes_on(kind):
    import time

    from std_msgs.msg import String

    from hipbi_ros.nodes.lifecycle import InputNode

    with owner_and_talker("errors") as (owner, talker, inputs):
        errors, seen = [], []

        def callback(msg):
            seen.append(msg.data)
            if msg.data == "bad":
                raise RuntimeError("callback bug")

        inp = InputNode(owner, kind, errors.append)
        inputs.append(inp)
        inp.subscribe(String, "chatter", callback, 10)
        inp.start()
        pub = talker.create_publisher(String, "/chatter", 10)
        t_end = time.monotonic() + 10.0
        while "good" not in seen and time.monotonic() < t_end:
            pub.publish(String(data="bad" if not errors else "good"))
            time.sleep(0.02)
        assert errors and isinstance(errors[0], RuntimeError), errors
        assert "good" in seen  # still taking messages after the error
        inp.stop()  # idempotent: stopped again on the way out


def test_the_waitset_input_thread_takes_every_subscription_also_one_added_after_start():
    import time

    from std_msgs.msg import String

    from hipbi_ros.nodes.lifecycle import InputNode

    with pytest.raises(ValueError, match="'bogus' is not one of"):
        InputNode(None, "bogus")
    with owner_and_talker("ws") as (owner, talker, inputs):
        seen = []
        inp = InputNode(owner, "waitset", lambda e: seen.append(("error", e)))
        inputs.append(inp)
        inp.subscribe(String, "a", lambda m: seen.append(("a", m.data)), 10)
        inp.start()
        inp.subscribe(String, "b", lambda m: seen.append(("b", m.data)), 10)  # after start
        pubs = {t: talker.create_publisher(String, f"/{t}", 10) for t in "ab"}
        t_end = time.monotonic() + 10.0
        while {k for k, _ in seen} != {"a", "b"} and time.monotonic() < t_end:
            for t, pub in pubs.items():
                pub.publish(String(data=t * 3))
            time.sleep(0.02)
        assert ("a", "aaa") in seen and ("b", "bbb") in seen, seen
        assert not [x for x in seen if x[0] == "error"]
        t0 = time.monotonic()
        inp.stop()
        assert time.monotonic() - t0 < 0.5  # the wait ends within POLL
        assert not inp._thread.is_alive()


def test_a_poll_input_takes_its_messages_only_when_asked_newest_valid_first():
    import time

    from std_msgs.msg import String

    from hipbi_ros.nodes import qos
    from hipbi_ros.nodes.lifecycle import InputNode

    with owner_and_talker("poll") as (owner, talker, inputs):
        seen, tried, errors = [], [], []

        def newest(msg):  # accepts only even numbers, like a state check
            tried.append(msg.data)
            return int(msg.data) % 2 == 0

        inp = InputNode(owner, "poll", errors.append)
        inputs.append(inp)
        inp.subscribe(String, "s", newest, qos.STREAM_SUB, newest_valid=True)
        inp.subscribe(String, "w", lambda m: seen.append(m.data), qos.STREAM_SUB)
        inp.start()  # no thread: nothing is taken until poll()
        assert not inp._thread.is_alive()
        pubs = {t: talker.create_publisher(String, f"/{t}", qos.STREAM_PUB) for t in "sw"}
        t_end = time.monotonic() + 10.0
        while (min(p.get_subscription_count() for p in pubs.values()) == 0
               and time.monotonic() < t_end):
            time.sleep(0.01)
        time.sleep(0.2)
        for i in range(20):  # 0 .. 18 even, 19 odd: the newest valid is 18
            pubs["s"].publish(String(data=str(i)))
            pubs["w"].publish(String(data=str(i)))
        time.sleep(0.3)
        assert tried == [] and seen == []  # no callback between polls
        t_end = time.monotonic() + 5.0
        while len(seen) < 20 and time.monotonic() < t_end:
            inp.poll()
            time.sleep(0.05)
        assert tried == ["19", "18"], tried  # newest first, stops at the first accepted
        assert seen == [str(i) for i in range(20)]  # the others in arrival order
        assert inp.poll() == 0 and not errors
        other = InputNode(owner, "waitset")
        inputs.append(other)
        with pytest.raises(RuntimeError, match="runs its own thread"):
            other.poll()
        single = InputNode(owner, "single")
        inputs.append(single)
        with pytest.raises(ValueError, match="newest_valid needs the 'poll' or 'waitset'"):
            single.subscribe(String, "x", print, 10, newest_valid=True)


def test_the_waitset_input_takes_what_waits_newest_valid_first():
    """The controller's joint states: a burst that arrives while the callback is busy is
    read newest first, up to the first message the callback accepts (raw: as bytes)."""
    import time

    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from hipbi_ros.nodes import qos
    from hipbi_ros.nodes.lifecycle import InputNode

    with owner_and_talker("wsn") as (owner, talker, inputs):
        tried, errors = [], []

        def newest(blob):  # accepts only even numbers, like a state check
            data = deserialize_message(blob, String).data
            tried.append(data)
            if data == "0":
                time.sleep(0.5)  # busy: the burst waits in the queue meanwhile
            return int(data) % 2 == 0

        inp = InputNode(owner, "waitset", errors.append)
        inputs.append(inp)
        inp.subscribe(String, "s", newest, qos.STREAM_SUB, newest_valid=True, raw=True)
        inp.start()
        pub = talker.create_publisher(String, "/s", qos.STREAM_PUB)
        t_end = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < t_end:
            time.sleep(0.01)
        time.sleep(0.2)
        pub.publish(String(data="0"))
        while not tried and time.monotonic() < t_end:
            time.sleep(0.005)
        for i in range(1, 20):  # while "0" is in the callback: 19 odd, 18 even
            pub.publish(String(data=str(i)))
        while len(tried) < 3 and time.monotonic() < t_end:
            time.sleep(0.01)
        time.sleep(0.3)
        assert tried == ["0", "19", "18"], tried
        assert not errors


def test_cpus_parameters_are_checked_and_pin_every_thread():
    import os
    import threading

    from hipbi_ros.core.exceptions import ConfigError
    from hipbi_ros.nodes.lifecycle import pin_process
    from hipbi_ros.nodes.params import START_ONLY, check_node_parameter, parse_cpus

    allowed = sorted(os.sched_getaffinity(0))
    assert parse_cpus("controller.cpus", "") is None
    assert parse_cpus("controller.cpus", allowed[0]) == {allowed[0]}  # -p x:=0 is an int
    assert parse_cpus("planner.cpus", ",".join(map(str, allowed))) == set(allowed)
    for bad, why in (("a", "comma-separated CPU numbers"), ("999", "not among them"),
                     (1.5, "as a string")):
        with pytest.raises(ConfigError, match=f"controller.cpus: .*{why}"):
            check_node_parameter("controller.cpus", bad)
    assert {"controller.cpus", "planner.cpus", "sim.cpus"} <= set(START_ONLY)

    class FakeNode:
        params = {"sim.cpus": str(allowed[-1])}
        logged = []

        def get_logger(self):
            return self

        def info(self, text):
            self.logged.append(text)

    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)  # a thread that exists before pinning
    worker.start()
    before = os.sched_getaffinity(0)
    try:
        node = FakeNode()
        pin_process(node, "sim.cpus")
        for tid in os.listdir("/proc/self/task"):
            assert os.sched_getaffinity(int(tid)) == {allowed[-1]}
        assert node.logged == [f"sim.cpus: pinned to CPUs [{allowed[-1]}]"]
    finally:
        stop.set()
        worker.join()
        for tid in os.listdir("/proc/self/task"):
            os.sched_setaffinity(int(tid), before)


def test_dds_defaults_set_synchronous_publication_unless_the_user_chose():
    import os

    from hipbi_ros.demo import ros_env
    from hipbi_ros.nodes.lifecycle import PUBLICATION_MODE, dds_defaults

    key, mode = PUBLICATION_MODE
    assert dds_defaults({}) == {key: mode}
    assert dds_defaults({key: "ASYNCHRONOUS"}) == {key: "ASYNCHRONOUS"}  # the user's wins
    assert ros_env(7)[key] == os.environ.get(key, mode)


def test_takes_info_follows_rclpys_rule_for_callbacks():
    """InputNode hands a two-argument callback the message info, by rclpy's rule (its own
    check, not rclpy's private Subscription._callback_type)."""
    from hipbi_ros.nodes.lifecycle import takes_info

    class C:
        def one(self, msg):
            pass

        def two(self, msg, info):
            pass

    assert not takes_info(lambda m: None)
    assert takes_info(lambda m, i: None)
    assert not takes_info(lambda m, i=None: None)  # callable with one: the message only
    assert not takes_info(lambda *a: None)
    assert not takes_info(C().one) and takes_info(C().two)
    assert not takes_info(print)  # a builtin


@pytest.mark.parametrize("sim", [False, True])
def test_the_inputs_ros_time_is_the_node_clocks(sim):
    """``WorldInputs.ros_now_ns`` (the stamp checks' and the tick's ROS time) reads what the
    node's clock reads: the system clock, or sim time under ``use_sim_time``."""
    from hipbi_ros.nodes.controller import Controller

    rclpy.init(args=["--ros-args", "-p", "scenario:=maze", "-p",
                     f"use_sim_time:={'true' if sim else 'false'}"])
    node = None
    try:
        node = Controller()
        c0 = node.get_clock().now().nanoseconds
        t = node.inputs.ros_now_ns()
        c1 = node.get_clock().now().nanoseconds
        assert isinstance(t, int) and c0 <= t <= c1
        assert (t == 0) == sim  # sim time before any /clock message reads 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def test_the_diagnostics_report_fused_ticks_among_the_counted_ticks(ros):
    """The report runs beside the tick: a tick in progress may count as fused before the
    meter counts it (seen once on CI: ticks_fused 6744 > ticks 6743)."""
    from hipbi_ros.nodes.controller import Controller

    ros("scenario:=maze")
    node = Controller()
    try:
        sent = []
        node.diag_pub.publish = sent.append
        node.meter.count, node.fused_ticks = 6743, 6744  # the in-progress tick fused, uncounted
        node.diagnostics_callback()
        node.meter.count, node.fused_ticks = 6744, 6744
        node.diagnostics_callback()
        reports = [{kv.key: kv.value for kv in m.status[0].values} for m in sent]
        assert [(r["ticks"], r["ticks_fused"]) for r in reports] == [("6743", "6743"),
                                                                     ("6744", "6744")]
    finally:
        node.destroy_node()
