"""``port = "auto"``: find the FT300 among the OS's serial ports without disturbing anything else plugged in.

Only ports that can be an FT300's adapter are probed: USB serial bridges (the chips USB RS-485 adapters are built on,
recognised by USB vendor id, or a description that says RS-485).  A built-in UART, a modem, a CDC-ACM board (an
Arduino, a 3-D printer) is never opened.  A probed port is first only listened to: a port that already talks is
either an FT300 streaming (valid stream frames: only then is it jammed) or another device (left alone, never written
to).  A silent port gets one Modbus read of the firmware register, which an FT300 answers with ``F…``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable, Sequence
from typing import Protocol

from pcnl_rig.drivers.ft300 import codec
from pcnl_rig.drivers.ft300.identity import is_ft300_firmware
from pcnl_rig.drivers.ft300.serial_session import SerialSession
from pcnl_rig.drivers.ft300.stream_parser import StreamParser
from pcnl_rig.errors import RigConnectionError, RigError

log = logging.getLogger(__name__)

#: USB vendor ids of the USB–serial bridge chips RS-485 adapters use.  Robotiq's ACC-ADT-USB-RS485 shows up as an
#: FTDI device (/dev/ttyUSB*) in its manual's Linux set-up; the others cover third-party adapters.
USB_SERIAL_VENDORS = {0x0403: "FTDI", 0x10C4: "Silicon Labs CP210x", 0x067B: "Prolific PL2303", 0x1A86: "WCH CH34x",
                      0x04E2: "Exar/MaxLinear"}
_DESCRIPTION_HINTS = ("rs485", "rs-485", "rs 485", "robotiq")
#: Listening time before anything is written: 15 frames of a streaming sensor.
LISTEN_S = 0.15


class PortInfo(Protocol):
    """What pyserial's ``list_ports`` says about a port (``serial.tools.list_ports_common.ListPortInfo``)."""

    device: str
    vid: int | None
    description: str
    manufacturer: str | None
    product: str | None


def adapter_ports(ports: Iterable[PortInfo]) -> list[str]:
    """The devices among ``ports`` that can be an FT300's USB RS-485 adapter, in name order."""
    found = []
    for p in ports:
        text = " ".join(t for t in (p.description, p.manufacturer, p.product) if t).lower()
        if (p.vid is not None and p.vid in USB_SERIAL_VENDORS) or any(h in text for h in _DESCRIPTION_HINTS):
            found.append(p.device)
    return sorted(found)


def candidate_ports() -> tuple[list[str], list[str]]:
    """(ports that can be an FT300 adapter, every serial port the OS lists)."""
    from serial.tools import list_ports

    listed = list(list_ports.comports())
    return adapter_ports(listed), sorted(p.device for p in listed)


def probe(port: str, *, baudrate: int = 19200, slave_id: int = codec.SLAVE_ID, listen_s: float = LISTEN_S) -> None:
    """Return if an FT300 answers on ``port``; a streaming one is jammed, anything else is never written to.

    :raises RigError: not an FT300 (the message says what was seen).
    """
    session = SerialSession(port, baudrate=baudrate, slave_id=slave_id, retries=0, jam_timeout_s=1.0)
    try:
        session.link.open()
        heard = bytearray()
        end = time.monotonic() + listen_s
        while (left := end - time.monotonic()) > 0:
            heard += session.link.read_some(left)
        if heard:
            frames = StreamParser().feed(heard)
            if len(frames) < 2:
                raise RigConnectionError(f"another device talks on it ({len(heard)} bytes in {listen_s:g} s, no FT300 "
                                         "stream frames): left alone")
            regs = session.jam()  # an FT300 streaming: now it may be jammed
        else:
            regs = session.modbus_read(codec.REG_FIRMWARE, 3)
        if not regs or not is_ft300_firmware(regs[0]):
            raise RigConnectionError("a Modbus device answers, but not as an FT300")
    finally:
        session.disconnect()


def find_ft300_port(candidates: Sequence[str] | None = None, *, baudrate: int = 19200,
                    slave_id: int = codec.SLAVE_ID, listen_s: float = LISTEN_S) -> str:
    """Probe ports for an FT300 (see the module docstring) and return the first that is one.

    :param candidates: ports to try; default: the USB serial adapters the OS lists (:func:`candidate_ports`).
    :raises RigConnectionError: none is; the message lists every port tried and why, or the ports left out.
    """
    if candidates is None:
        ports, listed = candidate_ports()
        if not ports:
            others = f" (it lists {', '.join(listed)}, none a USB serial adapter)" if listed else ""
            raise RigConnectionError(f"no FT300 found: no USB RS-485 adapter among the OS's serial ports{others}; "
                                     "plug in the adapter, or set ft300.port to the device path")
    else:
        ports = list(candidates)
    tried = []
    for port in ports:
        try:
            probe(port, baudrate=baudrate, slave_id=slave_id, listen_s=listen_s)
        except RigError as err:
            tried.append(f"{port} ({err})")
            continue
        log.info("FT300 found on %s", port)
        return port
    raise RigConnectionError("no FT300 found; ports tried: " + "; ".join(tried)
                             + ". Check the sensor's power and the adapter, or set ft300.port explicitly")
