"""QoS profiles of the stack, chosen per topic (see :mod:`hipbi_ros.nodes.topics`).

Rule: publishers offer RELIABLE, subscribers request BEST_EFFORT. A best-effort reader matches
both reliable and best-effort writers, so every subscriber works whichever QoS the other side
(our bridge, ros2_control, a ``ros2 bag play``) offers; over shared memory on one host nothing
is lost unless a queue overflows, hence the deep queues on the fast topics. Incompatible-QoS
events are logged by :func:`event_callbacks`.
"""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _profile(depth: int, reliable: bool, latched: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


# Fast streams (joint states, commands at the controller rate): no stall may drop a sample.
STREAM_PUB = _profile(100, reliable=True)
STREAM_SUB = _profile(100, reliable=False)
# The joint-state input of a controller on the 'single' or 'events' input: only the newest
# state matters (as ros2_control's realtime buffer). A deeper queue read in order would hand
# a busy controller states that are already old, one after the other, and its latency would
# grow with the queue. The 'waitset' input (the default) and the planner read STREAM_SUB's
# deep queue newest valid first instead (InputNode newest_valid): the newest state, unless
# bad messages came after it.
STATE_SUB = _profile(1, reliable=False)
# World snapshots (goal, obstacles): only the newest matters.
WORLD_PUB = _profile(10, reliable=True)
WORLD_SUB = _profile(10, reliable=False)
# Temperatures: latched so a controller started late gets the last plan at once.
PLAN_PUB = _profile(1, reliable=True, latched=True)
PLAN_SUB = _profile(10, reliable=False)
# Episode events: latched history, so a late recorder or monitor still sees every event.
EVENT_PUB = _profile(100, reliable=True, latched=True)
EVENT_SUB = _profile(100, reliable=True, latched=True)
# /diagnostics follows the ROS convention (reliable, volatile).
DIAG_PUB = _profile(10, reliable=True)


def event_callbacks(node, topic: str, publisher: bool = False):
    """Callbacks that log incompatible-QoS events on ``topic`` (throttled)."""

    def incompatible_qos_callback(event):
        node.get_logger().warning(
            f"{topic}: incompatible QoS with a remote "
            f"{'subscriber' if publisher else 'publisher'} "
            f"(policy {event.last_policy_kind}, total {event.total_count})",
            throttle_duration_sec=5.0,
        )

    if publisher:
        return PublisherEventCallbacks(incompatible_qos=incompatible_qos_callback)
    return SubscriptionEventCallbacks(incompatible_qos=incompatible_qos_callback)
