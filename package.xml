<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hipbi_ros</name>
  <version>0.1.0</version>
  <description>
    Hierarchical Policy Blending as Inference (HiPBI) for reactive robot control: Riemannian
    motion policies blended as a weighted product of Gaussian experts (fast controller), with
    the temperatures planned by iCEM over a Dirichlet (slow planner), plus RMPflow and iCEM-MPC
    baselines, planar and Franka Panda (PyBullet) scenarios.
  </description>
  <maintainer email="hipbi-ros@example.com">hipbi_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- No rosdep keys: install from PyPI (pip install pybullet rosbags). -->
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
