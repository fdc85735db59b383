"""Foxglove's protobuf schemas for ``foxglove.PoseInFrame`` and ``foxglove.Log``, encoded and decoded by hand.

These two topics are written as protobuf (not JSON) because rerun's MCAP reader turns protobuf foxglove messages into
its own types (3-D poses, text logs), while JSON channels reach it only as raw blobs; Foxglove reads either.  The
schemas are small and fixed, so a few lines of wire format replace a dependency on ``protobuf``: the schema record is
a ``FileDescriptorSet`` built here, matching the field numbers of Foxglove's ``.proto`` files.  ``PoseInFrame``
carries one extra field (15, ``t_mono_ns``): readers that do not know it skip it, as protobuf intends.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

# ----------------------------------------------------------------------------------------------- wire format
_DOUBLE = struct.Struct("<d")
_FIXED32 = struct.Struct("<I")
_U64 = (1 << 64) - 1


def _varint(n: int) -> bytes:
    n &= _U64  # negative int64 values are sent as their two's complement, 10 bytes
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint((field << 3) | wire_type)


def _ld(field: int, data: bytes | str) -> bytes:
    raw = data.encode() if isinstance(data, str) else data
    return _key(field, 2) + _varint(len(raw)) + raw


def _vi(field: int, n: int) -> bytes:
    return _key(field, 0) + _varint(n)


def _read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift >= 70:
            raise ValueError("varint too long")


def _signed64(n: int) -> int:
    return n - (1 << 64) if n >= 1 << 63 else n


# ----------------------------------------------------------------------------------------------- descriptors
_T_DOUBLE, _T_INT64, _T_INT32, _T_FIXED32, _T_STRING, _T_MESSAGE, _T_ENUM = 1, 3, 5, 7, 9, 11, 14


def _field(name: str, number: int, typ: int, type_name: str = "") -> bytes:
    out = _ld(1, name) + _vi(3, number) + _vi(4, 1) + _vi(5, typ)
    if type_name:
        out += _ld(6, type_name)
    return out + _ld(10, name)


def _message(name: str, fields: list[bytes], enums: tuple[bytes, ...] = ()) -> bytes:
    return _ld(1, name) + b"".join(_ld(2, f) for f in fields) + b"".join(_ld(4, e) for e in enums)


def _enum(name: str, values: list[tuple[str, int]]) -> bytes:
    return _ld(1, name) + b"".join(_ld(2, _ld(1, n) + _vi(2, v)) for n, v in values)


def _file(name: str, package: str, messages: list[bytes], deps: tuple[str, ...] = ()) -> bytes:
    return (_ld(1, name) + _ld(2, package) + b"".join(_ld(3, d) for d in deps)
            + b"".join(_ld(4, m) for m in messages) + _ld(12, "proto3"))


_TIMESTAMP_FILE = _file("google/protobuf/timestamp.proto", "google.protobuf",
                        [_message("Timestamp", [_field("seconds", 1, _T_INT64), _field("nanos", 2, _T_INT32)])])
_POSE_FILE = _file("foxglove/PoseInFrame.proto", "foxglove", [
    _message("Vector3", [_field(c, i + 1, _T_DOUBLE) for i, c in enumerate("xyz")]),
    _message("Quaternion", [_field(c, i + 1, _T_DOUBLE) for i, c in enumerate("xyzw")]),
    _message("Pose", [_field("position", 1, _T_MESSAGE, ".foxglove.Vector3"),
                      _field("orientation", 2, _T_MESSAGE, ".foxglove.Quaternion")]),
    _message("PoseInFrame", [_field("timestamp", 1, _T_MESSAGE, ".google.protobuf.Timestamp"),
                             _field("frame_id", 2, _T_STRING), _field("pose", 3, _T_MESSAGE, ".foxglove.Pose"),
                             _field("t_mono_ns", 15, _T_INT64)]),
], deps=("google/protobuf/timestamp.proto",))
_LOG_FILE = _file("foxglove/Log.proto", "foxglove", [
    _message("Log", [_field("timestamp", 1, _T_MESSAGE, ".google.protobuf.Timestamp"),
                     _field("level", 2, _T_ENUM, ".foxglove.Log.Level"), _field("message", 3, _T_STRING),
                     _field("name", 4, _T_STRING), _field("file", 5, _T_STRING), _field("line", 6, _T_FIXED32)],
             enums=(_enum("Level", [("UNKNOWN", 0), ("DEBUG", 1), ("INFO", 2), ("WARNING", 3), ("ERROR", 4),
                                    ("FATAL", 5)]),)),
], deps=("google/protobuf/timestamp.proto",))

#: Schema name → serialized ``FileDescriptorSet`` (the MCAP schema data for encoding ``protobuf``).
DESCRIPTOR_SETS: dict[str, bytes] = {
    "foxglove.PoseInFrame": _ld(1, _TIMESTAMP_FILE) + _ld(1, _POSE_FILE),
    "foxglove.Log": _ld(1, _TIMESTAMP_FILE) + _ld(1, _LOG_FILE),
}


# ----------------------------------------------------------------------------------------------- encoders
def _timestamp(log_time_ns: int) -> bytes:
    sec, nsec = divmod(log_time_ns, 1_000_000_000)
    return _vi(1, sec) + _vi(2, nsec)


#: ``pose`` (field 3) has a fixed layout: position (3 doubles, 27 bytes) and orientation (4 doubles, 36 bytes).
_POSE = struct.Struct("<4sBdBdBd2sBdBdBdBd")
_POSE_HEAD = b"\x1a\x43\x0a\x1b"


def encode_pose_in_frame(log_time_ns: int, frame_id: str, position: tuple[float, float, float],
                         orientation_xyzw: tuple[float, float, float, float], t_mono_ns: int) -> bytes:
    """A ``foxglove.PoseInFrame`` message."""
    (x, y, z), (qx, qy, qz, qw) = position, orientation_xyzw
    pose = _POSE.pack(_POSE_HEAD, 0x09, x, 0x11, y, 0x19, z, b"\x12\x24", 0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw)
    return _ld(1, _timestamp(log_time_ns)) + _ld(2, frame_id) + pose + _vi(15, t_mono_ns)


def encode_log(log_time_ns: int, level: int, message: str, name: str, file: str, line: int) -> bytes:
    """A ``foxglove.Log`` message (``level`` 0–5)."""
    return (_ld(1, _timestamp(log_time_ns)) + _vi(2, level) + _ld(3, message) + _ld(4, name) + _ld(5, file)
            + _key(6, 5) + _FIXED32.pack(line & 0xFFFFFFFF))


# ----------------------------------------------------------------------------------------------- decoders
#: Per message type: field number → (column name, kind, nested spec); the column names match the JSON topics'.
_Spec = dict[int, tuple[str, str, Any]]
_TS_SPEC: _Spec = {1: ("sec", "int64", None), 2: ("nsec", "int64", None)}
_VEC_SPEC: _Spec = {i + 1: (c, "double", None) for i, c in enumerate("xyz")}
_QUAT_SPEC: _Spec = {i + 1: (c, "double", None) for i, c in enumerate("xyzw")}
_POSE_SPEC: _Spec = {1: ("position", "message", _VEC_SPEC), 2: ("orientation", "message", _QUAT_SPEC)}
SPECS: dict[str, _Spec] = {
    "foxglove.PoseInFrame": {1: ("timestamp", "message", _TS_SPEC), 2: ("frame_id", "string", None),
                             3: ("pose", "message", _POSE_SPEC), 15: ("t_mono_ns", "int64", None)},
    "foxglove.Log": {1: ("timestamp", "message", _TS_SPEC), 2: ("level", "int64", None),
                     3: ("message", "string", None), 4: ("name", "string", None), 5: ("file", "string", None),
                     6: ("line", "int64", None)},
}


def _defaults(spec: _Spec, prefix: str, out: dict[str, Any]) -> None:
    # proto3 omits default values on the wire: an absent field reads as 0 / "" (as every protobuf reader does).
    for name, kind, sub in spec.values():
        if kind == "message":
            _defaults(sub, f"{prefix}{name}.", out)
        else:
            out[prefix + name] = "" if kind == "string" else (0.0 if kind == "double" else 0)


def _decode_into(buf: bytes, start: int, end: int, spec: _Spec, prefix: str, out: dict[str, Any]) -> None:
    pos = start
    while pos < end:
        tag, pos = _read_varint(buf, pos)
        field, wire = tag >> 3, tag & 7
        entry = spec.get(field)
        if wire == 0:
            value, pos = _read_varint(buf, pos)
            if entry is not None:
                out[prefix + entry[0]] = _signed64(value)
        elif wire == 1:
            if entry is not None:
                out[prefix + entry[0]] = _DOUBLE.unpack_from(buf, pos)[0]
            pos += 8
        elif wire == 5:
            if entry is not None:
                out[prefix + entry[0]] = _FIXED32.unpack_from(buf, pos)[0]
            pos += 4
        elif wire == 2:
            length, pos = _read_varint(buf, pos)
            if entry is not None:
                name, kind, sub = entry
                if kind == "message":
                    _decode_into(buf, pos, pos + length, sub, f"{prefix}{name}.", out)
                else:
                    out[prefix + name] = buf[pos:pos + length].decode("utf-8", errors="replace")
            pos += length
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
    if pos != end:
        raise ValueError("protobuf message overruns its length")


_POSE_COLUMNS = tuple(f"pose.position.{c}" for c in "xyz") + tuple(f"pose.orientation.{c}" for c in "xyzw")


def _decode_pose_fast(payload: bytes) -> dict[str, Any] | None:
    """Our own writer's layout (timestamp, frame_id, fixed pose, t_mono_ns) with one struct unpack; None otherwise."""
    try:
        if payload[0] != 0x0A:
            return None
        ts_len = payload[1]
        ts_end = 2 + ts_len
        sec, p = _read_varint(payload, 3) if payload[2] == 0x08 else (0, 2)
        nsec, p = _read_varint(payload, p + 1) if p < ts_end and payload[p] == 0x10 else (0, p)
        if p != ts_end or payload[p] != 0x12:
            return None
        flen = payload[p + 1]
        if flen & 0x80:
            return None  # a frame_id of 128 bytes or more: the general decoder handles its longer length
        frame_id = payload[p + 2:p + 2 + flen].decode()
        p += 2 + flen
        v = _POSE.unpack_from(payload, p)
        if v[0] != _POSE_HEAD or v[7] != b"\x12\x24":
            return None
        p += _POSE.size
        if p >= len(payload) or payload[p] != 0x78:
            return None
        t_mono, p = _read_varint(payload, p + 1)
        if p != len(payload):
            return None
    except (IndexError, struct.error, UnicodeDecodeError):
        return None
    out: dict[str, Any] = {"timestamp.sec": sec, "timestamp.nsec": nsec, "frame_id": frame_id}
    out.update(zip(_POSE_COLUMNS, (v[2], v[4], v[6], v[9], v[11], v[13], v[15]), strict=True))
    out["t_mono_ns"] = _signed64(t_mono)
    return out


def decode(schema_name: str, payload: bytes) -> dict[str, Any]:
    """Flattened fields of one message of a schema in :data:`SPECS` (``pose.position.x``, ``timestamp.sec``, …).

    :raises ValueError: malformed message.
    """
    if schema_name == "foxglove.PoseInFrame":
        fast = _decode_pose_fast(payload)
        if fast is not None:
            return fast
    spec = SPECS[schema_name]
    out: dict[str, Any] = {}
    _defaults(spec, "", out)
    _decode_into(payload, 0, len(payload), spec, "", out)
    return out


def _varints(buf: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised varint decode at each ``pos`` (at most 9 bytes, i.e. < 2**63): (values, lengths), or None."""
    window = buf[pos[:, None] + np.arange(9)]
    last = window < 0x80
    if not last.any(axis=1).all():
        return None
    length = last.argmax(axis=1) + 1
    keep = np.arange(9)[None, :] < length[:, None]
    parts = (window & 0x7F).astype(np.uint64) << (np.arange(9, dtype=np.uint64) * np.uint64(7))
    return np.where(keep, parts, np.uint64(0)).sum(axis=1, dtype=np.uint64), length


def decode_pose_columns(payloads: list[bytes]) -> dict[str, Any] | None:
    """Columns of many ``PoseInFrame`` messages of our writer's layout at once (numpy), or None to decode one by one.

    Every structural byte is checked; any message off the expected layout sends the whole batch to the slow path.
    """
    if not payloads:
        return None
    try:
        return _pose_columns(payloads)
    except IndexError:  # a damaged message pointing past the end of the batch
        return None


def _pose_columns(payloads: list[bytes]) -> dict[str, Any] | None:
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=len(payloads))
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    buf = np.frombuffer(b"".join(payloads) + bytes(256), dtype=np.uint8)
    if not ((buf[starts] == 0x0A) & (buf[starts + 2] == 0x08)).all():
        return None
    sec = _varints(buf, starts + 3)
    if sec is None:
        return None
    p_nsec = starts + 3 + sec[1]
    if not (buf[p_nsec] == 0x10).all():
        return None
    nsec = _varints(buf, p_nsec + 1)
    if nsec is None:
        return None
    ts_end = p_nsec + 1 + nsec[1]
    if not ((ts_end == starts + 2 + buf[starts + 1]) & (buf[ts_end] == 0x12) & (buf[ts_end + 1] < 0x80)).all():
        return None
    flen = buf[ts_end + 1].astype(np.int64)
    pose = ts_end + 2 + flen
    fixed = buf[pose[:, None] + np.arange(_POSE.size)]
    key_offsets = (0, 1, 2, 3, 4, 13, 22, 31, 32, 33, 42, 51, 60)
    key_bytes = (0x1A, 0x43, 0x0A, 0x1B, 0x09, 0x11, 0x19, 0x12, 0x24, 0x09, 0x11, 0x19, 0x21)
    if not (fixed[:, key_offsets] == np.array(key_bytes, dtype=np.uint8)).all():
        return None
    after = pose + _POSE.size
    if not (buf[after] == 0x78).all():
        return None
    mono = _varints(buf, after + 1)
    if mono is None or not (after + 1 + mono[1] == starts + lengths).all():
        return None
    cols: dict[str, Any] = {"timestamp.sec": sec[0].astype(np.int64), "timestamp.nsec": nsec[0].astype(np.int64)}
    cols["frame_id"] = [p[int(a - s):int(a - s) + int(n)].decode("utf-8", errors="replace")
                        for p, a, s, n in zip(payloads, ts_end + 2, starts, flen, strict=True)]
    for name, off in zip(_POSE_COLUMNS, (5, 14, 23, 34, 43, 52, 61), strict=True):
        cols[name] = np.ascontiguousarray(fixed[:, off:off + 8]).view("<f8").ravel()
    cols["t_mono_ns"] = mono[0].astype(np.int64)
    return cols
