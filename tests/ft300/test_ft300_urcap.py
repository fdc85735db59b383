"""The URCap transport: the pure text parser, and the facade against the double's TCP servers on 127.0.0.1."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
from ft300_helpers import Collector, Recorder
from hypothesis import given, settings
from hypothesis import strategies as st

from pcnl_rig.drivers.ft300 import FT300, StallEvent
from pcnl_rig.drivers.ft300.urcap_backend import UrcapBackend
from pcnl_rig.drivers.ft300.urcap_codec import UrcapStreamParser
from pcnl_rig.errors import DeviceFault, RigConnectionError
from pcnl_rig.records import Wrench
from pcnl_rig.sim_doubles.ft300 import ConstantWrench, FT300Double
from pcnl_rig.sim_doubles.ft300.urcap_server import format_urcap_wrench

TRUE = Wrench(3.0, -1.0, -20.0, 0.1, 0.2, -0.05)


def test_text_parser_skips_malformed_records() -> None:
    p = UrcapStreamParser()
    data = b"(1.0 , 2.0 , 3.0 , 0.1 , 0.2 , 0.3)junk(1,2,3)(4.5 , -1 , 0 , 0 , 0 , 0.001)(1 , 2 (7,7,7,7,7,7)"
    out = p.feed(data)
    assert out == [Wrench(1.0, 2.0, 3.0, 0.1, 0.2, 0.3), Wrench(4.5, -1.0, 0, 0, 0, 0.001), Wrench(7, 7, 7, 7, 7, 7)]
    assert p.records == 3 and p.malformed == 2 and p.bytes_skipped == 4


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.tuples(*[st.integers(-30000, 30000)] * 6), min_size=1, max_size=20),
       cuts=st.lists(st.integers(1, 30), min_size=1, max_size=20))
def test_text_parser_any_chunking(values: list[tuple[int, ...]], cuts: list[int]) -> None:
    wrenches = [Wrench(*(v / 100 for v in row[:3]), *(v / 1000 for v in row[3:])) for row in values]
    blob = b"".join(format_urcap_wrench(w) for w in wrenches)
    p = UrcapStreamParser()
    out: list[Wrench] = []
    pos = k = 0
    while pos < len(blob):
        out += p.feed(blob[pos : pos + cuts[k % len(cuts)]])
        pos += cuts[k % len(cuts)]
        k += 1
    assert out == wrenches and p.malformed == 0


@pytest.fixture
def double() -> Iterator[FT300Double]:
    with FT300Double(ConstantWrench(TRUE), seed=9, noise=False, bias=Wrench(-10.0, 5.0, 30.0, 0, 0, 0)) as d:
        yield d


def test_urcap_identity_stream_and_zero(double: FT300Double, collector: Collector) -> None:
    assert double.urcap_stream_port and double.urcap_command_port
    with FT300.urcap("127.0.0.1", stream_port=double.urcap_stream_port,
                     command_port=double.urcap_command_port) as ft:
        assert (ft.identity.firmware, ft.identity.serial_number, ft.identity.year) == ("FTS-3.0.4", "FTS-0042", 2019)
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(30)
        first = collector.samples[0].wrench
        assert first.fx == pytest.approx(TRUE.fx - 10.0, abs=0.05)
        assert first.fz == pytest.approx(TRUE.fz + 30.0, abs=0.05)
        offset = ft.zero(20)
        assert offset.fz == pytest.approx(TRUE.fz + 30.0, abs=0.05)
        assert ft.zeroed(collector.samples[-1]).fz == pytest.approx(0.0, abs=0.05)
        # The URCap's own zero (SET ZRO) shifts what it serves.
        assert isinstance(ft.backend, UrcapBackend)
        ft.backend.hardware_zero()
        n = len(collector.samples)
        assert collector.wait_count(n + 20)
        assert abs(collector.samples[-1].wrench.fz) < 0.05
        with pytest.raises(DeviceFault, match="unknown command"):
            ft.backend.command("GET XYZ")
        assert ft.counters.frames >= 50 and ft.counters.malformed_records == 0


def test_urcap_stream_reconnects(double: FT300Double, collector: Collector) -> None:
    events: Recorder[StallEvent] = Recorder()
    with FT300.urcap("127.0.0.1", stream_port=double.urcap_stream_port or 0,
                     command_port=double.urcap_command_port or 0) as ft:
        ft.on_stall(events)
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(10)
        double.urcap.drop_clients()  # type: ignore[union-attr]
        assert events.wait_for(lambda ev: any("disconnected" in e.reason for e in ev), timeout=5)
        n = len(collector.samples)
        assert collector.wait_count(n + 20)
        assert ft.counters.reconnects >= 1


def test_urcap_unreachable_is_a_clear_error() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening: connection refused
        with pytest.raises(RigConnectionError, match=f"127.0.0.1:{port}.*URCap"):
            FT300.urcap("127.0.0.1", stream_port=port, command_port=port).open()
