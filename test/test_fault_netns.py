"""The planner on another host: two network namespaces joined by a veth pair.

The test makes its own "hosts": namespace A (10.213.0.1/24, the workstation) runs the planner,
namespace B (10.213.0.2/24, the robot's computer) runs the sim_bridge, the controller and the
probe. The namespaces hold only their loopback and their veth end, so nothing can leave them;
DDS discovery is SUBNET inside them (over the veth, UDPv4 only - no shared memory between
the "hosts"), LOCALHOST everywhere else. The episode runs with the remote planner's
temperatures (NORMAL), then the link is cut (``ip link set ... down``): the controller falls
back (DEGRADED) and stays safe; the link is restored: the planner's temperatures are used
again (NORMAL) and the episode reaches the goal, with no collision from the cut until 1 s
after NORMAL is back.

The maze (seed 3), as in ``test_fault_planner.py``: its fallback (the RMPflow weights) is a
competent controller, so "no collision" tests the link fault's handling. The box world at these
test rates collided in 4 of 26 seeded runs with no fault at all (population 32; 1 of 25 with
the scenario's 64), each in the steps right after the box reversed at the end of its travel,
which the planner's constant-velocity forecast does not foresee.

Skipped, with the reason, where network namespaces cannot be made (not root, no
CAP_NET_ADMIN, no iproute2).
"""

import os
import signal
import time

import pytest

import faults as F

DOMAIN = 36


def test_remote_planner_over_a_veth_link_cut_and_restored(tmp_path):
    why = F.netns_unavailable()
    if why:
        pytest.skip(f"network namespaces unavailable: {why}")
    net = F.Netns(f"{os.getpid() % 100000}")
    env = F.ros_env(DOMAIN, discovery="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    stack = probe = None
    try:
        net.create()
        a, b = net.prefix(net.a), net.prefix(net.b)
        stack = F.Stack(tmp_path, "maze", 3, DOMAIN, F.RATES,
                        prefix={"planner": a, "controller": b, "sim_bridge": b},
                        env={n: env for n in ("planner", "controller", "sim_bridge")})
        probe = F.Probe(env, prefix=b)
        F.launch(stack, record=False)
        probe.wait_event("start", 40)
        t_remote = probe.wait_mode("normal", 10)  # temperatures arrive over the veth
        time.sleep(0.3)
        t_cut = time.monotonic()
        net.link(False)
        t_degraded = probe.wait_mode("degraded", 6, after=t_cut)
        time.sleep(1.0)
        t_up = time.monotonic()
        net.link(True)
        t_normal = probe.wait_mode("normal", 15, after=t_up)
        done = probe.wait_event("done", 60)
        alive = stack.alive()
    finally:
        if stack is not None:
            codes = stack.stop(signal.SIGINT)
        if probe is not None:
            probe.close()
        net.close()
    print("\nfrom the cut: " + probe.timeline(t_cut))  # shown with a failure
    assert all(alive.values()), alive
    # The fault's handling, from the cut until 1 s after NORMAL is back, must not collide;
    # the rest of the episode is the planner's own (see test_fault_planner.py).
    assert not probe.collisions(t_cut, t_normal + 1.0), done
    assert done["success"], done
    assert all(c == 0 for c in codes.values()), codes
    assert t_degraded - t_cut <= 1.5 + 0.6, t_degraded - t_cut
    modes = [m for t, m in probe.controller_modes() if t_cut <= t <= t_up]
    assert "braking" not in modes, "the robot side kept its state stream"
    print(f"\nnetns: remote plans in use (normal at t={t_remote - t_cut:+.2f} s from the cut); "
          f"link down -> degraded {t_degraded - t_cut:.2f} s; link up -> normal "
          f"{t_normal - t_up:.2f} s; episode {done['steps']} steps, success {done['success']}, "
          f"safe {done['safe']}")
