"""Payload codecs: hand-written protobuf for the foxglove types, JSON frames, metadata — exact round trips."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from pcnl_rig.recording import protobuf as pb
from pcnl_rig.recording.encode import dumps
from pcnl_rig.recording.loader import _json_frame
from pcnl_rig.recording.metadata import decode_metadata, encode_metadata

doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)
int64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)


def same_float(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)


@settings(max_examples=300, deadline=None)
@given(log_time=st.integers(0, 2**63 - 1), frame=st.text(max_size=300), pos=st.tuples(doubles, doubles, doubles),
       quat=st.tuples(doubles, doubles, doubles, doubles), t_mono=int64)
def test_pose_in_frame_round_trips_bit_exactly(log_time: int, frame: str, pos: tuple[float, float, float],
                                               quat: tuple[float, float, float, float], t_mono: int) -> None:
    msg = pb.encode_pose_in_frame(log_time, frame, pos, quat, t_mono)
    got = pb.decode("foxglove.PoseInFrame", msg)
    generic: dict[str, object] = {}
    pb._defaults(pb.SPECS["foxglove.PoseInFrame"], "", generic)
    pb._decode_into(msg, 0, len(msg), pb.SPECS["foxglove.PoseInFrame"], "", generic)
    assert got == generic or all(
        same_float(got[k], generic[k]) if isinstance(got[k], float) else got[k] == generic[k] for k in got)
    assert got["timestamp.sec"] * 1_000_000_000 + got["timestamp.nsec"] == log_time
    assert got["frame_id"] == frame and got["t_mono_ns"] == t_mono
    for name, value in zip(pb._POSE_COLUMNS, (*pos, *quat), strict=True):
        assert same_float(got[name], value)


@settings(max_examples=200, deadline=None)
@given(level=st.integers(0, 5), message=st.text(), name=st.text(max_size=50), line=st.integers(0, 2**32 - 1))
def test_log_round_trips(level: int, message: str, name: str, line: int) -> None:
    got = pb.decode("foxglove.Log", pb.encode_log(123_456_789_012, level, message, name, "f.py", line))
    assert (got["level"], got["message"], got["name"], got["file"], got["line"]) == (level, message, name, "f.py",
                                                                                      line)
    assert (got["timestamp.sec"], got["timestamp.nsec"]) == (123, 456_789_012)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=50))
def test_json_frames_keep_every_bit(values: list[float]) -> None:
    df = _json_frame([dumps({"force": {"z": v}, "n": i}) for i, v in enumerate(values)])
    assert all(same_float(a, b) for a, b in zip(df["force.z"].tolist(), values, strict=True))
    assert df["n"].tolist() == list(range(len(values)))


def test_non_finite_json_values_load_as_nan() -> None:
    df = _json_frame([dumps({"x": math.nan, "y": 1.0}), dumps({"x": math.inf, "y": 2.0})])
    assert df["x"].isna().all() and df["y"].tolist() == [1.0, 2.0]


def test_mixed_types_fall_back_to_python_flattening() -> None:
    df = _json_frame([dumps({"fields": {"v": 1.5}}), dumps({"fields": {"v": "text"}}), dumps({"q": [1, 2]})])
    assert df["fields.v"].tolist()[:2] == [1.5, "text"] and df["q.1"].tolist()[2] == 2


@given(st.dictionaries(st.text(min_size=1).filter(lambda k: k != "_json_keys"),
                       st.one_of(st.text(), st.integers(), st.booleans(), st.none(),
                                 st.lists(st.floats(allow_nan=False, allow_infinity=False)),
                                 st.dictionaries(st.text(), st.integers()))))
def test_metadata_round_trips_types(values: dict[str, object]) -> None:
    encoded = encode_metadata(values)
    assert all(isinstance(v, str) for v in encoded.values())
    assert decode_metadata(encoded) == values


poses = st.tuples(st.integers(0, 2**63 - 1), st.sampled_from(["base", "", "tool0", "é" * 70]),
                  st.tuples(doubles, doubles, doubles), st.tuples(doubles, doubles, doubles, doubles),
                  st.integers(0, 2**63 - 1))


@settings(max_examples=100, deadline=None)
@given(st.lists(poses, min_size=1, max_size=40), st.integers(0, 60))
def test_vectorised_pose_decoding_matches_the_message_decoder(batch: list[tuple], cut: int) -> None:
    msgs = [pb.encode_pose_in_frame(lt, f, p, q, tm) for lt, f, p, q, tm in batch]
    cols = pb.decode_pose_columns(msgs)
    one_by_one = [pb.decode("foxglove.PoseInFrame", m) for m in msgs]
    if cols is None:  # only allowed when a message is off the fast layout (a frame id of 128+ bytes)
        assert any(len(f.encode()) >= 128 for _, f, _, _, _ in batch)
        return
    for i, row in enumerate(one_by_one):
        for key, value in row.items():
            got = cols[key][i]
            assert same_float(float(got), value) if isinstance(value, float) else got == value, key
    damaged = [*msgs[:-1], msgs[-1][: max(0, len(msgs[-1]) - 1 - cut)]]
    assert pb.decode_pose_columns(damaged) is None
