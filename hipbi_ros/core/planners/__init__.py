"""Sampling planners: the iCEM engine, HiPBI (over temperatures) and iCEM-MPC (over actions)."""

from hipbi_ros.core.planners.hipbi import HiPBIConfig, HiPBIPlanner
from hipbi_ros.core.planners.icem import ICEMConfig
from hipbi_ros.core.planners.icem_mpc import ICEMMPCConfig, ICEMMPCPlanner
from hipbi_ros.core.planners.rmpflow import RMPflow

__all__ = [
    "HiPBIConfig",
    "HiPBIPlanner",
    "ICEMConfig",
    "ICEMMPCConfig",
    "ICEMMPCPlanner",
    "RMPflow",
]
