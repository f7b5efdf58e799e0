"""sim_bridge node: steps a simulation at ``sim.rate`` and publishes it as ROS topics.

Each tick applies the latest commanded acceleration (``/hipbi/reference`` accelerations,
converted to model units; the newest reference that passes the checks, taken when the tick
starts) for one tick (planar: one world step per tick), then publishes
``/joint_states``, the goal and obstacles (``/world/*`` PointCloud2 with velocities, and
``/world/markers`` for RViz at 10 Hz), ``/clock`` if ``sim.publish_clock`` and episode events
on ``/sim/events`` (``std_msgs/String`` JSON: ``ready``, ``start``, ``collision``,
``goal_reached``, ``done`` with the metrics). The episode clock starts once the controller's
reference and every topic of ``sim.start_after`` have delivered a message and
``/joint_states`` has ``sim.min_state_subscribers`` subscribers; until then the state is
published and the world held. Without a fresh command (older than 5 ticks) the
commanded acceleration is zero.
"""

from __future__ import annotations

import json
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import qos, topics
from hipbi_ros.nodes.lifecycle import InputNode, pin_process, spin_node
from hipbi_ros.nodes.conversions import message_class
from hipbi_ros.nodes.params import ScenarioParameters, time_scale
from hipbi_ros.nodes.timing import DeadlineLoop, Meter, diagnostic_array, log_errors
from sim_bridge.markers import world_markers
from sim_bridge.sims import make_sim


class SimBridge(Node):
    """See module docstring."""

    def __init__(self):
        super().__init__("sim_bridge", automatically_declare_parameters_from_overrides=True)
        self.params = ScenarioParameters(self)
        pin_process(self, "sim.cpus")
        p = self.params
        self.sim = make_sim(p.values)
        self.ts = time_scale(p.values)
        self.rate = float(p["sim.rate"])
        self.frame = p["sim.frame_id"]
        self.seed = int(p.values.get("seed", 0))
        self.sim.reset(self.seed)
        self.accel = np.zeros(len(self.sim.joint_names))
        self.accel_stamp = 0
        self.accel_tick = -1
        self.rejected = 0
        self.tick_count = 0
        self.started = False
        self.phase = getattr(self.sim, "phase", None)
        self.finished = False
        self.waiting = {t for t in p["sim.start_after"] if t}
        self.waiting.add(topics.REFERENCE)
        self.min_state_subscribers = int(p["sim.min_state_subscribers"])
        self.wait_subs = {}
        self.meter = Meter(1000)
        self.command_age = Meter(1000)
        pub = self.create_publisher
        self.state_pub = pub(JointState, topics.JOINT_STATES, qos.STREAM_PUB,
                             event_callbacks=qos.event_callbacks(self, topics.JOINT_STATES, True))
        self.goal_pub = pub(PointCloud2, topics.GOAL, qos.WORLD_PUB)
        self.spheres_pub = pub(PointCloud2, topics.SPHERES, qos.WORLD_PUB)
        self.boxes_pub = pub(PointCloud2, topics.BOXES, qos.WORLD_PUB)
        self.markers_pub = pub(MarkerArray, topics.MARKERS, qos.WORLD_PUB)
        self.events_pub = pub(String, topics.EVENTS, qos.EVENT_PUB)
        self.diag_pub = pub(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAG_PUB)
        self.clock_pub = pub(Clock, topics.CLOCK, 10) if p["sim.publish_clock"] else None
        # The controller's references are taken when a tick starts (InputNode "poll"): the
        # newest one that passes the checks, deserialised once, none of the others (no
        # callback per reference at the controller's rate).
        self.input = InputNode(self, "poll", log_errors(self, "input callback"))
        self.input.subscribe(JointTrajectory, topics.REFERENCE, self.reference_input,
                             qos.STREAM_SUB, newest_valid=True)
        self.create_timer(p["diagnostics.period"], self.diagnostics_callback)
        self.create_timer(0.1, self.markers_callback)
        self.create_timer(0.1, self.wait_callback)
        self.event("ready", scenario=p["scenario"], seed=self.seed, rate=self.rate)
        self.loop = DeadlineLoop(self.rate, self.tick, "sim_bridge", log_errors(self),
                                 alive=self.context.ok)
        self.loop.start()
        self.get_logger().info(
            f"sim_bridge: {p['scenario']} seed {self.seed} at {self.rate:g} Hz; waiting for "
            f"{sorted(self.waiting)} and {self.min_state_subscribers} subscriber(s) of "
            f"{topics.JOINT_STATES}")

    # ------------------------------------------------------------------ inputs

    def reference_input(self, msg: JointTrajectory) -> bool:
        """A reference taken by the tick's poll, newest first: True if it is used."""
        self.waiting.discard(topics.REFERENCE)
        try:
            a, stamp = conv.acceleration_from_reference(msg, self.sim.joint_names)
        except HipbiError as e:
            self.rejected += 1
            self.get_logger().warning(f"{topics.REFERENCE}: rejected: {e}",
                                      throttle_duration_sec=2.0)
            return False
        self.accel, self.accel_stamp, self.accel_tick = a, stamp, self.tick_count
        return True

    def wait_callback(self) -> None:
        """Subscribe (raw) to the start_after topics once their type is known."""
        if self.started:
            return
        types = dict(self.get_topic_names_and_types())
        for t in list(self.waiting):
            if t in self.wait_subs or t == topics.REFERENCE or t not in types:
                continue
            cls = message_class(types[t][0])
            self.wait_subs[t] = self.create_subscription(
                cls, t, lambda _m, t=t: self.waiting.discard(t), qos.PLAN_SUB, raw=True)

    # ------------------------------------------------------------------ loop

    def event(self, name: str, **fields) -> None:
        msg = String()
        msg.data = json.dumps(dict(event=name, step=self.sim.steps,
                                   stamp=self.get_clock().now().nanoseconds, **fields))
        self.events_pub.publish(msg)

    def tick(self) -> None:
        t0 = time.perf_counter()
        sim = self.sim
        if (not self.started and not self.waiting
                and self.state_pub.get_subscription_count() >= self.min_state_subscribers):
            self.started = True
            self.event("start")
        self.input.poll()
        if self.started and not sim.done:
            fresh = self.tick_count - self.accel_tick <= 5
            a = self.accel / self.ts**2 if fresh else np.zeros_like(self.accel)
            if self.accel_stamp:
                self.command_age.tick((self.get_clock().now().nanoseconds - self.accel_stamp)
                                      / 1e9)
            sim.step(a)
            if sim.collided_now:
                self.event("collision", clearance=float(getattr(sim, "clearance", lambda: 0)()))
            phase = getattr(sim, "phase", None)
            if phase != self.phase:  # Panda: intermediate target reached, final goal next
                self.phase = phase
                self.event("subgoal", phase=phase, goal=[float(g) for g in sim.context().goal])
            if sim.reached and not getattr(self, "_reached_sent", False):
                self._reached_sent = True
                self.event("goal_reached")
        self.tick_count += 1
        self.publish_state()
        if self.started and sim.done and not self.finished:
            self.finished = True
            self.event("done", **sim.summary())
            self.get_logger().info(f"episode done: {sim.summary()}")
            self.save_frame()
            if self.params["sim.exit_on_done"]:
                self.loop.stop()
                self.context.try_shutdown()
        self.meter.tick(time.perf_counter() - t0)

    def publish_state(self) -> None:
        sim = self.sim
        now = self.get_clock().now().nanoseconds
        f = self.frame
        self.state_pub.publish(conv.joint_state_msg(sim.joint_names, sim.q, sim.qd * self.ts, now))
        ctx = conv.context_to_ros(sim.context(), self.ts)
        self.goal_pub.publish(conv.cloud_msg(conv.GOAL_FIELDS, conv.goal_rows(ctx), now, f))
        self.spheres_pub.publish(conv.cloud_msg(conv.SPHERE_FIELDS, conv.sphere_rows(ctx), now, f))
        self.boxes_pub.publish(conv.cloud_msg(conv.BOX_FIELDS, conv.box_rows(ctx), now, f))
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=conv.to_stamp(
                int(sim.steps * sim.dt_model / self.ts * 1e9))))

    def save_frame(self) -> None:
        """The last frame of the scene as a PNG (``sim.render_file``; sims that render)."""
        path = self.params["sim.render_file"]
        if path and hasattr(self.sim, "render"):
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            plt.imsave(path, self.sim.render())

    def markers_callback(self) -> None:
        points, radii = self.sim.robot_points()
        self.markers_pub.publish(world_markers(
            self.sim.context(), points, radii, self.frame, self.get_clock().now().to_msg()))

    def diagnostics_callback(self) -> None:
        now = self.get_clock().now()
        values = {
            "rate_hz": self.meter.rate(),
            "target_rate_hz": self.rate,
            "overruns": self.loop.overruns,
            "compute_ms_mean": self.meter.mean_ms(),
            "compute_ms_max": self.meter.max_ms(),
            "command_age_ms_mean": self.command_age.mean_ms(),
            "command_age_ms_max": self.command_age.max_ms(),
            "steps": self.sim.steps,
            "started": self.started,
            "rejected./hipbi/reference": self.rejected,
        }
        self.diag_pub.publish(diagnostic_array(
            "hipbi_ros: sim_bridge", self.get_name(), values, now.to_msg()))

    def destroy_node(self):
        if hasattr(self, "loop"):
            self.loop.stop()
        if hasattr(self, "input"):
            self.input.stop()
        if hasattr(self, "sim") and hasattr(self.sim, "close"):
            self.sim.close()
        super().destroy_node()


def main(args=None):
    spin_node("sim_bridge", SimBridge, args)


if __name__ == "__main__":
    main()
