"""The one exception tree of pcnl-rig.

Every error the package raises on purpose is a :class:`RigError`; foreign errors (socket, serial, OS) are wrapped
with ``raise ... from err`` so a caller can catch one type per kind of failure.  The CLI prints a ``RigError`` as a
plain message (no traceback): it is an expected mistake or fault, worded for the person at the rig.
"""

from __future__ import annotations

from enum import IntEnum


class RigError(Exception):
    """Base of every error pcnl-rig raises on purpose."""


class RigConnectionError(RigError, ConnectionError):
    """A device could not be reached, or the link to it dropped.

    The message names the address tried and what to check.
    """


class ProtocolError(RigError):
    """Bytes from a device could not be decoded, or a reply did not fit the request."""


class DecodeError(ProtocolError):
    """A frame was malformed (bad length, bad CRC, unknown type)."""


class DeviceFault(RigError):
    """The device answered, but refused or reported a fault (controller refusal, protective stop, …)."""


class SafetyTrip(RigError):
    """A safety monitor stopped motion.

    :param monitor: the monitor that tripped (``"force"``, ``"depth"``, ``"stale_force"``, …).
    :param value: the measured value that crossed the limit.
    :param limit: the limit it crossed.
    """

    def __init__(self, message: str, *, monitor: str = "", value: float | None = None,
                 limit: float | None = None) -> None:
        super().__init__(message)
        self.monitor = monitor
        self.value = value
        self.limit = limit


class ConfigError(RigError, ValueError):
    """A configuration, protocol, parameter or sweep file is wrong.

    The message names the file, the field, the value and the allowed range.
    """


class RigTimeoutError(RigError, TimeoutError):
    """An operation did not finish within its computed timeout."""


class NotBuiltError(RigError):
    """A command or feature that the product will have but this version does not."""


class RecordingError(RigError):
    """The recording could not be opened, written or closed (the recorder raises it; the trial is not usable)."""


class ExitCode(IntEnum):
    """The process exit codes of every ``pcnl-rig`` subcommand (listed in ``--help`` and the README)."""

    #: Everything asked for was done; every trial succeeded.
    OK = 0
    #: A trial failed or tripped a safety limit, or could not be recorded.
    TRIAL_FAILED = 1
    #: A usage or validation error: a bad command line, file or value.  Nothing moved.
    USAGE = 2
    #: A device or connection error: a device not found, a link lost, a device fault.
    DEVICE = 3
    #: A trial never touched the tissue (its status is ``no_contact``).
    NO_CONTACT = 4
    #: Stopped by SIGHUP (the terminal closed), SIGINT (Ctrl-C), SIGTERM (shutdown, a process manager): 128 + signal.
    SIGHUP = 129
    SIGINT = 130
    SIGTERM = 143


EXIT_CODE_HELP = ("exit codes: 0 success; 1 a trial failed or tripped; 2 usage or validation error; 3 device or "
                  "connection error; 4 a trial had no tissue contact; 129/130/143 stopped by SIGHUP/SIGINT "
                  "(Ctrl-C)/SIGTERM")


def exit_code_for(err: BaseException) -> ExitCode:
    """The exit code of an error that ended a command."""
    if isinstance(err, (ConfigError, NotBuiltError)):
        return ExitCode.USAGE
    if isinstance(err, SafetyTrip):
        return ExitCode.TRIAL_FAILED
    if isinstance(err, (RigConnectionError, ProtocolError, DeviceFault, RigTimeoutError)):
        return ExitCode.DEVICE
    if isinstance(err, RecordingError):
        return ExitCode.TRIAL_FAILED  # data could not be kept: the trial is not usable
    return ExitCode.USAGE if isinstance(err, RigError) else ExitCode.TRIAL_FAILED


def exit_code_for_signal(signum: int) -> ExitCode:
    """128 + the signal's number, for the three signals that stop a run."""
    return ExitCode(128 + signum)
