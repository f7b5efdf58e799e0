"""Reactive experts, one per module. Each is a Gaussian in its task space (see ``base``)."""

from hipbi_ros.core.experts.base import Expert, pullback
from hipbi_ros.core.experts.boxes import BoxAvoidance
from hipbi_ros.core.experts.curl import Curl
from hipbi_ros.core.experts.damping import Damping
from hipbi_ros.core.experts.goal import GoalAttractor
from hipbi_ros.core.experts.spheres import SphereAvoidance

__all__ = [
    "BoxAvoidance",
    "Curl",
    "Damping",
    "Expert",
    "GoalAttractor",
    "SphereAvoidance",
    "pullback",
]
