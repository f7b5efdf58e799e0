"""Process life-cycle helpers shared by the nodes' ``main`` functions."""

from __future__ import annotations

import time

import rclpy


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
