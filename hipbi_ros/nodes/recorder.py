"""Recorder node: writes the live topics to a rosbag2 bag (MCAP, CDR, metadata version 9).

Subscribes with ``raw=True`` so the bag holds the exact wire bytes (what ``ros2 bag record``
stores; ``serialize_message`` may add padding the readers reject), via the pure-Python
``rosbags`` writer. Topics: ``recorder.topics`` (empty = every topic discovered, minus
``recorder.exclude``), discovered every 0.2 s. Like ``ros2 bag record`` it adapts its QoS to
the publishers it finds (reliable / transient-local only when every publisher offers it) and
stores the offered QoS in the metadata. SIGINT / SIGTERM close the bag (flush + metadata).
Parameters: ``recorder.output`` (bag directory, must not exist), ``recorder.storage``
(``mcap`` | ``sqlite3``), ``recorder.topics``, ``recorder.exclude``.
"""

from __future__ import annotations

import os
import threading
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from hipbi_ros.core.exceptions import ConfigError
from hipbi_ros.nodes.conversions import message_class
from hipbi_ros.nodes.lifecycle import (
    arm_stop_deadline,
    create_or_exit,
    init_or_exit,
    install_stop_handlers,
)

EXCLUDE = ["/parameter_events", "/rosout"]


def _qos_time(d) -> QosTime:
    return QosTime(sec=int(d.nanoseconds // 10**9), nsec=int(d.nanoseconds % 10**9))


def rosbags_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as the rosbags metadata type (offered_qos_profiles)."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


class Recorder(Node):
    """See module docstring."""

    def __init__(self):
        super().__init__("recorder")
        d = ParameterDescriptor
        self.declare_parameter("recorder.output", "", d(description="bag directory (new)"))
        self.declare_parameter("recorder.storage", "mcap", d(description="mcap | sqlite3"))
        self.declare_parameter("recorder.topics", [""], d(description="topics; [''] = all"))
        self.declare_parameter("recorder.exclude", EXCLUDE, d(description="topics not recorded"))
        out = self.get_parameter("recorder.output").value
        storage = self.get_parameter("recorder.storage").value
        if not out:
            raise ConfigError("recorder.output: expected a bag directory path, got ''")
        if os.path.exists(out):
            raise ConfigError(f"recorder.output: {out!r} already exists; expected a new path")
        if storage not in ("mcap", "sqlite3"):
            raise ConfigError(f"recorder.storage: expected mcap or sqlite3, got {storage!r}")
        self.add_on_set_parameters_callback(self.set_parameters_callback)
        self.topics = [t for t in self.get_parameter("recorder.topics").value if t]
        self.exclude = set(self.get_parameter("recorder.exclude").value)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(out, version=9, storage_plugin=plugin)
        self.writer.open()
        self.lock = threading.Lock()
        self.connections = {}
        self.subs = {}
        self.counts = {}
        self.closed = False
        self.create_timer(0.2, self.discover_callback)
        self.discover_callback()
        self.get_logger().info(f"recording to {out} ({storage})")

    def set_parameters_callback(self, parameters):
        from rcl_interfaces.msg import SetParametersResult

        names = [p.name for p in parameters]
        return SetParametersResult(
            successful=False, reason=f"{names[0]}: recorder parameters are read-only")

    def _subscription_qos(self, topic: str) -> tuple:
        infos = self.get_publishers_info_by_topic(topic)
        offered = [i.qos_profile for i in infos]
        reliable = bool(offered) and all(
            q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = bool(offered) and all(
            q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        profile = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        return profile, offered

    def discover_callback(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.exclude:
                continue
            if self.topics and topic not in self.topics:
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue  # only subscribers so far: wait for a publisher to know its QoS
            msgtype = types[0]
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"{topic}: type {msgtype} unknown here; not recorded")
                self.subs[topic] = None
                continue
            profile, offered = self._subscription_qos(topic)
            with self.lock:
                self.connections[topic] = self.writer.add_connection(
                    topic, msgtype, typestore=self.typestore,
                    offered_qos_profiles=[rosbags_qos(q) for q in offered])
                self.counts[topic] = 0
            self.subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self.write(t, data), profile, raw=True)
            self.get_logger().info(f"recording {topic} [{msgtype}]")

    def write(self, topic: str, data: bytes) -> None:
        with self.lock:
            if self.closed:
                return
            self.writer.write(self.connections[topic], time.time_ns(), data)
            self.counts[topic] += 1

    def drain(self, executor, idle: float = 0.3, limit: float = 10.0) -> None:
        """Take every message already queued: spin until nothing arrived for ``idle`` [s]."""
        t_end = time.monotonic() + limit
        last, t_last = -1, time.monotonic()
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.02)
            n = sum(self.counts.values())
            if n != last:
                last, t_last = n, time.monotonic()
            elif time.monotonic() - t_last > idle:
                break

    def close(self) -> None:
        with self.lock:
            if not self.closed:
                self.closed = True
                self.writer.close()

    def destroy_node(self):
        if hasattr(self, "writer"):
            self.close()
            self.get_logger().info(f"bag closed: {self.counts}")
        super().destroy_node()


def main(args=None):
    # Own SIGINT / SIGTERM handling: on a signal the recorder first drains what DDS already
    # delivered to its readers (it may lag behind the publishers on a loaded machine), then
    # closes the bag. rclpy's default handler would invalidate the context at once and lose
    # the queued tail of the run.
    init_or_exit("recorder", args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    install_stop_handlers(stop.set)
    node = create_or_exit("recorder", Recorder)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        node.drain(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if not stop.is_set():  # rclpy's take_message can fail mid-signal: a clean stop
            raise
    finally:
        arm_stop_deadline()  # also when the loop ended by an exception
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
