"""Test configuration: keep DDS discovery on this machine before anything imports rclpy."""

import os
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# A test-private domain so parallel runs on the same machine do not see each other's nodes.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
