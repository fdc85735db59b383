"""UR5 drivers: RTDE codec and client, dashboard client, URScript sender, the uploaded control program, the facade."""

from pcnl_rig.drivers.ur.dashboard import DashboardClient
from pcnl_rig.drivers.ur.rtde_client import RTDEClient, RTDEPackage
from pcnl_rig.drivers.ur.ur5 import UR5, MoveResult
from pcnl_rig.drivers.ur.urscript import URScriptSender

__all__ = ["UR5", "DashboardClient", "MoveResult", "RTDEClient", "RTDEPackage", "URScriptSender"]
