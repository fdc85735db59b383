"""The FT300 facade: one object the experiment uses, whatever the link (serial line or URCap sockets).

It owns the public behaviour once for every backend: a reader thread that stamps each sample with host monotonic time
(a burst read at once is spread back at the sensor's 100 Hz, see :func:`.timing.burst_stamps`; one held on its way
follows on from the frame before it, see :func:`.timing.follow_on_stamps`) and hands it to
subscribers and queues, software zeroing, stall detection, bounded reconnection after an unplug, and a bounded
close.  The link is used by one thread at a time: the reader while it runs, the caller only once it has ended.
"""

from __future__ import annotations

import logging
import queue as queue_mod
import threading
import time
from collections.abc import Callable
from dataclasses import fields
from types import TracebackType
from typing import TYPE_CHECKING

from pcnl_rig.drivers.ft300.backend import FT300Backend
from pcnl_rig.drivers.ft300.events import FT300Counters, LinkState, SensorChangedEvent, StallEvent
from pcnl_rig.drivers.ft300.identity import FT300Identity
from pcnl_rig.drivers.ft300.serial_backend import SerialBackend
from pcnl_rig.drivers.ft300.timing import (
    DEFAULT_STALL_S,
    MAX_FOLLOW_ON_SPAN_NS,
    Backoff,
    burst_stamps,
    follow_on_stamps,
)
from pcnl_rig.drivers.ft300.urcap_backend import UrcapBackend
from pcnl_rig.errors import RigConnectionError, RigError, RigTimeoutError
from pcnl_rig.records import Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns

if TYPE_CHECKING:
    from pcnl_rig.config import FT300Config

__all__ = ["FT300", "FT300Counters", "LinkState", "SensorChangedEvent", "StallEvent"]

log = logging.getLogger(__name__)

SampleCallback = Callable[[WrenchSample], None]
StallCallback = Callable[[StallEvent], None]
SensorChangeCallback = Callable[[SensorChangedEvent], None]


class FT300:
    """A Robotiq FT300, context manager (``with`` opens it; leaving stops the stream and closes the link).

    :param backend: the link (:class:`~pcnl_rig.drivers.ft300.serial_backend.SerialBackend` or
        :class:`~pcnl_rig.drivers.ft300.urcap_backend.UrcapBackend`).
    :param stall_timeout_s: no valid sample for this long (reader awake) is a stall; the rig file's
        ``[limits] force_stale_s`` (one limit per stream).  Default and its reasons: :data:`.timing.DEFAULT_STALL_S`.
    :param zero_samples: samples averaged by :meth:`zero` by default.
    :param reconnect: after the link drops, reopen it and restart the stream, waiting ``reconnect_interval_s`` first
        and doubling the wait up to ``reconnect_max_interval_s``; give up after ``reconnect_timeout_s`` (state
        :attr:`LinkState.FAILED`, the last error in :attr:`error`).
    :param close_timeout_s: the most :meth:`close` and :meth:`stop_stream` take on a live sensor.
    """

    def __init__(self, backend: FT300Backend, *, stall_timeout_s: float = DEFAULT_STALL_S, zero_samples: int = 100,
                 reconnect: bool = True, reconnect_interval_s: float = 0.1, reconnect_max_interval_s: float = 2.0,
                 reconnect_timeout_s: float = 60.0, close_timeout_s: float = 1.0) -> None:
        if min(stall_timeout_s, reconnect_interval_s, reconnect_timeout_s, close_timeout_s) <= 0 or zero_samples < 1:
            raise ValueError("FT300: timeouts and intervals must be > 0 and zero_samples ≥ 1")
        self.backend = backend
        self.stall_timeout_s = stall_timeout_s
        self.zero_samples = zero_samples
        self.reconnect = reconnect
        self.reconnect_interval_s = reconnect_interval_s
        self.reconnect_max_interval_s = reconnect_max_interval_s
        self.reconnect_timeout_s = reconnect_timeout_s
        self.close_timeout_s = close_timeout_s
        self._identity: FT300Identity | None = None
        self._state = LinkState.CLOSED
        self._subscribers: list[SampleCallback] = []
        self._stall_listeners: list[StallCallback] = []
        self._change_listeners: list[SensorChangeCallback] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        # Who closes the link when close() could not wait for the reader: decided under this lock.
        self._handover = threading.Lock()
        self._reader_running = False
        self._reader_closes_link = False
        self._offset = Wrench()
        self._offset_invalid: str | None = None  # why zeroed() refuses, after a sensor change
        self._latest: WrenchSample | None = None
        self._last_sample_ns = 0  # arrival of the last valid data (stall detection)
        self._last_stamp_ns = 0  # stamp of the last sample delivered (stamps are monotonic)
        # The last stamp taken from an arrival; 0 when the stream (re)started or stalled, so that nothing follows on.
        self._anchored_ns = 0
        self._skipped_at_last_read = 0
        self._stalled = False
        self._stream_wanted = False  # start_stream() was called and stop_stream() not yet
        self._counts = {f.name: 0 for f in fields(FT300Counters)}
        #: Attempts in the current (or last) outage.
        self.reconnect_attempts = 0
        #: The error that ended the stream (reconnection disabled or given up), else None.
        self.error: RigError | None = None

    # ------------------------------------------------------------------------------------------------- building
    @classmethod
    def from_config(cls, cfg: FT300Config) -> FT300:
        """The sensor described by a rig file's ``[ft300]`` section (serial or URCap by ``cfg.transport``)."""
        backend: FT300Backend
        if cfg.transport == "urcap":
            backend = UrcapBackend(cfg.urcap_host, stream_port=cfg.urcap_stream_port,
                                   command_port=cfg.urcap_command_port)
        else:
            backend = SerialBackend(cfg.port, baudrate=cfg.baudrate, slave_id=cfg.slave_id)
        return cls(backend, stall_timeout_s=cfg.stall_timeout_s, zero_samples=cfg.zero_samples)

    @classmethod
    def serial(cls, port: str, *, baudrate: int = 19200, stall_timeout_s: float = DEFAULT_STALL_S,
               reconnect: bool = True, reconnect_timeout_s: float = 60.0) -> FT300:
        """An FT300 on a serial port path, pyserial URL, or ``"auto"``."""
        return cls(SerialBackend(port, baudrate=baudrate), stall_timeout_s=stall_timeout_s, reconnect=reconnect,
                   reconnect_timeout_s=reconnect_timeout_s)

    @classmethod
    def urcap(cls, host: str, *, stream_port: int = 63351, command_port: int = 63350,
              stall_timeout_s: float = DEFAULT_STALL_S, reconnect: bool = True) -> FT300:
        """An FT300 on a UR wrist, through Robotiq's URCap."""
        return cls(UrcapBackend(host, stream_port=stream_port, command_port=command_port),
                   stall_timeout_s=stall_timeout_s, reconnect=reconnect)

    # ------------------------------------------------------------------------------------------------ life cycle
    def __enter__(self) -> FT300:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            self.close()
        except RigError as err:
            if exc is None:
                raise
            # Leaving on another error: that one is the news; this one goes with it instead of replacing it.
            log.error("FT300: closing after an error failed too: %s", err)
            exc.add_note(f"while closing the FT300 on {self.backend.address}: {err}")

    @property
    def state(self) -> LinkState:
        """Where the link stands (closed, open, streaming, reconnecting, failed)."""
        return self._state

    def open(self) -> None:
        """Open the link, bring the sensor to command mode (a stream left running is jammed) and read its identity.

        :raises RigConnectionError: the sensor is not there (the message names the address and what to check).
        """
        if self._state is not LinkState.CLOSED:
            return
        try:
            self.backend.connect()
            identity = self.backend.read_identity()
        except BaseException:
            self.backend.disconnect()
            raise
        self._adopt_identity(identity)
        self._state = LinkState.OPEN
        log.info("FT300 %s (firmware %s, %d) on %s", identity.serial_number, identity.firmware, identity.year,
                 self.backend.address)

    def close(self) -> None:
        """Stop the stream, confirm it stopped, and close the link; at most ``close_timeout_s`` on a live sensor.

        Idempotent.  While the link is down (:attr:`state` RECONNECTING, or FAILED with :attr:`error` set) the loss
        was already reported: the stop is not attempted and nothing is raised again (the next :meth:`open` jams the
        sensor).

        :raises RigError: the stream could not be confirmed stopped (the link is closed all the same), or the reader
            thread would not end (a subscriber callback that blocks); the link is then closed by that thread when it
            ends, never used by two threads at once.
        """
        deadline = time.monotonic() + self.close_timeout_s
        try:
            if self._stream_wanted or self.streaming:
                if self._state in (LinkState.RECONNECTING, LinkState.FAILED):
                    self._stream_wanted = False
                    self._join_reader(deadline)
                elif self._stop_stream(deadline):
                    raise RigTimeoutError(
                        f"FT300 on {self.backend.address}: the reader thread did not end within "
                        f"{self.close_timeout_s:g} s (a sample callback that blocks?); the stream may still run, and "
                        "the link is closed when that thread ends")
        finally:
            with self._handover:
                if self._reader_running:  # it still holds the link: it closes it on its way out
                    self._reader_closes_link = True
                else:
                    self.backend.disconnect()
            self._state = LinkState.CLOSED

    @property
    def identity(self) -> FT300Identity:
        """Firmware, serial number and year, read by :meth:`open` (and again on every reconnection)."""
        if self._identity is None:
            raise RigError("FT300: open() the sensor before asking for its identity")
        return self._identity

    # ---------------------------------------------------------------------------------------------------- stream
    @property
    def streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start_stream(self) -> None:
        """Start the 100 Hz stream and the reader thread that delivers samples."""
        if self._state is LinkState.FAILED:  # the old link is gone: start over
            self.close()
        if self._state is LinkState.CLOSED:
            self.open()
        if self.streaming:
            return
        self.backend.start_stream()
        self._stop.clear()
        self.error = None
        now = monotonic_ns()
        self._last_sample_ns = now
        self._last_stamp_ns = max(self._last_stamp_ns, now)  # no frame predates the stream's start
        self._anchored_ns = 0
        self._stalled = False
        self._stream_wanted = True
        self._state = LinkState.STREAMING
        self._reader_running = True
        self._thread = threading.Thread(target=self._reader, name="ft300-reader", daemon=True)
        self._thread.start()

    def stop_stream(self) -> None:
        """Stop the reader thread, then the sensor's stream, confirmed (Modbus answers again); ≤ ``close_timeout_s``.

        :raises RigError: not confirmed within the time (see :meth:`close`).
        """
        if self._stop_stream(time.monotonic() + self.close_timeout_s):
            raise RigTimeoutError(f"FT300 on {self.backend.address}: the reader thread did not end within "
                                  f"{self.close_timeout_s:g} s (a sample callback that blocks?); the stream is left "
                                  "running and the reader keeps the link")

    def _stop_stream(self, deadline: float) -> bool:
        """Join the reader, then stop the sensor's stream.  True when the reader would not end (link handed over)."""
        self._stream_wanted = False
        # The reader ends within one poll (10 ms) plus its callbacks; the stop itself needs the rest of the budget.
        if not self._join_reader(deadline - 0.6 * self.close_timeout_s):
            return True
        if self._state is not LinkState.FAILED:
            self._state = LinkState.OPEN
        self.backend.stop_stream(max(0.05, deadline - time.monotonic()))
        return False

    def _join_reader(self, deadline: float) -> bool:
        """Stop the reader thread and wait for it; False if it is still alive at ``deadline`` (it keeps the link)."""
        self._stop.set()
        t = self._thread
        if t is None or t is threading.current_thread():
            self._thread = None
            return True
        t.join(timeout=max(0.05, deadline - time.monotonic()))
        if t.is_alive():
            log.error("FT300 on %s: the reader thread did not end; it closes the link when it does",
                      self.backend.address)
            return False
        self._thread = None
        return True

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
        """Call ``callback(event)`` (reader thread) when the stream stalls, recovers, or ends for good."""
        with self._lock:
            self._stall_listeners = [*self._stall_listeners, callback]

    def on_sensor_change(self, callback: SensorChangeCallback) -> None:
        """Call ``callback(event)`` (reader thread) when a reconnection finds another sensor (zero offset dropped)."""
        with self._lock:
            self._change_listeners = [*self._change_listeners, callback]

    @property
    def stalled(self) -> bool:
        """True while the stream should run but the reader saw no valid sample for ``stall_timeout_s``, the link is
        down, or the reader ended (see :attr:`error`).  Judged by the reader, so a busy host that delays the reader
        does not make a healthy stream look stalled."""
        if not self._stream_wanted:
            return False
        return self._stalled or not self.streaming

    @property
    def last_sample_age_s(self) -> float:
        """Seconds since the last valid data arrived (since the stream start if none came yet)."""
        return (monotonic_ns() - self._last_sample_ns) / 1e9

    @property
    def latest(self) -> WrenchSample | None:
        """The most recent raw sample."""
        return self._latest

    # --------------------------------------------------------------------------------------------------- zeroing
    @property
    def offset(self) -> Wrench:
        """The software zero offset (raw wrench at rest), subtracted by :meth:`zeroed`.

        :raises RigError: the sensor changed since the offset was taken; :meth:`zero` again.
        """
        if self._offset_invalid is not None:
            raise RigError(self._offset_invalid)
        return self._offset

    def zeroed(self, wrench: Wrench | WrenchSample) -> Wrench:
        """A raw wrench (or sample) minus the zero offset.

        :raises RigError: the sensor changed since the offset was taken (its bias differs); :meth:`zero` again.
        """
        raw = wrench.wrench if isinstance(wrench, WrenchSample) else wrench
        return raw - self.offset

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
        serial_number = self.identity.serial_number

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
        if self.identity.serial_number != serial_number:
            raise RigError(f"FT300 on {self.backend.address}: the sensor changed while zeroing; zero again")
        sums = [sum(w.as_tuple()[k] for w in got) / n for k in range(6)]
        self._offset = Wrench(*sums)
        self._offset_invalid = None
        log.info("FT300 zero offset over %d samples: %s", n, self._offset)
        return self._offset

    def _adopt_identity(self, identity: FT300Identity) -> None:
        """Take the identity just read; another serial number than before drops the zero offset, then says so."""
        previous = self._identity
        self._identity = identity
        if previous is None or previous.serial_number == identity.serial_number:
            return
        # Another sensor behind the same address: its bias differs, so the old offset would give wrong forces.
        self._offset_invalid = (f"FT300 on {self.backend.address} is now {identity.serial_number} (was "
                                f"{previous.serial_number}): its zero offset no longer applies; call zero() again")
        self._count("sensor_changes")
        log.error("%s", self._offset_invalid)
        event = SensorChangedEvent(previous, identity, monotonic_ns())
        for cb in self._change_listeners:  # after the offset is dropped: a listener sees the refusal in place
            try:
                cb(event)
            except Exception:
                self._count("callback_errors")
                log.exception("FT300: a sensor-change callback raised")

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
            log.exception("FT300 reader thread crashed")
            self._fail(RigError(f"FT300 reader thread crashed: {err!r}"))
        finally:
            with self._handover:
                self._reader_running = False
                if self._reader_closes_link:  # close() gave up waiting and left the link to this thread
                    self._reader_closes_link = False
                    self.backend.disconnect()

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
                gap_s = (now - self._last_sample_ns) / 1e9
                self._deliver_burst(now, wrenches)
                self._last_sample_ns = now
                if self._stalled:  # after the samples are delivered: "recovered" means they are there
                    self._set_stalled(False, now, "recovered", gap_s)
            elif not self._stalled and now - self._last_sample_ns > stall_ns:
                self._set_stalled(True, now, f"no valid frame for {self.stall_timeout_s * 1000:.0f} ms")

    def _deliver_burst(self, arrival_ns: int, wrenches: list[Wrench]) -> None:
        skipped = self.backend.counters().get("bytes_skipped", 0)  # damaged bytes: frames may be lost in between
        stamps = None
        if skipped == self._skipped_at_last_read and arrival_ns - self._anchored_ns < MAX_FOLLOW_ON_SPAN_NS:
            stamps = follow_on_stamps(arrival_ns, self._last_stamp_ns, len(wrenches))
        if stamps is None:
            stamps = burst_stamps(arrival_ns, self._last_stamp_ns, len(wrenches))
            self._anchored_ns = stamps[-1]
        self._last_stamp_ns = stamps[-1]
        self._skipped_at_last_read = skipped
        for t, w in zip(stamps, wrenches, strict=True):
            self._deliver(WrenchSample(t, w))

    def _deliver(self, sample: WrenchSample) -> None:
        self._latest = sample
        self._counts["samples"] += 1
        for cb in self._subscribers:
            try:
                cb(sample)
            except Exception:  # one faulty consumer must not starve the others or the safety monitor
                self._counts["callback_errors"] += 1
                log.exception("FT300: a sample callback raised")

    def _set_stalled(self, stalled: bool, now: int, reason: str, age_s: float | None = None) -> None:
        self._stalled = stalled
        age = (now - self._last_sample_ns) / 1e9 if age_s is None else age_s
        if stalled:
            self._anchored_ns = 0  # frames after a stall start the stamps again from their arrival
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

    def _fail(self, err: RigError) -> None:
        """The stream ended for good: state and error first, then the event that announces them."""
        self.error = err
        self._state = LinkState.FAILED
        log.error("FT300 stream ended: %s", err)
        self._set_stalled(True, monotonic_ns(), f"failed: {err}")

    def _handle_link_loss(self, err: RigError) -> bool:
        """The link failed: report, then reopen with backoff until it works (True), we are stopped or it is given
        up (False, :attr:`error` set)."""
        self._counts["disconnects"] += 1
        may_retry = self.reconnect and isinstance(err, RigConnectionError)
        self._state = LinkState.RECONNECTING if may_retry else LinkState.FAILED
        # Reported even when the stream had already stalled: "the link is gone" is news to the consumer.
        self._set_stalled(True, monotonic_ns(), f"disconnected: {err}")
        if not may_retry:
            self._fail(err)
            return False
        backoff = Backoff(self.reconnect_interval_s, self.reconnect_max_interval_s)
        give_up = time.monotonic() + self.reconnect_timeout_s
        self.reconnect_attempts = 0
        last: RigError = err
        self.backend.cancel = self._stop  # a close() during a long jam round ends the round
        try:
            while time.monotonic() < give_up and not self._stop.wait(backoff.next_delay()):
                self.reconnect_attempts += 1
                self._counts["reconnect_attempts"] += 1
                try:
                    identity = self._reopen()
                except RigError as again:
                    last = again
                    if self.reconnect_attempts == 1 or self.reconnect_attempts % 10 == 0:
                        log.warning("FT300: reconnecting to %s (attempt %d): %s", self.backend.address,
                                    self.reconnect_attempts, again)
                    continue
                self._adopt_identity(identity)
                self._last_sample_ns = monotonic_ns()
                self._last_stamp_ns = max(self._last_stamp_ns, self._last_sample_ns)
                self._anchored_ns = 0
                self._state = LinkState.STREAMING
                self._counts["reconnects"] += 1
                log.warning("FT300 reconnected on %s after %d attempt(s)", self.backend.address,
                            self.reconnect_attempts)
                return True
        finally:
            self.backend.cancel = None
        if self._stop.is_set():
            return False
        self._fail(RigConnectionError(
            f"FT300 on {self.backend.address}: gave up reconnecting after {self.reconnect_attempts} attempts in "
            f"{self.reconnect_timeout_s:g} s; last error: {last}"))
        return False

    def _reopen(self) -> FT300Identity:
        self.backend.disconnect()
        self.backend.connect()
        identity = self.backend.read_identity()
        self.backend.start_stream()
        return identity
