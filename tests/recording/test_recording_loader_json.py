"""The loader flattens JSON messages of any depth into ``parent.child`` columns, the same way whichever of its two
decoders (Arrow's, or plain Python when a field's type varies) reads them.  The files are written by another writer
(the mcap library), as recordings from other tools would be."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import Writer

from pcnl_rig.recording import load_run

T0 = 1_800_000_000_000_000_000


def _write(path: Path, payloads: list[dict[str, Any]]) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="another-writer/1.0")
        sid = w.register_schema(name="other.State", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/other/state", message_encoding="json", schema_id=sid)
        for i, p in enumerate(payloads):
            w.add_message(channel_id=cid, log_time=T0 + i * 10_000_000, publish_time=T0 + i * 10_000_000,
                          sequence=i, data=json.dumps(p).encode())
        w.finish()


def _state(i: int, mode: Any) -> dict[str, Any]:
    return {"pose": {"position": {"x": 0.1 * i, "y": 0.2, "z": 0.3}, "frame": {"id": "base", "parent": {"id": "w"}}},
            "q": [0.0, 1.0 * i, 2.0], "mode": mode}


@pytest.mark.parametrize("varied", [False, True], ids=["uniform types", "a field whose type varies"])
def test_nested_json_is_flattened_at_every_depth(tmp_path: Path, varied: bool) -> None:
    path = tmp_path / "nested.mcap"
    _write(path, [_state(i, ("idle" if i % 2 else 7) if varied else 7) for i in range(4)])
    df = load_run(path)["/other/state"]
    expected = {"pose.position.x", "pose.position.y", "pose.position.z", "pose.frame.id", "pose.frame.parent.id",
                "q.0", "q.1", "q.2", "mode"}
    assert expected <= set(df.columns), sorted(df.columns)
    assert df["pose.position.x"].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert df["pose.frame.parent.id"].tolist() == ["w"] * 4
    assert df["q.1"].tolist() == pytest.approx([0.0, 1.0, 2.0, 3.0])
