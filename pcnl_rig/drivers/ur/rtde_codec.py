"""A pure RTDE codec: message records, encode/decode for both directions, recipes and an incremental framer.

No I/O here.  A frame is ``uint16 size`` (the whole frame, header included), ``uint8 type``, payload, all big-endian.
Protocol versions 1 and 2 differ in the output setup (v2 adds the frequency and a recipe id), in output data
packages (v2 starts with the recipe id) and in text messages (v2 carries length-prefixed message and source).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeAlias

from pcnl_rig.errors import DecodeError, ProtocolError

HEADER = struct.Struct(">HB")
HEADER_SIZE = HEADER.size
#: The largest frame the uint16 size field can describe.
MAX_FRAME = 0xFFFF
#: A setup request's name list is limited to this many bytes by the controller.
MAX_NAMES_BYTES = 2048

REQUEST_PROTOCOL_VERSION = ord("V")
GET_URCONTROL_VERSION = ord("v")
TEXT_MESSAGE = ord("M")
DATA_PACKAGE = ord("U")
CONTROL_PACKAGE_SETUP_OUTPUTS = ord("O")
CONTROL_PACKAGE_SETUP_INPUTS = ord("I")
CONTROL_PACKAGE_START = ord("S")
CONTROL_PACKAGE_PAUSE = ord("P")
MESSAGE_TYPES = frozenset(
    (REQUEST_PROTOCOL_VERSION, GET_URCONTROL_VERSION, TEXT_MESSAGE, DATA_PACKAGE, CONTROL_PACKAGE_SETUP_OUTPUTS,
     CONTROL_PACKAGE_SETUP_INPUTS, CONTROL_PACKAGE_START, CONTROL_PACKAGE_PAUSE)
)

#: RTDE type names → (struct codes, number of scalars).
TYPES: dict[str, tuple[str, int]] = {
    "DOUBLE": ("d", 1),
    "UINT32": ("I", 1),
    "INT32": ("i", 1),
    "UINT64": ("Q", 1),
    "UINT8": ("B", 1),
    "BOOL": ("?", 1),
    "VECTOR3D": ("ddd", 3),
    "VECTOR6D": ("dddddd", 6),
    "VECTOR6INT32": ("iiiiii", 6),
    "VECTOR6UINT32": ("IIIIII", 6),
}
#: Type names the controller answers for a name it cannot serve.
NOT_FOUND = "NOT_FOUND"
IN_USE = "IN_USE"

# Text message levels.
LEVEL_EXCEPTION, LEVEL_ERROR, LEVEL_WARNING, LEVEL_INFO = 0, 1, 2, 3

Value: TypeAlias = float | int | bool | tuple[float, ...] | tuple[int, ...]


# --- records -----------------------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class RequestProtocolVersion:
    version: int


@dataclass(frozen=True, slots=True)
class ProtocolVersionReply:
    accepted: bool


@dataclass(frozen=True, slots=True)
class GetURControlVersion:
    pass


@dataclass(frozen=True, slots=True)
class URControlVersion:
    major: int
    minor: int
    bugfix: int
    build: int


@dataclass(frozen=True, slots=True)
class TextMessage:
    message: str
    source: str = ""
    level: int = LEVEL_INFO


@dataclass(frozen=True, slots=True)
class SetupOutputs:
    """Output setup request; ``frequency`` is ``None`` in protocol 1."""

    names: tuple[str, ...]
    frequency: float | None = None


@dataclass(frozen=True, slots=True)
class SetupInputs:
    names: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class SetupReply:
    """Reply to an output or input setup; ``recipe_id`` is ``None`` for a protocol-1 output setup."""

    kind: int
    recipe_id: int | None
    types: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Start:
    pass


@dataclass(frozen=True, slots=True)
class Pause:
    pass


@dataclass(frozen=True, slots=True)
class ControlReply:
    """Reply to start or pause."""

    kind: int
    accepted: bool


@dataclass(frozen=True, slots=True)
class DataPackage:
    """A data package: the recipe id (``None`` for protocol-1 outputs) and the packed fields, still undecoded."""

    recipe_id: int | None
    data: bytes


Message: TypeAlias = (RequestProtocolVersion | ProtocolVersionReply | GetURControlVersion | URControlVersion
                      | TextMessage | SetupOutputs | SetupInputs | SetupReply | Start | Pause | ControlReply
                      | DataPackage)


# --- recipes -----------------------------------------------------------------------------------------------------

class Recipe:
    """A negotiated field list: packs and unpacks data packages with one precompiled struct.

    :param names: variable names, in recipe order.
    :param types: their RTDE type names (from the setup reply).
    :param recipe_id: the id the controller handed out.
    :raises ProtocolError: a type is ``NOT_FOUND``/``IN_USE`` or unknown.
    """

    __slots__ = ("_flatten", "_group", "_slices", "_struct", "names", "recipe_id", "types")

    def __init__(self, names: Sequence[str], types: Sequence[str], recipe_id: int | None = None) -> None:
        if len(names) != len(types):
            raise ProtocolError(f"recipe has {len(names)} names but {len(types)} types")
        codes = []
        slices: list[tuple[int, int]] = []
        pos = 0
        for name, type_name in zip(names, types, strict=True):
            if type_name not in TYPES:
                raise ProtocolError(f"variable {name!r} has no usable type ({type_name})")
            code, count = TYPES[type_name]
            codes.append(code)
            slices.append((pos, count))
            pos += count
        self.names = tuple(names)
        self.types = tuple(types)
        self.recipe_id = recipe_id
        self._struct = struct.Struct(">" + "".join(codes))
        self._slices = tuple(slices)
        self._group = _grouper(self._slices)
        self._flatten = _flattener(self._slices)

    @property
    def size(self) -> int:
        """Bytes of the packed fields (without header or recipe id)."""
        return self._struct.size

    def unpack(self, data: bytes | memoryview, offset: int = 0) -> tuple[Value, ...]:
        """Decode the packed fields (from ``offset`` on) into one value per name (vectors as tuples).

        :raises DecodeError: the data does not have the recipe's size.
        """
        if len(data) - offset != self._struct.size:
            raise DecodeError(f"data package of {len(data) - offset} bytes does not fit the recipe "
                              f"({self._struct.size} bytes)")
        return self._group(self._struct.unpack_from(data, offset))

    def pack(self, values: Sequence[Value]) -> bytes:
        """Encode one value per name (vectors as sequences) into packed fields."""
        try:
            fast = self._flatten(values)
        except TypeError:  # a vector given as an iterator (no len()): the loop below takes any iterable
            fast = None
        if fast is not None:
            try:
                return self._struct.pack(*fast)
            except struct.error:
                pass  # the loop below says what is wrong
        flat: list[object] = []
        for (_, count), value in zip(self._slices, values, strict=True):
            if count == 1:
                flat.append(value)
            else:
                seq = list(value)  # type: ignore[arg-type]
                if len(seq) != count:
                    raise ProtocolError(f"a vector field needs {count} values, got {len(seq)}")
                flat.extend(seq)
        try:
            return self._struct.pack(*flat)
        except struct.error as err:
            raise ProtocolError(f"cannot pack recipe values: {err}") from err


def _grouper(slices: tuple[tuple[int, int], ...]) -> Callable[[tuple[Value, ...]], tuple[Value, ...]]:
    """A function turning the struct's flat scalars into one value per field (vectors as tuples).

    Built once per recipe as a single expression (``lambda f: (f[0], f[1:7], …)``): the receive path runs it for
    every package, at 500 Hz, and a loop over the fields costs several times more.
    """
    parts = [f"f[{start}]" if count == 1 else f"f[{start}:{start + count}]" for start, count in slices]
    return eval(f"lambda f: ({', '.join(parts)},)")  # our own text, from numbers


def _flattener(slices: tuple[tuple[int, int], ...]) -> Callable[[Sequence[Value]], tuple[object, ...] | None]:
    """The inverse of :func:`_grouper`: one value per field → the struct's flat scalars, or None when a count is off.

    The controller double packs every recipe on every cycle; one expression (``(v[0], *v[1], …)`` behind a check
    of every length) costs a fraction of a loop over the fields.  None sends :meth:`Recipe.pack` to its loop,
    which names the field that does not fit.
    """
    checks = [f"len(v) == {len(slices)}"] + [f"len(v[{i}]) == {count}" for i, (_, count) in enumerate(slices)
                                              if count > 1]
    parts = [f"v[{i}]" if count == 1 else f"*v[{i}]" for i, (_, count) in enumerate(slices)]
    return eval(f"lambda v: ({', '.join(parts)},) if {' and '.join(checks)} else None")


# --- framing -----------------------------------------------------------------------------------------------------

def frame(msg_type: int, payload: bytes = b"") -> bytes:
    """One frame: size, type, payload."""
    size = HEADER_SIZE + len(payload)
    if size > MAX_FRAME:
        raise ProtocolError(f"frame of {size} bytes exceeds the RTDE limit of {MAX_FRAME}")
    return HEADER.pack(size, msg_type) + payload


class Framer:
    """Incremental framer: feed it any chunks of a byte stream, get back complete ``(type, payload)`` frames."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, chunk: bytes | memoryview) -> list[tuple[int, bytes]]:
        """Add bytes; return every frame now complete.

        :raises DecodeError: a size field smaller than the header (the stream is corrupt).
        """
        self._buf += chunk
        frames: list[tuple[int, bytes]] = []
        buf = self._buf
        pos = 0
        n = len(buf)
        while n - pos >= HEADER_SIZE:
            size, msg_type = HEADER.unpack_from(buf, pos)
            if size < HEADER_SIZE:
                raise DecodeError(f"RTDE frame size {size} is smaller than the 3-byte header")
            if n - pos < size:
                break
            frames.append((msg_type, bytes(buf[pos + HEADER_SIZE:pos + size])))
            pos += size
        if pos:
            del buf[:pos]
        return frames

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)


# --- encoding ----------------------------------------------------------------------------------------------------

def _names_bytes(names: Sequence[str]) -> bytes:
    data = ",".join(names).encode("ascii")
    if len(data) > MAX_NAMES_BYTES:
        raise ProtocolError(f"the name list is {len(data)} bytes; the controller accepts at most {MAX_NAMES_BYTES}")
    return data


def _short_string(text: str) -> bytes:
    data = text.encode("utf-8")[:255]
    return bytes([len(data)]) + data


def encode(msg: Message, protocol_version: int = 2) -> bytes:
    """Encode one message (either direction) as a frame."""
    if isinstance(msg, RequestProtocolVersion):
        return frame(REQUEST_PROTOCOL_VERSION, struct.pack(">H", msg.version))
    if isinstance(msg, ProtocolVersionReply):
        return frame(REQUEST_PROTOCOL_VERSION, struct.pack(">B", int(msg.accepted)))
    if isinstance(msg, GetURControlVersion):
        return frame(GET_URCONTROL_VERSION)
    if isinstance(msg, URControlVersion):
        return frame(GET_URCONTROL_VERSION, struct.pack(">IIII", msg.major, msg.minor, msg.bugfix, msg.build))
    if isinstance(msg, TextMessage):
        if protocol_version == 1:
            return frame(TEXT_MESSAGE, bytes([msg.level]) + msg.message.encode("utf-8"))
        return frame(TEXT_MESSAGE, _short_string(msg.message) + _short_string(msg.source) + bytes([msg.level]))
    if isinstance(msg, SetupOutputs):
        if protocol_version == 1:
            return frame(CONTROL_PACKAGE_SETUP_OUTPUTS, _names_bytes(msg.names))
        freq = 125.0 if msg.frequency is None else msg.frequency
        return frame(CONTROL_PACKAGE_SETUP_OUTPUTS, struct.pack(">d", freq) + _names_bytes(msg.names))
    if isinstance(msg, SetupInputs):
        return frame(CONTROL_PACKAGE_SETUP_INPUTS, _names_bytes(msg.names))
    if isinstance(msg, SetupReply):
        types = ",".join(msg.types).encode("ascii")
        head = b"" if msg.recipe_id is None else bytes([msg.recipe_id])
        return frame(msg.kind, head + types)
    if isinstance(msg, Start):
        return frame(CONTROL_PACKAGE_START)
    if isinstance(msg, Pause):
        return frame(CONTROL_PACKAGE_PAUSE)
    if isinstance(msg, ControlReply):
        return frame(msg.kind, bytes([int(msg.accepted)]))
    if isinstance(msg, DataPackage):
        head = b"" if msg.recipe_id is None else bytes([msg.recipe_id])
        return frame(DATA_PACKAGE, head + msg.data)
    raise ProtocolError(f"cannot encode {msg!r}")


# --- decoding ----------------------------------------------------------------------------------------------------

def _split_names(payload: bytes) -> tuple[str, ...]:
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError as err:
        raise DecodeError(f"variable list is not ASCII: {payload[:40]!r}") from err
    # Tolerate a trailing comma and blanks, as some clients send them.
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _need(payload: bytes, size: int, what: str) -> None:
    if len(payload) < size:
        raise DecodeError(f"{what}: payload of {len(payload)} bytes, need at least {size}")


def _read_short_string(payload: bytes, pos: int, what: str) -> tuple[str, int]:
    _need(payload, pos + 1, what)
    n = payload[pos]
    _need(payload, pos + 1 + n, what)
    return payload[pos + 1:pos + 1 + n].decode("utf-8", "replace"), pos + 1 + n


def _decode_text(payload: bytes, protocol_version: int) -> TextMessage:
    if protocol_version == 1:
        _need(payload, 1, "text message")
        return TextMessage(payload[1:].decode("utf-8", "replace"), "", payload[0])
    message, pos = _read_short_string(payload, 0, "text message")
    source, pos = _read_short_string(payload, pos, "text message")
    _need(payload, pos + 1, "text message")
    return TextMessage(message, source, payload[pos])


def decode_from_client(msg_type: int, payload: bytes, protocol_version: int = 2) -> Message:
    """Decode a frame a client sent to the controller.

    :raises DecodeError: unknown type or malformed payload.
    """
    if msg_type == REQUEST_PROTOCOL_VERSION:
        _need(payload, 2, "protocol version request")
        return RequestProtocolVersion(struct.unpack_from(">H", payload)[0])
    if msg_type == GET_URCONTROL_VERSION:
        return GetURControlVersion()
    if msg_type == TEXT_MESSAGE:
        return _decode_text(payload, protocol_version)
    if msg_type == CONTROL_PACKAGE_SETUP_OUTPUTS:
        if protocol_version == 1:
            return SetupOutputs(_split_names(payload), None)
        _need(payload, 8, "output setup")
        return SetupOutputs(_split_names(payload[8:]), struct.unpack_from(">d", payload)[0])
    if msg_type == CONTROL_PACKAGE_SETUP_INPUTS:
        return SetupInputs(_split_names(payload))
    if msg_type == CONTROL_PACKAGE_START:
        return Start()
    if msg_type == CONTROL_PACKAGE_PAUSE:
        return Pause()
    if msg_type == DATA_PACKAGE:
        _need(payload, 1, "input data package")
        return DataPackage(payload[0], payload[1:])
    raise DecodeError(f"unknown RTDE message type {msg_type} ({chr(msg_type)!r})" if 32 <= msg_type < 127
                      else f"unknown RTDE message type {msg_type}")


def decode_from_controller(msg_type: int, payload: bytes, protocol_version: int = 2) -> Message:
    """Decode a frame the controller sent to a client.

    :raises DecodeError: unknown type or malformed payload.
    """
    if msg_type == REQUEST_PROTOCOL_VERSION:
        _need(payload, 1, "protocol version reply")
        return ProtocolVersionReply(bool(payload[0]))
    if msg_type == GET_URCONTROL_VERSION:
        _need(payload, 16, "controller version reply")
        return URControlVersion(*struct.unpack_from(">IIII", payload))
    if msg_type == TEXT_MESSAGE:
        return _decode_text(payload, protocol_version)
    if msg_type == CONTROL_PACKAGE_SETUP_OUTPUTS:
        if protocol_version == 1:
            return SetupReply(msg_type, None, _split_names(payload))
        _need(payload, 1, "output setup reply")
        return SetupReply(msg_type, payload[0], _split_names(payload[1:]))
    if msg_type == CONTROL_PACKAGE_SETUP_INPUTS:
        _need(payload, 1, "input setup reply")
        return SetupReply(msg_type, payload[0], _split_names(payload[1:]))
    if msg_type in (CONTROL_PACKAGE_START, CONTROL_PACKAGE_PAUSE):
        _need(payload, 1, "start/pause reply")
        return ControlReply(msg_type, bool(payload[0]))
    if msg_type == DATA_PACKAGE:
        if protocol_version == 1:
            return DataPackage(None, payload)
        _need(payload, 1, "output data package")
        return DataPackage(payload[0], payload[1:])
    raise DecodeError(f"unknown RTDE message type {msg_type}")
