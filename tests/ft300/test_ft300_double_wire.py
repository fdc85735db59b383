"""The simulated sensor on the wire, seen through raw pyserial and the driver's backend (not the facade)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import serial

from pcnl_rig.drivers.ft300 import codec
from pcnl_rig.drivers.ft300.serial_backend import SerialBackend
from pcnl_rig.drivers.ft300.stream_parser import StreamParser
from pcnl_rig.errors import DeviceFault, RigTimeoutError
from pcnl_rig.records import Wrench
from pcnl_rig.sim_doubles.ft300 import ConstantWrench, FT300Double


@pytest.fixture
def double() -> Iterator[FT300Double]:
    with FT300Double(ConstantWrench(Wrench(fz=-3.0)), seed=1, urcap=False, noise=False, bias=Wrench()) as d:
        yield d


def test_exception_reply_for_an_unknown_register(double: FT300Double) -> None:
    backend = SerialBackend(double.port_path)
    try:
        backend.connect()
        with pytest.raises(DeviceFault, match=r"register 300.*illegal data address"):
            backend.modbus_read(300, 2)
        assert backend.modbus_read(codec.REG_YEAR, 1) == (2019,)  # and it keeps answering
    finally:
        backend.disconnect()


def test_a_read_of_some_force_registers_gets_the_live_values(double: FT300Double) -> None:
    # Registers 180–185 hold the live wrench whatever the read's first register: Fz alone, the torques alone.
    backend = SerialBackend(double.port_path)
    try:
        backend.connect()
        fz = codec.counts_to_registers(codec.wrench_to_counts(Wrench(fz=-3.0)))[2]
        assert backend.modbus_read(codec.REG_FORCE + 2, 1) == (fz,)
        assert backend.modbus_read(codec.REG_FORCE + 3, 3) == (0, 0, 0)
        assert backend.modbus_read(codec.REG_FORCE + 1, 3) == (0, fz, 0)
    finally:
        backend.disconnect()


def test_another_slave_id_gets_silence(double: FT300Double) -> None:
    backend = SerialBackend(double.port_path, slave_id=8, retries=0)
    try:
        with pytest.raises(RigTimeoutError, match="slave 8"):
            backend.connect()
    finally:
        backend.disconnect()


def test_streaming_sensor_ignores_modbus_and_stops_on_the_jam(double: FT300Double) -> None:
    with serial.Serial(double.port_path, 19200, timeout=1.0) as port:
        port.write(codec.START_STREAM.encode())
        assert port.read(8) == bytes.fromhex("09 10 01 9A 00 01 21 52")
        parser = StreamParser()
        port.write(codec.READ_WRENCH.encode())  # ignored in stream mode: only frames come back
        frames = []
        while len(frames) < 20:
            frames += parser.feed(port.read(16))
        assert parser.counters.bytes_skipped == 0 and parser.counters.crc_failures == 0
        assert all(codec.counts_to_wrench(f) == Wrench(fz=-3.0) for f in frames)
        port.write(b"\xff" * 16)
        # After the jam the line goes quiet (a frame may still be on its way) and Modbus answers again.
        port.timeout = 0.2
        deadline = time.monotonic() + 10.0  # bounds a sensor that ignored the jam: it would stream forever
        while port.read(16):
            assert time.monotonic() < deadline, "the sensor kept streaming after 16 bytes of 0xFF"
        assert not double.streaming
        port.write(codec.READ_YEAR.encode())
        assert port.read(7) == codec.encode_read_reply([2019])
