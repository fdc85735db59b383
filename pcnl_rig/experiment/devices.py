"""Production adapters: the UR5 and FT300 drivers as the runner's :class:`RobotPort` and :class:`SensorPort`.

``connect_rig(config)`` opens both devices from a rig file and yields a :class:`Rig`; leaving it stops the arm,
stops the stream and closes both.  The same code drives the simulated doubles and the hardware: only the addresses in
the rig file differ.

Stream staleness has one owner: the safety monitor, with the rig file's ``[limits] force_stale_s`` and
``robot_stale_s``.  The drivers' own stall and stale reports serve their reconnect logic and are only logged here.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

from pcnl_rig.config import RigConfig
from pcnl_rig.drivers.ft300.facade import FT300, StallEvent
from pcnl_rig.drivers.ur.ur5 import UR5
from pcnl_rig.experiment.rig import Rig, StateCallback, WrenchCallback
from pcnl_rig.records import Pose, RobotState
from pcnl_rig.timebase import monotonic_ns

log = logging.getLogger(__name__)


class FT300Port:
    """The FT300 facade as a :class:`SensorPort` (raw samples)."""

    def __init__(self, ft300: FT300) -> None:
        self.ft300 = ft300

    def subscribe(self, callback: WrenchCallback) -> None:
        self.ft300.subscribe(callback)


class UR5Port:
    """The UR5 facade as a :class:`RobotPort`; the driver itself says when its last command is done."""

    def __init__(self, ur5: UR5) -> None:
        self.ur5 = ur5

    def subscribe(self, callback: StateCallback) -> None:
        self.ur5.subscribe(callback)

    def latest_state(self) -> RobotState | None:
        return self.ur5.latest_state

    def start_move(self, pose: Pose, speed_m_s: float, accel_m_s2: float) -> None:
        self.ur5.move_linear(pose, speed_m_s, accel_m_s2, wait=False)

    def motion_done(self) -> bool:
        # Every command sent, a stop included, is done and the program is ready: a stopped move counts once at rest.
        return self.ur5.motion_done()

    def stop(self) -> int | None:
        # The driver writes the stop to the RTDE socket before returning: the time after return bounds "written".
        self.ur5.stop()
        return monotonic_ns()


@contextlib.contextmanager
def connect_rig(config: RigConfig) -> Iterator[Rig]:
    """Connect the arm and the sensor of a rig file, start the force stream, and yield the :class:`Rig`.

    :raises RigConnectionError: a device is not there (the message names the address and what to check).
    """
    with contextlib.ExitStack() as stack:
        ft300 = stack.enter_context(FT300.from_config(config.ft300))
        ur5 = UR5.from_config(config.robot, config.tool)
        stack.enter_context(ur5)
        stack.callback(_stop_quietly, ur5)  # runs first on the way out: the arm stops before anything closes
        ft300.start_stream()
        ident = ft300.identity
        identity: dict[str, object] = {
            "ft300": {"firmware": ident.firmware, "serial_number": ident.serial_number, "year": ident.year,
                      "address": ft300.backend.address},
            "robot": {"address": f"{config.robot.host}:{config.robot.rtde_port}", **ur5.identity},
        }
        rig = Rig(config, UR5Port(ur5), FT300Port(ft300), identity)
        ft300.on_stall(_log_stall)
        ur5.on_stale(_log_stale)
        yield rig


def _log_stall(event: StallEvent) -> None:
    if event.stalled:
        log.warning("FT300 stream stalled: %s", event.reason)


def _log_stale(stale: bool) -> None:
    if stale:
        log.warning("UR state stream stale (the run trips on [limits] robot_stale_s)")


def _stop_quietly(ur5: UR5) -> None:
    try:
        ur5.stop()
    except Exception as err:  # closing must go on: the control program's RTDE watchdog stops a silent host's arm
        log.error("stopping the arm while disconnecting failed: %s", err)
