"""The double's secondary client interface (TCP 30002): URScript in, robot messages out.

A program (``def``/``sec`` in column 1 … ``end`` in column 1) is collected whole; the pcnl-rig control program is
run natively, any other program is rejected with an error message (the double does not interpret general URScript).
A single line outside a program is one of the supported one-line commands or an error.  Errors and ``textmsg`` go
out as RTDE text messages and, on this connection, as primary-protocol robot messages (``int32 length, uint8 type 20,
uint64 timestamp, int8 source, uint8 robot message type 0 (text), text``).
"""

from __future__ import annotations

import contextlib
import socket
import struct
from collections.abc import Callable

from pcnl_rig.drivers.ur import control_program as cp
from pcnl_rig.drivers.ur.rtde_codec import LEVEL_ERROR
from pcnl_rig.sim_doubles.ur.arm import SimArm
from pcnl_rig.sim_doubles.ur.netutil import ClientServer, Writer, recv_lines
from pcnl_rig.sim_doubles.ur.programs import ControlProgram, ScriptError, parse_one_line

ROBOT_MESSAGE = 20
SOURCE_CONTROLLER = -2


def robot_text_message(text: str, t_ms: int) -> bytes:
    """A primary-protocol robot text message."""
    body = struct.pack(">BQbB", ROBOT_MESSAGE, t_ms, SOURCE_CONTROLLER, 0) + text.encode("utf-8")
    return struct.pack(">i", len(body) + 4) + body


class SecondaryServer(ClientServer):
    """Receives URScript on ``host:port``."""

    def __init__(self, arm: SimArm, host: str, port: int, remote_control: Callable[[], bool]) -> None:
        self.arm = arm
        self.remote_control = remote_control
        self.programs_received = 0
        super().__init__(host, port, "secondary")

    def _serve(self, sock: socket.socket) -> None:
        writer = Writer(sock)
        self.writers.append(writer)
        program: list[str] | None = None
        try:
            for raw in recv_lines(sock, writer):
                line = raw.decode("utf-8", "replace").rstrip("\r")
                if program is None and (line.startswith("def ") or line.startswith("sec ")):
                    program = [line]
                elif program is not None:
                    program.append(line)
                    if line.rstrip() == "end":
                        self._run_program("\n".join(program) + "\n", writer)
                        program = None
                elif line.strip():
                    self._run_line(line, writer)
        finally:
            writer.close()
            with contextlib.suppress(ValueError):
                self.writers.remove(writer)

    def _error(self, text: str, writer: Writer) -> None:
        with self.arm.lock:
            self.arm.say(text, LEVEL_ERROR, "URScript")
            t_ms = int(self.arm.t * 1000)
        writer.send(robot_text_message(text, t_ms))

    def _run_program(self, text: str, writer: Writer) -> None:
        self.programs_received += 1
        if not self.remote_control():
            self._error("Script rejected: the robot is in local control", writer)
            return
        layout = cp.parse_layout(text)
        if layout is None:
            first = text.splitlines()[0]
            self._error(f"Compile error: the simulated controller runs only the pcnl-rig control program, "
                        f"not '{first}'", writer)
            return
        with self.arm.lock:
            started = self.arm.run_program(ControlProgram(layout))
        if not started:
            self._error("Program not started: robot not ready (check power, brakes and safety)", writer)

    def _run_line(self, line: str, writer: Writer) -> None:
        if not self.remote_control():
            self._error("Script rejected: the robot is in local control", writer)
            return
        with self.arm.lock:
            try:
                program = parse_one_line(line, self.arm)
            except ScriptError as err:
                program = None
                failed: str | None = f"Compile error: {err}"
            else:
                failed = None
            if program is not None:
                self.arm.run_program(program)
        if failed:
            self._error(failed, writer)
