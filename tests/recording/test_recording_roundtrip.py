"""What was recorded is what loads, to the bit, for every topic; other readers (mcap, rerun) read the file too."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from recording_helpers import Recorded, record_run

from pcnl_rig.recording import load_run
from pcnl_rig.recording import topics as t


def bits(values: object) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.uint64)


def assert_bits(col: pd.Series, expected: list[float]) -> None:
    got = bits(col.to_numpy(dtype=np.float64))
    want = bits(expected)
    assert len(got) == len(want)
    bad = np.nonzero(got != want)[0]
    assert bad.size == 0, f"{col.name}: first mismatch at row {bad[0]}: {col.iloc[bad[0]]!r} != {expected[bad[0]]!r}"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Recorded]:
    path = tmp_path_factory.mktemp("rt") / "run.mcap"
    return path, record_run(path)


def test_wrench_topics_round_trip_to_the_bit(recorded: tuple[Path, Recorded]) -> None:
    path, fed = recorded
    run = load_run(path)
    assert not run.crashed and run.status == "success"
    raw, zeroed = run[t.FT300_WRENCH_RAW], run[t.FT300_WRENCH]
    assert raw.index.name == "t_s"
    for df, pick in ((raw, lambda s, z: s.wrench), (zeroed, lambda s, z: z)):
        ws = [pick(s, z) for s, z in fed.wrenches]
        for col, attr in (("force.x", "fx"), ("force.y", "fy"), ("force.z", "fz"), ("torque.x", "mx"),
                          ("torque.y", "my"), ("torque.z", "mz")):
            assert_bits(df[col], [getattr(w, attr) for w in ws])
        assert df["t_mono_ns"].tolist() == [s.t_mono_ns for s, _ in fed.wrenches]
        assert set(df["frame_id"]) == {t.FRAME_SENSOR}
    # log_time is the sample's monotonic time mapped through the run's one clock anchor.
    start = run.metadata[t.RUN_START]
    offset = start["clock_wall_anchor_ns"] - start["clock_mono_anchor_ns"]
    assert raw["log_time_ns"].tolist() == [s.t_mono_ns + offset for s, _ in fed.wrenches]
    assert np.allclose(raw.index.to_numpy(), (raw["log_time_ns"].to_numpy() - start["clock_wall_anchor_ns"]) / 1e9)
    ts = raw["timestamp.sec"].to_numpy() * 1_000_000_000 + raw["timestamp.nsec"].to_numpy()
    assert ts.tolist() == raw["log_time_ns"].tolist()


def test_robot_state_and_pose_round_trip(recorded: tuple[Path, Recorded]) -> None:
    path, fed = recorded
    run = load_run(path)
    st = run[t.UR_STATE]
    assert st["t_mono_ns"].tolist() == [s.t_mono_ns for s in fed.states]
    assert_bits(st["controller_time_s"], [s.controller_time_s for s in fed.states])
    for i, name in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        assert_bits(st[f"tcp_pose.{name}"], [s.tcp_pose.as_list()[i] for s in fed.states])
    for j in range(6):
        assert_bits(st[f"tcp_speed.{j}"], [s.tcp_speed[j] for s in fed.states])
        assert_bits(st[f"q.{j}"], [s.q[j] for s in fed.states])
    assert st["program_state"].tolist() == [s.program_state for s in fed.states]
    assert st["robot_mode"].tolist() == [7] * len(fed.states)
    pose = run[t.UR_TCP_POSE]
    assert_bits(pose["pose.position.z"], [s.tcp_pose.z for s in fed.states])
    quats = np.array([s.tcp_pose.quaternion_xyzw() for s in fed.states])
    for j, c in enumerate("xyzw"):
        assert_bits(pose[f"pose.orientation.{c}"], list(quats[:, j]))
    assert set(pose["frame_id"]) == {t.FRAME_BASE}


def test_needle_prediction_events_and_log_round_trip(recorded: tuple[Path, Recorded]) -> None:
    path, fed = recorded
    run = load_run(path)
    nd = run[t.NEEDLE]
    assert nd["t_mono_ns"].tolist() == [n[0] for n in fed.needle]
    for col, j in (("depth_mm", 1), ("velocity_mm_s", 2), ("axial_force_n", 3)):
        assert_bits(nd[col], [n[j] for n in fed.needle])
    pr = run[t.MODEL_PREDICTION]
    for key in ("depth_mm", "axial_force_n", "friction_n"):
        assert_bits(pr[key], [p[1][key] for p in fed.predictions])
    ev = run[t.EVENTS]
    assert list(zip(ev["kind"], ev["name"], strict=True)) == [(k, n) for k, n, _, _ in fed.events]
    trials = [None if pd.isna(x) else int(x) for x in ev["trial"]]
    assert trials == [tr for _, _, tr, _ in fed.events]
    assert ev["fields.target_depth_mm"].iloc[1] == 40.0
    assert ev["fields.target.2"].iloc[2] == 0.3
    assert ev["fields.operator_note"].iloc[3] == "batch 12 ü"
    lg = run[t.LOG]
    assert list(zip(lg["level"], lg["message"], lg["name"], strict=True)) == fed.logs


def test_metadata_and_attachments_round_trip(recorded: tuple[Path, Recorded]) -> None:
    path, fed = recorded
    run = load_run(path)
    start = run.metadata[t.RUN_START]
    assert start["run_id"] == "test-7" and start["gel_batch"] == 12 and start["protocol_hash"] == "abc"
    assert start["sensor"] == {"serial": "FT-1", "zero_offsets": [0.5, -0.25, 1.0, 0.01, 0.02, -0.03]}
    assert isinstance(start["software"], dict) and "mcap" in start["software"] and start["host"]
    stop = run.metadata[t.RUN_STOP]
    assert stop["status"] == "success" and stop["reason"] == "all trials done"
    counts = {topic: len(df) for topic, df in run.topics.items()}
    assert stop["message_counts"] == counts
    assert counts[t.FT300_WRENCH] == len(fed.wrenches) and counts[t.UR_STATE] == len(fed.states)
    assert stop["dropped_total"] == 0
    assert run.attachments["protocol.toml"] == b'name = "p1"\nspeed_mm_s = 5.0\n'
    assert run.attachment_media_types["rig.toml"] == "application/toml"
    assert run.channel_metadata[t.FT300_WRENCH]["frame_id"] == t.FRAME_SENSOR
    assert "N" in run.channel_metadata[t.FT300_WRENCH]["units"]
    # Every channel carries its topic's whole spec: a reader without our code learns what a topic means from it.
    for topic in run.topics:
        spec = t.TOPICS[topic]
        assert run.channel_metadata[topic] == {"description": spec.description, **spec.metadata}, topic


def test_mcap_library_reads_the_file(recorded: tuple[Path, Recorded]) -> None:
    path, fed = recorded
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        by_topic = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
                    for cid, ch in summary.channels.items()}
        assert by_topic[t.FT300_WRENCH_RAW] == len(fed.wrenches)
        schemas = {summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert {"foxglove.PoseInFrame", "foxglove.Log", "pcnl.Wrench"} <= schemas
        for schema in summary.schemas.values():
            if schema.name.startswith("foxglove."):
                # A FileDescriptorSet: package "foxglove" (field 2) and the message's short name (field 1).
                package, short = schema.name.split(".")
                assert schema.encoding == "protobuf"
                assert b"\x12\x08" + package.encode() in schema.data and short.encode() in schema.data
            else:
                doc = json.loads(schema.data)
                assert schema.encoding == "jsonschema" and doc["type"] == "object"
        fz = [json.loads(m.data)["force"]["z"] for _, _, m in reader.iter_messages(topics=[t.FT300_WRENCH])]
        assert fz == [z.fz for _, z in fed.wrenches]
        names = {m.name for m in reader.iter_metadata()}
        assert names == {t.RUN_START, t.RUN_STOP}
        assert {a.name for a in reader.iter_attachments()} == {"protocol.toml", "rig.toml"}


def test_rerun_decodes_the_foxglove_topics(recorded: tuple[Path, Recorded]) -> None:
    from rerun.chunk import McapReader

    path, fed = recorded
    translations: list[list[float]] = []
    log_text: list[str] = []
    for chunk in McapReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == t.UR_TCP_POSE and "InstancePoses3D:translations" in batch.schema.names:
            translations += [row[0] for row in batch.column("InstancePoses3D:translations").to_pylist()]
        if chunk.entity_path == t.LOG and "TextLog:text" in batch.schema.names:
            log_text += [row[0] for row in batch.column("TextLog:text").to_pylist()]
    assert len(translations) == len(fed.states)
    # rerun keeps float32: compare at that precision.
    with np.errstate(over="ignore"):  # the edge floats overflow float32 to inf, as they do in rerun
        want = np.array([[s.tcp_pose.x, s.tcp_pose.y, s.tcp_pose.z] for s in fed.states], dtype=np.float32)
    assert np.array_equal(np.array(translations, dtype=np.float32), want)
    assert log_text == [m for _, m, _ in fed.logs]


def test_rerun_mcap_reader_reads_every_topic(recorded: tuple[Path, Recorded]) -> None:
    from rerun.chunk import McapReader

    path, fed = recorded
    info = McapReader(path).info()
    assert info.summary_source == "embedded"
    counts = {c.topic: c.message_count for c in info.channels}
    assert counts[t.FT300_WRENCH] == len(fed.wrenches)
    assert counts[t.UR_TCP_POSE] == len(fed.states)
    assert {c.schema.name for c in info.channels if c.schema} >= {"foxglove.PoseInFrame", "foxglove.Log"}
    rows: dict[str, int] = {}
    for chunk in McapReader(path, decoders=["raw"]).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows[t.FT300_WRENCH] == len(fed.wrenches)
