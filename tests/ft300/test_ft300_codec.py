"""FT300 codec: golden frames of the reference, Modbus round trips, and the stream parser's resynchronisation."""

from __future__ import annotations

import struct

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pcnl_rig.drivers.ft300 import codec, stream_parser
from pcnl_rig.drivers.ft300.stream_parser import StreamParser
from pcnl_rig.errors import DecodeError, DeviceFault, ProtocolError
from pcnl_rig.records import Wrench

REF_WRENCH = Wrench(1.23, -4.56, 10.00, 0.123, -0.456, 1.000)


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_crc_check_value() -> None:
    assert codec.crc16(b"123456789") == 0x4B37


@pytest.mark.parametrize(
    ("request_", "golden"),
    [
        (codec.ReadRequest(180, 1), "09 03 00 B4 00 01 C5 64"),
        (codec.READ_WRENCH, "09 03 00 B4 00 06 84 A6"),
        (codec.START_STREAM, "09 10 01 9A 00 01 02 02 00 CD CA"),
        (codec.READ_FIRMWARE, "09 03 01 F4 00 03 44 8D"),
        (codec.READ_SERIAL, "09 03 01 FE 00 04 25 4D"),
        (codec.READ_YEAR, "09 03 02 02 00 01 25 3A"),
    ],
)
def test_requests_match_golden_frames(request_: codec.Request, golden: str) -> None:
    assert request_.encode() == h(golden)
    assert codec.decode_request(h(golden)) == request_


def test_read_reply_golden() -> None:
    golden = h("09 03 0C 00 7B FE 38 03 E8 00 7B FE 38 03 E8 3F EE")
    regs = codec.counts_to_registers(codec.wrench_to_counts(REF_WRENCH))
    assert codec.encode_read_reply(regs) == golden
    decoded = codec.decode_read_reply(golden, codec.READ_WRENCH)
    assert codec.counts_to_wrench(codec.registers_to_counts(decoded)) == REF_WRENCH


def test_write_echo_golden() -> None:
    golden = h("09 10 01 9A 00 01 21 52")
    assert codec.encode_write_reply(410, 1) == golden
    codec.decode_write_reply(golden, codec.START_STREAM)


@pytest.mark.parametrize(
    ("wrench", "golden"),
    [
        (REF_WRENCH, "20 4E 7B 00 38 FE E8 03 7B 00 38 FE E8 03 5B 4E"),
        (Wrench(), "20 4E 00 00 00 00 00 00 00 00 00 00 00 00 62 AF"),
        (Wrench(fx=200.0), "20 4E 20 4E 00 00 00 00 00 00 00 00 00 00 82 39"),
    ],
)
def test_stream_frames_golden(wrench: Wrench, golden: str) -> None:
    assert codec.encode_stream_frame(wrench) == h(golden)
    assert codec.decode_stream_frame(h(golden)) == wrench


def test_stream_frame_errors() -> None:
    good = bytearray(codec.encode_stream_frame(REF_WRENCH))
    with pytest.raises(DecodeError, match="CRC"):
        codec.decode_stream_frame(bytes(good[:-1]) + bytes([good[-1] ^ 1]))
    with pytest.raises(DecodeError, match="16"):
        codec.decode_stream_frame(bytes(good[:-1]))


def test_exception_reply_is_a_device_fault() -> None:
    frame = codec.encode_exception_reply(codec.FC_READ_HOLDING, 2)
    assert codec.reply_is_exception(frame)
    with pytest.raises(DeviceFault, match="illegal data address"):
        codec.decode_read_reply(frame, codec.READ_WRENCH)


def test_reply_mismatches() -> None:
    with pytest.raises(DecodeError, match="CRC"):
        codec.decode_read_reply(h("09 03 0C 00 7B FE 38 03 E8 00 7B FE 38 03 E8 3F EF"), codec.READ_WRENCH)
    reply = codec.encode_read_reply([1, 2, 3])
    with pytest.raises(ProtocolError, match="expected 12"):
        codec.decode_read_reply(reply, codec.READ_WRENCH)
    with pytest.raises(ProtocolError, match="slave"):
        codec.decode_read_reply(codec.encode_read_reply([0] * 6, slave=8), codec.READ_WRENCH)


def test_a_read_reply_whose_byte_count_contradicts_the_request_is_refused() -> None:
    # The right length on the wire but a byte count of 10 (five registers): the reply does not answer this request.
    body = bytes([codec.SLAVE_ID, codec.FC_READ_HOLDING, 10]) + bytes(12)
    with pytest.raises(ProtocolError, match="carries 10 bytes, expected 12"):
        codec.decode_read_reply(codec.with_crc(body), codec.READ_WRENCH)


def test_a_whole_frame_read_after_lost_sync_counts_one_resync() -> None:
    # Line noise with no header (scanned and dropped), then one frame in one read: the fast path ends the loss of sync.
    p = StreamParser()
    assert p.feed(bytes(20)) == []
    assert p.buffered == 0
    assert len(p.feed(codec.encode_stream_frame(REF_WRENCH))) == 1
    assert p.counters.as_dict() == {"frames": 1, "crc_failures": 0, "resyncs": 1, "bytes_skipped": 20}
    assert len(p.feed(codec.encode_stream_frame(REF_WRENCH))) == 1
    assert p.counters.resyncs == 1  # back in sync: the next frame is no resync


def test_counts_saturate_instead_of_wrapping() -> None:
    assert codec.wrench_to_counts(Wrench(fx=400.0, fy=-400.0, mz=40.0)) == (32767, -32768, 0, 0, 0, 32767)


def test_parser_keeps_frames_across_false_header_and_corruption() -> None:
    real = [codec.encode_stream_frame(Wrench(fx=200.0, fz=float(k))) for k in range(3)]
    corrupted = bytearray(codec.encode_stream_frame(Wrench(fy=1.0)))
    corrupted[-1] ^= 0xFF
    # A false header right before a real frame: its 16-byte window overlaps the real frame and fails the CRC.
    data = b"\x20\x4e\x01" + real[0] + bytes(corrupted) + real[1] + b"\x20" + real[2]
    p = StreamParser()
    out = []
    for k in range(0, len(data), 5):
        out += p.feed(data[k : k + 5])
    assert [codec.counts_to_wrench(c) for c in out] == [Wrench(fx=200.0, fz=float(k)) for k in range(3)]
    assert p.counters.frames == 3
    assert p.counters.crc_failures >= 2
    assert p.counters.resyncs == 3
    assert p.counters.bytes_skipped == 3 + 16 + 1


def test_clean_stream_counts_nothing_skipped_even_when_a_crc_ends_in_0x20() -> None:
    # Find a frame whose last byte is 0x20 (the first half of a header): it must not be kept as a header candidate.
    frame = next(f for k in range(5000) if (f := codec.encode_stream_counts((k, 0, 0, 0, 0, 0)))[-1] == 0x20)
    p = StreamParser()
    for _ in range(3):
        assert len(p.feed(frame)) == 1
    assert p.counters.as_dict() == {"frames": 3, "crc_failures": 0, "resyncs": 0, "bytes_skipped": 0}
    assert p.buffered == 0


counts_st = st.tuples(*[st.integers(-32768, 32767)] * 6)
# Values that plant false headers: 0x4E20 (200.00 N) in a field, or a 0x20 high byte followed by a 0x4E low byte.
tricky_counts_st = st.tuples(*[st.sampled_from([0x4E20, 0x204E, 0x2000, 0x20FF, 0x4E, 0x4E4E, -1, 0])] * 6)
garbage_st = st.one_of(
    st.binary(max_size=40),
    st.lists(st.sampled_from([b"\x20\x4e", b"\x20", b"\x4e", b"\xff", b"\x00"]), max_size=8).map(b"".join),
)


def _valid_windows(data: bytes) -> set[int]:
    return {o for o in range(len(data) - 15) if data[o : o + 2] == codec.HEADER and codec.crc_ok(data[o : o + 16])}


@settings(max_examples=300, deadline=None)
@given(
    frames=st.lists(st.one_of(counts_st, tricky_counts_st), min_size=1, max_size=25),
    garbage=st.lists(garbage_st, min_size=26, max_size=26),
    corrupt=st.lists(st.booleans(), min_size=25, max_size=25),
    cuts=st.lists(st.integers(1, 40), min_size=1, max_size=60),
)
def test_parser_never_loses_a_valid_frame(
    frames: list[tuple[int, ...]], garbage: list[bytes], corrupt: list[bool], cuts: list[int]
) -> None:
    data = bytearray()
    real_offsets: list[int] = []
    expected: list[tuple[int, ...]] = []
    for k, counts in enumerate(frames):
        data += garbage[k]
        frame = bytearray(codec.encode_stream_counts(counts))
        if corrupt[k]:
            frame[14] ^= 0x5A  # a corrupted CRC: this frame is garbage now
            data += frame
            continue
        real_offsets.append(len(data))
        expected.append(counts)
        data += frame
    data += garbage[-1]
    blob = bytes(data)
    # Random garbage passes the CRC with probability 1/65536; if hypothesis builds such a spurious frame overlapping
    # a real one, no framing could tell them apart, so that case is outside the claim.
    spurious = _valid_windows(blob) - set(real_offsets)
    assume(not any(abs(s - r) < codec.FRAME_LEN for s in spurious for r in real_offsets))

    parser = StreamParser()
    out: list[tuple[int, ...]] = []
    pos = 0
    k = 0
    while pos < len(blob):
        step = cuts[k % len(cuts)]
        out += parser.feed(blob[pos : pos + step])
        pos += step
        k += 1
    # Every real frame comes out, in order; extra frames can only be the spurious valid windows of the garbage.
    it = iter(out)
    assert all(any(got == want for got in it) for want in expected)
    assert len(expected) <= len(out) <= len(expected) + len(spurious)
    assert parser.counters.frames == len(out)
    assert parser.buffered < codec.FRAME_LEN


@settings(max_examples=200, deadline=None)
@given(counts=counts_st)
def test_stream_and_register_round_trip(counts: tuple[int, ...]) -> None:
    frame = codec.encode_stream_counts(counts)
    assert struct.unpack_from("<6h", frame, 2) == counts
    assert StreamParser().feed(frame) == [counts]
    assert codec.registers_to_counts(codec.counts_to_registers(counts)) == counts


def _feed_all(parser: StreamParser, blob: bytes, step: int) -> list[tuple[int, ...]]:
    out: list[tuple[int, ...]] = []
    for k in range(0, len(blob), step):
        out += parser.feed(blob[k : k + step])
    return out


@settings(max_examples=150, deadline=None)
@given(
    frames=st.lists(st.one_of(counts_st, tricky_counts_st), min_size=1, max_size=60),
    garbage=st.lists(garbage_st, min_size=61, max_size=61),
    corrupt=st.lists(st.integers(0, 3), min_size=60, max_size=60),
    step=st.integers(1, 40),
)
def test_scalar_and_vector_scans_agree(
    frames: list[tuple[int, ...]], garbage: list[bytes], corrupt: list[int], step: int
) -> None:
    # The same bytes fed in one large buffer (numpy scan) and in small pieces (scalar scan): the same frames, the
    # same counters (a short tail may wait in one and count as skipped in the other: the sum is the same).
    data = bytearray()
    for k, counts in enumerate(frames):
        data += garbage[k]
        frame = bytearray(codec.encode_stream_counts(counts))
        if corrupt[k] == 1:
            frame[2 + k % 14] ^= 0x5A
        elif corrupt[k] == 2:
            del frame[k % 16]
        data += frame
    data += garbage[-1]
    blob = bytes(data) * max(1, stream_parser.VECTOR_MIN_BYTES // max(1, len(data)) + 1)
    assert len(blob) >= stream_parser.VECTOR_MIN_BYTES
    small, large = StreamParser(), StreamParser()
    assert _feed_all(small, blob, step) == large.feed(blob)
    a, b = small.counters, large.counters
    assert (a.frames, a.crc_failures, a.resyncs) == (b.frames, b.crc_failures, b.resyncs)
    assert a.bytes_skipped + small.buffered == b.bytes_skipped + large.buffered


def test_a_split_at_every_offset_keeps_every_value() -> None:
    frames = [codec.encode_stream_counts((k, -k, 0x4E20, 0x204E, k * 7, -1)) for k in range(40)]
    blob = b"".join(frames)
    want = [(k, -k, 0x4E20, 0x204E, k * 7, -1) for k in range(40)]
    for cut in range(1, codec.FRAME_LEN):
        parser = StreamParser()
        got: list[tuple[int, ...]] = []
        for f in frames:
            got += parser.feed(f[:cut])
            got += parser.feed(f[cut:])
        assert got == want, f"split at offset {cut}"
        assert parser.counters.as_dict() == {"frames": 40, "crc_failures": 0, "resyncs": 0, "bytes_skipped": 0}
    assert StreamParser().feed(blob) == want  # one large buffer: the numpy scan
