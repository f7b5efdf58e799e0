"""Topic names of the stack (defaults; remap with ``--ros-args -r old:=new``).

| topic | type | QoS (pub / sub) | rate | from -> to |
|---|---|---|---|---|
| /joint_states | sensor_msgs/JointState | reliable depth 100 / best effort 100 | sim.rate | bridge -> controller, planner |
| /world/goal | sensor_msgs/PointCloud2 (x y z vx vy vz) | reliable 10 / best effort 10 | sim.rate | bridge -> controller, planner |
| /world/spheres | sensor_msgs/PointCloud2 (x y z vx vy vz radius) | same | sim.rate | bridge -> |
| /world/boxes | sensor_msgs/PointCloud2 (x y z vx vy vz hx hy hz) | same | sim.rate | bridge -> |
| /world/markers | visualization_msgs/MarkerArray | reliable 10 | 10 Hz | bridge -> RViz |
| /sim/events | std_msgs/String (JSON) | reliable transient-local 100 | on event | bridge -> |
| /hipbi/temperatures | sensor_msgs/JointState (name=experts, position=beta, velocity=alpha, effort=mean) | reliable transient-local 1 / best effort 10 | planner.rate | planner -> controller |
| /hipbi/reference | trajectory_msgs/JointTrajectory (1 point: q, qd, qdd) | reliable 100 / best effort 100 | controller.rate | controller -> bridge |
| controller.command_topic (/hipbi/command) | std_msgs/Float64MultiArray | reliable 100 | controller.rate | controller -> ros2_control |
| /diagnostics | diagnostic_msgs/DiagnosticArray | reliable 10 | diagnostics.period | every node -> |
| /clock | rosgraph_msgs/Clock | reliable 10 | sim.rate (if sim.publish_clock) | bridge -> |

Velocities are per second on every topic (see :mod:`hipbi_ros.nodes.conversions`).
"""

JOINT_STATES = "/joint_states"
GOAL = "/world/goal"
SPHERES = "/world/spheres"
BOXES = "/world/boxes"
MARKERS = "/world/markers"
EVENTS = "/sim/events"
TEMPERATURES = "/hipbi/temperatures"
REFERENCE = "/hipbi/reference"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
