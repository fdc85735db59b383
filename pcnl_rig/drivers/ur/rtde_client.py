"""RTDE client: negotiate, set up recipes, stream state on a receive thread, send inputs, reconnect.

Every state package is stamped with host monotonic ns at receipt beside the controller's ``timestamp``; a
:class:`~pcnl_rig.timebase.DeviceClockFit` maps controller time onto host time (offset and drift).  A stream with no
package for ``stale_cycles`` cycles is reported stale; a dropped connection is re-established and the recipes set up
again (a socket that reconnects but is not set up again delivers nothing).
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import select
import socket
import threading
import time
from collections.abc import Callable, Sequence

from pcnl_rig.drivers.ur import rtde_codec as c
from pcnl_rig.drivers.ur.rtde_variables import UPPER_REGISTER_RANGE
from pcnl_rig.drivers.ur.tcp import TcpClient
from pcnl_rig.errors import ConfigError, DeviceFault, ProtocolError, RigConnectionError, RigError, RigTimeoutError
from pcnl_rig.timebase import DeviceClockFit, monotonic_ns

log = logging.getLogger(__name__)
controller_log = logging.getLogger("pcnl_rig.ur.controller")

_LEVELS = {c.LEVEL_EXCEPTION: logging.ERROR, c.LEVEL_ERROR: logging.ERROR, c.LEVEL_WARNING: logging.WARNING,
           c.LEVEL_INFO: logging.INFO}


class RTDEPackage:
    """One output package: when the controller sampled it (host monotonic ns, from the controller's timestamp through
    the client's clock fit; never after its receipt), the controller's timestamp (s), and the values.

    ``row`` holds the values in recipe order (fast: ``row[client.index[name]]``); ``values`` maps names to them
    (built on each access: the receive path never pays for it).
    """

    __slots__ = ("controller_time_s", "names", "row", "t_mono_ns")

    def __init__(self, t_mono_ns: int, controller_time_s: float, names: tuple[str, ...],
                 row: tuple[c.Value, ...]) -> None:
        self.t_mono_ns = t_mono_ns
        self.controller_time_s = controller_time_s
        self.names = names
        self.row = row

    @property
    def values(self) -> dict[str, c.Value]:
        return dict(zip(self.names, self.row, strict=True))

    def __repr__(self) -> str:
        return f"RTDEPackage(t_mono_ns={self.t_mono_ns}, controller_time_s={self.controller_time_s}, {self.values})"


class RTDEClient(TcpClient):
    """A client of the controller's RTDE interface.

    :param host: controller address.
    :param port: RTDE port (30004).
    :param outputs: variable names to receive; ``timestamp`` is added first if missing.
    :param frequency_hz: output rate (≤ 125 on a CB3, ≤ 500 on an e-Series).
    :param inputs: input variable names this client will write (one recipe), or none.
    :param on_package: called on the receive thread with every package (keep it short).
    :param on_stale: called with True when the stream goes stale and False when data flows again.
    :param on_text: called with every text message the controller sends.
    :param timeout_s: connect and per-reply timeout.
    :param stale_cycles: missing cycles that make the stream stale.
    :param reconnect: re-establish a dropped connection (recipes set up again).
    :param send_timeout_s: the longest an input package may wait for room in the socket's send buffer; past it the
        connection is closed (a half-sent frame would misalign every later one) and re-established.
    """

    interface = "controller's RTDE interface"

    def __init__(self, host: str, port: int = 30004, *, outputs: Sequence[str], frequency_hz: float = 125.0,
                 inputs: Sequence[str] = (), on_package: Callable[[RTDEPackage], None] | None = None,
                 on_stale: Callable[[bool], None] | None = None,
                 on_text: Callable[[c.TextMessage], None] | None = None, timeout_s: float = 5.0,
                 stale_cycles: int = 10, reconnect: bool = True, send_timeout_s: float = 0.5) -> None:
        if not (math.isfinite(frequency_hz) and frequency_hz >= 1.0):
            # The RTDE guide: "the frequency must be between 1 and 500 Hz" (125 on a CB3).
            raise ConfigError(f"RTDE frequency {frequency_hz} Hz: allowed 1 to 500 Hz (1 to 125 Hz on a CB3); set "
                              f"robot.rtde_frequency_hz")
        names = list(outputs)
        if "timestamp" not in names:
            names.insert(0, "timestamp")
        super().__init__(host, port, timeout_s)
        self.output_names = tuple(names)
        #: Output name → its position in :attr:`RTDEPackage.row`.
        self.index = {n: i for i, n in enumerate(self.output_names)}
        self.input_names = tuple(inputs)
        self.frequency_hz = frequency_hz
        self.stale_cycles = stale_cycles
        self.reconnect_enabled = reconnect
        self.send_timeout_s = send_timeout_s
        self.on_package = on_package
        self.on_stale = on_stale
        self.on_text = on_text
        self.clock = DeviceClockFit()
        self.protocol_version = 2
        self.controller_version: tuple[int, int, int, int] | None = None
        self.packages = 0
        self.reconnects = 0
        self.latest: RTDEPackage | None = None
        self._sock: socket.socket | None = None
        self._framer = c.Framer()
        self._pending: list[tuple[int, bytes]] = []
        self._out_recipe: c.Recipe | None = None
        self._in_recipe: c.Recipe | None = None
        self._send_lock = threading.Lock()
        self._closing = threading.Event()
        self._connected = threading.Event()
        self._thread: threading.Thread | None = None
        self._stale = True
        self._last_rx_ns = 0
        self._last_inputs: tuple[c.Value, ...] | None = None
        self._ts_index = self.output_names.index("timestamp")
        self._fresh = threading.Condition()
        self._paused = False
        self._clock_every = max(1, int(frequency_hz // 62.5))
        self._block_best: tuple[float, float, int] | None = None
        self._block_n = 0
        self._replies: queue.Queue[c.ControlReply] = queue.Queue()

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def connect(self) -> None:
        """Connect, negotiate, set up the recipes, start streaming and the receive thread.

        :raises RigConnectionError: the controller cannot be reached.
        :raises DeviceFault: the controller refused a variable, a register or the start.
        :raises RigTimeoutError: the controller did not answer in time.
        """
        self._closing.clear()
        self._handshake()
        self._thread = threading.Thread(target=self._receive_loop, name="rtde-receive", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Pause the stream (best effort), close the socket and join the receive thread."""
        self._closing.set()
        sock = self._sock
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.sendall(c.encode(c.Pause(), self.protocol_version))
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                sock.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._connected.clear()

    def pause(self) -> None:
        """Ask the controller to stop streaming (the link stays up; the stream is not reported stale).

        :raises DeviceFault: refused.  :raises RigTimeoutError: no reply.
        """
        self._paused = True
        self._control(c.Pause(), c.CONTROL_PACKAGE_PAUSE)

    def resume(self) -> None:
        """Start streaming again after :meth:`pause`."""
        self._control(c.Start(), c.CONTROL_PACKAGE_START)
        self._last_rx_ns = monotonic_ns()
        self._paused = False

    def _control(self, msg: c.Message, kind: int) -> None:
        while not self._replies.empty():
            self._replies.get_nowait()
        with self._send_lock:
            sock = self._sock
            if sock is None or not self._connected.is_set():
                raise RigConnectionError(f"RTDE at {self.address}: not connected")
            self._send_locked(sock, c.encode(msg, self.protocol_version), type(msg).__name__)
        try:
            reply = self._replies.get(timeout=self.timeout_s)
        except queue.Empty as err:
            raise RigTimeoutError(f"RTDE at {self.address}: no reply to {type(msg).__name__} within "
                                  f"{self.timeout_s} s") from err
        if reply.kind != kind or not reply.accepted:
            raise DeviceFault(f"RTDE at {self.address}: the controller refused {type(msg).__name__}")

    def on_receive_thread(self) -> bool:
        """True when called from this client's receive thread (i.e. from inside a package callback)."""
        return self._thread is not None and threading.current_thread() is self._thread

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    @property
    def stale(self) -> bool:
        """True when no package arrived for ``stale_cycles`` cycles (or the link is down)."""
        if not self._connected.is_set():
            return True
        if self._paused:
            return False
        return self._stale or (monotonic_ns() - self._last_rx_ns) > self._stale_ns

    @property
    def _stale_ns(self) -> int:
        return int(self.stale_cycles / self.frequency_hz * 1e9)

    # --- handshake ---------------------------------------------------------------------------------------------

    def _open(self) -> socket.socket:
        return self._open_socket()

    def _request(self, sock: socket.socket, msg: c.Message, reply_type: int) -> c.Message:
        sock.sendall(c.encode(msg, self.protocol_version))
        deadline = time.monotonic() + self.timeout_s
        while True:
            for msg_type, payload in self._pending:
                self._pending = self._pending[1:]
                reply = c.decode_from_controller(msg_type, payload, self.protocol_version)
                if isinstance(reply, c.TextMessage):
                    self._text(reply)
                    continue
                if msg_type == reply_type:
                    return reply
                if msg_type == c.DATA_PACKAGE:
                    continue  # a package left from before a re-setup
                raise ProtocolError(f"RTDE at {self.address}: expected a reply of type {chr(reply_type)!r}, "
                                    f"got {chr(msg_type)!r}")
            if time.monotonic() > deadline:
                raise RigTimeoutError(f"RTDE at {self.address}: no reply to {type(msg).__name__} within "
                                      f"{self.timeout_s} s")
            try:
                chunk = sock.recv(65536)
            except TimeoutError as err:
                raise RigTimeoutError(f"RTDE at {self.address}: no reply to {type(msg).__name__} within "
                                      f"{self.timeout_s} s") from err
            if not chunk:
                raise RigConnectionError(f"RTDE at {self.address}: the controller closed the connection during "
                                         f"setup ({type(msg).__name__})")
            self._pending = self._pending + self._framer.feed(chunk)

    def _handshake(self, reconnecting: bool = False) -> None:
        sock = self._open()
        self._framer = c.Framer()
        self._pending = []
        try:
            self._setup(sock)
        except OSError as err:
            with contextlib.suppress(OSError):
                sock.close()
            raise RigConnectionError(f"RTDE at {self.address}: connection failed during setup ({err})") from err
        except RigError:
            with contextlib.suppress(OSError):
                sock.close()
            raise
        # Non-blocking from here on: the receive loop waits in select() (so no socket timeout is tied to the stale
        # period) and sends carry their own deadline (so a send never waits on the receive side's timing).
        sock.settimeout(0.0)
        if reconnecting:
            self.clock.reset()  # the controller may have restarted: its uptime no longer maps the same way
            self._block_best = None
            self._block_n = 0
        self._sock = sock
        self._last_rx_ns = monotonic_ns()
        self._stale = False
        self._paused = False
        self._connected.set()  # last: whoever sees "connected" finds the socket, recipes and clock in place

    def _setup(self, sock: socket.socket) -> None:
        self.protocol_version = 2
        reply = self._request(sock, c.RequestProtocolVersion(2), c.REQUEST_PROTOCOL_VERSION)
        if not (isinstance(reply, c.ProtocolVersionReply) and reply.accepted):
            # Old controllers (before 3.5) speak only protocol 1.
            self.protocol_version = 1
            reply = self._request(sock, c.RequestProtocolVersion(1), c.REQUEST_PROTOCOL_VERSION)
            if not (isinstance(reply, c.ProtocolVersionReply) and reply.accepted):
                raise DeviceFault(f"RTDE at {self.address}: the controller accepts neither protocol 2 nor 1")
        ver = self._request(sock, c.GetURControlVersion(), c.GET_URCONTROL_VERSION)
        assert isinstance(ver, c.URControlVersion)
        self.controller_version = (ver.major, ver.minor, ver.bugfix, ver.build)
        max_hz = 500.0 if ver.major >= 5 else 125.0
        if self.frequency_hz > max_hz:
            raise DeviceFault(f"RTDE at {self.address}: {self.frequency_hz} Hz requested but controller "
                              f"{ver.major}.{ver.minor} streams at most {max_hz:g} Hz (CB3: 125, e-Series: 500); "
                              f"lower robot.rtde_frequency_hz")
        freq = self.frequency_hz if self.protocol_version == 2 else None
        out = self._request(sock, c.SetupOutputs(self.output_names, freq), c.CONTROL_PACKAGE_SETUP_OUTPUTS)
        assert isinstance(out, c.SetupReply)
        self._out_recipe = self._recipe(self.output_names, out, "output")
        if self.input_names:
            inp = self._request(sock, c.SetupInputs(self.input_names), c.CONTROL_PACKAGE_SETUP_INPUTS)
            assert isinstance(inp, c.SetupReply)
            self._in_recipe = self._recipe(self.input_names, inp, "input")
        started = self._request(sock, c.Start(), c.CONTROL_PACKAGE_START)
        if not (isinstance(started, c.ControlReply) and started.accepted):
            raise DeviceFault(f"RTDE at {self.address}: the controller refused to start streaming")

    def _recipe(self, names: tuple[str, ...], reply: c.SetupReply, kind: str) -> c.Recipe:
        if len(reply.types) != len(names):
            raise ProtocolError(f"RTDE at {self.address}: {kind} setup of {len(names)} names answered with "
                                f"{len(reply.types)} types")
        missing = [n for n, t in zip(names, reply.types, strict=True) if t == c.NOT_FOUND]
        if missing:
            raise DeviceFault(f"RTDE at {self.address}: the controller (version "
                              f"{'.'.join(map(str, self.controller_version or ()))}) does not know the {kind} "
                              f"variable(s) {', '.join(missing)}; check the spelling against UR's RTDE guide for "
                              f"this software version")
        in_use = [n for n, t in zip(names, reply.types, strict=True) if t == c.IN_USE]
        if in_use:
            low = [n for n in in_use if (i := _register_index(n)) is not None and i not in UPPER_REGISTER_RANGE]
            hint = (" Registers 0–23 belong to EtherNet/IP, PROFINET or MODBUS when one is enabled: use the upper "
                    "range (robot.register_base = 24 or higher), or disable the fieldbus adapter."
                    if low else " Another RTDE client holds them: close it, or choose another robot.register_base.")
            raise DeviceFault(f"RTDE at {self.address}: input register(s) {', '.join(in_use)} are in use by "
                              f"another client.{hint}")
        rid = reply.recipe_id
        if (self.protocol_version == 2 or kind == "input") and not rid:
            size = len(",".join(names))
            why = f"its name list is {size} bytes, the controller takes at most {c.MAX_NAMES_BYTES}" \
                if size > c.MAX_NAMES_BYTES else (
                    f"check the frequency ({self.frequency_hz:g} Hz: the controller takes 1 to 125 Hz on a CB3, "
                    f"1 to 500 Hz on an e-Series)" if kind == "output" else "too many input recipes?")
            raise DeviceFault(f"RTDE at {self.address}: the controller refused the {kind} recipe (recipe id 0): "
                              f"{why}")
        return c.Recipe(names, reply.types, rid)

    # --- inputs ------------------------------------------------------------------------------------------------

    def send_inputs(self, values: Sequence[c.Value]) -> None:
        """Write one input package (values in the order of ``inputs``).  Safe from any thread.

        :raises RigConnectionError: the link is down.
        """
        recipe = self._in_recipe
        if recipe is None:
            raise RigError("this RTDE client was set up without inputs")
        data = c.encode(c.DataPackage(recipe.recipe_id, recipe.pack(values)), self.protocol_version)
        self._last_inputs = tuple(values)
        with self._send_lock:
            sock = self._sock
            if sock is None or not self._connected.is_set():
                raise RigConnectionError(f"RTDE at {self.address}: not connected (reconnecting)")
            self._send_locked(sock, data, "input package")

    def _send_locked(self, sock: socket.socket, data: bytes, what: str) -> None:
        """Send one whole frame within ``send_timeout_s`` (caller holds the send lock).

        A frame that cannot go whole closes the connection: the controller would read the rest of the stream from
        the middle of a frame.  The receive thread then sees the link drop and sets the recipes up again.

        :raises RigConnectionError: naming what was sent, how much went, and that the link is being re-established.
        """
        view = memoryview(data)
        sent = 0
        deadline = time.monotonic() + self.send_timeout_s
        try:
            while sent < len(data):
                try:
                    sent += sock.send(view[sent:])
                    continue
                except BlockingIOError:
                    pass
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([], [sock], [], left)[1]:
                    raise TimeoutError(f"send buffer full for {self.send_timeout_s} s")
        except (OSError, ValueError) as err:  # ValueError: the socket was closed under us
            self._drop_link(sock)
            raise RigConnectionError(
                f"RTDE at {self.address}: sending the {what} failed after {sent} of {len(data)} bytes ({err}); the "
                f"connection was closed so that no later frame is misaligned"
                f"{' and is being re-established' if self.reconnect_enabled else ''}") from err

    def _drop_link(self, sock: socket.socket) -> None:
        # Shut down rather than close: the receive thread is waiting on this socket and closes it itself.
        self._connected.clear()
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)

    # --- receiving ---------------------------------------------------------------------------------------------

    def wait_for_package(self, after_ns: int, timeout_s: float) -> RTDEPackage:
        """Block until a package received after host time ``after_ns`` arrives.

        :raises RigTimeoutError: none within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        with self._fresh:
            while self.latest is None or self.latest.t_mono_ns <= after_ns:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RigTimeoutError(f"RTDE at {self.address}: no fresh state package within {timeout_s} s")
                self._fresh.wait(left)
            return self.latest

    def _text(self, msg: c.TextMessage) -> None:
        controller_log.log(_LEVELS.get(msg.level, logging.INFO), "%s: %s", msg.source or "controller", msg.message)
        if self.on_text is not None:
            self.on_text(msg)

    def _set_stale(self, stale: bool) -> None:
        if stale == self._stale:
            return
        self._stale = stale
        if stale:
            log.warning("RTDE at %s: stream stale (no package for %d cycles)", self.address, self.stale_cycles)
        if self.on_stale is not None:
            self.on_stale(stale)

    def _receive_loop(self) -> None:
        while not self._closing.is_set():
            try:
                self._receive_until_dropped()
            except (RigError, OSError) as err:
                if self._closing.is_set():
                    return
                log.warning("RTDE at %s: link lost (%s)", self.address, err)
            self._connected.clear()
            old, self._sock = self._sock, None
            if old is not None:
                with contextlib.suppress(OSError):
                    old.close()
            if self._closing.is_set():
                return
            self._set_stale(True)
            if not self.reconnect_enabled:
                return
            self._reconnect()

    def _receive_until_dropped(self) -> None:
        sock = self._sock
        assert sock is not None and self._out_recipe is not None
        for msg_type, payload in self._pending:
            self._dispatch(msg_type, payload, monotonic_ns())
        self._pending = []
        buf = bytearray(65536)
        view = memoryview(buf)
        while not self._closing.is_set():
            # Wait for data at most until the stream would be stale (to report it), else in short steps (to see
            # close()); the socket has no timeout of its own.
            if self._stale or self._paused:
                wait = 0.25
            else:
                wait = max(0.0, (self._last_rx_ns + self._stale_ns - monotonic_ns()) / 1e9)
            try:
                ready = select.select([sock], [], [], wait)[0]
            except (OSError, ValueError) as err:  # ValueError: close() closed it under us (its fd is now -1)
                raise RigConnectionError(f"the socket was closed ({err})") from err
            if not ready:
                if not self._closing.is_set() and not self._paused and not self._stale \
                        and monotonic_ns() - self._last_rx_ns >= self._stale_ns:
                    self._set_stale(True)
                continue
            try:
                n = sock.recv_into(buf)  # into one reused buffer: no 64 KiB allocation per package
            except BlockingIOError:
                continue
            t_rx = monotonic_ns()
            if not n:
                raise RigConnectionError("the controller closed the connection")
            for msg_type, payload in self._framer.feed(view[:n]):
                self._dispatch(msg_type, payload, t_rx)

    def _dispatch(self, msg_type: int, payload: bytes, t_rx: int) -> None:
        recipe = self._out_recipe
        assert recipe is not None
        if msg_type == c.DATA_PACKAGE:
            # Unpacked in place (protocol 2: after the recipe id byte) with the recipe's precompiled struct.
            row = recipe.unpack(payload, 0 if self.protocol_version == 1 else 1)
            ts: float = row[self._ts_index]  # type: ignore[assignment]
            self._feed_clock(ts, t_rx)
            # Stamped when the controller sampled it, on the host's clock (never after its receipt): a busy host reads
            # packages in bursts, and receipt times would put a burst's states at one instant, so that pairing them
            # with the force samples by time would give a force the depth of tens of ms later.
            pkg = RTDEPackage(min(t_rx, self.clock.to_host_ns(ts)), ts, recipe.names, row)
            self._last_rx_ns = t_rx
            self.packages += 1
            if self._stale:
                self._set_stale(False)  # before the package is announced: a waiter woken by it sees fresh state
            with self._fresh:
                self.latest = pkg
                self._fresh.notify_all()
            if self.on_package is not None:
                self.on_package(pkg)
        elif msg_type == c.TEXT_MESSAGE:
            msg = c.decode_from_controller(msg_type, payload, self.protocol_version)
            assert isinstance(msg, c.TextMessage)
            self._text(msg)
        elif msg_type in (c.CONTROL_PACKAGE_START, c.CONTROL_PACKAGE_PAUSE):
            reply = c.decode_from_controller(msg_type, payload, self.protocol_version)
            assert isinstance(reply, c.ControlReply)
            self._replies.put(reply)

    def _feed_clock(self, ts: float, t_rx: int) -> None:
        # The fit wants the lower envelope of (receipt - controller time); giving it only the least-delayed package
        # of each block of ~16 ms keeps that envelope, lengthens the fit's window, and costs far less CPU at 500 Hz.
        delay = t_rx - ts * 1e9
        if self._block_best is None or delay < self._block_best[0]:
            self._block_best = (delay, ts, t_rx)
        self._block_n += 1
        if self._block_n >= self._clock_every or not self.clock.ready:
            _, best_ts, best_rx = self._block_best
            self.clock.add(best_ts, best_rx)
            self._block_best = None
            self._block_n = 0

    def _reconnect(self) -> None:
        delay = 0.05
        while not self._closing.is_set():
            try:
                self._handshake(reconnecting=True)
            except RigError as err:
                log.info("RTDE at %s: reconnect failed (%s); retrying in %.2f s", self.address, err, delay)
                if self._closing.wait(delay):
                    return
                delay = min(1.0, delay * 2)
                continue
            if self._closing.is_set():  # close() ran while we were reconnecting
                with contextlib.suppress(OSError):
                    if self._sock is not None:
                        self._sock.close()
                return
            self.reconnects += 1
            log.warning("RTDE at %s: reconnected (recipes set up again)", self.address)
            return


def _register_index(name: str) -> int | None:
    for prefix in ("input_int_register_", "input_double_register_", "input_bit_register_"):
        if name.startswith(prefix):
            return int(name[len(prefix):])
    return None
