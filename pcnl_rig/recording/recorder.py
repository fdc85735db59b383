"""The recorder: every run one MCAP file, written by one thread behind a bounded queue.

Producers (drivers' reader threads, the runner, logging) call the typed helpers from any thread; a helper only puts a
tuple on a deque and returns, so nobody ever waits for the disk.  The writer thread encodes, writes, flushes at least
once per ``flush_interval_s`` (0.1 s: a SIGKILL loses at most about that much, see docs/recording.md) and fsyncs at
phase boundaries, at ``run_stop`` and on close.  A failed write is reported as soon as the writer sees it (at the
latest at the next flush), in this order: the error is kept (:meth:`Recorder.check` raises), the failure listeners
run, then :attr:`Recorder.failed` is set, so a listener or a waiter on ``failed`` always finds the error in place.
When the queue is full a data sample is dropped *and counted*; the writer then records a ``/log`` warning saying how
many, and ``run_stop`` and :attr:`Recorder.stats` report them.  Events, logs and run records are never dropped
(they are rare, and they explain the run).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import platform
import socket
import sys
import threading
import uuid
import weakref
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Protocol

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.well_known import SchemaEncoding

from pcnl_rig import __version__
from pcnl_rig.errors import RecordingError, RigError
from pcnl_rig.recording import encode, foxglove_types
from pcnl_rig.recording import topics as t
from pcnl_rig.recording.filelock import hold_write_lock
from pcnl_rig.recording.metadata import encode_metadata
from pcnl_rig.recording.schemas import schema_bytes
from pcnl_rig.recording.write_failure import os_reason
from pcnl_rig.records import RobotState, Wrench, WrenchSample
from pcnl_rig.timebase import HostClock, monotonic_ns, wall_ns

log = logging.getLogger(__name__)

RunStatus = Literal["success", "abort", "fail", "no_contact"]
RUN_STATUSES: tuple[str, ...] = ("success", "abort", "fail", "no_contact")
#: A trial that met no gel where the protocol and the model say it is (see experiment/contact_check.py).
NO_CONTACT: RunStatus = "no_contact"

_DATA_TOPICS = {"robot": (t.UR_STATE, t.UR_TCP_POSE), "wrench": (t.FT300_WRENCH_RAW, t.FT300_WRENCH),
                "needle": (t.NEEDLE,), "prediction": (t.MODEL_PREDICTION,)}
#: How long close() waits for the writer to drain its queue before calling the recording failed.
_CLOSE_TIMEOUT_S = 120.0
#: The writer polls the queue this often when idle (producers never signal, to stay cheap).
_IDLE_POLL_S = 0.01
_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}
#: Default flush cadence: the data a SIGKILL can lose is what arrived since the last flush (docs/recording.md).
FLUSH_INTERVAL_S = 0.1

FailureListener = Callable[["RecordingError"], None]


#: Recorders not yet closed, so a process that exits without closing one still finishes its file.
_OPEN_RECORDERS: weakref.WeakSet[Recorder] = weakref.WeakSet()


class LiveView(Protocol):
    """What the recorder feeds a live view with: :class:`~pcnl_rig.recording.rerun_sink.RerunSink` draws from the
    typed samples, :class:`~pcnl_rig.recording.foxglove_live.FoxgloveLive` mirrors every message as written
    (``add_message``); each leaves the other half empty.

    Called on the writer thread only; an exception disables the view, never the recording.
    """

    def start(self, *, run_id: str, mono_anchor_ns: int) -> None: ...
    def add_message(self, topic: str, log_time_ns: int, payload: bytes) -> None: ...
    def add_robot_state(self, state: RobotState) -> None: ...
    def add_wrench(self, t_mono_ns: int, wrench: Wrench) -> None: ...
    def add_needle(self, t_mono_ns: int, depth_mm: float, velocity_mm_s: float, axial_force_n: float) -> None: ...
    def add_prediction(self, t_mono_ns: int, fields: dict[str, float]) -> None: ...
    def add_event(self, t_mono_ns: int, kind: str, name: str) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class RecorderStats:
    """A snapshot of the recorder's counters.

    :param written: messages written per topic.
    :param dropped: messages dropped per topic because the queue was full or the recorder closed.
    :param queue_high_water: the most items the queue ever held.
    :param queue_size: the queue's bound.
    """

    written: dict[str, int]
    dropped: dict[str, int]
    queue_high_water: int
    queue_size: int
    queued: int
    flushes: int
    fsyncs: int
    error: str = ""
    view_error: str = ""

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class Recorder:
    """Records one run to one MCAP file; a context manager.

    The ``record_*``, ``event``, ``phase`` and ``log`` helpers may be called from any thread and never wait for the
    disk.  Suggested ``run_start`` keys: ``run_id``, ``operator``, ``protocol_name``, ``protocol_hash``, ``rig``,
    ``gel_batch``, ``sensor`` (identity and zero offsets), ``robot``; any JSON-able value is kept with its type.

    :param path: the ``.mcap`` file to create (parents are created; an existing file is never overwritten).
    :param run_start: run metadata (run id, operator, protocol name and hash, rig, gel batch, sensor identity and
        zero offsets, …); software versions, host and clock anchors are added where missing.
    :param attachments: name → (bytes, media type), e.g. the protocol and rig files as run.
    :param queue_size: bound of the queue in front of the writer thread (items; a wrench sample is one item).
    :param flush_interval_s: the writer ends a chunk and flushes the file at least this often (bounds crash loss).
    :param view: a live view (rerun or Foxglove) fed from the writer thread.
    :param on_failure: called once, on the writer thread, with the error as soon as a write fails (see
        :meth:`add_failure_listener`).
    :param log_level: records of this level and above that reach the root logger go to ``/log`` while the
        recorder is open; None records only what :meth:`log` is given.
    :raises RecordingError: the file exists or cannot be created.
    """

    def __init__(self, path: str | Path, *, run_start: Mapping[str, object],
                 attachments: Mapping[str, tuple[bytes, str]] | None = None, queue_size: int = 200_000,
                 flush_interval_s: float = FLUSH_INTERVAL_S, view: LiveView | None = None,
                 chunk_size: int = 1024 * 1024, compression: Literal["zstd", "lz4", "none"] = "zstd",
                 on_failure: FailureListener | None = None, log_level: int | None = logging.INFO) -> None:
        if queue_size < 1 or flush_interval_s <= 0:
            raise RecordingError(f"queue_size must be ≥ 1 and flush_interval_s > 0 (got {queue_size}, "
                                 f"{flush_interval_s})")
        self.path = Path(path)
        self._capacity = queue_size
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._clock = HostClock.now()
        self._queue: deque[tuple[Any, ...]] = deque()
        self._wake = threading.Event()
        self._drop_lock = threading.Lock()
        self._dropped: dict[str, int] = {}
        self._dropped_reported = 0
        self._high_water = 0
        self._written: dict[str, int] = {topic: 0 for topic in t.TOPICS}
        self._flushes = 0
        self._fsyncs = 0
        self._stopped = False
        self._closing = False
        self._closed = False
        self._error: BaseException | None = None
        self._failure_listeners: list[FailureListener] = [on_failure] if on_failure is not None else []
        #: Set once the writer has failed, after check() raises and every failure listener has run.
        self.failed = threading.Event()
        self._view = view
        self._view_error = ""
        self.run_start = self._complete_run_start(run_start)
        self.run_id = str(self.run_start["run_id"])
        self._file = self._open(compression, chunk_size, attachments or {})
        if view is not None:
            self._start_view(view)
        self._thread = threading.Thread(target=self._run, name=f"recorder:{self.path.name}", daemon=True)
        self._thread.start()
        _OPEN_RECORDERS.add(self)
        self._log_handler: logging.Handler | None = None
        if log_level is not None:
            self._log_handler = self.log_handler(log_level)
            logging.getLogger().addHandler(self._log_handler)

    # ----------------------------------------------------------------- opening
    def _complete_run_start(self, given: Mapping[str, object]) -> dict[str, object]:
        info: dict[str, object] = {
            "run_id": uuid.uuid4().hex,
            "start_wall_ns": self._clock.wall_anchor_ns,
            "clock_mono_anchor_ns": self._clock.mono_anchor_ns,
            "clock_wall_anchor_ns": self._clock.wall_anchor_ns,
            "host": socket.gethostname(),
            "software": _software_versions(),
        }
        info.update(given)
        return info

    def _open(self, compression: str, chunk_size: int,
              attachments: Mapping[str, tuple[bytes, str]]) -> Any:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            f = open(self.path, "xb")  # noqa: SIM115 - closed in close(); "x": never overwrite a recording
            hold_write_lock(f)  # tells `pcnl-rig recover` this file is being written, not crashed
        except FileExistsError as err:
            raise RecordingError(f"{self.path} already exists: refusing to overwrite a recording "
                                 f"(choose another run name or move the old file)") from err
        except OSError as err:
            raise RecordingError(f"cannot create the recording {self.path}: {err}") from err
        try:
            # Foxglove's Rust MCAP writer (foxglove-sdk): about three times faster per message than the pure-Python
            # writer.  It opens the file we just created and locked ("x" above is what guarantees no overwrite).
            self._context = foxglove.Context()
            options = MCAPWriteOptions(compression=_COMPRESSION[compression], chunk_size=chunk_size,
                                       compression_threads=0)  # compress on the writer thread: no extra threads
            w = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._context, writer_options=options)
            self._channels: dict[str, Any] = {}
            for spec in t.TOPICS.values():
                if spec.encoding == "protobuf":
                    encoding, data = foxglove_types.schema(spec.schema_name)
                else:
                    encoding, data = SchemaEncoding.JSONSchema, schema_bytes(spec.schema_name)
                self._channels[spec.topic] = foxglove.Channel(
                    spec.topic, schema=foxglove.Schema(name=spec.schema_name, encoding=encoding, data=data),
                    message_encoding=spec.encoding, context=self._context,
                    metadata={"description": spec.description, **spec.metadata})
            # The SDK's Channel.log only type-checks bytes before calling its Rust channel (``base``): call it directly,
            # a tenth of the writer's time per message.
            self._log_fns = {topic: ch.base.log for topic, ch in self._channels.items()}
            w.write_metadata(t.RUN_START, encode_metadata(self.run_start))
            now = wall_ns()
            for name, (data, media_type) in attachments.items():
                w.attach(log_time=now, create_time=now, name=name, media_type=media_type, data=data)
            w.flush()
            os.fsync(f.fileno())
        except RigError:
            f.close()
            raise
        except Exception as err:
            f.close()
            raise RecordingError(f"cannot start the recording {self.path}: {err}") from err
        self._writer = w
        return f

    def _start_view(self, view: LiveView) -> None:
        try:
            view.start(run_id=self.run_id, mono_anchor_ns=self._clock.mono_anchor_ns)
        except Exception as err:  # the live view is optional: never let it stop a recording
            self._disable_view(err)

    # ----------------------------------------------------------------- producers (any thread, never block)
    def _put(self, item: tuple[Any, ...], kind: str | None) -> None:
        """Queue ``item``; ``kind`` names the data stream (droppable) or is None for events/logs/run records."""
        q = self._queue
        n = len(q)
        if self._closing or self._error is not None or (kind is not None and n >= self._capacity):
            self._count_drop(_DATA_TOPICS[kind] if kind is not None else (item[-1],))
            return
        q.append(item)
        if n >= self._high_water:
            self._high_water = n + 1

    def _count_drop(self, topics: tuple[str, ...]) -> None:
        with self._drop_lock:
            for topic in topics:
                self._dropped[topic] = self._dropped.get(topic, 0) + 1

    def record_robot_state(self, state: RobotState) -> None:
        """Record one RTDE state package (writes ``/ur/state`` and ``/ur/tcp_pose``)."""
        self._put((self._w_robot, state), "robot")

    def record_wrench(self, sample: WrenchSample, zeroed: Wrench | None) -> None:
        """Record one FT300 sample as received (``/ft300/wrench_raw``) and zeroed (``/ft300/wrench``, if given)."""
        self._put((self._w_wrench, sample, zeroed), "wrench")

    def record_needle(self, t_mono_ns: int, depth_mm: float, velocity_mm_s: float, axial_force_n: float) -> None:
        """Record the needle's tip depth (mm), velocity (mm/s) and axial force (N) at host monotonic ``t_mono_ns``."""
        self._put((self._w_needle, t_mono_ns, depth_mm, velocity_mm_s, axial_force_n), "needle")

    def record_prediction(self, t_mono_ns: int, **fields: float) -> None:
        """Record the model's live prediction (``depth_mm``, ``axial_force_n``, …)."""
        self._put((self._w_prediction, t_mono_ns, fields), "prediction")

    def event(self, kind: str, name: str, *, trial: int | None = None, t_mono_ns: int | None = None,
              **fields: object) -> None:
        """Record an experiment event (``kind``: phase | command | safety_trip | note) with free fields.

        :param t_mono_ns: when it happened on the host's monotonic clock (default: now) — for a writer that records
            samples stamped with their own times (a replay, an import), so that events and samples share one clock.
        :raises RecordingError: ``kind`` is not one of the event kinds.
        """
        if kind not in t.EVENT_KINDS:
            raise RecordingError(f"event kind {kind!r} is not one of {', '.join(t.EVENT_KINDS)}")
        when = monotonic_ns() if t_mono_ns is None else t_mono_ns
        self._put((self._w_event, when, kind, name, trial, fields, t.EVENTS), None)

    def phase(self, name: str, *, trial: int | None = None, t_mono_ns: int | None = None, **fields: object) -> None:
        """Record a phase boundary and fsync the file there (asynchronously: the caller does not wait).

        :param t_mono_ns: as for :meth:`event`.
        :raises RecordingError: the writer has failed (the run should not go on unrecorded).
        """
        self.check()
        self.event("phase", name, trial=trial, t_mono_ns=t_mono_ns, **fields)
        self._put((self._w_fsync, None, t.EVENTS), None)
        self._wake.set()

    def log(self, level: int | str, message: str, name: str = "", *, file: str = "", line: int = 0) -> None:
        """Record a log line on ``/log``; ``level`` is a Python logging level (number or name)."""
        lvl = level if isinstance(level, int) else logging.getLevelName(str(level).upper())
        if not isinstance(lvl, int):
            lvl = logging.INFO
        self._put((self._w_log, monotonic_ns(), lvl, message, name, file, line, t.LOG), None)

    def log_handler(self, level: int = logging.INFO) -> logging.Handler:
        """A logging.Handler that records every log record on ``/log`` (attach it to the root logger for a run)."""
        return _RecorderLogHandler(self, level)

    def stop(self, status: RunStatus, reason: str = "", **fields: object) -> None:
        """Write the ``run_stop`` record (status, reason, message counts) and fsync; only the first call counts.

        :raises RecordingError: ``status`` is not one of :data:`RUN_STATUSES`.
        """
        if status not in RUN_STATUSES:
            raise RecordingError(f"run status {status!r} is not one of {', '.join(RUN_STATUSES)}")
        if self._stopped:
            return
        self._stopped = True
        self._put((self._w_stop, status, reason, fields, t.RUN_STOP), None)
        self._wake.set()

    def sync(self, timeout_s: float = 30.0) -> None:
        """Block until everything recorded so far is written and fsynced (for tests and checkpoints).

        :raises RecordingError: the writer failed or did not get there within ``timeout_s``.
        """
        done = threading.Event()
        self._put((self._w_fsync, done, t.EVENTS), None)
        self._wake.set()
        while not done.wait(0.05):
            self.check()
            timeout_s -= 0.05
            if timeout_s <= 0:
                raise RecordingError(f"recording {self.path}: writer did not catch up within the timeout")
        self.check()

    def add_failure_listener(self, listener: FailureListener) -> None:
        """Call ``listener(error)`` once, on the writer thread, as soon as a write fails (disk full, file gone, …).

        Meant for the safety monitor: an unrecorded insertion must stop.  The listener must not block; by the time it
        runs :meth:`check` already raises.  A listener added after the failure is called at once, here.
        """
        self._failure_listeners.append(listener)
        if self.failed.is_set() and self._error is not None:
            self._call_listener(listener, self._failure())

    def _failure(self) -> RecordingError:
        err = RecordingError(f"recording {self.path} failed: {self._error}")
        err.__cause__ = self._error
        return err

    def _call_listener(self, listener: FailureListener, err: RecordingError) -> None:
        try:
            listener(err)
        except Exception as exc:  # a listener's bug must not hide the recording failure from the others
            log.error("recording failure listener %r raised: %s", listener, exc)

    def check(self) -> None:
        """Raise if the writer thread has failed.

        :raises RecordingError: the writer failed (disk full, file removed, …).
        """
        if self._error is not None:
            raise RecordingError(f"recording {self.path} failed: {self._error}") from self._error

    @property
    def stats(self) -> RecorderStats:
        """Counters: messages written and dropped per topic, queue high-water mark."""
        with self._drop_lock:
            dropped = dict(self._dropped)
        return RecorderStats(written=dict(self._written), dropped=dropped, queue_high_water=self._high_water,
                             queue_size=self._capacity, queued=len(self._queue), flushes=self._flushes,
                             fsyncs=self._fsyncs, error=repr(self._error) if self._error else "",
                             view_error=self._view_error)

    @property
    def clock(self) -> HostClock:
        """The clock anchor of this run: ``log_time = clock.to_wall_ns(t_mono_ns)``."""
        return self._clock

    # ----------------------------------------------------------------- writer thread
    def _write(self, topic: str, log_time_ns: int, payload: bytes) -> None:
        # publish_time = log_time and the sequence per channel are set by the writer.
        self._log_fns[topic](payload, log_time_ns, None)
        self._written[topic] += 1
        if self._view is not None:
            self._view_call("add_message", topic, log_time_ns, payload)

    def _w_robot(self, s: RobotState) -> None:
        lt = self._clock.to_wall_ns(s.t_mono_ns)
        self._write(t.UR_STATE, lt, encode.robot_state_payload(lt, s))
        self._write(t.UR_TCP_POSE, lt, encode.pose_payload(lt, s, t.FRAME_BASE))
        if self._view is not None:
            self._view_call("add_robot_state", s)

    def _w_wrench(self, sample: WrenchSample, zeroed: Wrench | None) -> None:
        lt = self._clock.to_wall_ns(sample.t_mono_ns)
        self._write(t.FT300_WRENCH_RAW, lt, encode.wrench_sample_payload(lt, sample, t.FRAME_SENSOR))
        if zeroed is not None:
            self._write(t.FT300_WRENCH, lt, encode.wrench_payload(lt, sample.t_mono_ns, zeroed, t.FRAME_SENSOR))
        if self._view is not None:
            self._view_call("add_wrench", sample.t_mono_ns, zeroed if zeroed is not None else sample.wrench)

    def _w_needle(self, t_mono_ns: int, depth_mm: float, velocity_mm_s: float, axial_force_n: float) -> None:
        lt = self._clock.to_wall_ns(t_mono_ns)
        self._write(t.NEEDLE, lt, encode.needle_payload(lt, t_mono_ns, depth_mm, velocity_mm_s, axial_force_n))
        if self._view is not None:
            self._view_call("add_needle", t_mono_ns, depth_mm, velocity_mm_s, axial_force_n)

    def _w_prediction(self, t_mono_ns: int, fields: dict[str, float]) -> None:
        lt = self._clock.to_wall_ns(t_mono_ns)
        self._write(t.MODEL_PREDICTION, lt, encode.prediction_payload(lt, t_mono_ns, fields))
        if self._view is not None:
            self._view_call("add_prediction", t_mono_ns, fields)

    def _w_event(self, t_mono_ns: int, kind: str, name: str, trial: int | None, fields: dict[str, Any],
                 _topic: str) -> None:
        lt = self._clock.to_wall_ns(t_mono_ns)
        self._write(t.EVENTS, lt, encode.event_payload(lt, t_mono_ns, kind, name, trial, fields))
        if self._view is not None:
            self._view_call("add_event", t_mono_ns, kind, name)

    def _w_log(self, t_mono_ns: int, level: int, message: str, name: str, file: str, line: int,
               _topic: str) -> None:
        lt = self._clock.to_wall_ns(t_mono_ns)
        self._write(t.LOG, lt, encode.log_payload(lt, level, message, name, file, line))

    def _w_fsync(self, done: threading.Event | None, _topic: str) -> None:
        self._flush(fsync=True)
        if done is not None:
            done.set()

    def _w_stop(self, status: str, reason: str, fields: dict[str, object], _topic: str) -> None:
        self._report_drops()
        stats = self.stats
        now = wall_ns()
        record: dict[str, object] = {
            "status": status, "reason": reason, "stop_wall_ns": now,
            "duration_s": (now - self._clock.wall_anchor_ns) / 1e9,
            "message_counts": stats.written, "dropped": stats.dropped, "dropped_total": stats.dropped_total,
            "queue_high_water": stats.queue_high_water, "queue_size": stats.queue_size,
            **fields,
        }
        self._writer.write_metadata(t.RUN_STOP, encode_metadata(record))
        self._flush(fsync=True)

    def _flush(self, fsync: bool = False) -> None:
        self._writer.flush()
        self._flushes += 1
        if fsync:
            os.fsync(self._file.fileno())
            self._fsyncs += 1
        if self._view is not None:
            self._view_call("flush")

    def _report_drops(self) -> None:
        """Say in the file itself that samples were dropped (nothing is dropped silently)."""
        with self._drop_lock:
            total = sum(self._dropped.values())
            detail = ", ".join(f"{k}: {v}" for k, v in sorted(self._dropped.items()))
        if total > self._dropped_reported:
            self._w_log(monotonic_ns(), logging.WARNING,
                        f"recorder queue full: {total - self._dropped_reported} messages dropped "
                        f"({total} in total; {detail})", "pcnl_rig.recording", "", 0, t.LOG)
            self._dropped_reported = total

    def _view_call(self, method: str, *args: Any) -> None:
        try:
            getattr(self._view, method)(*args)
        except Exception as err:  # the live view is optional (even a view missing a method): recording goes on
            self._disable_view(err)

    def _disable_view(self, err: Exception) -> None:
        self._view = None
        self._view_error = f"{type(err).__name__}: {err}"
        log.warning("live view disabled: %s", self._view_error)

    def _run(self) -> None:
        q = self._queue
        next_flush = monotonic_ns() + self._flush_interval_ns
        try:
            while True:
                n = 0
                while q:
                    item = q.popleft()
                    item[0](*item[1:])
                    n += 1
                    if n & 1023 == 0 and monotonic_ns() >= next_flush:
                        break  # a long backlog must not postpone the once-a-second flush
                now = monotonic_ns()
                if now >= next_flush:
                    self._report_drops()
                    self._flush()
                    next_flush = now + self._flush_interval_ns
                if self._closing and not q:
                    return
                if n == 0:
                    self._wake.wait(_IDLE_POLL_S)
                    self._wake.clear()
        except BaseException as err:  # kept for check()/close(); producers then count what they cannot record
            self._fail(err)

    def _fail(self, err: BaseException) -> None:
        """Record the failure, then announce it: check() raises before any listener or waiter hears of it."""
        if not isinstance(err, OSError):  # the writer's own error: add the OS's words for what went wrong
            reason = os_reason(self.path, self._file.fileno() if not self._file.closed else None)
            if reason:
                wrapped = RecordingError(f"{err}: {reason}")
                wrapped.__cause__ = err
                err = wrapped
        self._error = err
        failure = self._failure()
        for listener in list(self._failure_listeners):
            self._call_listener(listener, failure)
        self.failed.set()
        log.error("recording %s failed: %s", self.path, err)

    # ----------------------------------------------------------------- closing
    def close(self) -> None:
        """Drain the queue, write the summary and footer, fsync and close; idempotent.

        Writes ``run_stop`` with status "fail" first if :meth:`stop` was not called.

        :raises RecordingError: the writer failed, or could not drain its queue in time.
        """
        if self._closed:
            return
        if not self._stopped:
            self.stop("fail", "recorder closed without stop()")
        self._closing = True
        if self._log_handler is not None:
            logging.getLogger().removeHandler(self._log_handler)
        self._wake.set()
        self._thread.join(_CLOSE_TIMEOUT_S)
        self._closed = True
        _OPEN_RECORDERS.discard(self)
        errors: list[str] = []
        if self._thread.is_alive():
            errors.append(f"writer still busy after {_CLOSE_TIMEOUT_S:.0f} s ({len(self._queue)} items queued)")
        elif self._error is not None:
            errors.append(f"writer failed: {self._error}")
            with contextlib.suppress(Exception):  # if the disk still takes it, the file says why the run ended
                self._writer.write_metadata(t.RUN_STOP, encode_metadata(
                    {"status": "fail", "reason": f"recording failed: {self._error}", "stop_wall_ns": wall_ns(),
                     "message_counts": dict(self._written)}))
            with contextlib.suppress(Exception):  # release the writer now, not at interpreter exit
                self._writer.close()
        else:
            try:
                self._writer.close()  # summary and footer
                os.fsync(self._file.fileno())
                self._fsyncs += 1
            except Exception as err:
                errors.append(f"cannot finish the file: {err}")
        try:
            self._file.close()
        except OSError as err:
            errors.append(f"cannot close the file: {err}")
        if self._view is not None:
            try:
                self._view.close()
            except Exception as err:
                self._view_error = f"{type(err).__name__}: {err}"
        with self._drop_lock:
            late = sum(self._dropped.values()) - self._dropped_reported
        if late > 0:
            log.warning("recording %s: %d messages arrived after the recorder closed and were not recorded",
                        self.path, late)
        if errors:
            raise RecordingError(f"recording {self.path}: " + "; ".join(errors)
                                 + " — what reached the disk loads by a linear scan; `pcnl-rig recover` makes it a "
                                   "complete file")

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self._stopped:
            if exc is None:
                self.stop("fail", "recorder closed without stop()")
            elif isinstance(exc, KeyboardInterrupt):
                self.stop("abort", "interrupted (Ctrl-C)")
            else:
                self.stop("fail", f"{type(exc).__name__}: {exc}")
        self.close()


#: Records of the foxglove SDK's own loggers (its sinks' write errors) forwarded at most once per this many seconds
#: per recorder and message.  Unthrottled they fed back: after one file's write failed, each message for it made
#: the SDK log "error logging message", which the log handler wrote again, to it and to every other recording: a
#: series file took 1458 such /log messages in 84 ms and filled the disk space the trial file had left.
SDK_LOG_INTERVAL_S = 1.0


class _RecorderLogHandler(logging.Handler):
    """Forwards log records to :meth:`Recorder.log` (non-blocking)."""

    def __init__(self, recorder: Recorder, level: int) -> None:
        super().__init__(level)
        self._recorder = recorder
        self._sdk_last: dict[str, int] = {}

    def _throttled(self, record: logging.LogRecord) -> bool:
        if not record.name.startswith("foxglove"):
            return False
        now = monotonic_ns()
        key = f"{record.name}:{record.msg}"
        last = self._sdk_last.get(key)
        if last is not None and now - last < SDK_LOG_INTERVAL_S * 1e9:
            return True
        self._sdk_last[key] = now
        return False

    def emit(self, record: logging.LogRecord) -> None:
        if self._recorder._closing or self._throttled(record):
            return
        try:
            message = record.getMessage()
            if record.exc_info:
                message += "\n" + logging.Formatter().formatException(record.exc_info)
            self._recorder.log(record.levelno, message, record.name, file=record.pathname, line=record.lineno)
        except Exception:
            self.handleError(record)


@atexit.register
def _close_open_recorders() -> None:
    """At interpreter exit, finish any recording left open (run_stop "fail"), instead of leaving a crashed file."""
    for rec in list(_OPEN_RECORDERS):
        try:
            rec.stop("fail", "process exited without closing the recorder")
            rec.close()
        except Exception as err:
            log.error("could not finish recording %s at exit: %s", rec.path, err)


def _software_versions() -> dict[str, str]:
    versions = {"pcnl_rig": __version__, "python": sys.version.split()[0], "platform": platform.platform()}
    from importlib.metadata import PackageNotFoundError, version

    for pkg in ("foxglove-sdk", "mcap", "numpy", "pandas", "rerun-sdk"):
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = "not installed"
    return versions

