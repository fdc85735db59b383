"""The FT300 on its own serial line (USB RS-485 adapter): Modbus RTU for commands, the 16-byte stream for data.

Start-up is robust to a sensor left streaming by a previous program: :meth:`SerialBackend.connect` always jams first
(:mod:`.serial_session`: until the line is silent and a Modbus read of the firmware register is answered).
"""

from __future__ import annotations

import logging
import time

from pcnl_rig.drivers.ft300 import codec
from pcnl_rig.drivers.ft300.backend import FT300Backend
from pcnl_rig.drivers.ft300.identity import FT300Identity, decode_firmware, decode_serial, is_ft300_firmware
from pcnl_rig.drivers.ft300.port_probe import find_ft300_port
from pcnl_rig.drivers.ft300.serial_link import SerialLink
from pcnl_rig.drivers.ft300.serial_session import SerialSession
from pcnl_rig.errors import DecodeError, DeviceFault, ProtocolError, RigConnectionError
from pcnl_rig.records import Wrench

log = logging.getLogger(__name__)


class SerialBackend(SerialSession, FT300Backend):
    """Modbus + stream over one serial port.

    :param port: device path, pyserial URL, or ``"auto"`` (probe the OS's serial ports on every connect, since a
        replugged adapter may come back under another name).
    The other parameters are the link's settings and timings, as for
    :class:`~pcnl_rig.drivers.ft300.serial_session.SerialSession`.
    """

    def __init__(self, port: str, *, baudrate: int = 19200, slave_id: int = codec.SLAVE_ID,
                 reply_timeout_s: float = 0.2, retries: int = 2, silence_s: float = 0.08, settle_s: float = 0.1,
                 jam_timeout_s: float = 2.0) -> None:
        super().__init__(port, baudrate=baudrate, slave_id=slave_id, reply_timeout_s=reply_timeout_s,
                         retries=retries, silence_s=silence_s, settle_s=settle_s, jam_timeout_s=jam_timeout_s)
        self.requested_port = port

    # -------------------------------------------------------------------------------------------------- commands
    def connect(self) -> None:
        if self.requested_port == "auto" and not self.link.is_open:
            port = find_ft300_port(baudrate=self.link.baudrate, slave_id=self.slave_id)
            self.link = SerialLink(port, baudrate=self.link.baudrate)
            self.address = f"{port} (auto)"
        self.link.open()
        regs = self.jam()
        if not regs or not is_ft300_firmware(regs[0]):
            shown = f"0x{regs[0]:04X}" if regs else "a Modbus exception"
            raise RigConnectionError(
                f"the device on {self.address} answers as Modbus slave {self.slave_id} but its firmware register "
                f"gives {shown}, not an FT300's; check the port")

    def read_identity(self) -> FT300Identity:
        firmware = decode_firmware(self.modbus_read(codec.REG_FIRMWARE, 3))
        serial_number = decode_serial(self.modbus_read(codec.REG_SERIAL, 4))
        year = self.modbus_read(codec.REG_YEAR, 1)[0]
        return FT300Identity(firmware, serial_number, year)

    def poll_wrench(self) -> Wrench:
        """One reading of registers 180–185 (command mode, not while streaming)."""
        return codec.counts_to_wrench(codec.registers_to_counts(self.modbus_read(codec.REG_FORCE, 6)))

    # ---------------------------------------------------------------------------------------------------- stream
    def start_stream(self) -> None:
        request = codec.WriteRequest(codec.REG_STREAM, (codec.STREAM_START,), self.slave_id)
        self.link.discard_input()
        self.parser.reset()
        self.link.write(request.encode())
        echo = self.link.read_exact(8, self.reply_timeout_s)
        try:
            codec.decode_write_reply(echo, request)
            return
        except DecodeError:
            pass  # a damaged echo: the frames that follow tell whether the stream started
        except (DeviceFault, ProtocolError) as err:
            raise DeviceFault(f"the FT300 on {self.address} refused to start streaming: {err}") from err
        self.parser.feed(echo)
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            if self.parser.feed(self.link.read_some(0.05)):
                return
        raise ProtocolError(f"the FT300 on {self.address} did not confirm the stream start and sends no frames")

    def read_wrenches(self, timeout_s: float) -> list[Wrench]:
        return [codec.counts_to_wrench(c) for c in self.parser.feed(self.link.read_some(timeout_s))]

    def stop_stream(self, timeout_s: float) -> None:
        self.jam(timeout_s)

    def counters(self) -> dict[str, int]:
        return {**self.parser.counters.as_dict(), **self._extra}
