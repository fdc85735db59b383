"""The one exception tree of pcnl-rig.

Every error the package raises on purpose is a :class:`RigError`; foreign errors (socket, serial, OS) are wrapped
with ``raise ... from err`` so a caller can catch one type per kind of failure.  The CLI prints a ``RigError`` as a
plain message (no traceback): it is an expected mistake or fault, worded for the person at the rig.
"""

from __future__ import annotations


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
