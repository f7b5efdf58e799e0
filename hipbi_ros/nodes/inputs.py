"""Subscriptions shared by the controller and the planner: joint state and world snapshot.

Each callback validates its message (:mod:`hipbi_ros.nodes.conversions`; stamps with
:class:`~hipbi_ros.core.safety.StampGate`; joint states also against the robot's limits with
:func:`~hipbi_ros.core.safety.check_measured_state`); a rejected message is counted, logged
(throttled) and dropped, so only checked values reach the core. The latest accepted sample of
each input is kept with its header stamp and its stamp on the receiver's local clock
(:func:`~hipbi_ros.core.safety.receiver_stamp`: steady time, or sim time under
``use_sim_time``), which the fail-safe rules judge. :meth:`WorldInputs.context` predicts the
world to "now" under the constant-velocity model, at most ``obstacle_timeout`` ahead (stale
obstacles stay at their last predicted positions; never dropped).
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Callable, Optional

import numpy as np
from sensor_msgs.msg import JointState, PointCloud2

from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.core.safety import Limits, SafetyConfig, StampGate, check_measured_state
from hipbi_ros.core.safety import receiver_stamp
from hipbi_ros.core.types import Context
from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import qos, topics
from hipbi_ros.nodes.wire import JointStateReader


class WorldInputs:
    """Latest joint state, goal and obstacles for ``node`` (not a Node itself).

    Args:
        node: the owning node (subscriptions are created on it).
        joint_names: the model's joints, in the model's order.
        dim: workspace dimension d (2 planar, 3 Panda).
        time_scale: model time units per second.
        floor_height: Context.floor_height (scenario parameter), or None.
        limits: the robot's hard limits (model units) for the joint-state plausibility check;
            None: no check.
        config: clock tolerance and obstacle timeout (defaults of SafetyConfig if None).
        input_node: an :class:`~hipbi_ros.nodes.lifecycle.InputNode` to subscribe on (its
            own thread: the controller; ``poll``, taken when the owner asks: the planner,
            which keeps the newest valid joint state of a deep queue); None: on ``node``,
            with QoS event logging.
    """

    def __init__(self, node, joint_names, dim: int, time_scale: float,
                 floor_height: Optional[float] = None, limits: Optional[Limits] = None,
                 config: Optional[SafetyConfig] = None, input_node=None):
        self.node = node
        self.joint_names = list(joint_names)
        self.dim = dim
        self.time_scale = time_scale
        self.floor_height = floor_height
        self.limits = limits
        self.config = config or SafetyConfig()
        self.state: Optional[conv.JointSample] = None
        self.state_count = 0
        self.on_state: Optional[Callable[[], None]] = None  # called after each accepted state
        self.goal = None
        self.spheres = None
        self.boxes = None
        self.stamps = {"goal": 0, "spheres": 0, "boxes": 0}
        # Stamps on the receiver's local clock [s] (None: not received yet).
        self.local = {"state": None, "goal": None, "spheres": None, "boxes": None}
        tol = self.config.clock_tolerance
        self.gates = {k: StampGate(t, tol) for k, t in (
            ("state", topics.JOINT_STATES), ("goal", topics.GOAL), ("spheres", topics.SPHERES),
            ("boxes", topics.BOXES), ("temperatures", topics.TEMPERATURES))}
        self.sim_time = bool(node.get_parameter("use_sim_time").value)
        self.rejected = Counter()
        self.last_rejection = {}
        self._cache_key, self._cache = None, None
        if input_node is not None:
            sub = input_node.subscribe
        else:
            def sub(msg_type, topic, callback, profile):
                return node.create_subscription(msg_type, topic, callback, profile,
                                                event_callbacks=qos.event_callbacks(node, topic))
        # Joint states are read from their serialized bytes (wire.JointStateReader: the
        # stamp and the arrays straight from the buffer, the names parsed once).
        self._reader = JointStateReader(joint_names)
        if input_node is not None and input_node.kind in ("poll", "waitset"):
            # What waits is taken newest first until a state passes the checks: the planner
            # when its cycle asks (the queue is deep enough for a cycle of a 1 kHz stream),
            # the controller at each wake of its input thread (the newest state, unless bad
            # messages came after it).
            state_sub = input_node.subscribe(JointState, topics.JOINT_STATES,
                                             self.joint_state_raw_callback, qos.STREAM_SUB,
                                             newest_valid=True, raw=True)
        elif input_node is not None:
            state_sub = input_node.subscribe(JointState, topics.JOINT_STATES,
                                             self.joint_state_raw_callback, qos.STATE_SUB,
                                             raw=True)
        else:
            state_sub = sub(JointState, topics.JOINT_STATES, self.joint_state_callback,
                            qos.STATE_SUB)
        self._subs = [
            state_sub,
            sub(PointCloud2, topics.GOAL, self.goal_callback, qos.WORLD_SUB),
            sub(PointCloud2, topics.SPHERES, self.spheres_callback, qos.WORLD_SUB),
            sub(PointCloud2, topics.BOXES, self.boxes_callback, qos.WORLD_SUB),
        ]

    def local_now(self) -> float:
        """The receiver's local clock [s]: steady time, or the node's sim time."""
        if self.sim_time:
            return self.node.get_clock().now().nanoseconds / 1e9
        return time.monotonic()

    def ros_now_ns(self) -> int:
        """The node's ROS time [ns]: without sim time, the system clock that rclpy's ROS
        clock reads (``time.time_ns``, a C call instead of rclpy's Python wrappers: it is
        read twice per joint state); with sim time, the node's clock."""
        if self.sim_time:
            return self.node.get_clock().now().nanoseconds
        return time.time_ns()

    def reject(self, topic: str, err: Exception) -> None:
        self.rejected[topic] += 1
        self.last_rejection[topic] = str(err)[:160]
        self.node.get_logger().warning(
            f"{topic}: rejected message ({self.rejected[topic]} so far): {err}",
            throttle_duration_sec=2.0)

    def accept_stamp(self, key: str, stamp_ns: int) -> float:
        """Check a header stamp (raises StampError); return it on the local clock [s]."""
        ros_now = self.ros_now_ns() / 1e9
        self.gates[key].check(stamp_ns / 1e9, ros_now)
        return receiver_stamp(stamp_ns / 1e9, ros_now, self.local_now())

    def joint_state_callback(self, msg: JointState) -> bool:
        """Validate and keep a joint state; True if accepted (False: rejected, counted)."""
        return self._accept_state(lambda: conv.joint_state_from_msg(msg, self.joint_names))

    def joint_state_raw_callback(self, blob: bytes) -> bool:
        """:meth:`joint_state_callback` for a serialized JointState (the subscriptions')."""
        return self._accept_state(lambda: self._reader.read(blob))

    def _accept_state(self, read: Callable[[], conv.JointSample]) -> bool:
        try:
            s = read()
            if self.limits is not None:
                check_measured_state(topics.JOINT_STATES, s.q, s.qd / self.time_scale,
                                     self.limits)
            self.local["state"] = self.accept_stamp("state", s.stamp_ns)
            self.state = s
            self.state_count += 1
        except HipbiError as e:
            self.reject(topics.JOINT_STATES, e)
            return False
        if self.on_state is not None:
            self.on_state()
        return True

    def goal_callback(self, msg: PointCloud2) -> None:
        try:
            rows = conv.cloud_from_msg(msg, conv.GOAL_FIELDS, topics.GOAL)
            goal = conv.goal_from_rows(rows, self.dim)
            self.local["goal"] = self.accept_stamp("goal", conv.stamp_ns(msg.header.stamp))
            self.goal = goal
            self.stamps["goal"] = conv.stamp_ns(msg.header.stamp)
        except HipbiError as e:
            self.reject(topics.GOAL, e)

    def spheres_callback(self, msg: PointCloud2) -> None:
        try:
            rows = conv.cloud_from_msg(msg, conv.SPHERE_FIELDS, topics.SPHERES)
            spheres = conv.spheres_from_rows(rows, self.dim)
            self.local["spheres"] = self.accept_stamp(
                "spheres", conv.stamp_ns(msg.header.stamp))
            self.spheres = spheres
            self.stamps["spheres"] = conv.stamp_ns(msg.header.stamp)
        except HipbiError as e:
            self.reject(topics.SPHERES, e)

    def boxes_callback(self, msg: PointCloud2) -> None:
        try:
            rows = conv.cloud_from_msg(msg, conv.BOX_FIELDS, topics.BOXES)
            boxes = conv.boxes_from_rows(rows, self.dim)
            self.local["boxes"] = self.accept_stamp("boxes", conv.stamp_ns(msg.header.stamp))
            self.boxes = boxes
            self.stamps["boxes"] = conv.stamp_ns(msg.header.stamp)
        except HipbiError as e:
            self.reject(topics.BOXES, e)

    def ready(self) -> bool:
        return self.state is not None and self.goal is not None

    def obstacle_stamp(self) -> Optional[float]:
        """Local stamp [s] of the oldest world snapshot (goal, spheres, boxes) received."""
        got = [v for k, v in self.local.items() if k != "state" and v is not None]
        return min(got) if got else None

    def context(self, now_ns: int) -> Context:
        """World in model units, predicted from the goal's stamp to ``now_ns`` (at most
        ``obstacle_timeout`` ahead: stale obstacles are held at their last predicted
        positions, never dropped)."""
        ctx, age = self.context_at(now_ns)
        return ctx.predict(age)

    def context_at(self, now_ns: int) -> tuple:
        """``(snapshot, age)``: the world in model units at the goal's stamp, and how far
        [model time] :meth:`context` predicts it for ``now_ns``. The snapshot is the same
        object until a new goal, spheres or boxes message arrives (or the time scale or the
        floor height changes)."""
        key = (id(self.goal), id(self.spheres), id(self.boxes), self.time_scale,
               self.floor_height)
        if self._cache_key != key:  # rebuild only when a new snapshot arrived
            ctx = conv.world_context(self.goal, self.spheres, self.boxes, self.floor_height, 0.0)
            self._cache = conv.context_to_model(ctx, self.time_scale)
            self._cache_key = key
        age_s = self.config.prediction_age((now_ns - self.stamps["goal"]) / 1e9)
        return self._cache, age_s * self.time_scale

    def model_state(self):
        """(q (1, n), qd (1, n)) of the latest joint state in model units."""
        s = self.state
        return s.q[None].copy(), (s.qd / self.time_scale)[None].copy()

    def ages_ms(self, now_ns: int) -> dict:
        from hipbi_ros.nodes.timing import age_ms

        out = {"state_age_ms": age_ms(now_ns, self.state.stamp_ns if self.state else 0)}
        for k, v in self.stamps.items():
            out[f"{k}_age_ms"] = age_ms(now_ns, v)
        return out

    def rejected_values(self) -> dict:
        """Counts of rejected messages per topic, and the last reason, for /diagnostics."""
        out = {f"rejected{t.replace('/', '.')}": n for t, n in sorted(self.rejected.items())}
        for t, why in sorted(self.last_rejection.items()):
            out[f"last_rejected{t.replace('/', '.')}"] = why
        return out


def workspace_dim(model) -> int:
    """d of the model's points (2 planar, 3 Panda)."""
    q = np.zeros((1, model.dof))
    q = np.clip(q, model.q_min, model.q_max)
    return int(model.kinematics(q, np.zeros_like(q)).points.shape[-1])
