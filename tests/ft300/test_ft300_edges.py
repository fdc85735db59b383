"""The FT300 driver at its edges, against the simulated sensor over a real pty and real sockets: closing, bursts,
another sensor behind the same path, reconnection that gives up, URCap commands that get no line, ``auto``."""

from __future__ import annotations

import contextlib
import itertools
import os
import pty
import socket
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest
from ft300_helpers import Collector, Recorder
from serial.tools.list_ports_common import ListPortInfo

from pcnl_rig.config import FT300Config, RigConfig, rig_from_dict
from pcnl_rig.drivers.ft300 import FT300, LinkState, SensorChangedEvent, StallEvent
from pcnl_rig.drivers.ft300.backend import FT300Backend
from pcnl_rig.drivers.ft300.identity import FT300Identity
from pcnl_rig.drivers.ft300.port_probe import adapter_ports, find_ft300_port
from pcnl_rig.drivers.ft300.serial_backend import SerialBackend
from pcnl_rig.drivers.ft300.timing import (
    DEFAULT_STALL_S,
    MAX_FOLLOW_ON_HOLE_NS,
    MAX_FOLLOW_ON_SPAN_NS,
    SENSOR_PERIOD_NS,
    Backoff,
    burst_stamps,
    follow_on_stamps,
)
from pcnl_rig.drivers.ft300.urcap_backend import UrcapBackend
from pcnl_rig.errors import DeviceFault, ProtocolError, RigConnectionError, RigError, RigTimeoutError
from pcnl_rig.records import Wrench, WrenchSample
from pcnl_rig.sim_doubles.ft300 import ConstantWrench, FT300Double, FT300Faults
from pcnl_rig.timebase import monotonic_ns

TRUE = Wrench(1.0, -2.0, -8.0, 0.02, -0.01, 0.0)


@pytest.fixture
def double() -> Iterator[FT300Double]:
    with FT300Double(ConstantWrench(TRUE), seed=21, urcap=False) as d:
        yield d


def wait_until(predicate: object, timeout: float = 10.0) -> bool:
    """Poll a condition another thread or process brings about, with a deadline that only bounds a hang."""
    assert callable(predicate)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


# ------------------------------------------------------------------------------------------------------------ close
def test_close_on_a_live_sensor_is_bounded_and_confirmed(double: FT300Double, collector: Collector) -> None:
    ft = FT300.serial(double.port_path)
    ft.open()
    ft.subscribe(collector)
    ft.start_stream()
    assert collector.wait_count(30)
    requests = double.stats["requests"]
    t0 = time.monotonic()
    ft.close()
    elapsed = time.monotonic() - t0
    # The budget is 1 s (close_timeout_s); the margin only absorbs a busy host.  The old close took 8–19 s.
    assert elapsed < 3.0
    assert not double.streaming and double.stats["jams"] >= 1
    assert double.stats["requests"] > requests  # the stop was confirmed by a Modbus read the sensor answered
    assert ft.state is LinkState.CLOSED and not ft.streaming


def test_close_raises_when_the_sensor_keeps_streaming(collector: Collector) -> None:
    faults = FT300Faults(jam_bytes_required=10**9)  # a sensor that never leaves stream mode
    with FT300Double(ConstantWrench(TRUE), seed=3, urcap=False, faults=faults) as d:
        backend = SerialBackend(d.port_path)
        ft = FT300(backend)
        ft.open()
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(10)
        t0 = time.monotonic()
        with pytest.raises(DeviceFault, match="did not return to command mode"):
            ft.close()
        assert time.monotonic() - t0 < 3.0
        assert d.streaming  # it really still streams: the error was the truth
        assert not backend.link.is_open and ft.state is LinkState.CLOSED  # the link is closed all the same


def test_a_reader_that_will_not_end_keeps_the_link_and_closes_it_later(double: FT300Double) -> None:
    release = threading.Event()
    entered = threading.Event()

    def stuck(sample: WrenchSample) -> None:
        entered.set()
        release.wait(30)  # a consumer that blocks the reader thread

    backend = SerialBackend(double.port_path)
    ft = FT300(backend)
    ft.open()
    ft.subscribe(stuck)
    ft.start_stream()
    assert entered.wait(10)
    jams = double.stats["jams"]
    with pytest.raises(RigTimeoutError, match="reader thread did not end"):
        ft.close()
    # Nothing was written on a link the reader still holds: no jam went out, the sensor streams on.
    assert double.stats["jams"] == jams and double.streaming and backend.link.is_open
    release.set()
    assert wait_until(lambda: not backend.link.is_open)  # the reader closed it on its way out
    assert not ft.streaming


# ---------------------------------------------------------------------------------------------------- timestamps
def test_burst_stamps_go_back_at_the_sensor_cadence() -> None:
    arrival = 10_000_000_000
    stamps = burst_stamps(arrival, previous_ns=arrival - 500_000_000, n=5)
    assert stamps == [arrival - k * SENSOR_PERIOD_NS for k in (4, 3, 2, 1, 0)]
    # Frames that came faster than 100 Hz are spread between the previous stamp and the arrival.
    tight = burst_stamps(arrival, previous_ns=arrival - 20_000_000, n=5)
    assert tight[-1] == arrival and tight[0] > arrival - 20_000_000
    assert all(b > a for a, b in itertools.pairwise(tight))
    assert burst_stamps(arrival, arrival - 1, 1) == [arrival]
    # Exactly at the boundary the cadence would put the first frame ON the previous stamp: spread instead.
    edge = burst_stamps(arrival, previous_ns=arrival - 4 * SENSOR_PERIOD_NS, n=5)
    assert edge[0] > arrival - 4 * SENSOR_PERIOD_NS and edge[-1] == arrival
    assert all(b > a for a, b in itertools.pairwise(edge))


def test_a_burst_held_on_its_way_follows_on_from_the_frame_before_it() -> None:
    previous, period = 10_000_000_000, SENSOR_PERIOD_NS
    # Two frames sampled 10 and 20 ms after the previous one, held on their way and read together at +50 ms: from
    # their arrival they would be placed at +40 and +50 ms, a 30 ms hole the sensor never left.
    arrival = previous + 50_000_000
    assert burst_stamps(arrival, previous, 2) == [arrival - period, arrival]
    assert follow_on_stamps(arrival, previous, 2) == [previous + period, previous + 2 * period]
    # A frame on time (within half a period of its slot) is stamped from its arrival: no hole to fill.
    assert follow_on_stamps(previous + period + period // 2, previous, 1) is None
    # Frames that came faster than 100 Hz leave no hole either (burst_stamps spreads them).
    assert follow_on_stamps(previous + 20_000_000, previous, 5) is None
    # A hole as long as a stall is a stall: the stamps start again from the arrival.
    assert follow_on_stamps(previous + period + MAX_FOLLOW_ON_HOLE_NS, previous, 1) == [previous + period]
    assert follow_on_stamps(previous + period + MAX_FOLLOW_ON_HOLE_NS + 1, previous, 1) is None


class _NoLink(FT300Backend):
    """A backend with no line behind it, for the facade's stamping rule alone: only its counters are read."""

    address = "nowhere"

    def __init__(self) -> None:
        self.bytes_skipped = 0

    def connect(self) -> None: ...
    def read_identity(self) -> FT300Identity:
        raise RigConnectionError("no line")
    def start_stream(self) -> None: ...
    def read_wrenches(self, timeout_s: float) -> list[Wrench]:
        return []
    def stop_stream(self, timeout_s: float) -> None: ...
    def disconnect(self) -> None: ...
    def counters(self) -> dict[str, int]:
        return {"bytes_skipped": self.bytes_skipped}


def test_a_burst_after_damaged_bytes_or_a_long_follow_on_is_stamped_from_its_arrival(collector: Collector) -> None:
    # The follow-on rule may only fill a hole the sensor never left.  Damaged bytes since the previous frame mean a
    # frame may be lost in that hole (it was sampled, its slot is taken): following on would place the next frames
    # a period early.  And after 1 s of following on, the next stamps come from an arrival again, so a sensor clock
    # slower than 100 Hz cannot pull the stamps away from the host's.  Arrival times are given, not read: the rule
    # alone, deterministic on any machine (the wire-level hold is in the test below).
    backend = _NoLink()
    ft = FT300(backend)
    ft.subscribe(collector)
    period, t0 = SENSOR_PERIOD_NS, 10_000_000_000

    def burst(arrival_ns: int, n: int) -> list[int]:
        before = len(collector.samples)
        ft._deliver_burst(arrival_ns, [TRUE] * n)
        return [s.t_mono_ns for s in collector.samples[before:]]

    assert burst(t0, 1) == [t0]  # the first frame is stamped from its arrival
    # Two frames held 10 ms on their way, no byte damaged: they follow on from the frame before.
    assert burst(t0 + 40_000_000, 2) == [t0 + period, t0 + 2 * period]
    # The next frame is damaged on the line (skipped), the two after it held 10 ms: stamped from their arrival,
    # leaving the lost frame's slot empty, not placed in it.
    last = t0 + 2 * period
    backend.bytes_skipped += 23
    assert burst(last + 40_000_000, 2) == [last + 30_000_000, last + 40_000_000]
    # With no byte damaged since, following on resumes.
    last += 40_000_000
    assert burst(last + 30_000_000, 1) == [last + period]
    last += period
    # Held bursts that follow on for a second of arrivals: the one that reaches past the second is stamped from its
    # arrival again, though it too would fill a hole.
    anchor = last - period  # the last stamp taken from an arrival
    while True:
        arrival = last + 2 * period + period // 2  # one frame, held 15 ms: a hole to fill
        stamps = burst(arrival, 1)
        if arrival - anchor >= MAX_FOLLOW_ON_SPAN_NS:
            assert stamps == [arrival]
            break
        assert stamps == [last + period]
        last = stamps[0]


class _WriterHeldTwice:
    """A constant wrench whose readings, once armed, hold the double's writer thread twice: 50 ms on one frame, then
    30 ms on the first frame of the backlog after it, as a busy machine holds a sensor's writer.  The frames then
    reach the reader late and in pieces (the first alone, the backlog after), each piece's newest frame stale."""

    def __init__(self) -> None:
        self.armed = threading.Event()
        self.done = threading.Event()
        self.holds_s = [0.05, 0.03]
        self.held_at_ns: list[int] = []

    def wrench_at(self, t_mono_ns: int) -> Wrench:
        if self.armed.is_set() and self.holds_s:
            self.held_at_ns.append(t_mono_ns)
            time.sleep(self.holds_s.pop(0))  # the injected fault: what a busy machine does to the writer
            if not self.holds_s:
                self.done.set()
        return TRUE


def test_frames_held_on_their_way_leave_no_hole_in_the_stamps(collector: Collector) -> None:
    # Found in a loaded run: a 160 mm/s needle crossed the 5 mm first-contact window in such a hole (two frames'
    # stamps pushed 20 ms late, the window left empty).  The sensor sampled every 10 ms; so must the stamps say.
    source = _WriterHeldTwice()
    with FT300Double(source, seed=21, urcap=False) as double, FT300.serial(double.port_path) as ft:
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(20)
        source.armed.set()
        assert source.done.wait(30.0)
        after = len(collector.samples) + 20
        assert collector.wait_count(after)
        assert ft.counters.bytes_skipped == 0
    held = source.held_at_ns[0]
    stamps = [s.t_mono_ns for s in collector.samples if held - 50_000_000 <= s.t_mono_ns <= held + 250_000_000]
    gaps_ms = [(b - a) / 1e6 for a, b in itertools.pairwise(stamps)]
    # Stamped from their arrival the held frames leave 40–60 ms holes; following on, the stamps keep the cadence
    # (an unheld frame arrives at most half a period late before it is placed from its arrival).
    assert max(gaps_ms) < 25.0, gaps_ms
    assert all(g > 0 for g in gaps_ms)


def test_reconnect_backoff_doubles_up_to_its_maximum() -> None:
    backoff = Backoff(0.1, 0.5)
    assert [backoff.next_delay() for _ in range(6)] == pytest.approx([0.1, 0.2, 0.4, 0.5, 0.5, 0.5])


def test_a_burst_read_at_once_keeps_its_spacing(double: FT300Double, collector: Collector) -> None:
    delayed = threading.Event()
    late: list[int] = []

    def slow_once(sample: WrenchSample) -> None:
        late.append(int(sample.t_mono_ns <= monotonic_ns()))  # never stamped later than its delivery
        if not delayed.is_set():
            delayed.set()
            # The injected fault: the host keeps the reader from reading for 1 s.  Long, because a double that is
            # itself descheduled by L just before it sends the frames a backlog is stamped from (its last frame
            # then arrives L late) leaves the reader only (D + L)/10 ms frames for D of time: the driver rightly
            # spreads them at 10·D/(D + L) ms.  A 150 ms fault read 5.4 ms under load (L ≈ 130 ms); 1 s keeps the
            # spacing within 30 % of the period for doubles up to ~0.4 s late (100–350 ms seen on this machine).
            time.sleep(1.0)

    with FT300.serial(double.port_path) as ft:
        ft.subscribe(slow_once)
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(150)
    stamps = [s.t_mono_ns for s in collector.samples]
    assert all(b > a for a, b in itertools.pairwise(stamps)), "stamps must be strictly increasing"
    assert all(late)
    # The backlog after the delay (~100 frames) arrived in a few reads; its frames are still about 10 ms apart.
    gaps = [b - a for a, b in itertools.pairwise(stamps[1:21])]
    assert sorted(gaps)[len(gaps) // 2] == pytest.approx(SENSOR_PERIOD_NS, rel=0.3)


def test_a_busy_reader_is_not_a_stalled_stream(double: FT300Double) -> None:
    # The reader judges stalls: while it is held up (a busy host), nobody reports the stream stalled, and when it
    # wakes the backlog is there, so it reports nothing either.
    events: Recorder[StallEvent] = Recorder()
    hold = threading.Event()
    held = threading.Event()

    def block_once(sample: WrenchSample) -> None:
        if not held.is_set():
            held.set()
            hold.wait(30)

    with FT300.serial(double.port_path, stall_timeout_s=1.0) as ft:
        ft.on_stall(events)
        ft.subscribe(block_once)
        ft.start_stream()
        assert held.wait(10)
        assert wait_until(lambda: ft.last_sample_age_s > 1.5)  # longer than the stall timeout...
        assert not ft.stalled  # ...yet not a stall: the sensor is fine, only the reader is late
        hold.set()
        n = ft.counters.samples
        assert wait_until(lambda: ft.counters.samples >= n + 100)
    assert not [e for e in events.items if e.stalled]


def test_the_stall_follows_the_rig_files_one_force_stream_limit() -> None:
    """One limit per stream: a rig file's driver stall is its ``[limits] force_stale_s`` (the monitor enforces it);
    a driver built without a rig file keeps its own default (reasons in ``drivers/ft300/timing.py``)."""
    tight = rig_from_dict({"limits": {"force_stale_s": 0.3}})
    assert tight.ft300.stall_timeout_s == tight.limits.force_stale_s == 0.3
    assert RigConfig().ft300.stall_timeout_s == RigConfig().limits.force_stale_s
    assert FT300Config().stall_timeout_s > 0 and DEFAULT_STALL_S == 0.25


# ---------------------------------------------------------------------------------------------- another sensor
def test_another_sensor_behind_the_same_path_drops_the_zero(tmp_path: Path, collector: Collector) -> None:
    changes: Recorder[SensorChangedEvent] = Recorder()
    first = FT300Double(ConstantWrench(TRUE), seed=1, urcap=False, serial=42, link_dir=tmp_path)
    second = FT300Double(ConstantWrench(TRUE), seed=2, urcap=False, serial=43, link_dir=tmp_path,
                         bias=Wrench(5.0, 5.0, 5.0, 0.0, 0.0, 0.0))
    with first:
        ft = FT300.serial(first.port_path)
        ft.open()
        ft.on_sensor_change(changes)
        ft.subscribe(collector)
        ft.start_stream()
        ft.zero(20)
        assert ft.zeroed(collector.samples[-1]).force_norm < 10.0
    # The first adapter is gone; another sensor comes up behind the same path.
    with second:
        try:
            assert changes.wait_count(1, timeout=20)
            event = changes.items[0]
            assert (event.previous.serial_number, event.current.serial_number) == ("FTS-0042", "FTS-0043")
            assert ft.identity.serial_number == "FTS-0043"
            with pytest.raises(RigError, match=r"FTS-0043.*zero"):
                ft.zeroed(collector.samples[-1])
            assert ft.counters.sensor_changes == 1
            ft.zero(20)  # zeroing again makes zeroed() work
            n = len(collector.samples)
            assert collector.wait_count(n + 5)
            assert ft.zeroed(collector.samples[-1]).force_norm < 10.0
        finally:
            ft.close()


# -------------------------------------------------------------------------------------------------- reconnection
def test_reconnection_gives_up_and_says_why(double: FT300Double) -> None:
    events: Recorder[tuple[StallEvent, LinkState]] = Recorder()
    ft = FT300(SerialBackend(double.port_path), reconnect_timeout_s=1.5, reconnect_interval_s=0.1)
    ft.open()
    ft.on_stall(lambda ev: events((ev, ft.state)))
    ft.start_stream()
    double.unplug()  # and never back
    assert events.wait_for(lambda evs: any(e.reason.startswith("failed") for e, _ in evs), timeout=20)
    disconnected = next((e, s) for e, s in events.items if e.reason.startswith("disconnected"))
    assert disconnected[1] is LinkState.RECONNECTING  # visible while it retries
    failed = next((e, s) for e, s in events.items if e.reason.startswith("failed"))
    assert failed[1] is LinkState.FAILED and failed[0].stalled
    assert isinstance(ft.error, RigConnectionError) and "gave up reconnecting" in str(ft.error)
    assert str(double.port_path) in str(ft.error)  # the last error names the path it tried
    # Backoff 0.1, 0.2, 0.4, 0.8 s: a handful of attempts in 1.5 s, not one every 0.1 s.
    assert 2 <= ft.reconnect_attempts <= 6
    assert ft.stalled and ft.state is LinkState.FAILED
    ft.close()  # the failure was already surfaced: closing a dead link does not raise again
    double.replug()


def test_close_during_an_outage_is_quiet_and_bounded(double: FT300Double) -> None:
    events: Recorder[StallEvent] = Recorder()
    ft = FT300.serial(double.port_path)
    ft.open()
    ft.on_stall(events)
    ft.start_stream()
    double.unplug()
    assert events.wait_for(lambda evs: any(e.reason.startswith("disconnected") for e in evs))
    assert ft.state is LinkState.RECONNECTING
    t0 = time.monotonic()
    ft.close()  # the loss was reported already; no stop can be confirmed on a missing port, and none is claimed
    assert time.monotonic() - t0 < 3.0
    assert not ft.streaming and ft.state is LinkState.CLOSED
    double.replug()


# ---------------------------------------------------------------------------------------------------- URCap
def test_swapped_urcap_ports_fail_fast(collector: Collector) -> None:
    with FT300Double(ConstantWrench(TRUE), seed=4) as d:
        assert d.urcap_stream_port and d.urcap_command_port
        swapped = UrcapBackend("127.0.0.1", stream_port=d.urcap_command_port, command_port=d.urcap_stream_port,
                               timeout_s=5.0)
        try:
            swapped.connect()
            with pytest.raises(ProtocolError, match=f"no line end.*stream port is {d.urcap_command_port}"):
                swapped.read_identity()
        finally:
            swapped.disconnect()


def _trickle_server(stop: threading.Event) -> tuple[socket.socket, threading.Thread]:
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        conn, _ = server.accept()
        with conn:
            while not stop.wait(0.05):  # one byte every 50 ms, never a newline: each recv returns in time
                try:
                    conn.send(b"x")
                except OSError:
                    return

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    return server, t


def test_a_urcap_command_has_an_overall_deadline() -> None:
    stop = threading.Event()
    server, t = _trickle_server(stop)
    port = server.getsockname()[1]
    backend = UrcapBackend("127.0.0.1", stream_port=port, command_port=port, timeout_s=0.5)
    try:
        t0 = time.monotonic()
        with pytest.raises(RigTimeoutError, match=r"did not answer 'GET SNU' within 0\.5 s"):
            backend.command("GET SNU")
        assert time.monotonic() - t0 < 5.0  # bounded by the deadline, not by the (endless) trickle
        assert backend._cmd is None  # the socket that may still carry a late reply is closed
    finally:
        stop.set()
        backend.disconnect()
        server.close()
        t.join(timeout=5)


# ------------------------------------------------------------------------------------------------------- auto
def _port_info(device: str, vid: int | None = None, description: str = "n/a") -> ListPortInfo:
    info = ListPortInfo(device, skip_link_detection=True)
    info.vid = vid
    info.description = description
    return info


def test_auto_only_considers_usb_serial_adapters() -> None:
    ports = [
        _port_info("/dev/ttyS0"),  # a built-in UART
        _port_info("/dev/ttyACM0", vid=0x2341, description="Arduino Uno"),
        _port_info("/dev/ttyUSB1", vid=0x0403, description="FT232R USB UART"),
        _port_info("/dev/ttyUSB0", vid=0x1A86, description="USB Serial"),
        _port_info("/dev/ttyACM1", vid=0x1234, description="USB RS485 converter"),
    ]
    assert adapter_ports(ports) == ["/dev/ttyACM1", "/dev/ttyUSB0", "/dev/ttyUSB1"]


class _Talker:
    """Another device on a pty: it talks (no FT300 frames) and records every byte written to it."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        tty.setraw(slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(slave)
        self._slave = slave
        self.received = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import select

        while not self._stop.wait(0.01):
            with contextlib.suppress(OSError):  # nobody reads the other end: a real line would drop the bytes too
                os.write(self.master, b"T=21.5C\r\n")
            while select.select([self.master], [], [], 0)[0]:
                try:
                    self.received += os.read(self.master, 4096)
                except OSError:
                    break

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        os.close(self.master)
        os.close(self._slave)


def test_auto_listens_first_and_jams_only_a_streaming_ft300() -> None:
    talker = _Talker()
    faults = FT300Faults(streaming_at_start=True)
    try:
        with FT300Double(ConstantWrench(TRUE), seed=5, urcap=False, faults=faults) as d:
            assert find_ft300_port([talker.path, d.port_path]) == d.port_path
            assert d.stats["jams"] == 1  # the streaming sensor was recognised by its frames, then jammed
        with pytest.raises(RigConnectionError, match="another device talks on it"):
            find_ft300_port([talker.path])
        assert talker.received == b""  # never written to: no jam, no Modbus request
    finally:
        talker.close()
