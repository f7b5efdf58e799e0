"""ROS parameters of the stack: the scenario file's parameters plus the node parameters.

Every node declares the same set, so one ``--params-file config/<scenario>.yaml`` serves all of
them: the scenario's own keys (flattened, e.g. ``hipbi.horizon``; defaults from the installed
``config/<scenario>.yaml``) and :data:`NODE_PARAMETERS` (rates, topics, modes). Values are
validated at start and on every live ``set_parameters`` by building the core objects
(:func:`hipbi_ros.scenario.build`) and checking the node ranges; a refusal names the parameter
and the accepted range. Unknown parameter names are refused at start.
"""

from __future__ import annotations

import array
from dataclasses import dataclass
from typing import Callable, Optional

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)

from hipbi_ros import scenario as scen
from hipbi_ros.core.exceptions import ConfigError, HipbiError


@dataclass(frozen=True)
class NodeParameter:
    """A node parameter: default, meaning (with unit), and range or choices."""

    default: object
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    choices: Optional[tuple] = None


NODE_PARAMETERS = {
    "sim.rate": NodeParameter(
        50.0, "sim_bridge tick rate [Hz]. Planar worlds: one world step per tick, so model "
        "units per step convert to ROS units per second with this rate (also read by the "
        "controller and planner). Panda: physics rate.", 1.0, 5000.0),
    "sim.headless": NodeParameter(True, "PyBullet without a GUI window (Panda scenes)."),
    "sim.publish_clock": NodeParameter(False, "publish /clock (sim time) from the bridge."),
    "sim.start_after": NodeParameter(
        ["/hipbi/temperatures"], "topics that must have delivered a message (besides the "
        "controller's reference) before the episode clock starts; [''] = none."),
    "sim.exit_on_done": NodeParameter(False, "the bridge exits when the episode ends."),
    "sim.min_state_subscribers": NodeParameter(
        0, "the episode clock also waits until /joint_states has at least this many "
        "subscribers (hipbi-demo and hipbi.launch.py record:=true: 3, controller, planner and "
        "recorder, so that the bag holds the whole episode).", 0, 1000),
    "sim.render_file": NodeParameter(
        "", "PNG written with a rendered frame when the episode ends ('' = none; Panda)."),
    "sim.frame_id": NodeParameter("world", "frame of the goal, obstacle and marker topics."),
    "sim.cpus": NodeParameter(
        "", "CPUs the sim_bridge process may run on, comma-separated as for taskset (e.g. "
        "'1'; '' = any); set at start."),
    "controller.rate": NodeParameter(500.0, "controller tick rate [Hz] (Panda FCI: 1000).",
                                     1.0, 5000.0),
    "controller.cpus": NodeParameter(
        "", "CPUs the controller process may run on, comma-separated as for taskset (e.g. "
        "'0' with planner.cpus:='1': the planner never takes the controller's core; '' = "
        "any); set at start."),
    "controller.tick_on_state": NodeParameter(
        True, "tick at once on every fresh joint state, inside its callback (then on at "
        "controller.rate from it), so a state's command goes out without waiting for the next "
        "period or a thread hand-over; a state under half a period after a tick waits for the "
        "next one."),
    "controller.executor": NodeParameter(
        "waitset", "how the controller's input thread (its subscriptions, on the hidden node "
        "_controller_input) waits: 'waitset' (rcl's wait set directly: the "
        "SingleThreadedExecutor's wait, take and callback without its Python per wake; about "
        "a third of its CPU per message), 'single' (SingleThreadedExecutor) or 'events' "
        "(rclpy's experimental EventsExecutor, callbacks dispatched from C++, also for the "
        "node's own executor; in the network-cut fault test its controller twice saw its own "
        "robot's state stream stall past controller.state_timeout, 2 of 6 runs, measured "
        "before the input thread; 'single' 0 of 5).",
        choices=("waitset", "single", "events")),
    "controller.command_mode": NodeParameter(
        "velocity", "what the command topic carries: integrated joint velocities or "
        "positions (ros2_control forward_velocity/position controller).",
        choices=("velocity", "position")),
    "controller.command_topic": NodeParameter(
        "/hipbi/command", "std_msgs/Float64MultiArray command topic (e.g. "
        "/forward_velocity_controller/commands)."),
    "controller.state_timeout": NodeParameter(
        0.05, "joint states older than this (receiver's clock) brake the arm to rest [s]; "
        "at least two periods of the state stream (2 / sim.rate).", 0.001, 10.0),
    "controller.temperature_periods": NodeParameter(
        3.0, "temperatures older than this many planner periods (1/planner.rate) are stale: "
        "fallback towards rmpflow.weights (DEGRADED).", 0.5, 1000.0),
    "controller.decay_time": NodeParameter(
        0.5, "time constant of the decay from the last good temperatures to rmpflow.weights "
        "[s].", 0.001, 60.0),
    "controller.obstacle_timeout": NodeParameter(
        0.5, "world snapshots older than this are reported stale and held at their last "
        "predicted positions [s].", 0.001, 60.0),
    "controller.limit_margin": NodeParameter(
        0.02, "share of every joint limit (position range, velocity, acceleration, jerk) kept "
        "in reserve by the command limiter.", 0.0, 0.45),
    "controller.jerk_limit": NodeParameter(
        0.0, "jerk limit of the commands [model units/time unit^3]; 0 = the model's (Panda: "
        "the official limits; planar point mass: none).", 0.0, 1e9),
    "controller.clock_tolerance": NodeParameter(
        0.5, "input stamps further ahead of the receiver's clock than this are rejected [s].",
        0.0, 60.0),
    "controller.stop_timeout": NodeParameter(
        1.0, "on SIGINT / SIGTERM: longest time spent braking to rest before the final zero "
        "command [s].", 0.0, 10.0),
    "planner.rate": NodeParameter(10.0, "planning cycles per second [Hz].", 0.1, 1000.0),
    "planner.cpus": NodeParameter(
        "", "CPUs the planner process may run on, comma-separated as for taskset (e.g. '1'; "
        "'' = any); set at start."),
    "planner.lookahead": NodeParameter(
        0, "look-ahead steps of the planner; 0 = hipbi.horizon of the scenario file.", 0, 1000),
    "diagnostics.period": NodeParameter(1.0, "/diagnostics publishing period [s].",
                                        0.05, 60.0),
}
# Parameters ROS itself declares or the user may pass.
BUILTIN_PREFIXES = ("use_sim_time", "qos_overrides.", "start_type_description_service")
PLANAR = ("box", "maze")


def descriptor(name: str) -> ParameterDescriptor:
    p = NODE_PARAMETERS.get(name)
    if p is None:
        return ParameterDescriptor(description=f"scenario parameter (see config/*.yaml): {name}")
    d = ParameterDescriptor(description=p.description)
    if p.choices:
        d.additional_constraints = "one of: " + ", ".join(p.choices)
    if p.low is not None and isinstance(p.default, float):
        d.floating_point_range = [FloatingPointRange(from_value=p.low, to_value=p.high)]
    elif p.low is not None and isinstance(p.default, int):
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
    return d


def plain(value):
    """rclpy parameter value as plain Python (arrays -> lists)."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


def time_scale(params: dict) -> float:
    """Model time units per second: sim.rate for the planar worlds (steps), 1 for the Panda."""
    return float(params["sim.rate"]) if params.get("scenario") in PLANAR else 1.0


def floor_height(params: dict):
    """Context.floor_height: ``world.floor_height``; Panda scenes default to the table top
    (z = 0), the planar worlds have no floor."""
    default = 0.0 if str(params.get("scenario", "")).startswith("panda") else None
    return params.get("world.floor_height", default)


def safety_config(params: dict):
    """The :class:`~hipbi_ros.core.safety.SafetyConfig` of the node parameters."""
    from hipbi_ros.core.safety import SafetyConfig

    # A timeout below the state stream's own period would brake between every two samples
    # (the planar worlds step at sim.rate, e.g. 12.5 Hz = 80 ms): at least two periods.
    return SafetyConfig(
        state_timeout=max(float(params["controller.state_timeout"]),
                          2.0 / float(params["sim.rate"])),
        planner_period=1.0 / float(params["planner.rate"]),
        temperature_periods=float(params["controller.temperature_periods"]),
        obstacle_timeout=float(params["controller.obstacle_timeout"]),
        decay_time=float(params["controller.decay_time"]),
        margin=float(params["controller.limit_margin"]),
        clock_tolerance=float(params["controller.clock_tolerance"]),
    )


def check_node_parameter(name: str, value) -> None:
    p = NODE_PARAMETERS[name]
    if p.choices and value not in p.choices:
        raise ConfigError(f"{name}: expected one of {', '.join(p.choices)}, got {value!r}")
    if p.low is not None:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not ok or not (p.low <= value <= p.high):
            raise ConfigError(f"{name}: expected a value in [{p.low}, {p.high}], got {value!r}")
    if isinstance(p.default, str) and name.endswith("_topic") and not str(value).startswith("/"):
        raise ConfigError(f"{name}: expected an absolute topic name, got {value!r}")
    if name.endswith(".cpus"):
        parse_cpus(name, value)


#: Node parameters fixed once the node runs (a change is refused: restart instead).
START_ONLY = ("scenario", "sim.cpus", "controller.cpus", "planner.cpus")


def parse_cpus(name: str, value) -> Optional[set]:
    """A ``*.cpus`` parameter as a set of CPU numbers this process may use (None: '', any).

    Raises:
        ConfigError: not a comma-separated list of CPUs available to this process.
    """
    import os

    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)  # -p controller.cpus:=0 arrives as an integer
    text = value.strip() if isinstance(value, str) else None
    if text is None:
        raise ConfigError(f"{name}: expected CPU numbers as a string such as '0' or '0,1', "
                          f"got {value!r}")
    if not text:
        return None
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    try:
        cpus = {int(c) for c in text.split(",")}
    except ValueError:
        raise ConfigError(f"{name}: expected comma-separated CPU numbers such as '0' or "
                          f"'0,1', got {value!r}") from None
    if allowed is None:
        raise ConfigError(f"{name}: this system cannot pin a process to CPUs; leave it ''")
    bad = sorted(cpus - set(allowed))
    if bad:
        raise ConfigError(f"{name}: expected CPUs out of {allowed} (those this process may "
                          f"use), got {value!r} ({bad} not among them)")
    return cpus


def validate(params: dict, known: set):
    """Raise ConfigError (naming the parameter) unless ``params`` builds a scenario.

    Returns:
        the built :class:`hipbi_ros.scenario.Scenario`.
    """
    unknown = sorted(
        k for k in params if k not in known and not k.startswith(BUILTIN_PREFIXES)
    )
    if unknown:
        import difflib

        close = difflib.get_close_matches(unknown[0], sorted(known), n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        raise ConfigError(
            f"{unknown[0]}: unknown parameter; accepted: the keys of config/"
            f"{params.get('scenario')}.yaml and the node parameters (--ros-args -p name:=value)"
            f"{hint}" + (f" (unknown: {unknown})" if len(unknown) > 1 else ""))
    for name in NODE_PARAMETERS:
        check_node_parameter(name, params[name])
    look = int(params["planner.lookahead"]) or None
    try:
        built = scen.build(params, lookahead=look)
        if params.get("scenario") in PLANAR:
            scen.build_world(params)  # the world.* parameters the bridge uses
        return built
    except HipbiError:
        raise
    except (TypeError, KeyError, AttributeError) as e:  # malformed values reach the core
        raise ConfigError(f"scenario parameters: {e}") from None


class ScenarioParameters:
    """Declares, validates and tracks a node's parameters (see module docstring).

    The node must be created with ``automatically_declare_parameters_from_overrides=True``
    so the params file's keys are declared with their types. After construction,
    :attr:`values` holds the flat dict and :attr:`scenario` the built core objects;
    ``on_change(scenario)`` is called after an accepted live change.

    A live change is refused ("cannot change at run time; restart") for the parameters of
    :data:`START_ONLY` and of ``start_only`` (what the node reads once, at start), and for
    every parameter of a node without ``on_change`` (it applies none): a change the node
    would accept and then not apply is never accepted.

    Raises:
        ConfigError: at start, naming the offending parameter.
    """

    def __init__(self, node, on_change: Optional[Callable] = None, start_only=()):
        self.node = node
        self.on_change = on_change
        self.start_only = frozenset(START_ONLY) | frozenset(start_only)
        if not node.has_parameter("scenario"):
            node.declare_parameter("scenario", "box", ParameterDescriptor(
                description="scenario name: " + ", ".join(scen.SCENARIOS), read_only=True))
        name = node.get_parameter("scenario").value
        try:
            defaults = scen.scenario_params(name)
        except HipbiError as e:
            raise ConfigError(f"scenario: {e}") from None
        self.known = set(defaults) | set(NODE_PARAMETERS) | {"scenario"}
        for k, v in defaults.items():
            if not node.has_parameter(k):
                node.declare_parameter(k, v, descriptor(k))
        for k, p in NODE_PARAMETERS.items():
            if not node.has_parameter(k):
                node.declare_parameter(k, p.default, descriptor(k))
        names = node.list_parameters([], 0).names  # every declared name, overrides included
        self.values = {p.name: plain(p.value) for p in node.get_parameters(names)}
        self.scenario = validate(self.values, self.known)
        node.add_on_set_parameters_callback(self.set_parameters_callback)
        node.add_post_set_parameters_callback(self.post_set_parameters_callback)
        self._pending = None

    def set_parameters_callback(self, parameters) -> SetParametersResult:
        candidate = dict(self.values)
        for p in parameters:
            fixed = self.on_change is None or p.name in self.start_only
            if fixed and plain(p.value) != self.values.get(p.name):
                who = "" if self.on_change is not None else \
                    f" ({self.node.get_name()} applies its parameters at start only)"
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name}: cannot change at run time{who}; restart")
            candidate[p.name] = plain(p.value)
        try:
            built = validate(candidate, self.known)
        except HipbiError as e:
            return SetParametersResult(successful=False, reason=str(e))
        self._pending = (candidate, built)
        return SetParametersResult(successful=True)

    def post_set_parameters_callback(self, parameters) -> None:
        if self._pending is None:
            return
        self.values, self.scenario = self._pending
        self._pending = None
        if self.on_change is not None:
            self.on_change(self.scenario)

    def __getitem__(self, name):
        return self.values[name]


def markdown_table() -> str:
    """The node parameters as a Markdown table (pasted into the README; a test keeps both in
    step)."""
    rows = ["| parameter | default | range | meaning |", "|---|---|---|---|"]
    for name, p in NODE_PARAMETERS.items():
        if p.choices:
            rng = " / ".join(str(c) for c in p.choices)
        elif p.low is not None or p.high is not None:
            rng = f"[{p.low:g}, {p.high:g}]"
        else:
            rng = "-"
        desc = p.description.replace("|", "/")
        rows.append(f"| `{name}` | `{p.default}` | {rng} | {desc} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
