"""The seam between the UR double and the shared world (gel scene, needle model)."""

from __future__ import annotations

from typing import Protocol

from pcnl_rig.records import Pose


class MotionWorld(Protocol):
    """What the controller double tells the world each cycle, and what it asks back."""

    def set_tcp(self, t_mono_ns: int, pose: Pose, tcp_speed: tuple[float, ...]) -> None:
        """The TCP is at ``pose`` moving at ``tcp_speed`` (base frame) at host time ``t_mono_ns``."""

    def tool_force_n(self) -> float:
        """Magnitude of the contact force on the tool (N), for the protective-stop threshold."""


class FreeSpace:
    """The default world: nothing to touch."""

    def __init__(self) -> None:
        self.last_pose: Pose | None = None

    def set_tcp(self, t_mono_ns: int, pose: Pose, tcp_speed: tuple[float, ...]) -> None:
        self.last_pose = pose

    def tool_force_n(self) -> float:
        return 0.0
