"""The FT300 on a UR wrist, through Robotiq's URCap: text stream on TCP 63351, line commands on TCP 63350."""

from __future__ import annotations

import contextlib
import select
import socket

from pcnl_rig.drivers.ft300.backend import FT300Backend
from pcnl_rig.drivers.ft300.identity import FT300Identity
from pcnl_rig.drivers.ft300.urcap_codec import UrcapStreamParser
from pcnl_rig.errors import DeviceFault, ProtocolError, RigConnectionError, RigTimeoutError
from pcnl_rig.records import Wrench

_CHECK = "check the robot is on, the host address, and that Robotiq's FT300 URCap is installed and active"


class UrcapBackend(FT300Backend):
    """Commands and stream through the UR controller.

    :param host: the UR controller's address.
    :param stream_port, command_port: the URCap's ports (63351, 63350 on a real controller).
    :param timeout_s: connect and command-reply timeout.
    """

    def __init__(self, host: str, *, stream_port: int = 63351, command_port: int = 63350,
                 timeout_s: float = 2.0) -> None:
        self.host = host
        self.stream_port = stream_port
        self.command_port = command_port
        self.timeout_s = timeout_s
        self.address = f"{host}:{command_port}/{stream_port} (URCap)"
        self.parser = UrcapStreamParser()
        self._cmd: socket.socket | None = None
        self._cmd_buf = b""
        self._stream: socket.socket | None = None

    def _connect(self, port: int, what: str) -> socket.socket:
        try:
            return socket.create_connection((self.host, port), timeout=self.timeout_s)
        except OSError as err:
            raise RigConnectionError(
                f"FT300 URCap {what} port {self.host}:{port} unreachable: {err}; {_CHECK}") from err

    def connect(self) -> None:
        if self._cmd is None:
            self._cmd = self._connect(self.command_port, "command")
            self._cmd_buf = b""

    def command(self, text: str) -> str:
        """Send one command line (``GET SNU``, ``SET ZRO``, …) and return the reply line.

        :raises RigTimeoutError: no reply in time.  :raises RigConnectionError: the socket closed.
        """
        if self._cmd is None:
            self.connect()
        assert self._cmd is not None
        try:
            self._cmd.sendall(text.encode("ascii") + b"\n")
            while b"\n" not in self._cmd_buf:
                chunk = self._cmd.recv(4096)
                if not chunk:
                    raise RigConnectionError(f"FT300 URCap command port {self.host}:{self.command_port} closed")
                self._cmd_buf += chunk
        except TimeoutError as err:
            raise RigTimeoutError(f"FT300 URCap did not answer {text!r} within {self.timeout_s} s") from err
        except OSError as err:
            raise RigConnectionError(f"FT300 URCap command {text!r} failed: {err}; {_CHECK}") from err
        line, _, self._cmd_buf = self._cmd_buf.partition(b"\n")
        reply = line.decode("ascii", "replace").strip()
        if reply.upper().startswith("ERROR"):
            raise DeviceFault(f"FT300 URCap refused {text!r}: {reply}")
        return reply

    def read_identity(self) -> FT300Identity:
        year_text = self.command("GET PYE")
        try:
            year = int(year_text)
        except ValueError as err:
            raise ProtocolError(f"FT300 URCap answered GET PYE with {year_text!r}, not a year") from err
        return FT300Identity(self.command("GET FWV"), self.command("GET SNU"), year)

    def hardware_zero(self) -> None:
        """``SET ZRO``: the URCap zeroes its own stream (the facade's software zero works on top of it)."""
        self.command("SET ZRO")

    def start_stream(self) -> None:
        if self._stream is None:
            self._stream = self._connect(self.stream_port, "stream")
            self._stream.setblocking(False)
            self.parser.reset()

    def read_wrenches(self, timeout_s: float) -> list[Wrench]:
        sock = self._stream
        if sock is None:
            raise RigConnectionError(f"FT300 URCap stream {self.host}:{self.stream_port} is not connected")
        try:
            readable, _, _ = select.select([sock], [], [], timeout_s)
            if not readable:
                return []
            data = sock.recv(65536)
        except BlockingIOError:
            return []
        except (OSError, ValueError) as err:
            raise RigConnectionError(f"FT300 URCap stream {self.host}:{self.stream_port} failed: {err}") from err
        if not data:
            raise RigConnectionError(f"FT300 URCap stream {self.host}:{self.stream_port} closed by the controller")
        return self.parser.feed(data)

    def stop_stream(self) -> None:
        sock, self._stream = self._stream, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()

    def disconnect(self) -> None:
        self.stop_stream()
        sock, self._cmd = self._cmd, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()

    def counters(self) -> dict[str, int]:
        p = self.parser
        return {"frames": p.records, "malformed_records": p.malformed, "bytes_skipped": p.bytes_skipped}
