"""Dashboard client (TCP 29999): one ASCII command line, one reply line; a refusal is a clear error.

Each method knows the reply a successful command starts with (from UR's dashboard reference); any other reply is the
controller refusing, raised as :class:`~pcnl_rig.errors.DeviceFault` quoting the controller's words.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import TypeVar

from pcnl_rig.drivers.ur.modes import RobotMode, SafetyMode
from pcnl_rig.drivers.ur.tcp import TcpClient
from pcnl_rig.errors import DeviceFault, ProtocolError, RigConnectionError, RigTimeoutError

BANNER_PREFIX = "Connected: Universal Robots Dashboard Server"
#: Longer than any reply line the dashboard server sends.
MAX_LINE = 4096


class DashboardClient(TcpClient):
    """A connection to the dashboard server.  Thread-safe: one command at a time.

    :param host: controller address.
    :param port: dashboard port (29999).
    :param timeout_s: connect and per-reply timeout.
    """

    interface = "dashboard server"

    def __init__(self, host: str, port: int = 29999, timeout_s: float = 5.0) -> None:
        super().__init__(host, port, timeout_s)
        self._sock: socket.socket | None = None
        self._buf = b""
        self._lock = threading.Lock()

    def connect(self) -> None:
        """Connect and check the banner.

        :raises RigConnectionError: unreachable, or the peer is not a UR dashboard server.
        """
        with self._lock:
            self._connect_locked()

    def _connect_locked(self) -> None:
        self._sock = self._open_socket()
        self._buf = b""
        banner = self._read_line()
        if not banner.startswith(BANNER_PREFIX):
            self._close_locked()
            raise RigConnectionError(f"{self.address} is not a UR dashboard server (it said {banner!r})")

    def close(self) -> None:
        with self._lock:
            self._close_locked()

    def _close_locked(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._sock = None

    def _read_line(self) -> str:
        assert self._sock is not None
        while b"\n" not in self._buf:
            try:
                chunk = self._sock.recv(4096)
            except TimeoutError as err:
                raise RigTimeoutError(f"UR dashboard at {self.address}: no reply within {self.timeout_s} s") from err
            except OSError as err:
                raise RigConnectionError(f"UR dashboard at {self.address}: connection lost ({err})") from err
            if not chunk:
                raise RigConnectionError(f"UR dashboard at {self.address}: the controller closed the connection")
            self._buf += chunk
            if len(self._buf) > MAX_LINE:
                raise RigConnectionError(f"UR dashboard at {self.address}: {len(self._buf)} bytes without a line "
                                         f"end; this is not a dashboard server's reply")
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode("utf-8", "replace").strip()

    def command(self, line: str) -> str:
        """Send one command and return the reply line (reconnecting once if the link had dropped)."""
        with self._lock:
            for attempt in (0, 1):
                if self._sock is None:
                    self._connect_locked()
                assert self._sock is not None
                try:
                    self._sock.sendall((line + "\n").encode())
                    return self._read_line()
                except RigTimeoutError:
                    # A late reply would be read as the answer to the next command: start over on a new link.
                    self._close_locked()
                    raise
                except (RigConnectionError, OSError):
                    self._close_locked()
                    if attempt:
                        raise
            raise AssertionError("unreachable")

    def _expect(self, line: str, *prefixes: str) -> str:
        reply = self.command(line)
        if not any(reply.lower().startswith(p.lower()) for p in prefixes):
            raise DeviceFault(f"UR dashboard at {self.address}: '{line}' refused: {reply}")
        return reply

    # --- the reference table -----------------------------------------------------------------------------------

    def power_on(self) -> None:
        self._expect("power on", "Powering on")

    def power_off(self) -> None:
        self._expect("power off", "Powering off")

    def brake_release(self) -> None:
        self._expect("brake release", "Brake releasing")

    def play(self) -> None:
        self._expect("play", "Starting program")

    def stop(self) -> None:
        self._expect("stop", "Stopped")

    def pause(self) -> None:
        self._expect("pause", "Pausing program")

    def load(self, program: str) -> None:
        self._expect(f"load {program}", "Loading program")

    def unlock_protective_stop(self) -> None:
        """:raises DeviceFault: refused (e.g. less than 5 s after the stop), with the controller's reason."""
        self._expect("unlock protective stop", "Protective stop releasing")

    def close_safety_popup(self) -> None:
        self._expect("close safety popup", "closing safety popup")

    def robot_mode(self) -> RobotMode:
        reply = self._expect("robotmode", "Robotmode:")
        return _enum(RobotMode, reply.split(":", 1)[1], reply)

    def safety_mode(self) -> SafetyMode:
        # "safetymode" exists on CB3 and e-Series ("safetystatus" only from 5.4).
        reply = self._expect("safetymode", "Safetymode:")
        return _enum(SafetyMode, reply.split(":", 1)[1], reply)

    def safety_status(self) -> SafetyMode:
        """``safetystatus`` (5.4 and later; finer than ``safetymode``)."""
        reply = self._expect("safetystatus", "Safetystatus:")
        return _enum(SafetyMode, reply.split(":", 1)[1], reply)

    def is_in_remote_control(self) -> bool:
        """True in remote control; always True on controllers before 5.6 (no local/remote distinction)."""
        reply = self.command("is in remote control").lower()
        if reply in ("true", "false"):
            return reply == "true"
        return True

    def program_state(self) -> tuple[str, str]:
        """(state, program name), e.g. ``("PLAYING", "pcnl_rig.urp")``."""
        reply = self.command("programState")
        state, _, name = reply.partition(" ")
        if state not in ("STOPPED", "PLAYING", "PAUSED"):
            raise ProtocolError(f"UR dashboard at {self.address}: unexpected programState reply {reply!r}")
        return state, name

    def running(self) -> bool:
        reply = self._expect("running", "Program running:")
        return reply.split(":", 1)[1].strip().lower() == "true"

    def polyscope_version(self) -> str:
        return self.command("PolyscopeVersion")

    def quit(self) -> None:
        with contextlib.suppress(RigConnectionError):
            self._expect("quit", "Disconnected")
        self.close()

    # --- compound ----------------------------------------------------------------------------------------------

    def wait_robot_mode(self, mode: RobotMode, timeout_s: float) -> None:
        """Poll ``robotmode`` until it reads ``mode``.

        :raises RigTimeoutError: not reached in time (the message names the mode it stayed in).
        """
        deadline = time.monotonic() + timeout_s
        current = self.robot_mode()
        while current != mode:
            if time.monotonic() > deadline:
                raise RigTimeoutError(f"UR dashboard at {self.address}: robot mode is {current.name}, not "
                                      f"{mode.name}, after {timeout_s} s")
            time.sleep(0.05)  # polling the controller: there is no event to wait on
            current = self.robot_mode()

    def power_on_and_release_brakes(self, timeout_s: float = 30.0) -> None:
        """Power on, wait for IDLE, release the brakes, wait for RUNNING.  The arm must be clear!"""
        if self.robot_mode() == RobotMode.RUNNING:
            return
        self.power_on()
        self.wait_robot_mode(RobotMode.IDLE, timeout_s)
        self.brake_release()
        self.wait_robot_mode(RobotMode.RUNNING, timeout_s)


E = TypeVar("E", RobotMode, SafetyMode)


def _enum(kind: type[E], name: str, reply: str) -> E:
    try:
        return kind[name.strip()]
    except KeyError as err:
        raise ProtocolError(f"unexpected dashboard reply {reply!r}") from err
