"""Production adapters: the UR5 and FT300 drivers as the runner's :class:`RobotPort` and :class:`SensorPort`.

``connect_rig(config)`` opens both devices from a rig file and yields a :class:`Rig`; leaving it stops the arm,
stops the stream and closes both.  The same code drives the simulated doubles and the hardware: only the addresses in
the rig file differ.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any

from pcnl_rig.config import RigConfig
from pcnl_rig.experiment.rig import Rig, StateCallback, WrenchCallback
from pcnl_rig.records import Pose, RobotState
from pcnl_rig.timebase import monotonic_ns

log = logging.getLogger(__name__)


class FT300Port:
    """The FT300 facade as a :class:`SensorPort` (raw samples; stall reports go to the rig's fault listeners)."""

    def __init__(self, ft300: Any) -> None:
        self.ft300 = ft300

    def subscribe(self, callback: WrenchCallback) -> None:
        self.ft300.subscribe(callback)


class UR5Port:
    """The UR5 facade as a :class:`RobotPort`.

    A move is done when the control program reports READY and has finished the last command it acknowledged, which
    is at least the last move sent (a stop is a command too, so a stopped move counts as done once at rest).
    """

    def __init__(self, ur5: Any) -> None:
        self.ur5 = ur5
        self._last_seq = -1

    def subscribe(self, callback: StateCallback) -> None:
        self.ur5.subscribe(callback)

    def latest_state(self) -> RobotState | None:
        state: RobotState | None = self.ur5.latest_state
        return state

    def start_move(self, pose: Pose, speed_m_s: float, accel_m_s2: float) -> None:
        result = self.ur5.move_linear(pose, speed_m_s, accel_m_s2, wait=False)
        self._last_seq = int(result.seq)

    def motion_done(self) -> bool:
        from pcnl_rig.drivers.ur.control_program import STATE_READY

        s: RobotState | None = self.ur5.latest_state
        if s is None:
            return False
        ack, done = int(s.extra.get("ack_seq", -1)), int(s.extra.get("done_seq", -1))  # type: ignore[call-overload]
        return s.program_state == STATE_READY and ack >= self._last_seq and done >= ack

    def stop(self) -> int | None:
        # The driver writes the stop to the RTDE socket before returning: the time after return bounds "written".
        self.ur5.stop()
        return monotonic_ns()


@contextlib.contextmanager
def connect_rig(config: RigConfig) -> Iterator[Rig]:
    """Connect the arm and the sensor of a rig file, start the force stream, and yield the :class:`Rig`.

    :raises RigConnectionError: a device is not there (the message names the address and what to check).
    """
    from pcnl_rig.drivers.ft300.facade import FT300
    from pcnl_rig.drivers.ur.ur5 import UR5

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
            "robot": {"address": f"{config.robot.host}:{config.robot.rtde_port}",
                      **_robot_identity(ur5)},
        }
        rig = Rig(config, UR5Port(ur5), FT300Port(ft300), identity)
        ft300.on_stall(lambda ev: _on_stall(rig, ev))
        # The rig file's stale_cycles defines a stale robot stream; a stale stream (or a lost link) trips the run at
        # once, rather than waiting for the protocol's robot_stale_s.
        ur5.on_stale(lambda stale: _on_robot_stale(rig, config, stale))
        yield rig


def _robot_identity(ur5: Any) -> dict[str, object]:
    info = getattr(ur5, "identity", None)
    if isinstance(info, dict):
        return info
    version = getattr(ur5, "controller_version", None)
    return {"controller_version": str(version)} if version is not None else {}


def _on_stall(rig: Rig, event: Any) -> None:
    # The safety monitor's own stale-force limit (the protocol's) decides the trip; a stall report is only logged.
    if event.stalled:
        log.warning("FT300 stream stalled: %s", event.reason)


def _on_robot_stale(rig: Rig, config: RigConfig, stale: bool) -> None:
    if stale:
        cycles = config.robot.stale_cycles
        rig.report_fault("stale_robot", f"robot state stream stale: no RTDE package for {cycles} cycles "
                                        f"({cycles / config.robot.rtde_frequency_hz * 1000:.0f} ms) from "
                                        f"{config.robot.host}:{config.robot.rtde_port}")


def _stop_quietly(ur5: Any) -> None:
    try:
        ur5.stop()
    except Exception as err:  # closing must go on: the control program's RTDE watchdog stops a silent host's arm
        log.error("stopping the arm while disconnecting failed: %s", err)
