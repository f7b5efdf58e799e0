"""Subscriptions shared by the controller and the planner: joint state and world snapshot.

Each callback validates its message (:mod:`hipbi_ros.nodes.conversions`); a rejected message
is counted, logged (throttled) and dropped, so only checked values reach the core. The latest
accepted sample of each input is kept with its header stamp; :meth:`WorldInputs.context`
predicts the world to "now" under the constant-velocity model.
"""

from __future__ import annotations

from collections import Counter
from typing import Optional

import numpy as np
from sensor_msgs.msg import JointState, PointCloud2

from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.core.types import Context
from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import qos, topics


class WorldInputs:
    """Latest joint state, goal and obstacles for ``node`` (not a Node itself).

    Args:
        node: the owning node (subscriptions are created on it).
        joint_names: the model's joints, in the model's order.
        dim: workspace dimension d (2 planar, 3 Panda).
        time_scale: model time units per second.
        floor_height: Context.floor_height (scenario parameter), or None.
    """

    def __init__(self, node, joint_names, dim: int, time_scale: float,
                 floor_height: Optional[float] = None):
        self.node = node
        self.joint_names = list(joint_names)
        self.dim = dim
        self.time_scale = time_scale
        self.floor_height = floor_height
        self.state: Optional[conv.JointSample] = None
        self.state_count = 0
        self.goal = None
        self.spheres = None
        self.boxes = None
        self.stamps = {"goal": 0, "spheres": 0, "boxes": 0}
        self.rejected = Counter()
        self._cache_key, self._cache = None, None
        sub = node.create_subscription
        self._subs = [
            sub(JointState, topics.JOINT_STATES, self.joint_state_callback, qos.STREAM_SUB,
                event_callbacks=qos.event_callbacks(node, topics.JOINT_STATES)),
            sub(PointCloud2, topics.GOAL, self.goal_callback, qos.WORLD_SUB,
                event_callbacks=qos.event_callbacks(node, topics.GOAL)),
            sub(PointCloud2, topics.SPHERES, self.spheres_callback, qos.WORLD_SUB,
                event_callbacks=qos.event_callbacks(node, topics.SPHERES)),
            sub(PointCloud2, topics.BOXES, self.boxes_callback, qos.WORLD_SUB,
                event_callbacks=qos.event_callbacks(node, topics.BOXES)),
        ]

    def reject(self, topic: str, err: Exception) -> None:
        self.rejected[topic] += 1
        self.node.get_logger().warning(
            f"{topic}: rejected message ({self.rejected[topic]} so far): {err}",
            throttle_duration_sec=2.0)

    def joint_state_callback(self, msg: JointState) -> None:
        try:
            self.state = conv.joint_state_from_msg(msg, self.joint_names)
            self.state_count += 1
        except HipbiError as e:
            self.reject(topics.JOINT_STATES, e)

    def goal_callback(self, msg: PointCloud2) -> None:
        try:
            rows = conv.cloud_from_msg(msg, conv.GOAL_FIELDS, topics.GOAL)
            self.goal = conv.goal_from_rows(rows, self.dim)
            self.stamps["goal"] = conv.stamp_ns(msg.header.stamp)
        except HipbiError as e:
            self.reject(topics.GOAL, e)

    def spheres_callback(self, msg: PointCloud2) -> None:
        try:
            rows = conv.cloud_from_msg(msg, conv.SPHERE_FIELDS, topics.SPHERES)
            self.spheres = conv.spheres_from_rows(rows, self.dim)
            self.stamps["spheres"] = conv.stamp_ns(msg.header.stamp)
        except HipbiError as e:
            self.reject(topics.SPHERES, e)

    def boxes_callback(self, msg: PointCloud2) -> None:
        try:
            rows = conv.cloud_from_msg(msg, conv.BOX_FIELDS, topics.BOXES)
            self.boxes = conv.boxes_from_rows(rows, self.dim)
            self.stamps["boxes"] = conv.stamp_ns(msg.header.stamp)
        except HipbiError as e:
            self.reject(topics.BOXES, e)

    def ready(self) -> bool:
        return self.state is not None and self.goal is not None

    def context(self, now_ns: int) -> Context:
        """World in model units, predicted from the goal's stamp to ``now_ns``."""
        key = (id(self.goal), id(self.spheres), id(self.boxes), self.time_scale)
        if self._cache_key != key:  # rebuild only when a new snapshot arrived
            ctx = conv.world_context(self.goal, self.spheres, self.boxes, self.floor_height, 0.0)
            self._cache = conv.context_to_model(ctx, self.time_scale)
            self._cache_key = key
        ctx = self._cache
        age_s = max(0.0, (now_ns - self.stamps["goal"]) / 1e9)
        return ctx.predict(age_s * self.time_scale)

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
        return {f"rejected{t.replace('/', '.')}": n for t, n in sorted(self.rejected.items())}


def workspace_dim(model) -> int:
    """d of the model's points (2 planar, 3 Panda)."""
    q = np.zeros((1, model.dof))
    q = np.clip(q, model.q_min, model.q_max)
    return int(model.kinematics(q, np.zeros_like(q)).points.shape[-1])
