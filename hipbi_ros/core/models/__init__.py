"""Robot models: batched kinematics and limit-respecting integration."""

from hipbi_ros.core.models.base import RobotModel
from hipbi_ros.core.models.point_mass import PointMass

__all__ = ["PointMass", "RobotModel"]
