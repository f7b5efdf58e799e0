"""DeadlineLoop: absolute-deadline pacing and the controller's tick-on-state kick.

Real threads and wall time, with wide margins (a 50 ms period; the machine is shared): a kick
at least half a period after a tick ticks at once; an earlier kick adds no tick and keeps
the schedule.
"""

import threading
import time

import numpy as np

from hipbi_ros.nodes.timing import DeadlineLoop, Soon

PERIOD = 0.05


def _loop():
    ticks, ready = [], threading.Event()

    def fn():
        ticks.append(time.monotonic())
        ready.set()

    return DeadlineLoop(1.0 / PERIOD, fn, "test-loop"), ticks, ready


def _wait_ticks(ticks, n, timeout=5.0):
    t_end = time.monotonic() + timeout
    while len(ticks) < n and time.monotonic() < t_end:
        time.sleep(0.001)
    assert len(ticks) >= n, f"only {len(ticks)} ticks in {timeout} s"


def test_kick_late_in_the_period_ticks_at_once_and_rephases():
    loop, ticks, ready = _loop()
    loop.start()
    try:
        assert ready.wait(5.0)
        _wait_ticks(ticks, 2)
        t_last = ticks[-1]
        time.sleep(max(0.0, t_last + 0.6 * PERIOD - time.monotonic()))
        n = len(ticks)
        t_kick = time.monotonic()
        loop.kick()
        _wait_ticks(ticks, n + 1)
        assert ticks[n] - t_kick < 0.3 * PERIOD, "the kick did not tick at once"
        assert loop.kicks == 1
        _wait_ticks(ticks, n + 2)
        # Re-phased: the next tick one period after the kicked one, not at the old deadline.
        assert abs((ticks[n + 1] - ticks[n]) - PERIOD) < 0.3 * PERIOD
    finally:
        loop.stop()


def test_kick_early_in_the_period_adds_no_tick():
    loop, ticks, ready = _loop()
    loop.start()
    try:
        assert ready.wait(5.0)
        _wait_ticks(ticks, 2)
        n = len(ticks)
        loop.kick()  # right after a tick: deferred to the next deadline
        _wait_ticks(ticks, n + 1)
        assert ticks[n] - ticks[n - 1] > 0.5 * PERIOD, "an early kick added a tick"
        assert loop.kicks == 0
    finally:
        loop.stop()


def test_inline_kick_ticks_in_the_caller_and_rephases_the_loop():
    loop, ticks, ready = _loop()
    threads = []
    fn = loop.fn

    def record():
        threads.append(threading.current_thread().name)
        fn()

    loop.fn = record
    loop.start()
    try:
        assert ready.wait(5.0)
        _wait_ticks(ticks, 2)
        # Early (right after a tick): deferred, no tick added.
        assert not loop.tick_inline()
        assert loop.inline_ticks == 0
        time.sleep(max(0.0, ticks[-1] + 0.6 * PERIOD - time.monotonic()))
        n = len(ticks)
        assert loop.tick_inline()
        assert len(ticks) == n + 1 and threads[-1] == threading.current_thread().name
        assert loop.inline_ticks == 1 and loop.kicks == 1
        _wait_ticks(ticks, n + 2)
        # The loop thread's next tick is 1 + STATE_SLACK periods after the inline one.
        wait = (1.0 + DeadlineLoop.STATE_SLACK) * PERIOD
        assert abs((ticks[n + 1] - ticks[n]) - wait) < 0.2 * PERIOD
        assert threads[-1] == "test-loop"
    finally:
        loop.stop()


def test_inline_kicks_never_double_tick():
    loop, ticks, ready = _loop()
    loop.start()
    try:
        assert ready.wait(5.0)
        t_end = time.monotonic() + 20 * PERIOD
        while time.monotonic() < t_end:  # a state stream faster than the loop
            loop.tick_inline()
            time.sleep(0.05 * PERIOD)
        gaps = np.diff(ticks)
        assert gaps.min() >= 0.45 * PERIOD, f"two ticks {gaps.min():.4f} s apart"
        assert loop.inline_ticks > 0
    finally:
        loop.stop()


def test_a_state_stream_at_the_rate_drives_the_ticks():
    """States every period, a little late or early: every state ticks inline, the loop
    itself does not add ticks in between (the rate is the stream's)."""
    loop, ticks, ready = _loop()
    loop.start()
    try:
        assert ready.wait(5.0)
        rng = np.random.default_rng(0)
        t0 = time.monotonic() + PERIOD
        for k in range(30):
            t = t0 + k * PERIOD + rng.uniform(-0.1, 0.15) * PERIOD
            time.sleep(max(0.0, t - time.monotonic()))
            loop.tick_inline()
        n_inline = loop.inline_ticks
        assert n_inline >= 28, f"only {n_inline} of 30 states ticked inline"
        t_end = time.monotonic()
        in_stream = [t for t in ticks if t0 - 0.2 * PERIOD <= t <= t_end]
        assert len(in_stream) <= 31, f"{len(in_stream)} ticks for 30 states"
    finally:
        loop.stop()


def test_a_slower_state_stream_keeps_the_loop_rate():
    """States every second period (a 100 Hz bridge under a 200 Hz controller): each state
    ticks inline and the loop ticks in between, so the rate stays ``rate``."""
    loop, ticks, ready = _loop()
    loop.start()
    try:
        assert ready.wait(5.0)
        t0 = time.monotonic() + PERIOD
        for k in range(12):
            time.sleep(max(0.0, t0 + 2 * k * PERIOD - time.monotonic()))
            loop.tick_inline()
        t_end = time.monotonic()
        n = len([t for t in ticks if t0 + 2 * PERIOD <= t <= t_end])
        assert 19 <= n <= 23, f"{n} ticks in 22 periods"
        assert loop.inline_ticks >= 9
    finally:
        loop.stop()


def test_a_long_inline_tick_is_not_followed_by_a_loop_tick():
    """A state stream at the rate whose ticks take 70% of a period: the loop's deadline
    (1 + STATE_SLACK periods after the previous tick) passes while the next state's tick
    still runs in the caller. The loop must re-phase to that tick, not tick right after it
    (it did: about one extra tick per state, half a period after it)."""
    ticks = []
    loop = DeadlineLoop(1.0 / PERIOD, lambda: None, "test-loop")

    def slow():
        ticks.append((time.monotonic(), threading.current_thread().name))
        if threading.current_thread().name != "test-loop":
            time.sleep(0.7 * PERIOD)

    loop.fn = slow
    loop.start()
    try:
        t0 = time.monotonic() + PERIOD
        late = 0  # states this (loaded, shared) machine delivered late: the loop may fill in
        for k in range(20):
            time.sleep(max(0.0, t0 + k * PERIOD - time.monotonic()))
            late += time.monotonic() - (t0 + k * PERIOD) > 0.25 * PERIOD
            loop.tick_inline()
        own = [t for t, who in ticks if who == "test-loop" and t0 + PERIOD < t]
        assert late <= 5, f"{late} of 20 states late by a quarter period: machine overloaded"
        assert loop.inline_ticks >= 19 - 2 * late, (
            f"only {loop.inline_ticks} of 20 states ticked inline ({late} late)")
        assert len(own) <= 1 + late, (
            f"the loop added {len(own)} ticks to 20 states ({late} of them late)")
    finally:
        loop.stop()


def test_soon_runs_off_the_caller_coalesces_and_survives_an_error():
    runs, errors = [], []
    gate = threading.Event()

    def report():
        runs.append(threading.current_thread().name)
        gate.wait(1.0)  # a slow report: the requests meanwhile become one more run
        if len(runs) == 1:
            raise RuntimeError("first report fails")

    s = Soon(report, "reporter", errors.append)
    s.request()
    deadline = time.monotonic() + 2.0
    while not runs and time.monotonic() < deadline:  # the first report is running
        time.sleep(0.001)
    t0 = time.perf_counter()
    for _ in range(50):
        s.request()
    assert time.perf_counter() - t0 < 0.05  # the caller never waits for the report
    time.sleep(0.05)
    gate.set()
    deadline = time.monotonic() + 2.0
    while s.runs < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert s.runs == 2 and runs == ["reporter", "reporter"]  # 50 requests, two runs
    assert len(errors) == 1 and "first report fails" in str(errors[0])
    s.request()
    deadline = time.monotonic() + 2.0
    while s.runs < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert s.runs == 3  # the error did not end the thread
    s.stop()
    assert not s._thread.is_alive()
