"""The production FT300 driver against the simulated sensor over a real pseudo-terminal."""

from __future__ import annotations

from collections.abc import Iterator

import minimalmodbus
import pytest
from ft300_helpers import Collector, Recorder

from pcnl_rig.config import FT300Config
from pcnl_rig.drivers.ft300 import FT300, StallEvent, codec, find_ft300_port
from pcnl_rig.drivers.ft300.serial_backend import SerialBackend
from pcnl_rig.errors import RigConnectionError
from pcnl_rig.records import Wrench
from pcnl_rig.sim_doubles.ft300 import FALSE_HEADER_COUNTS, ConstantWrench, FT300Double, FT300Faults

TRUE = Wrench(1.5, -2.0, -12.0, 0.05, -0.02, 0.01)


@pytest.fixture
def double() -> Iterator[FT300Double]:
    with FT300Double(ConstantWrench(TRUE), seed=7, urcap=False) as d:
        yield d


def test_identity_and_jam_of_a_sensor_left_streaming() -> None:
    with FT300Double(ConstantWrench(TRUE), seed=1, urcap=False, faults=FT300Faults(streaming_at_start=True)) as d:
        assert d.streaming
        with FT300.serial(d.port_path) as ft:
            assert ft.identity.firmware == "FTS-3.0.4"
            assert ft.identity.serial_number == "FTS-0042"
            assert ft.identity.year == 2019
            assert d.stats["jams"] == 1 and not d.streaming
            assert ft.counters.jams == 1


def test_zeroing_finds_the_bias_and_raw_samples_keep_flowing(double: FT300Double, collector: Collector) -> None:
    with FT300.from_config(FT300Config(port=double.port_path)) as ft:
        ft.subscribe(collector)
        ft.start_stream()
        offset = ft.zero(100)
        assert ft.offset == offset
        expected = double.model.offset_at(collector.samples[-1].t_mono_ns) + TRUE.as_tuple()
        # Mean of 100 samples: noise σ ≤ 1.2 N → σ of the mean 0.12 N; moments σ ≤ 0.03 → 0.003 N·m.
        for got, want, tol in zip(offset.as_tuple(), expected, (0.6, 0.6, 0.3, 0.015, 0.015, 0.015), strict=True):
            assert got == pytest.approx(want, abs=tol)
        n = len(collector.samples)
        assert collector.wait_count(n + 50)
        later = collector.samples[n:]
        # Raw samples still carry the bias (tens of newtons); zeroed ones are centred on zero.
        assert sum(s.wrench.fz for s in later) / len(later) == pytest.approx(expected[2], abs=0.5)
        assert sum(ft.zeroed(s).fz for s in later) / len(later) == pytest.approx(0.0, abs=0.5)


@pytest.mark.slow
def test_delivered_rate_is_100_hz_within_1_percent(collector: Collector) -> None:
    with FT300Double(ConstantWrench(TRUE), seed=2, urcap=False, noise=False) as d, FT300.serial(d.port_path) as ft:
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(1)
        t0 = collector.samples[0].t_mono_ns
        assert collector.wait_for(lambda s: s[-1].t_mono_ns - t0 >= 10_000_000_000, timeout=30)
        stamps = [s.t_mono_ns for s in collector.samples]
    inside = [t for t in stamps if t - t0 <= 10_000_000_000]
    rate = (len(inside) - 1) / ((inside[-1] - t0) / 1e9)
    assert rate == pytest.approx(100.0, rel=0.01)
    assert ft.counters.crc_failures == 0 and ft.counters.bytes_skipped == 0


def _run_with_faults(faults: FT300Faults, collector: Collector, seed: int) -> tuple[FT300, FT300Double]:
    with FT300Double(ConstantWrench(TRUE), seed=seed, urcap=False, faults=faults) as d:
        with FT300.serial(d.port_path) as ft:
            ft.subscribe(collector)
            ft.start_stream()
            assert collector.wait_count(150)
            d.set_faults(stall=True)  # freeze the sensor so "sent" and "received" can be compared exactly
            sent = d.sent_frames()
            want = [f.counts for f in sent]
            assert collector.wait_for(lambda s: len(s) >= len(want), timeout=5)
        return ft, d


@pytest.mark.parametrize(
    ("faults", "kinds"),
    [
        (FT300Faults(crc_error_rate=0.05), {"crc"}),
        (FT300Faults(false_header_rate=0.2), {"false_header"}),
        (FT300Faults(garbage_rate=0.1), {"garbage_before"}),
        (FT300Faults(drop_byte_rate=0.05), {"dropped_byte"}),
        (FT300Faults(split_rate=0.3), {"split"}),
        (FT300Faults(crc_error_rate=0.05, false_header_rate=0.1, garbage_rate=0.05, drop_byte_rate=0.03,
                     split_rate=0.2), {"crc", "false_header", "garbage_before", "dropped_byte", "split"}),
    ],
    ids=["crc", "false_header", "garbage", "dropped_bytes", "split", "all"],
)
def test_every_valid_frame_survives_line_faults(faults: FT300Faults, kinds: set[str], collector: Collector) -> None:
    ft, d = _run_with_faults(faults, collector, seed=11)
    every = d.sent_frames(valid_only=False)
    assert kinds <= {f.kind for f in every}, "the fault was not injected: the test would prove nothing"
    want = [f.counts for f in every if f.valid]
    got = collector.counts()
    assert got == want  # every undamaged frame, in order, nothing invented
    c = ft.counters
    assert c.frames == len(want) and c.samples == len(want)
    # Only the damaged frames before the last valid one are sure to have been judged: the parser has passed every
    # byte of them.  One sent last waits in its buffer for the bytes that would complete it (the sensor froze), or
    # is still unread when the driver closes (a run under load once missed one such frame's 15 bytes).
    judged = every[:max(i for i, f in enumerate(every) if f.valid)]
    damaged = sum(1 for f in judged if not f.valid)
    if "crc" in kinds:
        assert c.crc_failures >= sum(1 for f in judged if f.kind == "crc")
    if "crc" in kinds or "dropped_byte" in kinds:
        # A damaged frame's 15 or 16 bytes are skipped (a dropped header byte leaves no header to fail a CRC).
        assert c.bytes_skipped >= 15 * damaged and c.resyncs >= 1
    if "garbage_before" in kinds:
        assert c.bytes_skipped > 0 and c.resyncs >= 1
    if "false_header" in kinds:
        assert FALSE_HEADER_COUNTS in got
    if kinds == {"split"} or kinds == {"false_header"}:
        assert c.crc_failures == 0 and c.bytes_skipped == 0


def test_stall_is_reported_and_recovers(double: FT300Double, collector: Collector) -> None:
    # A generous stall timeout: this shared VM sometimes freezes a process for ~0.3 s, which a 50 ms timeout would
    # rightly report as a stall and muddle the test.  The detection logic is the same at any timeout.
    events: Recorder[StallEvent] = Recorder()
    with FT300.serial(double.port_path, stall_timeout_s=0.6) as ft:
        ft.on_stall(events)
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(20)
        double.set_faults(stall=True)
        assert events.wait_for(lambda ev: any(e.stalled and "no valid frame" in e.reason for e in ev), timeout=5)
        stall = next(e for e in events.items if e.stalled)
        assert stall.age_s >= 0.6
        assert ft.stalled and ft.last_sample_age_s >= 0.6
        n = len(collector.samples)
        double.set_faults(stall=False)
        assert events.wait_for(lambda ev: not ev[-1].stalled and ev[-1].reason == "recovered", timeout=5)
        assert collector.wait_count(n + 10)
        assert ft.counters.stalls >= 1


def test_reconnects_after_unplug(double: FT300Double, collector: Collector) -> None:
    events: Recorder[StallEvent] = Recorder()
    with FT300.serial(double.port_path) as ft:
        ft.on_stall(events)
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(20)
        jams_before = double.stats["jams"]
        double.unplug()
        assert events.wait_for(lambda ev: any(e.stalled and "disconnected" in e.reason for e in ev), timeout=5)
        assert ft.stalled
        n = len(collector.samples)
        double.replug()
        assert collector.wait_count(n + 50, timeout=10)
        c = ft.counters
        assert c.disconnects == 1 and c.reconnects == 1
        # The sensor kept streaming while unplugged: the driver had to jam it before restarting the stream.
        assert double.stats["jams"] == jams_before + 1


def test_sticky_sensor_needs_several_jam_rounds(collector: Collector) -> None:
    faults = FT300Faults(jam_bytes_required=120)
    with FT300Double(ConstantWrench(TRUE), seed=3, urcap=False, noise=False, bias=Wrench(), faults=faults) as d:
        backend = SerialBackend(d.port_path)
        with FT300(backend) as ft:
            ft.subscribe(collector)
            ft.start_stream()
            assert collector.wait_count(10)
            rounds = ft.counters.jam_rounds
            ft.stop_stream()
            assert ft.counters.jam_rounds - rounds >= 3  # 3 × 50 bytes ≥ 120
            assert not d.streaming
            assert _close(backend.poll_wrench(), TRUE, tol=0.1)  # Modbus works again (drift: a few 0.01 N)


def _close(a: Wrench, b: Wrench, tol: float) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(a.as_tuple(), b.as_tuple(), strict=True))


def test_auto_detection_probes_candidates(double: FT300Double) -> None:
    assert find_ft300_port(["/nonexistent/ttyUSB9", double.port_path]) == double.port_path
    with pytest.raises(RigConnectionError) as info:
        find_ft300_port(["/nonexistent/ttyUSB9", "/nonexistent/ttyUSB8"])
    assert "/nonexistent/ttyUSB9" in str(info.value) and "/nonexistent/ttyUSB8" in str(info.value)


def test_missing_port_is_a_clear_error() -> None:
    with pytest.raises(RigConnectionError, match=r"/nonexistent/ttyUSB7.*adapter"):
        FT300.serial("/nonexistent/ttyUSB7").open()


def test_minimalmodbus_reads_the_doubles_registers() -> None:
    true = Wrench(12.34, -5.67, -89.01, 0.123, -0.456, 1.234)
    with FT300Double(ConstantWrench(true), seed=5, urcap=False, noise=False, bias=Wrench(-20.0, 0, 0, 0, 0, 0)) as d:
        inst = minimalmodbus.Instrument(d.port_path, codec.SLAVE_ID)
        inst.serial.baudrate = 19200  # type: ignore[union-attr]
        inst.serial.timeout = 1.0  # type: ignore[union-attr]
        try:
            regs = inst.read_registers(180, 6, functioncode=3)
            fx = inst.read_register(180, 2, functioncode=3, signed=True)
            firmware = inst.read_registers(500, 3, functioncode=3)
            year = inst.read_register(514, 0, functioncode=3)
        finally:
            inst.serial.close()  # type: ignore[union-attr]
    signed = codec.registers_to_counts(regs)
    want = (true.fx - 20.0, true.fy, true.fz, true.mx, true.my, true.mz)
    scales = (100, 100, 100, 1000, 1000, 1000)
    # Drift over the test's few milliseconds is far below one count; allow one count of rounding either way.
    assert all(abs(s - w * k) <= 1.01 for s, w, k in zip(signed, want, scales, strict=True))
    assert fx == pytest.approx(true.fx - 20.0, abs=0.011)
    assert firmware[0] >> 8 == ord("F") and year == 2019


def test_a_raising_subscriber_does_not_starve_the_others(double: FT300Double, collector: Collector) -> None:
    def broken(sample: object) -> None:
        raise RuntimeError("consumer bug")

    with FT300.serial(double.port_path) as ft:
        ft.subscribe(broken)
        ft.subscribe(collector)
        q = ft.queue()
        ft.start_stream()
        assert collector.wait_count(20)
        assert ft.counters.callback_errors >= 20
        assert q.get(timeout=5).wrench == collector.samples[0].wrench


def test_without_reconnect_an_unplug_ends_the_stream_loudly(double: FT300Double) -> None:
    events: Recorder[StallEvent] = Recorder()
    with FT300.serial(double.port_path, reconnect=False) as ft:
        ft.on_stall(events)
        ft.start_stream()
        double.unplug()
        assert events.wait_for(lambda ev: any("disconnected" in e.reason for e in ev), timeout=5)
        assert ft._thread is not None
        ft._thread.join(timeout=5)
        assert isinstance(ft.error, RigConnectionError)
        assert ft.stalled  # the consumer must not believe a dead stream is fine
    double.replug()
