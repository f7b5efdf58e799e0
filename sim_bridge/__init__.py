"""Simulations for hipbi_ros: the planar box and maze worlds, the PyBullet Panda scene, and the
ROS 2 bridge node that publishes them."""
