"""Read an MCAP file record by record, in file order, surviving a truncated tail.

A file whose writer was killed has no summary or footer, and its last record may be cut short.  This scanner walks
the data section (chunks are decompressed and their messages parsed with ``struct``, which is much faster than
building one record object per message), keeps everything up to the first damaged record, and says where and why it
stopped.  Files written by other tools (unchunked messages, other compressions) read the same way.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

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
    p = Path(path)
    out = ScanResult(file_size=p.stat().st_size)
    with open(p, "rb") as f:
        _scan_stream(f, out)
    return out


def _scan_stream(f: BinaryIO, out: ScanResult) -> None:
    reader = StreamReader(f, emit_chunks=True, record_size_limit=out.file_size + 1)
    records: Iterator[object] = reader.records
    first = True
    while True:
        try:
            rec = next(records)
        except StopIteration:
            break
        except Exception as err:  # a truncated or damaged tail: keep what came before it
            if first:
                raise
            out.stop_reason = f"{type(err).__name__} after {out.bytes_read} of {out.file_size} bytes"
            break
        first = False
        out.bytes_read = f.tell()
        if isinstance(rec, Chunk):
            try:
                _parse_chunk(_decompress(rec), out)
            except Exception as err:
                out.stop_reason = f"damaged chunk at about byte {out.bytes_read}: {err}"
                break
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
            break
        elif isinstance(rec, Message):
            out.messages.setdefault(rec.channel_id, []).append((rec.log_time, rec.publish_time, rec.sequence,
                                                                 rec.data))
    if not out.complete and not out.stop_reason:
        out.stop_reason = f"file ends after {out.file_size} bytes without a footer"
