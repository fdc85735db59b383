"""What the UR socket clients (RTDE, dashboard, secondary interface) share: an address, a context manager that
connects on entry and closes on exit, and one way to open the socket with an error that says what to check."""

from __future__ import annotations

import socket
from types import TracebackType
from typing import Self

from pcnl_rig.errors import RigConnectionError


class TcpClient:
    """Base of a client of one controller port; subclasses implement :meth:`connect` and :meth:`close`.

    :param interface: how the error names the port ("RTDE interface", "dashboard server", …).
    """

    interface = "interface"

    def __init__(self, host: str, port: int, timeout_s: float) -> None:
        self.host = host
        self.port = port
        self.timeout_s = timeout_s

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def connect(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _open_socket(self) -> socket.socket:
        """A connected socket with ``timeout_s`` on every operation.

        :raises RigConnectionError: naming the address and what to check.
        """
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as err:
            raise RigConnectionError(
                f"cannot reach the UR {self.interface} at {self.address} ({err}); check that the robot is on, the "
                f"host address in the rig file, and the network cable") from err
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(self.timeout_s)
        return sock
