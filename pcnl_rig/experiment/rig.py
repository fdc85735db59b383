"""The Rig the runner drives: a robot port and a sensor port, narrow on purpose.

The runner needs very little of the devices: start a linear move, know when it is done, stop at once, and a stream of
robot states and of wrench samples.  Those needs are the :class:`RobotPort` and :class:`SensorPort` protocols; the
production adapters over the UR5 and FT300 drivers live in :mod:`pcnl_rig.experiment.devices`, and a minimal in-process
mock for logic tests in ``tests/support/mock_rig.py``.  The runner cannot tell which it drives.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from pcnl_rig.config import RigConfig
from pcnl_rig.records import Pose, RobotState, WrenchSample

StateCallback = Callable[[RobotState], None]
WrenchCallback = Callable[[WrenchSample], None]


class RobotPort(Protocol):
    """What the runner needs of the arm."""

    def subscribe(self, callback: StateCallback) -> None:
        """Call ``callback`` from the reader thread with every robot state."""

    def latest_state(self) -> RobotState | None:
        """The newest robot state, or None before the first."""

    def start_move(self, pose: Pose, speed_m_s: float, accel_m_s2: float) -> None:
        """Start a straight-line TCP move to ``pose``; returns once the controller accepted it."""

    def motion_done(self) -> bool:
        """True once the last move finished (or was stopped) and the arm is still."""

    def stop(self) -> int | None:
        """Stop the arm at once; thread-safe.  Returns the monotonic ns the stop was written, when known."""


class SensorPort(Protocol):
    """What the runner needs of the force-torque sensor (raw samples; the runner zeroes them itself)."""

    def subscribe(self, callback: WrenchCallback) -> None:
        """Call ``callback`` from the reader thread with every raw wrench sample."""


@dataclass
class Rig:
    """Robot + sensor as connected, with the rig file and the devices' identities for the run's snapshot."""

    config: RigConfig
    robot: RobotPort
    sensor: SensorPort
    identity: dict[str, object] = field(default_factory=dict)
