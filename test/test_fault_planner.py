"""Fault: the planner process is killed (SIGKILL) right after the episode starts, and restarted.

The controller must go on controlling on fallback temperatures (the last plan decaying to the
RMPflow weights) and report DEGRADED on /diagnostics within the temperature timeout (3
planner periods = 1.5 s here), without a collision; after the restart it must use the new
planner's temperatures again (NORMAL), with no collision until 1 s after that, and the
episode still reaches the goal (its safety after that is the planner's own, printed). At the end
every node gets SIGTERM and must exit 0; the bag must read back whole.

The maze (seed 3) is used: there the fallback (RMPflow weights) is itself a competent
controller, so "no collision" tests the fault handling and not the planner. In the box world
one of eight such runs collided 1.3 s *after* the recovery: the restarted planner's first,
cold-started plans set the box expert to its floor while the box was predicted (constant
velocity) to move away, and it bounced back - a planner limitation, not a fallback one.
"""

import signal
import time

import numpy as np

import faults as F

DOMAIN = 31


def test_planner_killed_mid_episode_falls_back_safely_and_recovers_after_restart(tmp_path):
    stack = F.Stack(tmp_path, "maze", 3, DOMAIN, F.RATES)
    probe = F.Probe(F.ros_env(DOMAIN))
    try:
        F.launch(stack)
        probe.wait_event("start", 40)
        time.sleep(0.2)
        t_kill = time.monotonic()
        assert stack.kill("planner") == -signal.SIGKILL
        t_degraded = probe.wait_mode("degraded", 6, after=t_kill)
        time.sleep(1.0)
        t_restart = time.monotonic()
        stack.start("planner")
        t_normal = probe.wait_mode("normal", 20, after=t_restart)
        done = probe.wait_event("done", 60)
        time.sleep(0.3)
    finally:
        codes = stack.stop(signal.SIGTERM)
        probe.close()
    print("\nfrom the kill: " + probe.timeline(t_kill))  # shown with a failure
    # The fault's handling, from the kill until 1 s after NORMAL is back, must not collide.
    # Later in the episode the planner's own rate applies (Table I, maze HiPBI LA 75 async:
    # 99% safe; one fresh-clone CI run here ended unsafe): reported, not asserted.
    assert not probe.collisions(t_kill, t_normal + 1.0), done
    assert done["success"], done
    assert all(c == 0 for c in codes.values()), codes
    assert t_degraded - t_kill <= 1.5 + 0.6, t_degraded - t_kill
    print(f"\nplanner killed: degraded after {t_degraded - t_kill:.2f} s, planner restarted, "
          f"normal {t_normal - t_restart:.2f} s after the restart; episode "
          f"{done['steps']} steps, success {done['success']}, safe {done['safe']}")

    bag = F.check_bag_whole(stack.bag)
    diag = F.diag_values(bag, "hipbi_ros: controller")
    modes = [v["mode"] for _, v in diag]
    i = modes.index("degraded", modes.index("normal"))
    assert "normal" in modes[i:], "normal again after the restart"
    temps = [(F.stamp_s(m), m) for _, m in bag["msgs"]["/hipbi/temperatures"]]
    stamps = np.array([s for s, _ in temps])
    assert np.diff(stamps).max() > 2.0, "a gap while the planner was gone"
    after = stamps > stamps[np.argmax(np.diff(stamps))]
    assert after.sum() >= 1, "the restarted planner's plans are in the bag"
    last = diag[-1][1]
    assert int(last["entered.degraded"]) >= 1 and int(last["entered.normal"]) >= 2, last
    t, qd, a = F.references(bag)
    assert np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= 10.0 * 12.5 + 1e-6)
    assert np.all(np.abs(a) <= 6.0 * 12.5**2 + 1e-6)
    fallback = [(s, v) for s, v in diag if v["mode"] == "degraded"]
    print(f"degraded for {fallback[-1][0] - fallback[0][0]:.2f} s (diagnostics stamps)")
