"""The simulated URCap side of an FT300 on a UR wrist: the text stream (TCP 63351) and the command port (TCP 63350).

Stream: every connected client receives ``(fx , fy , fz , mx , my , mz)`` — floats, no newline — every 10 ms on
absolute deadlines (the real URCap's rate is unverified; 100 Hz is the sensor's).  Commands, one per line, answered with
one line: ``GET SNU`` → serial number, ``GET FWV`` → firmware, ``GET PYE`` → production year, ``SET ZRO`` → ``Done``
(and the stream is zeroed at the current reading, as the URCap does); anything else → ``ERROR unknown command``.  The
reply wording is the double's choice (unverified against a real URCap).
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from collections.abc import Callable

from pcnl_rig.drivers.ft300.identity import decode_firmware, decode_serial
from pcnl_rig.records import Wrench
from pcnl_rig.timebase import monotonic_ns

log = logging.getLogger(__name__)

PERIOD_NS = 10_000_000


def format_urcap_wrench(w: Wrench) -> bytes:
    """One stream record as the URCap sends it."""
    return (f"({w.fx:.2f} , {w.fy:.2f} , {w.fz:.2f} , {w.mx:.3f} , {w.my:.3f} , {w.mz:.3f})").encode("ascii")


class UrcapServer:
    """Two TCP servers on one host: the stream and the command port, each served by one daemon thread."""

    def __init__(self, reading_at: Callable[[int], Wrench], registers: dict[int, int], *, host: str = "127.0.0.1",
                 stream_port: int = 0, command_port: int = 0) -> None:
        self._reading_at = reading_at
        self._firmware = decode_firmware([registers[500], registers[501], registers[502]])
        self._serial = decode_serial([registers[510], registers[511], registers[512], registers[513]])
        self._year = registers[514]
        self._zero = Wrench()
        self._stream_sock = socket.create_server((host, stream_port))
        self._command_sock = socket.create_server((host, command_port))
        self.stream_port: int = self._stream_sock.getsockname()[1]
        self.command_port: int = self._command_sock.getsockname()[1]
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        #: Set while the stream is paused (a fault: clients stay connected but get nothing).
        self.stall = False

    def start(self) -> None:
        for target, name in ((self._stream_loop, "ft300-urcap-stream"), (self._command_loop, "ft300-urcap-cmd")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)
        for s in [self._stream_sock, self._command_sock, *self._clients]:
            with contextlib.suppress(OSError):
                s.close()

    def drop_clients(self) -> None:
        """Close every stream connection (as a controller restart would)."""
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            with contextlib.suppress(OSError):
                c.close()

    def _stream_loop(self) -> None:
        self._stream_sock.settimeout(0)
        start = monotonic_ns()
        k = 1
        while not self._stop.is_set():
            due = start + k * PERIOD_NS
            wait = (due - monotonic_ns()) / 1e9
            if wait > 0:
                time.sleep(wait)  # pacing to an absolute deadline, not synchronisation
            k += 1
            if monotonic_ns() - due > 10 * PERIOD_NS:  # starved: skip ahead instead of bursting
                k = (monotonic_ns() - start) // PERIOD_NS + 1
            with contextlib.suppress(BlockingIOError, OSError):
                conn, _ = self._stream_sock.accept()
                conn.setblocking(False)
                with self._lock:
                    self._clients.append(conn)
            if self.stall:
                continue
            with self._lock:
                clients = list(self._clients)
            if not clients:
                continue
            record = format_urcap_wrench(self._reading_at(due) - self._zero)
            for c in clients:
                try:
                    c.send(record)
                except (BlockingIOError, OSError):
                    with self._lock:
                        if c in self._clients:
                            self._clients.remove(c)
                    with contextlib.suppress(OSError):
                        c.close()

    def _command_loop(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._command_sock, selectors.EVENT_READ)
        buffers: dict[socket.socket, bytearray] = {}
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.1):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                if sock is self._command_sock:
                    conn, _ = sock.accept()
                    sel.register(conn, selectors.EVENT_READ)
                    buffers[conn] = bytearray()
                    continue
                try:
                    data = sock.recv(4096)
                except OSError:
                    data = b""
                if not data:
                    sel.unregister(sock)
                    buffers.pop(sock, None)
                    sock.close()
                    continue
                buf = buffers[sock]
                buf += data
                while b"\n" in buf:
                    line, _, rest = bytes(buf).partition(b"\n")
                    buf[:] = rest
                    with contextlib.suppress(OSError):
                        sock.sendall(self._answer(line.decode("ascii", "replace").strip()) + b"\n")
        for key in list(sel.get_map().values()):
            if key.fileobj is not self._command_sock:
                with contextlib.suppress(OSError):
                    key.fileobj.close()  # type: ignore[union-attr]
        sel.close()

    def _answer(self, command: str) -> bytes:
        cmd = " ".join(command.upper().split())
        if cmd == "GET SNU":
            return self._serial.encode()
        if cmd == "GET FWV":
            return self._firmware.encode()
        if cmd == "GET PYE":
            return str(self._year).encode()
        if cmd == "SET ZRO":
            self._zero = self._reading_at(monotonic_ns())
            return b"Done"
        return b"ERROR unknown command"
