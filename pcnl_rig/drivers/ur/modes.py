"""Controller enumerations (robot mode, safety mode, runtime state, status bits) as the RTDE guide numbers them."""

from __future__ import annotations

from enum import IntEnum


class RobotMode(IntEnum):
    NO_CONTROLLER = -1
    DISCONNECTED = 0
    CONFIRM_SAFETY = 1
    BOOTING = 2
    POWER_OFF = 3
    POWER_ON = 4
    IDLE = 5
    BACKDRIVE = 6
    RUNNING = 7
    UPDATING_FIRMWARE = 8


class SafetyMode(IntEnum):
    NORMAL = 1
    REDUCED = 2
    PROTECTIVE_STOP = 3
    RECOVERY = 4
    SAFEGUARD_STOP = 5
    SYSTEM_EMERGENCY_STOP = 6
    ROBOT_EMERGENCY_STOP = 7
    VIOLATION = 8
    FAULT = 9
    VALIDATE_JOINT_ID = 10
    UNDEFINED = 11
    AUTOMATIC_MODE_SAFEGUARD_STOP = 12
    SYSTEM_THREE_POSITION_ENABLING_STOP = 13


class RuntimeState(IntEnum):
    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


# robot_status_bits
ROBOT_POWER_ON = 1 << 0
ROBOT_PROGRAM_RUNNING = 1 << 1

# safety_status_bits
SAFETY_NORMAL = 1 << 0
SAFETY_REDUCED = 1 << 1
SAFETY_PROTECTIVE_STOPPED = 1 << 2
SAFETY_RECOVERY = 1 << 3
SAFETY_SAFEGUARD_STOPPED = 1 << 4
SAFETY_SYSTEM_ESTOP = 1 << 5
SAFETY_ROBOT_ESTOP = 1 << 6
SAFETY_ESTOPPED = 1 << 7
SAFETY_STOPPED_DUE_TO_SAFETY = 1 << 10
