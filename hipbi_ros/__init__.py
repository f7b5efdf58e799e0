"""hipbi_ros: Hierarchical Policy Blending as Inference (HiPBI) for reactive robot control."""

__version__ = "0.1.0"
