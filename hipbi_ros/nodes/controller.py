"""Controller node (fast loop): the blended RMP action at a fixed rate, behind the fail-safe rules.

At every tick (``controller.rate``, absolute-deadline pacing; with ``controller.tick_on_state``
also at once on each fresh joint state, inside the state's callback, the schedule re-phased to
it) it takes the latest joint state, the world predicted to now and the latest temperatures,
and asks :class:`~hipbi_ros.core.safety.Supervisor` for the command: the blended action
``a = policy.action(q, qd, ctx, beta)`` (paper Eq. 1) in NORMAL mode, with fallback
temperatures (the last good ones decaying to ``rmpflow.weights``) in DEGRADED mode, a smooth
jerk-limited brake in BRAKING / STOPPING mode (or when the policy fails or returns non-finite
values), always through the :class:`~hipbi_ros.core.safety.CommandLimiter` (position,
velocity, acceleration and jerk limits with ``controller.limit_margin``). The result is
integrated one tick into a reference ``(q, qd)``. Between joint-state messages the reference
is propagated by the model; a new, fresh joint state resets it. Publishes the reference
(positions, velocities, accelerations) on ``/hipbi/reference`` and the velocity or position
command on ``controller.command_topic`` (``std_msgs/Float64MultiArray``, joint order of the
model) for ros2_control's forward command controllers.

Modes (on ``/diagnostics`` with counts, and logged when they change; input ages are judged
on the receiver's clock: steady time, or sim time under ``use_sim_time``):

- WAITING: no joint state or goal yet; nothing is published (the robot holds itself).
- NORMAL: fresh joint state (younger than ``controller.state_timeout``) and temperatures
  (younger than ``controller.temperature_periods`` planner periods).
- DEGRADED: temperatures stale or the planner gone; fallback temperatures; recovers with the
  first fresh plan.
- BRAKING: joint state stale; the reference brakes to rest and holds; resumes on fresh state.
- STOPPING: SIGINT / SIGTERM: the reference brakes to rest (at most
  ``controller.stop_timeout``), then a final command with zero velocity (velocity mode) or the
  reached position (position mode) is published and the node exits 0.

Stale obstacles are never dropped: they are held at their last predicted positions.

Threads: every subscription sits on a hidden helper node (``_controller_input``,
:class:`~hipbi_ros.nodes.lifecycle.InputNode`) spun by its own thread, so a joint state's
callback (and the inline tick) does not wait for this node's executor, which serves the
parameters, services and the diagnostics timer; the loop thread ticks when no state comes.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from hipbi_ros.core.exceptions import HipbiError
from hipbi_ros.core.safety import Limits, Mode, Supervisor
from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import qos, topics
from hipbi_ros.nodes.inputs import WorldInputs, workspace_dim
from hipbi_ros.nodes.lifecycle import (
    InputNode,
    arm_stop_deadline,
    create_or_exit,
    init_or_exit,
    install_stop_handlers,
    make_executor,
    pin_process,
    warm_up_policy,
)
from hipbi_ros.nodes.params import ScenarioParameters, floor_height, safety_config, time_scale
from hipbi_ros.nodes.timing import (DeadlineLoop, Meter, Soon, age_ms, diagnostic_array,
                                    log_errors)
from hipbi_ros.nodes.wire import CommandWire, ReferenceWire, WireError, command_msg

LEVEL = {Mode.NORMAL: DiagnosticStatus.OK, Mode.DEGRADED: DiagnosticStatus.WARN,
         Mode.WAITING: DiagnosticStatus.WARN, Mode.STOPPING: DiagnosticStatus.WARN,
         Mode.BRAKING: DiagnosticStatus.ERROR}


class Controller(Node):
    """See module docstring."""

    def __init__(self):
        super().__init__("controller", automatically_declare_parameters_from_overrides=True)
        # Read once below (the input thread, the publisher, the timer): start-only.
        self.params = ScenarioParameters(self, on_change=self.configure, start_only=(
            "controller.executor", "controller.command_topic", "diagnostics.period"))
        pin_process(self, "controller.cpus")
        self.meter = Meter(2000)
        self.latency = Meter(500)
        self.lock = threading.RLock()
        self.supervisor = None
        self.stop_requested = 0.0  # monotonic time of the stop request (0: none)
        self.stopped = threading.Event()
        self.configure(self.params.scenario)
        warm_up_policy(self, self.policy, rollout=False)  # no rollouts here: less memory
        p = self.params
        # Every input is taken by a thread of its own, on a hidden helper node (InputNode):
        # this node's executor no longer rebuilds its whole wait set before each state.
        self.input = InputNode(self, p["controller.executor"], log_errors(self, "input callback"))
        self.inputs = WorldInputs(self, self.model.joint_names, self.dim, self.ts,
                                  floor_height(p.values), self.limits, self.safety,
                                  input_node=self.input)
        self.temperatures = None
        self.input.subscribe(JointState, topics.TEMPERATURES, self.temperatures_callback,
                             qos.PLAN_SUB)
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
        # A mode change is reported at once, but from a thread of its own: building and
        # publishing the report costs ~0.5 ms, which the tick (the state's thread) must not
        # wait for, least of all when the mode flaps under load.
        self.diagnostics_soon = Soon(self.diagnostics_callback, "controller_diagnostics",
                                     log_errors(self, "diagnostics"))
        self.ref = None  # (q (1, n), qd (1, n)) in model units
        self.ref_state_count = -1
        self.fused_ticks = 0  # ticks served by the fused compiled call (_fused_tick)
        self.fused_errors_seen = 0
        self.loop = DeadlineLoop(p["controller.rate"], self.tick, "controller", log_errors(self),
                                 alive=self.context.ok)
        if p["controller.tick_on_state"]:
            self.inputs.on_state = self.loop.tick_inline
        self.loop.start()
        self.input.start()
        self.get_logger().info(
            f"controller: {p['scenario']} at {p['controller.rate']:g} Hz, "
            f"{p['controller.command_mode']} commands on {self.command_topic}, "
            f"experts {self.policy.names}; state timeout {self.safety.state_timeout:g} s, "
            f"temperatures stale after {self.safety.temperature_timeout:g} s")

    def configure(self, scenario) -> None:
        """(Re)build from the validated scenario (start and accepted live changes)."""
        with self.lock:
            self.policy = scenario.policy
            self.beta_floor = float(scenario.hipbi.beta_floor)
            self.model = scenario.policy.model
            self.dim = workspace_dim(self.model)
            self.ts = time_scale(self.params.values)
            self.mode = self.params["controller.command_mode"]
            self.dt = 1.0 / self.params["controller.rate"]
            self.safety = safety_config(self.params.values)
            self.wire = self._wire()
            jerk = float(self.params["controller.jerk_limit"]) or None
            self.limits = Limits.of_model(self.model, jerk)
            old = self.supervisor
            self.supervisor = Supervisor(self.limits, self.safety, scenario.rmpflow_weights)
            if old is not None:  # keep what was received and the last command
                new = self.supervisor
                new.health.state_stamp = old.health.state_stamp
                new.health.obstacle_stamp = old.health.obstacle_stamp
                if old.fallback.last is not None and old.fallback.last.shape == (
                        len(self.policy.names),):
                    new.temperatures(old.fallback.last, old.fallback.last_stamp)
                new.entered, new.replaced, new.a_prev = old.entered, old.replaced, old.a_prev
                new.fused_errors = old.fused_errors
                new.stopping = old.stopping
            if hasattr(self, "loop"):
                self.loop.set_rate(self.params["controller.rate"])
                self.inputs.time_scale = self.ts
                self.inputs.limits = self.limits
                self.inputs.config = self.safety
                self.inputs.floor_height = floor_height(self.params.values)
                self.inputs.on_state = (self.loop.tick_inline
                                        if self.params["controller.tick_on_state"] else None)

    # ------------------------------------------------------------------ inputs

    def temperatures_callback(self, msg: JointState) -> None:
        try:
            t = conv.temperatures_from_msg(msg, self.policy.names, self.beta_floor)
            local = self.inputs.accept_stamp("temperatures", t.stamp_ns)
        except HipbiError as e:
            self.inputs.reject(topics.TEMPERATURES, e)
            return
        self.temperatures = t
        self.supervisor.temperatures(t.beta, local)

    # ------------------------------------------------------------------ loop

    def request_stop(self) -> None:
        """SIGINT / SIGTERM: brake to rest, then the final command (see module docstring)."""
        if self.stop_requested:  # a second signal: stop now
            self.finish_stop()
            return
        self.stop_requested = time.monotonic()
        self.get_logger().info("stop requested: braking to rest")

    def tick(self) -> None:
        if self.stopped.is_set():
            return
        with self.lock:
            self._tick()

    def _tick(self) -> None:
        inputs, sup = self.inputs, self.supervisor
        if self.stop_requested and not sup.stopping:
            sup.stop()
        if not inputs.ready():
            if sup.stopping:
                self.finish_stop()
            return
        t0 = time.perf_counter()
        now = inputs.local_now()
        sup.state(inputs.local["state"])
        sup.obstacles(inputs.obstacle_stamp())
        mode = sup.mode(now)
        fresh = False
        if self.ref is None or (inputs.state_count != self.ref_state_count
                                and mode in (Mode.NORMAL, Mode.DEGRADED)):
            fresh = True
            self.ref_state_count = inputs.state_count
            self.ref = inputs.model_state()
            state_stamp = inputs.state.stamp_ns
        q, qd = self.ref
        ros_now = inputs.ros_now_ns()
        dt = self.dt * self.ts

        def policy(beta):
            return self.policy.action(q, qd, inputs.context(ros_now), beta)[0]

        d = sup.step(now, q[0], qd[0], dt, policy, self._fused_tick(q, qd, ros_now, dt))
        if d.integrated is not None:
            q_n, qd_n, a = d.integrated
            self.fused_ticks += 1
        else:
            q_n, qd_n, a = self.model.integrate(q, qd, d.a[None], dt)
        sup.applied(a[0])
        self.ref = (q_n, qd_n)
        self.publish(q_n[0], qd_n[0], a[0], ros_now)
        if d.reason:
            self.get_logger().error(f"{d.reason}: braking", throttle_duration_sec=2.0)
        if sup.fused_errors != self.fused_errors_seen:  # served by the policy path instead
            self.fused_errors_seen = sup.fused_errors
            self.get_logger().error(f"fused tick failed ({sup.last_fused_error}); the "
                                    "policy's own path served the tick",
                                    throttle_duration_sec=2.0)
        if d.changed:
            # rclpy: one severity per call site. Braking / stopping always logged; the
            # planner-driven changes throttled (a planner slower than planner.rate flaps).
            if d.mode in (Mode.BRAKING, Mode.STOPPING):
                self.get_logger().warning(f"mode: {d.mode.value}")
            elif d.mode is Mode.NORMAL:
                self.get_logger().info("mode: normal", throttle_duration_sec=1.0)
            else:
                self.get_logger().warning(f"mode: {d.mode.value}", throttle_duration_sec=1.0)
            self.diagnostics_soon.request()
        if fresh and state_stamp:
            self.latency.tick((ros_now - state_stamp) / 1e9)
        self.meter.tick(time.perf_counter() - t0)
        if sup.stopping:
            timeout = float(self.params["controller.stop_timeout"])
            if sup.at_rest(qd_n[0]) or time.monotonic() - self.stop_requested > timeout:
                self.finish_stop()

    def _fused_tick(self, q, qd, ros_now: int, dt: float):
        """The NORMAL tick's policy, limiter and integration in one compiled call
        (:meth:`PandaFastPath.tick <hipbi_ros.core.fast.panda.PandaFastPath.tick>`, the same
        results to the bit), or None where it does not apply (the point mass, the numpy
        reference, a limiter without its compiled port)."""
        path = self.policy.fast_path()
        consts = self.supervisor.limiter.kernel_constants
        if path is None or consts is None or not hasattr(path, "tick") \
                or self.model is not self.policy.model:
            return None
        inputs, ridge = self.inputs, self.policy.ridge

        def fused(beta, a_prev):
            ctx, age = inputs.context_at(ros_now)
            return path.tick(q, qd, ctx, age, beta, ridge, consts, a_prev, dt)

        return fused

    def _wire(self):
        """The serialized command and reference templates (:mod:`~hipbi_ros.nodes.wire`) for
        the model's joints and this period, or None: message objects then."""
        names = self.model.joint_names
        try:
            return CommandWire(names), ReferenceWire(names, self.dt)
        except WireError as e:
            self.get_logger().warning(f"publishing message objects (slower): {e}")
            return None

    def publish(self, q, qd, a, stamp: int) -> None:
        """Command, then reference (model units -> per second), of one tick: the command
        is what the robot waits for. Both go out as serialized templates (about 50 us less
        per tick than message objects; the same messages)."""
        ts = self.ts
        value = qd * ts if self.mode == "velocity" else q
        if self.wire is not None:
            cmd_wire, ref_wire = self.wire
            self.command_pub.publish(cmd_wire.serialize(value))
            self.reference_pub.publish(ref_wire.serialize(q, qd * ts, a * ts * ts, stamp))
            return
        names = self.model.joint_names
        self.command_pub.publish(command_msg(names, value))
        self.reference_pub.publish(conv.reference_msg(names, q, qd * ts, a * ts * ts, stamp,
                                                      self.dt))

    def finish_stop(self) -> None:
        """The last command: zero velocity (velocity mode) or the reached position."""
        with self.lock:
            if self.stopped.is_set():
                return
            self.stopped.set()
            if self.context.ok():
                self._final_command()

    def _final_command(self) -> None:
        n = self.model.dof
        if self.ref is not None:
            q = self.ref[0][0]
            self.ref = (self.ref[0], np.zeros((1, n)))
            self.publish(q, np.zeros(n), np.zeros(n), self.get_clock().now().nanoseconds)
        elif self.mode == "velocity":
            self.command_pub.publish(command_msg(self.model.joint_names, np.zeros(n)))
        self.get_logger().info("stopped: final command published (zero velocity)")

    # ------------------------------------------------------------------ reporting

    def diagnostics_callback(self) -> None:
        now = self.get_clock().now()
        sup, inputs = self.supervisor, self.inputs
        local = inputs.local_now()
        mode = sup.current or Mode.WAITING
        # This runs beside the tick: the tick in progress may already count as fused but not
        # yet as a tick (the meter counts it when it returns). Fused ticks are reported among
        # the counted ones, so that ticks_fused <= ticks in every report.
        ticks = self.meter.count
        fused = min(self.fused_ticks, ticks)
        values = {
            "mode": mode.value,
            "mode_age_s": 0.0 if sup.since is None else local - sup.since,
            "rate_hz": self.meter.rate(),
            "target_rate_hz": float(self.params["controller.rate"]),
            "ticks": ticks,
            "overruns": self.loop.overruns,
            "ticks_on_state": self.loop.kicks,
            "ticks_fused": fused,
            "fused_errors": sup.fused_errors,
            "compute_ms_mean": self.meter.mean_ms(),
            "compute_ms_max": self.meter.max_ms(),
            "state_to_command_ms_mean": self.latency.mean_ms(),
            "state_to_command_ms_p99": self.latency.percentile_ms(99),
            "temperatures_age_ms": (
                float("inf") if self.temperatures is None
                else age_ms(now.nanoseconds, self.temperatures.stamp_ns)),
            "using_planner": mode is Mode.NORMAL,
            "obstacles_stale": bool(sup.health.obstacles_stale(local)),
        }
        values.update({f"entered.{k}": v for k, v in sorted(sup.entered.items())})
        values.update({f"replaced.{k}": v for k, v in sorted(sup.replaced.items())})
        values.update(inputs.ages_ms(now.nanoseconds))
        values.update(inputs.rejected_values())
        self.diag_pub.publish(diagnostic_array(
            "hipbi_ros: controller", self.get_name(), values, now.to_msg(),
            level=LEVEL[mode], message=mode.value))

    def destroy_node(self):
        if hasattr(self, "input"):
            self.input.stop()
        if hasattr(self, "loop"):
            self.loop.stop()
        if hasattr(self, "diagnostics_soon"):
            self.diagnostics_soon.stop()
        super().destroy_node()


def main(args=None):
    # A thread waiting for the GIL gets it after at most this long (CPython default 5 ms):
    # the tick thread must not wait out the executor thread's message handling.
    sys.setswitchinterval(2e-4)
    # Own SIGINT / SIGTERM handling: the controller must still publish while it brakes to
    # rest; rclpy's default handler would invalidate the context at once.
    init_or_exit("controller", args, signal_handler_options=SignalHandlerOptions.NO)
    node = create_or_exit("controller", Controller)
    install_stop_handlers(node.request_stop)
    # The node's own executor (parameters, services, the diagnostics timer) wakes about once
    # a second: a wait set of its own would buy nothing there.
    executor = make_executor("events" if node.params["controller.executor"] == "events"
                             else "single")
    executor.add_node(node)
    grace = float(node.params["controller.stop_timeout"]) + 1.0
    try:
        while rclpy.ok() and not node.stopped.is_set():
            executor.spin_once(timeout_sec=0.05)
            if node.stop_requested and time.monotonic() - node.stop_requested > grace:
                node.finish_stop()  # the loop thread did not get there: stop from here
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        arm_stop_deadline()  # also when the loop ended by an exception
        if not node.stopped.is_set():
            node.finish_stop()
        time.sleep(0.05)  # let DDS hand the final command to the transport
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
