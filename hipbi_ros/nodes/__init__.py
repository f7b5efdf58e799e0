"""Thin rclpy adapters over the core: controller, planner, recorder (+ shared helpers).

Nothing here holds an algorithm: the nodes convert messages to core types
(:mod:`~hipbi_ros.nodes.conversions`), call the core and publish the result. Topic names,
QoS and units are documented in :mod:`~hipbi_ros.nodes.topics`.
"""
