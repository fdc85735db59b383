"""Read an MCAP file record by record, in file order, surviving a truncated tail.

A file whose writer was killed has no summary or footer, and its last record may be cut short.  This scanner walks
the data section (chunks are decompressed and their messages parsed with ``struct``, which is much faster than
building one record object per message), keeps everything up to the first damaged record, and says where and why it
stopped.  Files written by other tools (unchunked messages, other compressions) read the same way.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema

MCAP_MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<HIQQ")
_REC_HEAD = struct.Struct("<BQ")


@dataclass(slots=True)
class ScanResult:
    """Everything a scan found.

    :param messages: channel id → list of (log_time ns, publish_time ns, sequence, payload), in file order.
    :param complete: the footer was reached (the writer finished the file).
    :param stop_reason: why the scan stopped early, if it did.
    """

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, list[tuple[int, int, int, bytes]]] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False
    chunks: int = 0
    stop_reason: str = ""
    bytes_read: int = 0
    file_size: int = 0

    @property
    def message_count(self) -> int:
        return sum(len(v) for v in self.messages.values())


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(chunk.data))
    if chunk.compression == "":
        return bytes(chunk.data)
    raise McapError(f"unsupported chunk compression {chunk.compression!r}")


def _parse_chunk(data: bytes, out: ScanResult) -> None:
    """Parse the records inside one decompressed chunk into ``out``."""
    off = 0
    n = len(data)
    messages = out.messages
    unpack_rec = _REC_HEAD.unpack_from
    unpack_msg = _MSG_HEAD.unpack_from
    while off + 9 <= n:
        op, length = unpack_rec(data, off)
        body = off + 9
        end = body + length
        if end > n:
            raise McapError("record runs past the end of its chunk")
        if op == Opcode.MESSAGE:
            cid, seq, log_time, pub_time = unpack_msg(data, body)
            lst = messages.get(cid)
            if lst is None:
                lst = messages[cid] = []
            lst.append((log_time, pub_time, seq, data[body + 22:end]))
        elif op == Opcode.CHANNEL:
            ch = Channel.read(ReadDataStream(BytesIO(data[body:end])))
            out.channels[ch.id] = ch
        elif op == Opcode.SCHEMA:
            sc = Schema.read(ReadDataStream(BytesIO(data[body:end])))
            out.schemas[sc.id] = sc
        off = end


def scan(path: str | Path) -> ScanResult:
    """Scan ``path`` from start to end (or to the first damaged record).

    :raises McapError: the file is not an MCAP file at all (bad magic).
    :raises OSError: the file cannot be read.
    """
    data = Path(path).read_bytes()
    out = ScanResult(file_size=len(data))
    _scan_bytes(data, out)
    return out


#: Top-level records worth parsing; the rest (message and chunk indexes, statistics, summary offsets) are skipped.
_READERS: dict[int, Callable[[ReadDataStream], object]] = {
    Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read,
    Opcode.METADATA: Metadata.read, Opcode.ATTACHMENT: Attachment.read, Opcode.FOOTER: Footer.read,
}


def _scan_bytes(data: bytes, out: ScanResult) -> None:
    if data[:8] != MCAP_MAGIC:
        raise McapError("not an MCAP file (bad magic)")
    off, n = 8, len(data)
    view = memoryview(data)
    while True:
        if off + 9 > n:
            out.stop_reason = f"file ends after {n} bytes without a footer"
            break
        op, length = _REC_HEAD.unpack_from(data, off)
        body, end = off + 9, off + 9 + length
        if end > n:
            out.stop_reason = f"last record (opcode {op:#04x}) cut short at byte {n} of {end}"
            break
        try:
            if op == Opcode.MESSAGE:
                cid, seq, log_time, pub_time = _MSG_HEAD.unpack_from(data, body)
                out.messages.setdefault(cid, []).append((log_time, pub_time, seq, data[body + 22:end]))
            elif op in _READERS:
                rec = _READERS[op](ReadDataStream(BytesIO(view[body:end])))
                if isinstance(rec, Chunk):
                    _parse_chunk(_decompress(rec), out)
                    out.chunks += 1
                elif isinstance(rec, Schema):
                    out.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    out.channels[rec.id] = rec
                elif isinstance(rec, Metadata):
                    out.metadata.append(rec)
                elif isinstance(rec, Attachment):
                    out.attachments.append(rec)
                elif isinstance(rec, Footer):
                    out.complete = True
                    out.bytes_read = end
                    break
        except Exception as err:  # a damaged record: keep everything before it
            out.stop_reason = f"damaged record (opcode {op:#04x}) at byte {off}: {type(err).__name__}: {err}"
            break
        off = end
        out.bytes_read = off
