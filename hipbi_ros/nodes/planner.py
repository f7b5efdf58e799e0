"""Planner node (slow loop): HiPBI's iCEM over the temperatures at ``planner.rate``.

Each cycle first takes its inputs (the newest joint state of its queue that passes the checks,
and the world messages since the last cycle; no callback runs between cycles), then plans from
the latest joint state and the world predicted to now
(:class:`~hipbi_ros.core.planners.hipbi.HiPBIPlanner`, warm-started from the previous cycle)
and publishes the temperatures on ``/hipbi/temperatures`` as a ``sensor_msgs/JointState``:
``name`` = expert names (the order of ``experts.names``), ``position`` = beta handed to the
controller (``hipbi.execute``: best sample or mean), ``velocity`` = the Dirichlet concentration
alpha of the first segment, ``effort`` = its mean alpha / sum(alpha); ``header.stamp`` = the
time the plan was published. A cycle that takes longer than the period delays the next one
(no backlog); the achieved rate is on ``/diagnostics``.

Fail-safe: inputs are validated like the controller's (rejected messages counted on
``/diagnostics``); a cycle whose joint state is older than the controller's temperature
timeout (``controller.temperature_periods`` planner periods, receiver's clock) publishes
nothing (a plan for where the robot was long ago is not a plan; the controller falls back).
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.core.planners import HiPBIPlanner
from hipbi_ros.core.safety import Limits, age
from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import qos, topics
from hipbi_ros.nodes.inputs import WorldInputs, workspace_dim
from hipbi_ros.nodes.lifecycle import InputNode, pin_process, spin_node, warm_up_policy
from hipbi_ros.nodes.params import ScenarioParameters, floor_height, safety_config, time_scale
from hipbi_ros.nodes.timing import DeadlineLoop, Meter, diagnostic_array, log_errors


class Planner(Node):
    """See module docstring."""

    def __init__(self):
        super().__init__("planner", automatically_declare_parameters_from_overrides=True)
        self.params = ScenarioParameters(self, on_change=self.configure,
                                         start_only=("diagnostics.period",))  # its timer
        pin_process(self, "planner.cpus")
        self.meter = Meter(200)
        self.last_cost = float("nan")
        self.skipped_stale = 0
        self.configure(self.params.scenario)
        warm_up_policy(self, self.policy)
        p = self.params
        # The inputs are taken when a cycle starts (InputNode "poll"): the newest valid joint
        # state of the queue, so the planner checks one state per cycle, not each of the 100
        # a 1 kHz stream brings between its cycles.
        self.input = InputNode(self, "poll", log_errors(self, "input callback"))
        self.inputs = WorldInputs(self, self.policy.model.joint_names, self.dim, self.ts,
                                  floor_height(p.values), Limits.of_model(self.policy.model),
                                  self.safety, input_node=self.input)
        self.pub = self.create_publisher(
            JointState, topics.TEMPERATURES, qos.PLAN_PUB,
            event_callbacks=qos.event_callbacks(self, topics.TEMPERATURES, True))
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAG_PUB)
        self.create_timer(p["diagnostics.period"], self.diagnostics_callback)
        self.loop = DeadlineLoop(p["planner.rate"], self.cycle, "planner", log_errors(self),
                                 alive=self.context.ok, catch_up=False)
        self.loop.start()
        self.get_logger().info(
            f"planner: {p['scenario']} at {p['planner.rate']:g} Hz, horizon "
            f"{self.planner.config.horizon}, experts {self.policy.names}")

    def configure(self, scenario) -> None:
        self.policy = scenario.policy
        self.dim = workspace_dim(self.policy.model)
        self.ts = time_scale(self.params.values)
        self.planner = HiPBIPlanner(scenario.policy, scenario.cost, scenario.hipbi)
        self.planner.reset(int(self.params.values.get("seed", 0)))
        self.safety = safety_config(self.params.values)
        if hasattr(self, "loop"):
            self.loop.set_rate(self.params["planner.rate"])
            self.inputs.time_scale = self.ts
            self.inputs.config = self.safety
            self.inputs.limits = Limits.of_model(self.policy.model)
            self.inputs.floor_height = floor_height(self.params.values)

    def cycle(self) -> None:
        self.input.poll()
        if not self.inputs.ready():
            return
        if age(self.inputs.local_now(), self.inputs.local["state"]) > \
                self.safety.temperature_timeout:
            self.skipped_stale += 1
            self.get_logger().warning("joint state stale: not planning",
                                      throttle_duration_sec=2.0)
            return
        t0 = time.perf_counter()
        now = self.get_clock().now().nanoseconds
        q, qd = self.inputs.model_state()
        # The state is older than now: predict the world to the state's time, not beyond.
        ctx = self.inputs.context(self.inputs.state.stamp_ns or now)
        planner = self.planner
        try:
            plan = planner.command(q, qd, ctx)
        except HipbiError as e:
            self.get_logger().error(f"planner: {e}", throttle_duration_sec=2.0)
            return
        if not np.all(np.isfinite(plan.beta)):
            self.get_logger().error("planner: non-finite temperatures, not published")
            return
        self.last_cost = float(plan.cost)
        self.pub.publish(conv.temperatures_msg(
            planner.names, plan.beta, plan.alpha, self.get_clock().now().nanoseconds))
        self.meter.tick(time.perf_counter() - t0)

    def diagnostics_callback(self) -> None:
        now = self.get_clock().now()
        values = {
            "rate_hz": self.meter.rate(),
            "target_rate_hz": float(self.params["planner.rate"]),
            "cycles": self.meter.count,
            "compute_ms_mean": self.meter.mean_ms(),
            "compute_ms_max": self.meter.max_ms(),
            "cost": self.last_cost,
            "skipped_stale_state": self.skipped_stale,
        }
        values.update(self.inputs.ages_ms(now.nanoseconds))
        values.update(self.inputs.rejected_values())
        self.diag_pub.publish(diagnostic_array(
            "hipbi_ros: planner", self.get_name(), values, now.to_msg()))

    def destroy_node(self):
        if hasattr(self, "loop"):
            self.loop.stop(timeout=5.0)
        if hasattr(self, "input"):
            self.input.stop()
        super().destroy_node()


def main(args=None):
    spin_node("planner", Planner, args)


if __name__ == "__main__":
    main()
