"""Pacing and measurement shared by the nodes: an absolute-deadline loop, rate/compute meters,
and the ``/diagnostics`` message.

An rclpy timer at 1 ms reaches only ~900 Hz on this machine kind; a thread that sleeps to
absolute deadlines holds the rate (a missed deadline is counted and the schedule restarts from
now instead of bursting to catch up).
"""

from __future__ import annotations

import threading
import traceback
import time
from collections import deque
from typing import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue


class DeadlineLoop:
    """Call ``fn()`` at ``rate`` [Hz] from a daemon thread, paced by absolute deadlines.

    Kicks (:meth:`kick`, :meth:`tick_inline`) tick at once and re-phase the schedule. When the
    inline kicks come about once a period (a joint-state stream at the loop's rate), the loop
    waits ``1 + STATE_SLACK`` periods after each, so that it ticks on its own only for late
    states; a slower stream leaves the loop at ``rate`` between states.

    ``catch_up``: a tick up to one period late is followed at once by the next (the average
    rate holds); False: any late tick restarts the schedule (a slow planning cycle delays the
    next one). ``alive``: the loop ends when it returns False (ROS context shut down).
    """

    #: Extra share of a period the loop waits after an inline tick before ticking by itself.
    STATE_SLACK = 0.5

    def __init__(self, rate: float, fn: Callable[[], None], name: str = "loop",
                 on_error: Callable[[BaseException], None] = None,
                 alive: Callable[[], bool] = None, catch_up: bool = True):
        self.period = 1.0 / float(rate)
        self.fn = fn
        self.on_error = on_error
        self.alive = alive or (lambda: True)
        self.catch_up = catch_up
        self.overruns = 0
        self.errors = 0
        self._stop = threading.Event()
        self._kick = threading.Event()
        self.kicks = 0
        self.inline_ticks = 0
        # One tick at a time (loop thread or an inline kick); the start of the last one.
        self._tick_lock = threading.Lock()
        self._last_start = -float("inf")
        self._rephased = False
        self._kicked = False  # kick() called (a wake-up of the loop without it is stale)
        self._early = None
        self._last_call = None  # time of the last tick_inline call
        self._stream = None  # smoothed period of the tick_inline calls [s]
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self._kick.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def set_rate(self, rate: float) -> None:
        self.period = 1.0 / float(rate)

    def kick(self) -> None:
        """Tick now instead of at the next deadline, and re-phase the schedule to now.

        The controller kicks on every fresh joint state: the command for it goes out at once
        (like ros2_control's read - update - write), not up to one period later. A kick less
        than half a period after the last tick is deferred to the next deadline.
        """
        self._kicked = True
        self._kick.set()

    def tick_inline(self) -> bool:
        """:meth:`kick`, with the tick run in the calling thread (the joint-state callback):
        no hand-over to the loop thread before the command goes out. Same rule: a kick less
        than half a period after the last tick is deferred to the next deadline (returns
        False, and the loop's next tick moves to ``1 + STATE_SLACK`` periods after this
        call); otherwise ticks now, re-phases the loop's schedule to it and returns True.
        A tick already running in the loop thread makes this one wait for it first."""
        if self._stop.is_set() or not self.alive():
            return False
        with self._tick_lock:
            started = time.monotonic()
            if self._last_call is not None:  # the stream's period (smoothed)
                gap = started - self._last_call
                self._stream = gap if self._stream is None else 0.8 * self._stream + 0.2 * gap
            self._last_call = started
            if started - self._last_start < 0.5 * self.period:
                if not self._locked():
                    return False  # a slower stream: the loop keeps its own schedule
                # Early: this state waits for the loop's tick, which moves to 1 + STATE_SLACK
                # periods after it, so that the next state (one period on) ticks inline: a
                # stream at the loop's rate locks the ticks to itself.
                self._early = started
                self._kick.set()
                return False
            self._call(started)
            self.kicks += 1
            self.inline_ticks += 1
            self._rephased = True
        self._kick.set()  # wake the loop thread: it re-phases to this tick (_inline_deadline)
        return True

    def _call(self, started: float) -> None:
        """``fn()`` (with ``_tick_lock`` held), errors counted and reported."""
        self._last_start = started
        try:
            self.fn()
        except Exception as e:  # noqa: BLE001 - a bad tick must not kill the loop
            if not self.alive():
                return  # shut down mid-tick (publish on an invalid context): just stop
            self.errors += 1
            if self.on_error is not None:
                self.on_error(e)
            else:
                traceback.print_exc()

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            if not self.alive():  # the ROS context is shut down: nothing may publish now
                break
            with self._tick_lock:
                started = time.monotonic()
                if self._rephased:
                    # An inline tick ran while this deadline came due (it held the lock, or
                    # its kick is still on its way): that was this tick; re-phase to it.
                    self._rephased = False
                    deadline = self._inline_deadline()
                elif started - self._last_start >= 0.5 * self.period:
                    self._call(started)
                    deadline += self.period
                else:  # a tick came just before this deadline: it was this tick
                    deadline = self._inline_deadline()
            delay = deadline - time.monotonic()
            if delay > 0:
                kicked = self._wait_kick(deadline)
                if kicked is not None:
                    deadline = kicked
            elif delay < -self.period or not self.catch_up:
                # Late: restart the schedule from now rather than burst to catch up (with
                # catch_up, up to one period of lateness is made up to hold the rate).
                self.overruns += delay < -self.period
                deadline = time.monotonic()

    def _inline_deadline(self) -> float:
        """The loop's next tick after an inline one: ``1 + STATE_SLACK`` periods later, so
        that a state stream at about the loop's rate drives the ticks (a state a little late
        still ticks, instead of the loop ticking first and deferring the state a period)."""
        slack = self.STATE_SLACK if self._locked() else 0.0
        return self._last_start + self.period * (1.0 + slack)

    def _locked(self) -> bool:
        """The inline kicks come about once a period or faster (a state stream at the loop's
        rate): the loop then only fills in for late states. A slower stream (a 100 Hz bridge
        under a 200 Hz controller) leaves the loop on its own schedule between states."""
        return self._stream is not None and self._stream < 1.25 * self.period

    def _wait_kick(self, deadline: float):
        """Sleep until ``deadline``. Returns None at the deadline (tick then); the time to
        tick at after a kick that came at least half a period after the last tick (now).
        After an inline tick or an early inline kick it re-phases (no tick now) and waits on;
        a wake-up whose cause :meth:`_run` already handled is ignored. An earlier kick keeps
        the schedule (the state waits at most one period), so that kicks never add ticks
        beyond about ``rate``."""
        while True:
            delay = deadline - time.monotonic()
            if delay <= 0 or not self._kick.wait(delay):
                return None
            self._kick.clear()
            if self._stop.is_set():
                return time.monotonic()
            if self._rephased:
                self._rephased = False
                deadline = self._inline_deadline()
                continue
            early, self._early = self._early, None
            if early is not None:
                deadline = early + self.period * (1.0 + self.STATE_SLACK)
                continue
            kicked, self._kicked = self._kicked, False
            if not kicked:  # the wake-up of an inline tick that _run already re-phased to
                continue
            now = time.monotonic()
            if now - self._last_start >= 0.5 * self.period:
                self.kicks += 1
                return now


class Soon:
    """Runs ``callback`` on a thread of its own soon after :meth:`request` (requests made
    while it runs are coalesced into one more run): work a loop must not wait for, e.g. a
    report that costs more than a tick. Works beside any executor (rclpy's EventsExecutor
    has no guard conditions).

    Args:
        callback: what to run (no arguments).
        name: the thread's name.
        on_error: called with the exception when ``callback`` raises (the thread goes on).
    """

    def __init__(self, callback: Callable[[], None], name: str,
                 on_error: Callable[[BaseException], None]):
        self.callback, self.on_error = callback, on_error
        self.runs = 0
        self._wanted = threading.Event()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def request(self) -> None:
        self._wanted.set()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop = True
        self._wanted.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            self._wanted.wait()
            if self._stop:
                return
            self._wanted.clear()
            try:
                self.callback()
            except Exception as e:  # noqa: BLE001 - reported, and the next request runs
                self.on_error(e)
            self.runs += 1


class Meter:
    """Achieved rate [Hz] and durations [ms] over the last ``window`` events."""

    def __init__(self, window: int = 1000):
        self.times = deque(maxlen=window)
        self.durations = deque(maxlen=window)
        self.count = 0

    def tick(self, duration_s: float = 0.0, now: float = None) -> None:
        self.times.append(time.monotonic() if now is None else now)
        self.durations.append(duration_s)
        self.count += 1

    def rate(self) -> float:
        if len(self.times) < 2:
            return 0.0
        span = self.times[-1] - self.times[0]
        return (len(self.times) - 1) / span if span > 0 else 0.0

    def mean_ms(self) -> float:
        return 1e3 * float(np.mean(self.durations)) if self.durations else 0.0

    def max_ms(self) -> float:
        return 1e3 * float(np.max(self.durations)) if self.durations else 0.0

    def percentile_ms(self, p: float) -> float:
        return 1e3 * float(np.percentile(self.durations, p)) if self.durations else 0.0


def diagnostic_array(name: str, hardware_id: str, values: dict, stamp, level=None,
                     message: str = "ok") -> DiagnosticArray:
    """One DiagnosticStatus named ``name`` with ``values`` as KeyValues (floats to 4 digits)."""
    st = DiagnosticStatus()
    st.level = DiagnosticStatus.OK if level is None else level
    st.name = name
    st.hardware_id = hardware_id
    st.message = message
    st.values = [
        KeyValue(key=k, value=(f"{v:.4g}" if isinstance(v, float) else str(v)))
        for k, v in values.items()
    ]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [st]
    return arr


def age_ms(now_ns: int, stamp_ns: int) -> float:
    """Age of a stamp on the receiver's clock [ms]; inf when never received (stamp 0)."""
    return float("inf") if not stamp_ns else (now_ns - stamp_ns) / 1e6


def log_errors(node, what: str = "loop tick") -> Callable[[BaseException], None]:
    """An ``on_error`` for :class:`DeadlineLoop` (or an input thread: ``what``) that logs
    the traceback (throttled)."""

    def on_error(_e):
        node.get_logger().error(f"{what} failed:\n{traceback.format_exc()}",
                                throttle_duration_sec=2.0)

    return on_error
