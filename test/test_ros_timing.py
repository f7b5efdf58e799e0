"""DeadlineLoop: absolute-deadline pacing and the controller's tick-on-state kick.

Real threads and wall time, with wide margins (a 50 ms period; the machine is shared): a kick
at least half a period after a tick ticks at once; an earlier kick adds no tick and keeps
the schedule.
"""

import threading
import time

from hipbi_ros.nodes.timing import DeadlineLoop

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
