"""Small socket helpers shared by the double's servers: a listener thread and a non-blocking writer."""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Callable, Iterator

#: A client whose unsent backlog grows past this is dropped, as a controller drops a client that stops reading.
MAX_BACKLOG = 1 << 20


class Listener:
    """Accepts connections on ``host:port`` (0 = ephemeral) and hands each to ``on_client`` in its own thread."""

    def __init__(self, host: str, port: int, on_client: Callable[[socket.socket], None], name: str) -> None:
        self._sock = socket.create_server((host, port), reuse_port=False)
        self._sock.settimeout(0.2)
        self.port: int = self._sock.getsockname()[1]
        self._on_client = on_client
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{name}-listen", daemon=True)
        self._name = name

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            threading.Thread(target=self._on_client, args=(conn,), name=f"{self._name}-client", daemon=True).start()

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        self._thread.join(timeout=2)


class Writer:
    """Writes to a socket without ever blocking the caller (the control loop): what cannot go now waits."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._lock = threading.Lock()
        self._backlog = bytearray()
        self.closed = False

    def send(self, data: bytes) -> bool:
        """Queue and flush ``data``; False when the client is gone or too slow (then the socket is closed)."""
        with self._lock:
            if self.closed:
                return False
            self._backlog += data
            try:
                while self._backlog:
                    n = self.sock.send(self._backlog, socket.MSG_DONTWAIT)
                    del self._backlog[:n]
            except BlockingIOError:
                if len(self._backlog) > MAX_BACKLOG:
                    self._close_locked()
                    return False
            except OSError:
                self._close_locked()
                return False
            return True

    def _close_locked(self) -> None:
        self.closed = True
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self._close_locked()


class ClientServer:
    """A listener and the writers of its clients, for servers whose clients each get one thread (:meth:`_serve`).

    ``close`` stops accepting and drops every client; ``drop_all`` drops the clients only (fault injection).
    """

    def __init__(self, host: str, port: int, name: str) -> None:
        self.writers: list[Writer] = []
        self._listener = Listener(host, port, self._serve, name)
        self.port = self._listener.port

    def start(self) -> None:
        self._listener.start()

    def close(self) -> None:
        self._listener.close()
        self.drop_all()

    def drop_all(self) -> None:
        for w in list(self.writers):
            w.close()

    def _serve(self, sock: socket.socket) -> None:
        raise NotImplementedError


def recv_lines(sock: socket.socket, writer: Writer, bufsize: int = 65536) -> Iterator[bytes]:
    """The ``\n``-terminated lines a client sends (without the ``\n``), until it hangs up or its writer closes."""
    buf = b""
    while not writer.closed:
        try:
            chunk = sock.recv(bufsize)
        except OSError:
            return
        if not chunk:
            return
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            yield line
