"""Process life-cycle helpers shared by the nodes' ``main`` functions.

- Start: :func:`init_or_exit` and :func:`create_or_exit` turn a missing or malformed
  ``--params-file``, an unknown parameter or a value out of range into ONE line on stdout
  (``<node>: refusing to start: <parameter>: <expected>, got <value>``) and exit code 2,
  instead of a traceback.
- Stop: SIGINT and SIGTERM end every node cleanly (exit code 0): rclpy's own handler for the
  planner and the bridge, the node's own for the controller (brakes to rest first) and the
  recorder (drains and closes the bag first); see :func:`install_stop_handlers`. A stop
  that hangs ends the process after :data:`STOP_DEADLINE_S` with every thread's stack in its
  log (:func:`arm_stop_deadline`).
"""

from __future__ import annotations

import faulthandler
import re
import signal
import time
from typing import Callable, Optional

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


#: Fast DDS's publication mode for every node of this stack, unless the environment sets
#: one: SYNCHRONOUS sends each sample inside ``publish()``. Fast DDS's default
#: (ASYNCHRONOUS: a sender thread per participant) held a 1 kHz controller's commands back
#: and dropped the oldest from the writer's queue, in about half of the 20 s hipbi-perf
#: runs; with SYNCHRONOUS only a one-time hold of 333 ms about 3 s after start remains (5 of
#: 34 runs, README "Speed").
PUBLICATION_MODE = ("RMW_FASTRTPS_PUBLICATION_MODE", "SYNCHRONOUS")


def dds_defaults(env=None) -> dict:
    """Set this stack's DDS defaults (:data:`PUBLICATION_MODE`) in ``env`` (default
    ``os.environ``, before rclpy starts) where the user set nothing; returns ``env``."""
    import os

    env = os.environ if env is None else env
    env.setdefault(*PUBLICATION_MODE)
    return env


def init_or_exit(name: str, args=None, **kwargs) -> None:
    """``rclpy.init`` or the one-line refusal (bad ``--ros-args``, unreadable params file).

    The params files are checked first (a clear reason); rcl's own error output during
    ``rclpy.init`` is held back so a refusal is exactly one line (shown if init succeeds).
    The stack's DDS defaults (:func:`dds_defaults`) are set first.
    """
    import os
    import sys
    import tempfile

    from rclpy._rclpy_pybind11 import RCLError

    dds_defaults()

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


def pin_process(node, name: str) -> None:
    """Pin every thread of this process (rclpy's and DDS's included; threads started later
    inherit it) to the CPUs of the node parameter ``name`` (``*.cpus``; '' leaves it to
    the OS), and log it."""
    import os

    from hipbi_ros.nodes.params import parse_cpus

    cpus = parse_cpus(name, node.params[name])
    if cpus is None:
        return
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:  # a thread that just ended
            pass
    node.get_logger().info(f"{name}: pinned to CPUs {sorted(cpus)}")


STOP_DEADLINE_S = 15.0
_deadline_armed = False


def arm_stop_deadline(seconds: Optional[float] = None) -> None:
    """The last resort of a stop: if this process still runs ``seconds`` after its stop
    began, every thread's stack goes to stderr (the node's log) and it exits with code 1.

    So a node stuck in its teardown never outlives its bringup (nor keeps a robot's command
    topic alive), and its log says where it was stuck. The normal stops end well inside it:
    the controller brakes for at most ``controller.stop_timeout`` (<= 10 s) + 1 s, the
    recorder drains for at most 10 s. Armed once: a later call keeps the first deadline.
    ``seconds``: None is :data:`STOP_DEADLINE_S`.
    """
    global _deadline_armed
    if _deadline_armed:
        return
    _deadline_armed = True
    faulthandler.dump_traceback_later(STOP_DEADLINE_S if seconds is None else seconds,
                                      exit=True)


def install_stop_handlers(on_stop: Callable[[], None]) -> None:
    """SIGINT and SIGTERM call ``on_stop()`` (for nodes started with
    ``SignalHandlerOptions.NO``, which stop in their own way before shutting rclpy down),
    with the stop deadline armed (:func:`arm_stop_deadline`)."""
    def handler(*_):
        arm_stop_deadline()
        on_stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


def watch_for_shutdown(period: float = 0.2) -> None:
    """Arm the stop deadline once the ROS context is shut down (a thread polling
    ``rclpy.ok()``): for nodes stopped by rclpy's own SIGINT / SIGTERM handler, whose stop
    runs no Python handler of ours."""
    import threading

    def watch():
        while rclpy.ok():
            time.sleep(period)
        arm_stop_deadline()

    threading.Thread(target=watch, name="stop_deadline", daemon=True).start()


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


def make_executor(kind: str, context=None):
    """An rclpy executor: ``events`` (``rclpy.experimental.EventsExecutor``, which dispatches
    from C++ and skips the Python wait-set rebuild of every ``spin_once``) or ``single``
    (``SingleThreadedExecutor``); on ``context`` (None: the default context)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor: {kind!r} is not one of 'events', 'single'")


def takes_info(callback) -> bool:
    """Whether a subscription callback takes ``(message, info)`` rather than the message
    alone: rclpy's own rule (a callback that accepts one argument gets the message only)."""
    import inspect

    try:
        inspect.signature(callback).bind(object())
        return False
    except TypeError:
        pass
    except ValueError:  # no signature to read (a builtin): as rclpy, message only
        return False
    try:
        inspect.signature(callback).bind(object(), object())
        return True
    except TypeError:
        return False


def _deliver(sub, taken, with_info: bool) -> None:
    """Run ``sub``'s callback on a taken ``(message, info)``, as rclpy's executor does: a
    callback of two arguments (``with_info``, :func:`takes_info`) also gets the message
    info (source and received timestamps)."""
    if with_info:
        sub.callback(*taken)
    else:
        sub.callback(taken[0])


#: Kinds of :class:`InputNode`: a thread on its own bare wait set or on an rclpy executor,
#: or no thread (``poll``: the owner takes the messages when it needs them).
INPUT_KINDS = ("waitset", "single", "events", "poll")


class InputNode:
    """A hidden helper node that takes a node's subscriptions, spun by a thread of its own.

    rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python from every entity of
    its nodes on each ``spin_once``. For the controller (5 subscriptions, 4 publishers, 8
    services, a timer and 18 QoS event handlers) that cost more CPU per joint state than
    the callback and the tick together (measured in process at 1 kHz: 440 us of executor
    time per state, 290 us without the event handlers). Here every input waits in a wait
    set of its own: the subscriptions and nothing else. The owner keeps its parameters,
    services, timers and publishers on its own executor, which then wakes about once a
    second, so the two threads rarely contend for the GIL.

    ``kind``: ``waitset`` (default) waits on rcl's wait set directly (:meth:`_spin_waitset`):
    the same rcl wait, take and callback as the ``SingleThreadedExecutor``, without its
    per-wake Python (entity filters, handle contexts, a new wait set, a task per message):
    at a 1 kHz JointState stream from another process, 84-88 against 226-272 us of the
    subscriber's process CPU per message (README "Speed"). ``single`` / ``events``: that
    rclpy executor (:func:`make_executor`). ``poll``: no thread; the owner calls :meth:`poll`
    when it needs its inputs (the planner, once per cycle: the newest valid joint state of
    its queue, instead of a callback for each of 1000 states a second).

    The subscriptions get no QoS event handlers: a best-effort, volatile subscriber with
    default deadline and liveliness (every subscriber of this stack, :mod:`qos`) is
    compatible with any publisher, so rclpy's incompatible-QoS handlers could never fire.

    The helper node is hidden (``_<owner>_input``: not in ``ros2 node list``; ``ros2 topic
    info -v`` shows it as the subscriber) and takes no command-line arguments of its own;
    :meth:`subscribe` resolves a topic with the owner's namespace and remappings, so ``-r
    joint_states:=...`` given to the owner still applies.

    Args:
        owner: the node whose inputs these are (its context, namespace and remappings).
        kind: one of :data:`INPUT_KINDS`.
        on_error: called with an exception a callback raised (the thread goes on).
    """

    #: Longest wait [s] before the thread looks at its stop flag and the context again.
    POLL = 0.05
    #: Most messages a newest_valid subscription takes per wake of the wait-set thread.
    NEWEST_LIMIT = 100

    def __init__(self, owner, kind: str = "waitset", on_error: Callable = None):
        import threading

        from rclpy.parameter import Parameter

        if kind not in INPUT_KINDS:
            raise ValueError(f"input executor: {kind!r} is not one of {INPUT_KINDS}")
        self.owner = owner
        self.kind = kind
        self.node = rclpy.create_node(
            f"_{owner.get_name()}_input", namespace=owner.get_namespace(),
            context=owner.context, use_global_arguments=False,
            start_parameter_services=False, enable_rosout=False,
            parameter_overrides=[Parameter("start_type_description_service", value=False)])
        # rclpy's own /parameter_events publisher on every node brings two QoS event
        # handlers; nothing is published there, so they leave the wait set.
        self._parked = list(self.node.waitables)  # given back before destroy_node
        for w in self._parked:
            self.node.remove_waitable(w)
        self.executor = None
        if kind not in ("waitset", "poll"):
            self.executor = make_executor(kind, owner.context)
            self.executor.add_node(self.node)
        self._subs = []  # in the order subscribed: the order callbacks run in one wake
        self._newest = set()  # ids of the newest_valid subscriptions (raw takes)
        self._newest_raw = set()  # those of them whose callback takes the bytes
        self._with_info = set()  # ids of the subscriptions whose callback takes the info
        self.on_error = on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=self.node.get_name(),
                                        daemon=True)

    def subscribe(self, msg_type, topic: str, callback: Callable, qos_profile,
                  newest_valid: bool = False, raw: bool = False):
        """A subscription to ``topic`` (resolved as the owner would) on the helper node
        (``raw``: the callback gets the serialised bytes, as rclpy's ``raw=True``).

        ``newest_valid`` (``poll`` and ``waitset`` kinds): each :meth:`poll`, or each wake
        of the wait-set thread, takes every waiting message of this topic as bytes and
        hands ``callback`` the newest first, then older ones until the callback returns
        True (accepted): the newest valid message, deserialised (or, with ``raw``, as
        bytes) and checked once, not the whole queue. The older ones are dropped unread.
        So a flood of bad messages cannot hide a good one that came just before them (with
        a depth-1 queue the last message alone would be read)."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        if newest_valid and self.kind not in ("poll", "waitset"):
            raise ValueError(f"{topic}: newest_valid needs the 'poll' or 'waitset' input, not "
                             f"{self.kind!r}")
        sub = self.node.create_subscription(
            msg_type, self.owner.resolve_topic_name(topic), callback, qos_profile,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
            raw=newest_valid or raw)
        self._subs.append(sub)
        if takes_info(callback):
            self._with_info.add(id(sub))
        if newest_valid:
            self._newest.add(id(sub))
            if raw:
                self._newest_raw.add(id(sub))
        return sub

    def start(self) -> None:
        if self.kind != "poll":
            self._thread.start()

    def poll(self, limit: int = 1000) -> int:
        """``poll`` kind: take the messages waiting in each subscription (at most ``limit``
        each) and run their callbacks in the calling thread, in the order subscribed: in
        arrival order, or newest first until one is accepted (``newest_valid``). Returns
        how many messages were taken."""
        if self.kind != "poll":
            raise RuntimeError(f"InputNode.poll: this input runs its own thread ({self.kind})")
        taken_n = 0
        for sub in list(self._subs):
            n, failed = self._take_all(sub, sub.handle, limit, id(sub) in self._newest)
            taken_n += n
            if failed:
                return taken_n
        return taken_n

    def _take_all(self, sub, handle, limit: int, newest: bool) -> tuple:
        """Take up to ``limit`` waiting messages of ``sub`` and run its callback on them: in
        arrival order, or newest first until one is accepted (``newest``). Returns
        (messages taken, True if the input must end)."""
        waiting = []
        for _ in range(limit):
            try:
                with handle:
                    taken = handle.take_message(sub.msg_type, sub.raw)
            except Exception as e:  # noqa: BLE001 - shut down mid-take
                if self._failed(e):
                    return len(waiting), True
                break
            if taken is None:
                break
            waiting.append(taken)
        if newest:
            from rclpy.serialization import deserialize_message

            waiting.reverse()
            as_bytes = id(sub) in self._newest_raw
        for taken in waiting:
            try:
                if newest:
                    data = taken[0] if as_bytes else deserialize_message(taken[0], sub.msg_type)
                    if sub.callback(data) is True:
                        break
                else:
                    _deliver(sub, taken, id(sub) in self._with_info)
            except Exception as e:  # noqa: BLE001 - a callback bug
                if self._failed(e):
                    return len(waiting), True
        return len(waiting), False

    def _running(self) -> bool:
        return not self._stop.is_set() and self.owner.context.ok()

    def _failed(self, e: Exception) -> bool:
        """A callback or the wait raised: True to end the thread (shutting down)."""
        if not self.owner.context.ok() or self._stop.is_set():
            return True
        if self.on_error is not None:
            self.on_error(e)
        return False

    def _spin(self) -> None:
        if self.executor is None:
            self._spin_waitset()
            return
        from rclpy.executors import ExternalShutdownException

        while self._running():
            try:
                self.executor.spin_once(timeout_sec=self.POLL)
            except (ExternalShutdownException, KeyboardInterrupt):
                break
            except Exception as e:  # noqa: BLE001 - shut down mid-take, or a callback bug
                if self._failed(e):
                    break

    def _spin_waitset(self) -> None:
        """Wait on the subscriptions, take one message from each ready one and run its
        callback (in the order subscribed), as ``SingleThreadedExecutor.spin_once`` does for
        subscriptions (:func:`_deliver`). The context's and the subscriptions' handles are
        held while the thread runs, so that neither is destroyed under a wait or a take
        (:meth:`stop` joins the thread before it destroys the node); a subscription added
        later joins at the next wake."""
        from contextlib import ExitStack

        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        timeout_ns = int(self.POLL * 1e9)
        with ExitStack() as held:
            try:
                ctx = self.owner.context.handle
                held.enter_context(ctx)
            except Exception:  # noqa: BLE001 - the context is gone already
                return
            subs, handles, wait_set = [], [], None
            while self._running():
                try:
                    if len(subs) != len(self._subs):  # new subscriptions: a new wait set
                        for sub in self._subs[len(subs):]:
                            held.enter_context(sub.handle)
                            handles.append(sub.handle)
                            subs.append(sub)
                        wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, ctx)
                    if not subs:
                        self._stop.wait(self.POLL)
                        continue
                    wait_set.clear_entities()
                    for h in handles:
                        wait_set.add_subscription(h)
                    wait_set.wait(timeout_ns)
                    ready = wait_set.get_ready_entities("subscription")
                    if not ready:
                        continue
                    for sub, h in zip(subs, handles):
                        if h.pointer not in ready:
                            continue
                        if id(sub) in self._newest:  # all waiting, newest valid first
                            if self._take_all(sub, h, self.NEWEST_LIMIT, True)[1]:
                                return
                            continue
                        taken = h.take_message(sub.msg_type, sub.raw)
                        if taken is not None:
                            try:
                                _deliver(sub, taken, id(sub) in self._with_info)
                            except Exception as e:  # noqa: BLE001 - a callback bug
                                if self._failed(e):
                                    return
                except Exception as e:  # noqa: BLE001 - shut down mid-wait or mid-take
                    if self._failed(e):
                        return

    def stop(self, timeout: float = 1.0) -> None:
        """End the thread, then destroy the helper node (idempotent)."""
        import threading

        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        if self.node is not None:
            if self.executor is not None:
                try:
                    self.executor.shutdown(timeout_sec=0.5)
                except Exception:  # noqa: BLE001 - the context is already gone
                    pass
            for w in self._parked:  # destroy_node removes them itself
                self.node.add_waitable(w)
            self.node.destroy_node()
            self.node = None


def spin_node(name: str, factory: Callable, args=None) -> None:
    """The ``main()`` of a node that rclpy's own SIGINT / SIGTERM handler may stop at once
    (planner, sim_bridge): init (one-line refusal on bad parameters), spin, clean shutdown.
    The controller has its own loop: it must keep publishing while it brakes to rest."""
    from rclpy.executors import ExternalShutdownException

    init_or_exit(name, args)
    node = create_or_exit(name, factory)
    watch_for_shutdown()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if not shutting_down():  # rclpy's take_message can fail mid-SIGINT: a clean stop
            raise
    finally:
        arm_stop_deadline()  # also when spin ended by an exception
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
    from hipbi_ros.core.fast import aot

    if rollout or aot.load() is None:
        how = "numba" + ("" if rollout else f"; ahead-of-time kernels unused: {aot.aot_reason()}")
    else:
        how = "ahead-of-time compiled tick kernels"
    node.get_logger().info(f"policy: compiled path, kernels ready in {seconds:.2f} s ({how})")
