"""The simulated FT300: a pseudo-terminal that behaves like the sensor on its RS-485 adapter, byte for byte.

In Modbus mode it answers function 0x03 reads (forces 180–185, acceleration 190–192, identity 500–502 and 510–514)
and 0x10 writes (0x0200 to register 410 starts the stream) as slave 9, with exception replies for unknown registers,
and silence for other slaves or bad CRCs.  In stream mode it writes a 16-byte frame every 10 ms on absolute deadlines
(``start + k · 10 ms``; a late thread catches up instead of drifting), ignores Modbus requests, and returns to Modbus
mode after a run of 0xFF bytes (the jam).  It also serves Robotiq's URCap text protocol on TCP (see
:mod:`~pcnl_rig.sim_doubles.ft300.urcap_server`).

The device path: a pty slave (``/dev/pts/N``) vanishes when its master is closed, so the double publishes a stable
symlink ``<tmpdir>/ttyFT300`` → the current slave.  :meth:`FT300Double.unplug` closes the pty and removes the link (the
driver's reads fail, as on a USB unplug); :meth:`FT300Double.replug` opens a fresh pty and re-creates the link; a driver
reconnects by reopening the configured path.  The sensor itself stays powered across an unplug (only the adapter
went), so a sensor that was streaming still streams after the replug.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import logging
import os
import pty
import queue
import select
import tempfile
import threading
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from pcnl_rig.drivers.ft300 import codec
from pcnl_rig.drivers.ft300.identity import encode_identity
from pcnl_rig.errors import DecodeError
from pcnl_rig.records import Wrench
from pcnl_rig.sim_doubles.ft300.faults import FALSE_HEADER_COUNTS, FT300Faults
from pcnl_rig.sim_doubles.ft300.sensor_model import SensorErrorModel, SensorErrors
from pcnl_rig.sim_doubles.ft300.sources import WrenchSource
from pcnl_rig.sim_doubles.ft300.urcap_server import UrcapServer
from pcnl_rig.timebase import monotonic_ns

log = logging.getLogger(__name__)

PERIOD_NS = 10_000_000  # 100 Hz
_MAX_CATCH_UP = 100  # frames a late thread writes in a burst (a real sensor never skips) before skipping ahead
_SPLIT_GAP_NS = 3_000_000


@dataclass(frozen=True, slots=True)
class SentFrame:
    """One frame the double wrote (or meant to): for tests that compare what was sent with what arrived.

    :param kind: ``"ok"``, ``"false_header"``, ``"split"``, ``"garbage_before"`` (all valid and expected to arrive),
        or ``"crc"`` / ``"dropped_byte"`` (damaged: a driver must skip them).
    """

    seq: int
    t_mono_ns: int
    counts: codec.RawCounts
    kind: str

    @property
    def valid(self) -> bool:
        return self.kind not in ("crc", "dropped_byte")


class FT300Double:
    """A simulated FT300 on a real pseudo-terminal (and the URCap sockets), started on ``with`` entry.

    :param source: the true wrench (sensor frame) — :class:`ConstantWrench`, :class:`CsvTrace` or the rig's World.
    :param seed: seeds noise, drift and fault draws.
    :param faults: fault injection; mutable at run time through :attr:`faults` or :meth:`set_faults`.
    :param noise: add the FT300's noise.
    :param bias: the static offset; ``None`` keeps the typical tens-of-newtons offset, ``Wrench()`` removes it.
    :param errors: the full error model (bias, noise, drift), overriding ``bias``.
    :param urcap: also serve the URCap text protocol on TCP.
    :param urcap_stream_port, urcap_command_port: 0 = ephemeral.
    :param firmware_version, serial: what the identity registers say.
    """

    def __init__(self, source: WrenchSource, *, seed: int = 0, faults: FT300Faults | None = None, noise: bool = True,
                 bias: Wrench | None = None, errors: SensorErrors | None = None, urcap: bool = True,
                 urcap_host: str = "127.0.0.1", urcap_stream_port: int = 0, urcap_command_port: int = 0,
                 firmware_version: tuple[int, int, int] = (3, 0, 4), serial: int = 42, year: int = 2019,
                 link_dir: str | Path | None = None) -> None:
        self.source = source
        self.faults = faults if faults is not None else FT300Faults()
        if errors is None:
            errors = SensorErrors() if bias is None else SensorErrors(bias=bias)
        self._t0_ns = monotonic_ns()
        self.model = SensorErrorModel(errors, seed=seed, noise=noise, t0_ns=self._t0_ns)
        self._fault_rng = np.random.default_rng([seed, 4])
        self._registers = encode_identity("FTS", firmware_version, "FTS", serial, year)
        self._registers.update({190: 0, 191: 0, 192: 1000, 410: 0})
        self._urcap_wanted = urcap
        self._urcap_args = (urcap_host, urcap_stream_port, urcap_command_port)
        self.urcap: object | None = None
        self._link_dir_arg = link_dir
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._link: Path | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self.pty_path: str | None = None
        self._wake_r, self._wake_w = os.pipe()
        self._commands: queue.Queue[Callable[[], None]] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._running = False
        # Sensor state, owned by the serial thread.
        self.streaming = False
        self._stream_start_ns = 0
        self._k = 0
        self._ff_run = 0
        self._inbuf = bytearray()
        self._pending: deque[tuple[int, bytes]] = deque()
        self._batch: bytearray | None = None  # frames of one backlog, written together (see _emit_due)
        self._seq = 0
        #: Every frame sent (bounded), for tests.
        self.sent: deque[SentFrame] = deque(maxlen=200_000)
        #: Counters of what the double did: requests answered, jams seen, bytes lost to a full pty buffer, …
        self.stats: dict[str, int] = {"requests": 0, "exceptions": 0, "jams": 0, "stream_starts": 0,
                                      "bytes_lost": 0, "unplugs": 0}
        self._state_lock = threading.Lock()

    # ------------------------------------------------------------------------------------------------ life cycle
    def __enter__(self) -> FT300Double:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def start(self) -> None:
        """Open the pty, publish the symlink, start the serial thread (and the URCap servers)."""
        if self._running:
            return
        if self._link_dir_arg is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="ft300-sim-")
            link_dir = Path(self._tmp.name)
        else:
            link_dir = Path(self._link_dir_arg)
        self._link = link_dir / "ttyFT300"
        if not self.faults.unplugged:
            self._open_pty()
        if self.faults.streaming_at_start:
            self._start_streaming()
        self._running = True
        self._thread = threading.Thread(target=self._serial_loop, name="ft300-double-serial", daemon=True)
        self._thread.start()
        if self._urcap_wanted:
            host, sport, cport = self._urcap_args
            server = UrcapServer(self.reading_at, self._registers, host=host, stream_port=sport, command_port=cport)
            server.start()
            self.urcap = server

    def close(self) -> None:
        """Stop every thread, close the pty and the sockets, remove the symlink."""
        if self.urcap is not None:
            self.urcap.close()  # type: ignore[attr-defined]
            self.urcap = None
        if self._running:
            self._running = False
            os.write(self._wake_w, b"x")
            if self._thread is not None:
                self._thread.join(timeout=5)
        self._close_pty()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._wake_r = self._wake_w = -1
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    # ---------------------------------------------------------------------------------------------- public state
    @property
    def port_path(self) -> str:
        """The stable device path to give pyserial (a symlink to the current pty slave)."""
        if self._link is None:
            raise RuntimeError("FT300Double not started")
        return str(self._link)

    @property
    def urcap_stream_port(self) -> int | None:
        return None if self.urcap is None else int(self.urcap.stream_port)  # type: ignore[attr-defined]

    @property
    def urcap_command_port(self) -> int | None:
        return None if self.urcap is None else int(self.urcap.command_port)  # type: ignore[attr-defined]

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def reading_at(self, t_mono_ns: int) -> Wrench:
        """What the sensor reads now: true wrench + bias + drift + noise."""
        return self.model.apply(self.source.wrench_at(t_mono_ns), t_mono_ns)

    def sent_frames(self, *, valid_only: bool = True) -> list[SentFrame]:
        """Frames sent so far (a snapshot), optionally only the undamaged ones."""
        frames = list(self.sent)
        return [f for f in frames if f.valid] if valid_only else frames

    def set_faults(self, **changes: Any) -> None:
        """Switch faults at run time, e.g. ``set_faults(stall=True)``; unknown names are refused.

        Applied by the serial thread between two frames, so when this returns no frame is half-way through being
        made under the old settings (tests compare :meth:`sent_frames` right after a stall).
        """
        for name in changes:
            if not hasattr(self.faults, name):
                raise ValueError(f"unknown FT300 fault {name!r}")
        dataclasses.replace(self.faults, **changes)  # validates the new combination before anything changes

        def apply() -> None:
            was_unplugged = self.faults.unplugged
            for name, value in changes.items():
                setattr(self.faults, name, value)
            if self.urcap is not None:  # a stalled sensor stalls the URCap's stream too
                self.urcap.stall = self.faults.stall  # type: ignore[attr-defined]
            if self.faults.unplugged and not was_unplugged:
                self._close_pty()
                self.stats["unplugs"] += 1
            elif was_unplugged and not self.faults.unplugged:
                self._open_pty()

        self._call_in_loop(apply)

    def unplug(self) -> None:
        """Pull the USB adapter: close the pty (the driver's reads fail) and remove the symlink."""
        self.set_faults(unplugged=True)

    def replug(self) -> None:
        """Plug it back: a fresh pty behind the same symlink."""
        self.set_faults(unplugged=False)

    # ---------------------------------------------------------------------------------------------------- the pty
    def _open_pty(self) -> None:
        if self._master is not None:
            return
        master, slave = pty.openpty()
        # Raw at once: a cooked line discipline would echo our own frames back to us and translate CR/LF.
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.pty_path = os.ttyname(slave)
        assert self._link is not None
        tmp_link = self._link.with_suffix(".new")
        with contextlib.suppress(FileNotFoundError):
            tmp_link.unlink()
        tmp_link.symlink_to(self.pty_path)
        tmp_link.replace(self._link)  # atomic: a reader never sees a half-made link
        self._inbuf.clear()
        self._pending.clear()

    def _close_pty(self) -> None:
        if self._link is not None:
            with contextlib.suppress(FileNotFoundError):
                self._link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    def _call_in_loop(self, fn: Callable[[], None]) -> None:
        # The serial thread owns the file descriptors: closing one under its select() would be a race.
        if not self._running or self._thread is None:
            fn()
            return
        done = threading.Event()

        def run() -> None:
            try:
                fn()
            finally:
                done.set()

        self._commands.put(run)
        os.write(self._wake_w, b"x")
        if not done.wait(timeout=5):
            raise RuntimeError("FT300 double's serial thread did not answer")

    # ----------------------------------------------------------------------------------------------- serial loop
    def _serial_loop(self) -> None:
        try:
            while self._running:
                self._run_commands()
                now = monotonic_ns()
                timeout = self._next_due_ns(now)
                fds = [self._wake_r] + ([self._master] if self._master is not None else [])
                readable, _, _ = select.select(fds, [], [], timeout)
                if self._wake_r in readable:
                    os.read(self._wake_r, 4096)
                if self._master is not None and self._master in readable:
                    self._read_input()
                self._emit_due(monotonic_ns())
        except Exception:  # a crashed double must say why, or tests only see a silent sensor
            log.exception("FT300 double: serial thread crashed")
            raise

    def _run_commands(self) -> None:
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            cmd()

    def _next_due_ns(self, now: int) -> float:
        due = []
        if self.streaming and not self.faults.stall:
            due.append(self._stream_start_ns + self._k * PERIOD_NS)
        if self._pending:
            due.append(self._pending[0][0])
        if not due:
            return 0.1
        return max(0.0, (min(due) - now) / 1e9)

    def _read_input(self) -> None:
        assert self._master is not None
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return
        except OSError as err:
            if err.errno == errno.EIO:  # no slave open at the moment: nothing to read
                return
            raise
        if self.streaming:
            self._watch_for_jam(data)
        else:
            self._inbuf += data
            self._serve_modbus()

    # ------------------------------------------------------------------------------------------------ stream mode
    def _start_streaming(self) -> None:
        self.streaming = True
        self._stream_start_ns = monotonic_ns()
        self._k = 1
        self._ff_run = 0
        self.stats["stream_starts"] += 1

    def _watch_for_jam(self, data: bytes) -> None:
        for b in data:
            self._ff_run = self._ff_run + 1 if b == codec.JAM_BYTE else 0
            if self._ff_run >= self.faults.jam_bytes_required:
                self.streaming = False
                self._ff_run = 0
                self._inbuf.clear()
                self.stats["jams"] += 1
                return

    def _emit_due(self, now: int) -> None:
        if self.streaming and not self.faults.stall:
            due = self._stream_start_ns + self._k * PERIOD_NS
            if now >= due:
                wait_for_the_arm = getattr(self.source, "wait_for_the_arm", None)  # the rig's world: see there
                if wait_for_the_arm is not None and wait_for_the_arm(due):
                    now = monotonic_ns()  # the frames that fell due meanwhile go out with this one
                late = (now - due) // PERIOD_NS
                if late >= _MAX_CATCH_UP:  # the thread was starved: skip ahead rather than burst
                    self._k += int(late)
                n = min(int(late) + 1, _MAX_CATCH_UP)
                # A backlog goes out in one write, as a host that was held reads the sensor's frames in one go.
                self._batch = bytearray()
                try:
                    for _ in range(n):
                        self._emit_frame(self._stream_start_ns + self._k * PERIOD_NS)
                        self._k += 1
                finally:
                    batch, self._batch = bytes(self._batch), None
                    if batch:
                        self._write(batch)
        elif self.streaming and self.faults.stall:
            # While stalled the deadlines keep moving, so the stream resumes on the sensor's own 10 ms grid.
            self._k = max(self._k, (now - self._stream_start_ns) // PERIOD_NS + 1)
        while self._pending and self._pending[0][0] <= now:
            self._write(self._pending.popleft()[1])

    def _emit_frame(self, t_ns: int) -> None:
        f = self.faults
        rng = self._fault_rng
        counts = codec.wrench_to_counts(self.reading_at(t_ns))
        kind = "ok"
        if f.false_header_rate and rng.random() < f.false_header_rate:
            counts, kind = FALSE_HEADER_COUNTS, "false_header"
        frame = bytearray(codec.encode_stream_counts(counts))
        prefix = b""
        if f.garbage_rate and rng.random() < f.garbage_rate:
            noise = rng.integers(0, 256, int(rng.integers(1, 24)), dtype=np.uint8).tobytes()
            prefix, kind = b"\x20\x4e" + noise[:5] + b"\x20" + noise[5:] + b"\x20\x4e", "garbage_before"
        if f.crc_error_rate and rng.random() < f.crc_error_rate:
            frame[14 + int(rng.integers(0, 2))] ^= int(rng.integers(1, 256))
            kind = "crc"
        elif f.drop_byte_rate and rng.random() < f.drop_byte_rate:
            del frame[int(rng.integers(0, codec.FRAME_LEN))]
            kind = "dropped_byte"
        data = prefix + bytes(frame)
        self._seq += 1
        self.sent.append(SentFrame(self._seq, t_ns, counts, kind))
        if f.split_rate and rng.random() < f.split_rate:
            cut = int(rng.integers(1, len(data)))
            self._queue_write(data[:cut], 0)
            self._queue_write(data[cut:], _SPLIT_GAP_NS)
            if kind == "ok":
                self.sent[-1] = SentFrame(self._seq, t_ns, counts, "split")
        else:
            self._queue_write(data, 0)

    def _queue_write(self, data: bytes, delay_ns: int) -> None:
        now = monotonic_ns()
        if not self._pending and delay_ns == 0:
            if self._batch is not None:
                self._batch += data
            else:
                self._write(data)
            return
        due = max(now + delay_ns, self._pending[-1][0] if self._pending else 0)
        self._pending.append((due, data))

    def _write(self, data: bytes) -> None:
        if self._master is None:
            self.stats["bytes_lost"] += len(data)  # unplugged: the bytes go nowhere
            return
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        except OSError as err:
            if err.errno != errno.EIO:
                raise
            written = 0
        # A full pty buffer (nobody reading) loses bytes, as a real line would.
        self.stats["bytes_lost"] += len(data) - written

    # ------------------------------------------------------------------------------------------------ Modbus mode
    def _serve_modbus(self) -> None:
        buf = self._inbuf
        while buf:
            if buf[0] != codec.SLAVE_ID:
                del buf[0]  # not for us, or line noise (e.g. the tail of a jam): resynchronise byte by byte
                continue
            length = codec.request_frame_length(buf)
            if length is None:
                return
            if length == 0 or length > 256:
                del buf[0]
                continue
            if len(buf) < length:
                return
            frame = bytes(buf[:length])
            try:
                request = codec.decode_request(frame)
            except DecodeError:
                del buf[0]
                continue
            del buf[:length]
            self._answer(request)
            if self.streaming:  # the stream started: the rest of the input is ignored
                buf.clear()
                return

    def _answer(self, request: codec.Request) -> None:
        self.stats["requests"] += 1
        if isinstance(request, codec.ReadRequest):
            regs = self._read_registers(request.address, request.count)
            if regs is None:
                self.stats["exceptions"] += 1
                self._write(codec.encode_exception_reply(codec.FC_READ_HOLDING, 2))
            else:
                self._write(codec.encode_read_reply(regs))
            return
        if request.address == codec.REG_STREAM and request.values == (codec.STREAM_START,):
            self._write(codec.encode_write_reply(request.address, 1))
            self._start_streaming()
            return
        self.stats["exceptions"] += 1
        code = 3 if request.address == codec.REG_STREAM else 2
        self._write(codec.encode_exception_reply(codec.FC_WRITE_MULTIPLE, code))

    def _read_registers(self, address: int, count: int) -> list[int] | None:
        regs = dict(self._registers)
        if address < codec.REG_FORCE + 6 and address + count > codec.REG_FORCE:
            counts = codec.wrench_to_counts(self.reading_at(monotonic_ns()))
            regs.update({codec.REG_FORCE + k: v for k, v in enumerate(codec.counts_to_registers(counts))})
        out = []
        for a in range(address, address + count):
            if a not in regs:
                return None
            out.append(regs[a])
        return out
