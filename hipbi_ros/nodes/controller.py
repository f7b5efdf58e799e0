"""Controller node (fast loop): the blended RMP action at a fixed rate.

At every tick (``controller.rate``, absolute-deadline pacing) it takes the latest joint state,
the world predicted to now and the latest temperatures, computes the blended action
``a = policy.action(q, qd, ctx, beta)`` (paper Eq. 1) and integrates it one tick into a
reference ``(q, qd)`` within the model limits. Between joint-state messages the reference is
propagated by the model; a new joint state resets it. Publishes the reference (positions,
velocities, accelerations) on ``/hipbi/reference`` and the velocity or position command on
``controller.command_topic`` (``std_msgs/Float64MultiArray``, joint order of the model) for
ros2_control's forward command controllers. Before the first plan it uses the normalised
``rmpflow.weights``.
"""

from __future__ import annotations

import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import qos, topics
from hipbi_ros.nodes.lifecycle import shutting_down
from hipbi_ros.nodes.inputs import WorldInputs, workspace_dim
from hipbi_ros.nodes.params import ScenarioParameters, floor_height, time_scale
from hipbi_ros.nodes.timing import DeadlineLoop, Meter, diagnostic_array, log_errors


class Controller(Node):
    """See module docstring."""

    def __init__(self):
        super().__init__("controller", automatically_declare_parameters_from_overrides=True)
        self.params = ScenarioParameters(self, on_change=self.configure)
        self.meter = Meter(2000)
        self.latency = Meter(500)
        self.configure(self.params.scenario)
        p = self.params
        self.inputs = WorldInputs(self, self.model.joint_names, self.dim, self.ts,
                                  floor_height(p.values))
        self.temperatures = None
        self.rejected_temperatures = 0
        self.create_subscription(JointState, topics.TEMPERATURES, self.temperatures_callback,
                                 qos.PLAN_SUB,
                                 event_callbacks=qos.event_callbacks(self, topics.TEMPERATURES))
        self.reference_pub = self.create_publisher(
            JointTrajectory, topics.REFERENCE, qos.STREAM_PUB,
            event_callbacks=qos.event_callbacks(self, topics.REFERENCE, True))
        self.command_topic = p["controller.command_topic"]
        self.command_pub = self.create_publisher(
            Float64MultiArray, self.command_topic, qos.STREAM_PUB,
            event_callbacks=qos.event_callbacks(self, self.command_topic, True))
        self.diag_pub = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, qos.DIAG_PUB)
        self.create_timer(p["diagnostics.period"], self.diagnostics_callback)
        self.ref = None  # (q (1, n), qd (1, n)) in model units
        self.ref_state_count = -1
        self.loop = DeadlineLoop(p["controller.rate"], self.tick, "controller", log_errors(self),
                                 alive=self.context.ok)
        self.loop.start()
        self.get_logger().info(
            f"controller: {p['scenario']} at {p['controller.rate']:g} Hz, "
            f"{p['controller.command_mode']} commands on {self.command_topic}, "
            f"experts {self.policy.names}")

    def configure(self, scenario) -> None:
        """(Re)build from the validated scenario (start and accepted live changes)."""
        self.policy = scenario.policy
        self.model = scenario.policy.model
        self.dim = workspace_dim(self.model)
        self.ts = time_scale(self.params.values)
        w = np.asarray(scenario.rmpflow_weights, float)
        self.fallback_beta = w / w.sum()
        self.mode = self.params["controller.command_mode"]
        self.dt = 1.0 / self.params["controller.rate"]
        if hasattr(self, "loop"):
            self.loop.set_rate(self.params["controller.rate"])
            self.inputs.time_scale = self.ts

    def temperatures_callback(self, msg: JointState) -> None:
        try:
            self.temperatures = conv.temperatures_from_msg(msg, self.policy.names)
        except HipbiError as e:
            self.rejected_temperatures += 1
            self.get_logger().warning(f"{topics.TEMPERATURES}: rejected message: {e}",
                                      throttle_duration_sec=2.0)

    def tick(self) -> None:
        if not self.inputs.ready():
            return
        t0 = time.perf_counter()
        now = self.get_clock().now().nanoseconds
        inputs = self.inputs
        if inputs.state_count != self.ref_state_count or self.ref is None:
            fresh = True
            self.ref_state_count = inputs.state_count
            self.ref = inputs.model_state()
            state_stamp = inputs.state.stamp_ns
        else:
            fresh = False
        q, qd = self.ref
        beta = self.fallback_beta if self.temperatures is None else self.temperatures.beta
        ctx = inputs.context(now)
        try:
            a = self.policy.action(q, qd, ctx, beta)
        except HipbiError as e:
            self.get_logger().error(f"policy: {e}", throttle_duration_sec=2.0)
            return
        q_n, qd_n, a = self.model.integrate(q, qd, a, self.dt * self.ts)
        self.ref = (q_n, qd_n)
        ts = self.ts
        stamp = now
        self.reference_pub.publish(conv.reference_msg(
            self.model.joint_names, q_n[0], qd_n[0] * ts, a[0] * ts * ts, stamp, self.dt))
        cmd = Float64MultiArray()
        cmd.layout.dim = [MultiArrayDimension(
            label=",".join(self.model.joint_names), size=self.model.dof, stride=self.model.dof)]
        cmd.data = [float(v) for v in (qd_n[0] * ts if self.mode == "velocity" else q_n[0])]
        self.command_pub.publish(cmd)
        if fresh and state_stamp:
            self.latency.tick((stamp - state_stamp) / 1e9)
        self.meter.tick(time.perf_counter() - t0)

    def diagnostics_callback(self) -> None:
        now = self.get_clock().now()
        values = {
            "rate_hz": self.meter.rate(),
            "target_rate_hz": float(self.params["controller.rate"]),
            "ticks": self.meter.count,
            "overruns": self.loop.overruns,
            "compute_ms_mean": self.meter.mean_ms(),
            "compute_ms_max": self.meter.max_ms(),
            "state_to_command_ms_mean": self.latency.mean_ms(),
            "state_to_command_ms_p99": self.latency.percentile_ms(99),
            "temperatures_age_ms": (
                float("inf") if self.temperatures is None
                else (now.nanoseconds - self.temperatures.stamp_ns) / 1e6),
            "rejected.temperatures": self.rejected_temperatures,
            "using_planner": self.temperatures is not None,
        }
        values.update(self.inputs.ages_ms(now.nanoseconds))
        values.update(self.inputs.rejected_values())
        self.diag_pub.publish(diagnostic_array(
            "hipbi_ros: controller", self.get_name(), values, now.to_msg()))

    def destroy_node(self):
        if hasattr(self, "loop"):
            self.loop.stop()
        super().destroy_node()


def main(args=None):
    rclpy.init(args=args)
    try:
        node = Controller()
    except HipbiError as e:
        print(f"controller: refusing to start: {e}", flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if not shutting_down():  # rclpy's take_message can fail mid-SIGINT: a clean stop
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
