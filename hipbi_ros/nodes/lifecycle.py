"""Process life-cycle helpers shared by the nodes' ``main`` functions.

- Start: :func:`init_or_exit` and :func:`create_or_exit` turn a missing or malformed
  ``--params-file``, an unknown parameter or a value out of range into ONE line on stdout
  (``<node>: refusing to start: <parameter>: <expected>, got <value>``) and exit code 2,
  instead of a traceback.
- Stop: SIGINT and SIGTERM end every node cleanly (exit code 0): rclpy's own handler for the
  planner and the bridge, the node's own for the controller (brakes to rest first) and the
  recorder (drains and closes the bag first); see :func:`install_stop_handlers`.
"""

from __future__ import annotations

import re
import signal
import time
from typing import Callable

import rclpy

from hipbi_ros.core.exceptions import HipbiError

EXIT_REFUSED = 2


def refuse(name: str, reason: str) -> None:
    """Print the one-line refusal and exit with :data:`EXIT_REFUSED`."""
    print(f"{name}: refusing to start: {reason}", flush=True)
    rclpy.try_shutdown()
    raise SystemExit(EXIT_REFUSED)


def init_error_reason(text: str) -> str:
    """rcl's init error (a multi-line traceback message) as one line naming the file."""
    m = re.search(r"Couldn't parse params file: '(?:--params-file )?([^']*)'\. Error: (.*?)"
                  r"(?:, at /|$)", text, re.S)
    if m:
        path, why = m.group(1), " ".join(m.group(2).split())
        if "Error opening YAML file" in why:
            return (f"--params-file {path}: expected a readable ROS 2 parameter YAML file "
                    f"(/**: ros__parameters: ...), got no such file or no access")
        return (f"--params-file {path}: expected a ROS 2 parameter YAML file "
                f"(/**: ros__parameters: ...), got malformed YAML ({why})")
    return " ".join(text.split())[:300]


def params_files(argv) -> list:
    """The ``--params-file`` paths among the ROS arguments of ``argv``."""
    argv = list(argv)
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def check_params_file(path: str) -> None:
    """Raise ConfigError (one line) unless ``path`` is a readable ROS 2 parameter file."""
    import yaml

    from hipbi_ros.core.exceptions import ConfigError

    form = "a ROS 2 parameter YAML file (/**: ros__parameters: ...)"
    try:
        with open(path) as f:
            tree = yaml.safe_load(f)
    except OSError as e:
        raise ConfigError(f"--params-file {path}: expected {form}, got {e.strerror}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        why = getattr(e, "problem", None) or type(e).__name__
        raise ConfigError(f"--params-file {path}: expected {form}, got malformed YAML{where} "
                          f"({why})") from None
    ok = isinstance(tree, dict) and tree and all(
        isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict)
        for v in tree.values())
    if not ok:
        raise ConfigError(f"--params-file {path}: expected {form}, got top-level keys "
                          f"{list(tree)[:5] if isinstance(tree, dict) else type(tree).__name__}")


def init_or_exit(name: str, args=None, **kwargs) -> None:
    """``rclpy.init`` or the one-line refusal (bad ``--ros-args``, unreadable params file).

    The params files are checked first (a clear reason); rcl's own error output during
    ``rclpy.init`` is held back so a refusal is exactly one line (shown if init succeeds).
    """
    import os
    import sys
    import tempfile

    from rclpy._rclpy_pybind11 import RCLError

    try:
        for path in params_files(sys.argv if args is None else args):
            check_params_file(path)
    except HipbiError as e:
        refuse(name, " ".join(str(e).split()))
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args, **kwargs)
            error = None
        except RCLError as e:
            error = str(e)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if error is not None:
            refuse(name, init_error_reason(error))
        held.seek(0)
        text = held.read()
        if text:
            os.write(2, text)


def create_or_exit(name: str, factory: Callable):
    """``factory()`` (the node) or the one-line refusal on a bad parameter."""
    try:
        return factory()
    except HipbiError as e:
        refuse(name, " ".join(str(e).split()))
    except KeyboardInterrupt:  # SIGINT while starting (e.g. compiling kernels): stop cleanly
        print(f"{name}: interrupted while starting; nothing was published", flush=True)
        rclpy.try_shutdown()
        raise SystemExit(0) from None


def install_stop_handlers(on_stop: Callable[[], None]) -> None:
    """SIGINT and SIGTERM call ``on_stop()`` (for nodes started with
    ``SignalHandlerOptions.NO``, which stop in their own way before shutting rclpy down)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: on_stop())


def shutting_down(timeout: float = 0.5) -> bool:
    """True if the ROS context is (or within ``timeout`` [s] becomes) shut down.

    On SIGINT rclpy may raise a ``RuntimeError`` from ``take_message`` in the executor before
    its signal handler has shut the context down; ``main`` treats that as a clean stop, and
    re-raises any other RuntimeError.
    """
    t_end = time.monotonic() + timeout
    while rclpy.ok():
        if time.monotonic() > t_end:
            return False
        time.sleep(0.01)
    return True


def make_executor(kind: str):
    """An rclpy executor: ``events`` (``rclpy.experimental.EventsExecutor``, which dispatches
    from C++ and skips the Python wait-set rebuild of every ``spin_once``) or ``single``
    (``SingleThreadedExecutor``)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    raise ValueError(f"executor: {kind!r} is not one of 'events', 'single'")


def spin_node(name: str, factory: Callable, args=None) -> None:
    """The ``main()`` of a node that rclpy's own SIGINT / SIGTERM handler may stop at once
    (planner, sim_bridge): init (one-line refusal on bad parameters), spin, clean shutdown.
    The controller has its own loop: it must keep publishing while it brakes to rest."""
    from rclpy.executors import ExternalShutdownException

    init_or_exit(name, args)
    node = create_or_exit(name, factory)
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


def warm_up_policy(node, policy, rollout: bool = True) -> None:
    """Compile (or load from numba's cache) the policy's kernels before the first tick or
    plan, so that no tick pays for it; log which path serves the policy and what it cost.
    ``rollout``: also the planner's rollout kernels (False: a controller)."""
    from hipbi_ros.core import fast

    if policy.fast_path() is None:
        node.get_logger().info(f"policy: numpy path ({policy.fast_reason or 'asked for'})")
        return
    from hipbi_ros.core.fast.panda import PandaFastPath

    which = "panda" if isinstance(policy.fast_path(), PandaFastPath) else "planar"
    node.get_logger().info(f"policy: compiled path; loading its kernels (the first start of "
                           f"a new install compiles them: up to a minute)")
    seconds = fast.warm_up(which=which, rollout=rollout)
    node.get_logger().info(f"policy: compiled path, kernels ready in {seconds:.2f} s")
