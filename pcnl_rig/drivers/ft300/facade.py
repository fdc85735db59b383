"""The FT300 facade: one object the experiment uses, whatever the link (serial line or URCap sockets).

It owns the public behaviour once for every backend: a reader thread that stamps each sample with host monotonic time
at receipt and hands it to subscribers and queues, software zeroing, stall detection, and reconnection after an
unplug without restarting the program.
"""

from __future__ import annotations

import logging
import queue as queue_mod
import threading
from collections.abc import Callable
from dataclasses import dataclass, fields
from types import TracebackType
from typing import TYPE_CHECKING

from pcnl_rig.drivers.ft300.backend import FT300Backend
from pcnl_rig.drivers.ft300.identity import FT300Identity
from pcnl_rig.errors import RigConnectionError, RigError, RigTimeoutError
from pcnl_rig.records import Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns

if TYPE_CHECKING:
    from pcnl_rig.config import FT300Config

log = logging.getLogger(__name__)

SampleCallback = Callable[[WrenchSample], None]


@dataclass(frozen=True, slots=True)
class StallEvent:
    """The stream stopped delivering (``stalled=True``) or came back (``stalled=False``).

    :param t_mono_ns: when the change was noticed (host monotonic ns).
    :param age_s: time since the last valid sample.
    :param reason: in words (``"no valid frame for 50 ms"``, ``"disconnected: …"``, ``"recovered"``).
    """

    stalled: bool
    t_mono_ns: int
    age_s: float
    reason: str


StallCallback = Callable[[StallEvent], None]


@dataclass(frozen=True, slots=True)
class FT300Counters:
    """A snapshot of what the driver saw since it was built."""

    frames: int = 0  # valid frames / records decoded by the link
    crc_failures: int = 0  # frame candidates with a bad CRC (corruption or a false 20 4E)
    resyncs: int = 0  # valid frames found after skipped bytes
    bytes_skipped: int = 0  # bytes that belonged to no valid frame
    malformed_records: int = 0  # URCap text records that were not six numbers
    samples: int = 0  # samples delivered
    stalls: int = 0  # times the stream stalled (no sample for stall_timeout_s, or a disconnect)
    disconnects: int = 0
    reconnects: int = 0
    jams: int = 0  # stream stops sent (0xFF until silence)
    jam_rounds: int = 0
    jam_bytes_discarded: int = 0
    modbus_retries: int = 0
    callback_errors: int = 0  # subscriber callbacks that raised (logged, the stream goes on)
    queue_drops: int = 0  # samples dropped because a consumer's queue was full


class FT300:
    """A Robotiq FT300, context manager (``with`` opens it; leaving stops the stream and closes the link).

    :param backend: the link (:class:`~pcnl_rig.drivers.ft300.serial_backend.SerialBackend` or
        :class:`~pcnl_rig.drivers.ft300.urcap_backend.UrcapBackend`).
    :param stall_timeout_s: no valid sample for this long is a stall.
    :param zero_samples: samples averaged by :meth:`zero` by default.
    :param reconnect: after the link drops, keep reopening it (every ``reconnect_interval_s``) and restart the stream.
    """

    def __init__(self, backend: FT300Backend, *, stall_timeout_s: float = 0.05, zero_samples: int = 100,
                 reconnect: bool = True, reconnect_interval_s: float = 0.1) -> None:
        if stall_timeout_s <= 0 or zero_samples < 1 or reconnect_interval_s <= 0:
            raise ValueError("stall_timeout_s and reconnect_interval_s must be > 0 and zero_samples ≥ 1")
        self.backend = backend
        self.stall_timeout_s = stall_timeout_s
        self.zero_samples = zero_samples
        self.reconnect = reconnect
        self.reconnect_interval_s = reconnect_interval_s
        self._identity: FT300Identity | None = None
        self._opened = False
        self._subscribers: list[SampleCallback] = []
        self._stall_listeners: list[StallCallback] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._offset = Wrench()
        self._latest: WrenchSample | None = None
        self._last_sample_ns = 0
        self._stalled = False
        self._stream_wanted = False  # start_stream() was called and stop_stream() not yet
        self._counts = {f.name: 0 for f in fields(FT300Counters)}
        #: The error that ended the stream (reconnect disabled), else None.
        self.error: RigError | None = None

    # ------------------------------------------------------------------------------------------------- building
    @classmethod
    def from_config(cls, cfg: FT300Config) -> FT300:
        """The sensor described by a rig file's ``[ft300]`` section (serial or URCap by ``cfg.transport``)."""
        backend: FT300Backend
        if cfg.transport == "urcap":
            from pcnl_rig.drivers.ft300.urcap_backend import UrcapBackend

            backend = UrcapBackend(cfg.urcap_host, stream_port=cfg.urcap_stream_port,
                                   command_port=cfg.urcap_command_port)
        else:
            from pcnl_rig.drivers.ft300.serial_backend import SerialBackend

            backend = SerialBackend(cfg.port, baudrate=cfg.baudrate, slave_id=cfg.slave_id)
        return cls(backend, stall_timeout_s=cfg.stall_timeout_s, zero_samples=cfg.zero_samples)

    @classmethod
    def serial(cls, port: str, *, baudrate: int = 19200, stall_timeout_s: float = 0.05,
               reconnect: bool = True) -> FT300:
        """An FT300 on a serial port path, pyserial URL, or ``"auto"``."""
        from pcnl_rig.drivers.ft300.serial_backend import SerialBackend

        return cls(SerialBackend(port, baudrate=baudrate), stall_timeout_s=stall_timeout_s, reconnect=reconnect)

    @classmethod
    def urcap(cls, host: str, *, stream_port: int = 63351, command_port: int = 63350,
              stall_timeout_s: float = 0.05, reconnect: bool = True) -> FT300:
        """An FT300 on a UR wrist, through Robotiq's URCap."""
        from pcnl_rig.drivers.ft300.urcap_backend import UrcapBackend

        return cls(UrcapBackend(host, stream_port=stream_port, command_port=command_port),
                   stall_timeout_s=stall_timeout_s, reconnect=reconnect)

    # ------------------------------------------------------------------------------------------------ life cycle
    def __enter__(self) -> FT300:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def open(self) -> None:
        """Open the link, bring the sensor to command mode (a stream left running is jammed) and read its identity.

        :raises RigConnectionError: the sensor is not there (the message names the address and what to check).
        """
        if self._opened:
            return
        try:
            self.backend.connect()
            self._identity = self.backend.read_identity()
        except BaseException:
            self.backend.disconnect()
            raise
        self._opened = True
        log.info("FT300 %s (firmware %s, %d) on %s", self._identity.serial_number, self._identity.firmware,
                 self._identity.year, self.backend.address)

    def close(self) -> None:
        """Stop the stream (best effort: the link may be gone) and close the link.  Idempotent."""
        try:
            if self.streaming or self._stream_wanted:
                self.stop_stream()
        except RigError as err:
            log.warning("FT300: could not stop the stream cleanly on %s: %s", self.backend.address, err)
        finally:
            self._join_reader()
            self.backend.disconnect()
            self._opened = False

    @property
    def identity(self) -> FT300Identity:
        """Firmware, serial number and year, read by :meth:`open`."""
        if self._identity is None:
            raise RigError("FT300: open() the sensor before asking for its identity")
        return self._identity

    # ---------------------------------------------------------------------------------------------------- stream
    @property
    def streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start_stream(self) -> None:
        """Start the 100 Hz stream and the reader thread that delivers samples."""
        if not self._opened:
            self.open()
        if self.streaming:
            return
        self.backend.start_stream()
        self._stop.clear()
        self.error = None
        self._last_sample_ns = monotonic_ns()
        self._stalled = False
        self._stream_wanted = True
        self._thread = threading.Thread(target=self._reader, name="ft300-reader", daemon=True)
        self._thread.start()

    def stop_stream(self) -> None:
        """Stop the reader thread, then the sensor's stream (jam until silent); Modbus works again afterwards."""
        self._stream_wanted = False
        self._join_reader()
        self.backend.stop_stream()

    def _join_reader(self) -> None:
        self._stop.set()
        t, self._thread = self._thread, None
        if t is not None and t is not threading.current_thread():
            t.join(timeout=10)

    def subscribe(self, callback: SampleCallback) -> Callable[[], None]:
        """Call ``callback(sample)`` from the reader thread for every sample (keep it quick); returns an unsubscribe.

        A callback that raises is logged and counted (``callback_errors``); the stream goes on.
        """
        with self._lock:
            self._subscribers = [*self._subscribers, callback]

        def unsubscribe() -> None:
            with self._lock:
                self._subscribers = [c for c in self._subscribers if c is not callback]

        return unsubscribe

    def queue(self, maxsize: int = 100_000) -> queue_mod.Queue[WrenchSample]:
        """A new queue that receives every sample from now on (a full queue drops and counts ``queue_drops``)."""
        q: queue_mod.Queue[WrenchSample] = queue_mod.Queue(maxsize)

        def put(sample: WrenchSample) -> None:
            try:
                q.put_nowait(sample)
            except queue_mod.Full:
                self._count("queue_drops")

        self.subscribe(put)
        return q

    def on_stall(self, callback: StallCallback) -> None:
        """Call ``callback(event)`` (reader thread) when the stream stalls and when it recovers."""
        with self._lock:
            self._stall_listeners = [*self._stall_listeners, callback]

    @property
    def stalled(self) -> bool:
        """True while the stream should run but no valid sample arrived for ``stall_timeout_s``, the link is down,
        or the reader ended (see :attr:`error`)."""
        if not self._stream_wanted:
            return False
        return self._stalled or not self.streaming or self.last_sample_age_s > self.stall_timeout_s

    @property
    def last_sample_age_s(self) -> float:
        """Seconds since the last valid sample (since the stream start if none came yet)."""
        return (monotonic_ns() - self._last_sample_ns) / 1e9

    @property
    def latest(self) -> WrenchSample | None:
        """The most recent raw sample."""
        return self._latest

    # --------------------------------------------------------------------------------------------------- zeroing
    @property
    def offset(self) -> Wrench:
        """The software zero offset (raw wrench at rest), subtracted by :meth:`zeroed`."""
        return self._offset

    def zeroed(self, wrench: Wrench | WrenchSample) -> Wrench:
        """A raw wrench (or sample) minus the zero offset."""
        raw = wrench.wrench if isinstance(wrench, WrenchSample) else wrench
        return raw - self._offset

    def zero(self, n_samples: int | None = None, timeout_s: float | None = None) -> Wrench:
        """Software zeroing: average the next ``n_samples`` raw samples and keep that as the offset.

        Raw samples keep flowing unchanged; use :meth:`zeroed` for the zeroed wrench.  The stream must be running.

        :raises RigTimeoutError: fewer samples arrived than asked for within the timeout (a stalled stream).
        """
        n = n_samples if n_samples is not None else self.zero_samples
        if n < 1:
            raise ValueError("n_samples must be ≥ 1")
        if not self.streaming:
            raise RigError("FT300: start_stream() before zero()")
        got: list[Wrench] = []
        done = threading.Event()

        def collect(sample: WrenchSample) -> None:
            if len(got) < n:
                got.append(sample.wrench)
                if len(got) == n:
                    done.set()

        unsubscribe = self.subscribe(collect)
        wait = timeout_s if timeout_s is not None else 3 * n * 0.01 + 2.0
        try:
            ok = done.wait(wait)
        finally:
            unsubscribe()
        if not ok:
            raise RigTimeoutError(f"FT300 zeroing got {len(got)} of {n} samples in {wait:.1f} s from "
                                  f"{self.backend.address}: the stream is stalled")
        sums = [sum(w.as_tuple()[k] for w in got) / n for k in range(6)]
        self._offset = Wrench(*sums)
        log.info("FT300 zero offset over %d samples: %s", n, self._offset)
        return self._offset

    # ------------------------------------------------------------------------------------------------- counters
    @property
    def counters(self) -> FT300Counters:
        """Link counters (frames, CRC failures, resyncs, bytes skipped, jams…) plus delivery counters."""
        values = dict(self._counts)
        for key, value in self.backend.counters().items():
            if key in values:
                values[key] = value
        return FT300Counters(**values)

    def _count(self, key: str, n: int = 1) -> None:
        self._counts[key] += n

    # ----------------------------------------------------------------------------------------------- the thread
    def _reader(self) -> None:
        try:
            self._read_loop()
        except Exception as err:  # a bug must not leave consumers believing the stream is fine
            self.error = RigError(f"FT300 reader thread crashed: {err!r}")
            log.exception("FT300 reader thread crashed")
            self._set_stalled(True, monotonic_ns(), str(self.error))

    def _read_loop(self) -> None:
        poll_s = min(0.01, self.stall_timeout_s / 2)
        stall_ns = int(self.stall_timeout_s * 1e9)
        while not self._stop.is_set():
            try:
                wrenches = self.backend.read_wrenches(poll_s)
            except RigError as err:
                if not self._handle_link_loss(err):
                    return
                continue
            now = monotonic_ns()
            if wrenches:
                if self._stalled:
                    self._set_stalled(False, now, "recovered")
                for w in wrenches:
                    self._deliver(WrenchSample(now, w))
                self._last_sample_ns = now
            elif not self._stalled and now - self._last_sample_ns > stall_ns:
                self._set_stalled(True, now, f"no valid frame for {self.stall_timeout_s * 1000:.0f} ms")

    def _deliver(self, sample: WrenchSample) -> None:
        self._latest = sample
        self._counts["samples"] += 1
        for cb in self._subscribers:
            try:
                cb(sample)
            except Exception:  # one faulty consumer must not starve the others or the safety monitor
                self._counts["callback_errors"] += 1
                log.exception("FT300: a sample callback raised")

    def _set_stalled(self, stalled: bool, now: int, reason: str) -> None:
        self._stalled = stalled
        age = (now - self._last_sample_ns) / 1e9
        if stalled:
            self._counts["stalls"] += 1
            log.warning("FT300 on %s stalled: %s", self.backend.address, reason)
        else:
            log.info("FT300 on %s: stream recovered after %.3f s", self.backend.address, age)
        event = StallEvent(stalled, now, age, reason)
        for cb in self._stall_listeners:
            try:
                cb(event)
            except Exception:
                self._counts["callback_errors"] += 1
                log.exception("FT300: a stall callback raised")

    def _handle_link_loss(self, err: RigError) -> bool:
        """The link failed: report, then reopen until it works (True) or we are stopped / may not (False)."""
        self._counts["disconnects"] += 1
        # Reported even when the stream had already stalled: "the link is gone" is news to the consumer.
        self._set_stalled(True, monotonic_ns(), f"disconnected: {err}")
        if not self.reconnect or not isinstance(err, RigConnectionError):
            self.error = err
            log.error("FT300 stream ended: %s", err)
            return False
        attempts = 0
        while not self._stop.wait(self.reconnect_interval_s):
            attempts += 1
            try:
                self.backend.disconnect()
                self.backend.connect()
                identity = self.backend.read_identity()
                self.backend.start_stream()
            except RigError as again:
                if attempts == 1 or attempts % 50 == 0:
                    log.warning("FT300: reconnecting to %s (attempt %d): %s", self.backend.address, attempts, again)
                continue
            self._counts["reconnects"] += 1
            log.warning("FT300 reconnected on %s after %d attempt(s)", self.backend.address, attempts)
            if identity != self._identity:
                # Another sensor behind the same path: its bias differs, so the zero offset no longer applies.
                log.error("FT300 on %s is now %s (was %s): zero it again before trusting zeroed forces",
                          self.backend.address, identity, self._identity)
                self._identity = identity
            return True
        return False
