"""The simulated UR controller double: RTDE, dashboard and secondary servers around a simulated UR5."""

from pcnl_rig.sim_doubles.ur.controller import DEFAULT_POSE, URControllerDouble
from pcnl_rig.sim_doubles.ur.faults import URFaults
from pcnl_rig.sim_doubles.ur.world import FreeSpace, MotionWorld

__all__ = ["DEFAULT_POSE", "FreeSpace", "MotionWorld", "URControllerDouble", "URFaults"]
