"""The FT300's identity registers (500–514), both ways: registers → :class:`FT300Identity` and back (for the double).

Layout (Robotiq's driver formats them with ``"%c%c%c-%hhu.%hhu.%hhu"`` and ``"%c%c%c-%.4lu"``):

- 500–502, six bytes big-endian: three ASCII characters, then major, minor, patch → ``"FTS-3.0.4"``.
  A sensor is recognised when the high byte of register 500 is ``'F'``.
- 510–511, four bytes: three ASCII characters (the fourth byte is ignored); 512 low word + 513 high word: a 32-bit
  number → ``"FTS-0042"``.
- 514: the production year.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pcnl_rig.errors import ProtocolError


@dataclass(frozen=True, slots=True)
class FT300Identity:
    """What the sensor says it is."""

    firmware: str
    serial_number: str
    year: int


def _chars(words: Sequence[int]) -> bytes:
    return b"".join(bytes([(w >> 8) & 0xFF, w & 0xFF]) for w in words)


def _printable(raw: bytes, what: str) -> str:
    if not all(0x20 <= b < 0x7F for b in raw):
        raise ProtocolError(f"FT300 {what} registers hold non-text bytes {raw.hex(' ')}: not an FT300?")
    return raw.decode("ascii")


def is_ft300_firmware(reg500: int) -> bool:
    """True when the high byte of register 500 is ``'F'`` (how Robotiq's driver recognises a sensor)."""
    return (reg500 >> 8) == ord("F")


def decode_firmware(regs: Sequence[int]) -> str:
    """Registers 500–502 → ``"FTS-3.0.4"``."""
    raw = _chars(regs[:3])
    return f"{_printable(raw[:3], 'firmware')}-{raw[3]}.{raw[4]}.{raw[5]}"


def decode_serial(regs: Sequence[int]) -> str:
    """Registers 510–513 → ``"FTS-0042"``."""
    raw = _chars(regs[:2])
    number = regs[2] | (regs[3] << 16)
    return f"{_printable(raw[:3], 'serial number')}-{number:04d}"


def encode_identity(prefix: str, version: tuple[int, int, int], serial_prefix: str, serial: int,
                    year: int) -> dict[int, int]:
    """The register map (address → value) of registers 500–502 and 510–514 (used by the simulated sensor)."""
    fw = prefix.encode("ascii")[:3].ljust(3, b" ") + bytes(version)
    sn = serial_prefix.encode("ascii")[:3].ljust(3, b" ") + b"\x00"
    regs = {500 + k: (fw[2 * k] << 8) | fw[2 * k + 1] for k in range(3)}
    regs.update({510 + k: (sn[2 * k] << 8) | sn[2 * k + 1] for k in range(2)})
    regs[512] = serial & 0xFFFF
    regs[513] = (serial >> 16) & 0xFFFF
    regs[514] = year
    return regs
