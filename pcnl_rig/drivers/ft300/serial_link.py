"""A thin serial transport on pyserial: open a port path or URL at 19200 8N1, read and write with timeouts.

Every pyserial / OS error becomes a :class:`~pcnl_rig.errors.RigConnectionError` naming the port and what to check, so
the driver above can treat "the adapter was unplugged" as one kind of failure.
"""

from __future__ import annotations

import contextlib
import time

import serial

from pcnl_rig.errors import RigConnectionError

_CHECK = ("check that the USB RS-485 adapter is plugged in, that the path is right (ls /dev/ttyUSB* "
          "/dev/serial/by-id), that you may open it (group dialout) and that no other program holds it")


#: The port's read timeout, set once: pyserial re-applies every termios setting (tcsetattr; on a USB adapter, control
#: transfers to the chip) each time the timeout changes, so reads loop on this fixed slice instead.
POLL_S = 0.005


class SerialLink:
    """One serial port, opened on :meth:`open`.

    :param port: a device path (``/dev/ttyUSB0``) or any pyserial URL (``socket://host:port``, ``loop://``).
    """

    def __init__(self, port: str, *, baudrate: int = 19200) -> None:
        self.port = port
        self.baudrate = baudrate
        self._ser: serial.SerialBase | None = None

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        """Open the port (8N1, no flow control).

        :raises RigConnectionError: the port does not exist or cannot be opened.
        """
        if self._ser is not None:
            return
        try:
            self._ser = serial.serial_for_url(self.port, baudrate=self.baudrate, bytesize=serial.EIGHTBITS,
                                              parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE, timeout=POLL_S,
                                              write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as err:
            raise RigConnectionError(f"FT300: cannot open serial port {self.port!r}: {err}; {_CHECK}") from err

    def close(self) -> None:
        """Close the port (idempotent; a vanished device is not an error here)."""
        ser, self._ser = self._ser, None
        if ser is not None:
            # The device may be gone already: closing cannot fail in any way that matters then.
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _port(self) -> serial.SerialBase:
        if self._ser is None:
            raise RigConnectionError(f"FT300: serial port {self.port!r} is not open")
        return self._ser

    def write(self, data: bytes) -> None:
        """Write all of ``data``.

        :raises RigConnectionError: the port failed (unplugged).
        """
        try:
            self._port().write(data)
        except (serial.SerialException, OSError) as err:
            raise RigConnectionError(f"FT300: write to {self.port!r} failed: {err}; {_CHECK}") from err

    def read_some(self, timeout_s: float) -> bytes:
        """Whatever arrives within ``timeout_s``: returns as soon as at least one byte is there (b"" on timeout).

        :raises RigConnectionError: the port failed (unplugged).
        """
        ser = self._port()
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                data = ser.read(1)  # waits at most POLL_S (the port's fixed timeout)
                if data:
                    waiting = ser.in_waiting
                    return bytes(data + ser.read(waiting)) if waiting else bytes(data)
                if time.monotonic() >= deadline:
                    return b""
        except (serial.SerialException, OSError) as err:
            raise RigConnectionError(f"FT300: read from {self.port!r} failed: {err}; {_CHECK}") from err

    def read_exact(self, n: int, timeout_s: float) -> bytes:
        """Up to ``n`` bytes, waiting at most about ``timeout_s`` in total (fewer means the line went quiet)."""
        deadline = time.monotonic() + timeout_s
        out = bytearray()
        ser = self._port()
        try:
            while len(out) < n:
                out += ser.read(n - len(out))
                if len(out) < n and time.monotonic() >= deadline:
                    break
        except (serial.SerialException, OSError) as err:
            raise RigConnectionError(f"FT300: read from {self.port!r} failed: {err}; {_CHECK}") from err
        return bytes(out)

    def discard_input(self) -> None:
        """Drop whatever the OS buffered."""
        try:
            self._port().reset_input_buffer()
        except (serial.SerialException, OSError) as err:
            raise RigConnectionError(f"FT300: {self.port!r} failed: {err}; {_CHECK}") from err
