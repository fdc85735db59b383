"""One serial line to an FT300 in command mode: the jam that stops a stream, and Modbus RTU transactions.

A jam is 50 × 0xFF, again while bytes keep coming, until the line is silent for ``silence_s``, then ``settle_s`` before
Modbus — Robotiq's own sequence — and it only counts once a Modbus read of the firmware register is answered: silence
alone can be a host that was busy, not a sensor that stopped.  Its own module because both the backend
(:mod:`.serial_backend`, on every connect) and the port probe (:mod:`.port_probe`, on each candidate port) talk
this way.
"""

from __future__ import annotations

import threading
import time

from pcnl_rig.drivers.ft300 import codec
from pcnl_rig.drivers.ft300.serial_link import SerialLink
from pcnl_rig.drivers.ft300.stream_parser import StreamParser
from pcnl_rig.errors import DecodeError, DeviceFault, ProtocolError, RigConnectionError, RigError, RigTimeoutError

JAM = bytes([codec.JAM_BYTE]) * 50


class SerialSession:
    """Jam and Modbus over one serial port (opened by the owner: ``session.link.open()``).

    :param port: device path or pyserial URL.
    :param reply_timeout_s: how long a Modbus reply may take (the sensor answers in a few ms; 19200 baud).
    :param retries: extra attempts of a Modbus request after a timeout or a corrupted reply.
    :param silence_s: quiet time after a jam before the Modbus read that confirms the stream stopped.
    :param settle_s: wait after the jam before talking Modbus.
    :param jam_timeout_s: how long a jam may go on before it gives up on a sensor that keeps streaming.
    """

    #: When set (the owner is closing), jam rounds end early with a RigConnectionError.
    cancel: threading.Event | None = None

    def __init__(self, port: str, *, baudrate: int = 19200, slave_id: int = codec.SLAVE_ID,
                 reply_timeout_s: float = 0.2, retries: int = 2, silence_s: float = 0.08, settle_s: float = 0.1,
                 jam_timeout_s: float = 2.0) -> None:
        self.address = port
        self.link = SerialLink(port, baudrate=baudrate)
        self.slave_id = slave_id
        self.reply_timeout_s = reply_timeout_s
        self.retries = retries
        self.silence_s = silence_s
        self.settle_s = settle_s
        self.jam_timeout_s = jam_timeout_s
        self.parser = StreamParser()
        self._extra = {"jams": 0, "jam_rounds": 0, "jam_bytes_discarded": 0, "modbus_retries": 0}

    def disconnect(self) -> None:
        self.link.close()

    def jam(self, timeout_s: float | None = None) -> tuple[int, ...]:
        """Stop a stream and confirm it stopped, within ``timeout_s`` (default ``jam_timeout_s``).

        50 × 0xFF, again while bytes keep coming, until the line is silent for ``silence_s``; ``settle_s``; then a
        Modbus read of the firmware register must be answered, else all of it again.

        :returns: the firmware registers (empty when the sensor answered with a Modbus exception: it listens).
        :raises RigTimeoutError: the line is silent and nothing answers Modbus (after ``retries`` more tries): no
            sensor, another slave id, or a wrong baud rate.
        :raises DeviceFault: still no Modbus answer by the deadline (the sensor keeps streaming).
        """
        deadline = time.monotonic() + (self.jam_timeout_s if timeout_s is None else timeout_s)
        self._extra["jams"] += 1
        why = "the line never went silent"
        unanswered = 0
        while time.monotonic() < deadline:
            if self._jam_until_silent(deadline):
                settle = min(self.settle_s, deadline - time.monotonic())
                if settle > 0:
                    time.sleep(settle)  # protocol timing (Robotiq waits too), not synchronisation
                self._extra["jam_bytes_discarded"] += len(self.link.read_some(0))
                self.link.discard_input()
                self.parser.reset()
                try:
                    regs = self._confirm(deadline)
                except RigTimeoutError:
                    unanswered += 1
                    if unanswered > self.retries:
                        raise
                    continue
                if regs is not None:
                    return regs
                why = "bytes that are no Modbus reply keep coming"
        raise DeviceFault(f"the FT300 on {self.address} did not return to command mode within "
                          f"{self.jam_timeout_s if timeout_s is None else timeout_s:g} s of jamming ({why}); "
                          "check the wiring, or power-cycle the sensor")

    def _check_cancel(self) -> None:
        if self.cancel is not None and self.cancel.is_set():
            raise RigConnectionError(f"FT300 on {self.address}: cancelled (the driver is closing)")

    def _jam_until_silent(self, deadline: float) -> bool:
        """Write jams until a full ``silence_s`` passes without a byte (True), or the deadline (False)."""
        # A jam takes 26 ms on the line at 19200 baud: bytes that arrive before then may be a frame already in
        # flight, so only bytes after it call for another jam (and the line is never flooded with 0xFF).
        wire_s = len(JAM) * 10 / self.link.baudrate
        while time.monotonic() < deadline:
            self._check_cancel()
            self._extra["jam_rounds"] += 1
            self.link.write(JAM)
            sent = time.monotonic()
            while True:
                wait = min(self.silence_s, deadline - time.monotonic())
                if wait <= 0:
                    return False
                chunk = self.link.read_some(wait)
                if not chunk:
                    return wait >= self.silence_s
                self._extra["jam_bytes_discarded"] += len(chunk)
                if time.monotonic() - sent >= wire_s:
                    break
        return False

    def _confirm(self, deadline: float) -> tuple[int, ...] | None:
        """The firmware registers if the sensor answers Modbus now (empty for an exception reply); None when what
        comes back is no reply (stream bytes: it still streams).

        :raises RigTimeoutError: nothing came back at all.
        """
        request = codec.ReadRequest(codec.REG_FIRMWARE, 3, self.slave_id)
        timeout = min(self.reply_timeout_s, max(0.01, deadline - time.monotonic()))
        try:
            return codec.decode_read_reply(self._transaction(request, retries=0, timeout_s=timeout), request)
        except DeviceFault:
            return ()  # a Modbus exception reply: the sensor is listening
        except ProtocolError:
            return None

    def _transaction(self, request: codec.Request, *, retries: int | None = None,
                     timeout_s: float | None = None) -> bytes:
        reply_timeout = self.reply_timeout_s if timeout_s is None else timeout_s
        last: RigError | None = None
        for attempt in range((self.retries if retries is None else retries) + 1):
            if attempt:
                self._extra["modbus_retries"] += 1
            self.link.discard_input()
            self.link.write(request.encode())
            head = self.link.read_exact(5, reply_timeout)
            if len(head) < 5:
                last = RigTimeoutError(
                    f"the FT300 on {self.address} did not answer a Modbus request (slave {self.slave_id}, register "
                    f"{request.address}) within {reply_timeout:g} s; check power, wiring, baud rate "
                    f"{self.link.baudrate} and that the sensor is not streaming")
                continue
            frame = head
            if not codec.reply_is_exception(head):
                frame += self.link.read_exact(request.reply_length - 5, reply_timeout)
            try:
                if isinstance(request, codec.ReadRequest):
                    codec.decode_read_reply(frame, request)
                else:
                    codec.decode_write_reply(frame, request)
            except DecodeError as err:  # line noise (or stream bytes): worth another try
                last = err
                continue
            return frame
        assert last is not None
        raise last

    def modbus_read(self, address: int, count: int) -> tuple[int, ...]:
        """Read holding registers (command mode only).

        :raises RigTimeoutError, DecodeError: no valid reply after the retries.
        :raises DeviceFault: the sensor answered with a Modbus exception.
        """
        request = codec.ReadRequest(address, count, self.slave_id)
        return codec.decode_read_reply(self._transaction(request), request)
