"""Bring up the HiPBI stack with a scenario's parameter file (full Jazzy install).

    ros2 launch hipbi_ros hipbi.launch.py scenario:=box seed:=0 record:=true bag:=runs/bag

Starts sim_bridge, planner and controller (and the recorder when ``record:=true``) with
``share/hipbi_ros/config/<scenario>.yaml``; ``params_file:=...`` overrides the file. To drive a
real robot, start only ``planner`` and ``controller`` (``sim:=false``) and remap
``controller.command_topic`` to the ros2_control forward command controller (README).
Here (PyPI ROS) use ``hipbi-demo`` instead: launch is not installable from PyPI.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    scenario = LaunchConfiguration("scenario").perform(context)
    params_file = LaunchConfiguration("params_file").perform(context) or os.path.join(
        get_package_share_directory("hipbi_ros"), "config", f"{scenario}.yaml")
    seed = int(LaunchConfiguration("seed").perform(context))
    common = [params_file, {"scenario": scenario, "seed": seed}]
    sim = LaunchConfiguration("sim")
    record = LaunchConfiguration("record").perform(context).lower() in ("true", "1")
    # When recording, the episode starts only once the recorder (with the controller and the
    # planner) takes the joint states, so that the bag holds every state of the episode.
    bridge = common + ([{"sim.min_state_subscribers": 3}] if record else [])
    nodes = [
        Node(package="hipbi_ros", executable="sim_bridge", name="sim_bridge",
             parameters=bridge, output="screen", condition=IfCondition(sim)),
        Node(package="hipbi_ros", executable="planner", name="planner",
             parameters=common, output="screen"),
        Node(package="hipbi_ros", executable="controller", name="controller",
             parameters=common, output="screen"),
        Node(package="hipbi_ros", executable="recorder", name="recorder", output="screen",
             parameters=[{"recorder.output": LaunchConfiguration("bag")}],
             condition=IfCondition(LaunchConfiguration("record"))),
    ]
    return nodes


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="box",
                              description="box | maze | panda_static | panda_dynamic"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="parameter file (default: the scenario's)"),
        DeclareLaunchArgument("seed", default_value="0", description="episode seed"),
        DeclareLaunchArgument("sim", default_value="true",
                              description="start sim_bridge (false on the real robot)"),
        DeclareLaunchArgument("record", default_value="false",
                              description="record a rosbag2 bag with the recorder"),
        DeclareLaunchArgument("bag", default_value="hipbi_bag",
                              description="bag directory (new) when record:=true"),
        OpaqueFunction(function=_nodes),
    ])
