"""Rig and protocol ranges at their documented edges: the edge the rule allows is accepted, the one it refuses is
refused with a one-line error naming the file, the field and the allowed range."""

from __future__ import annotations

from pathlib import Path

import pytest

from pcnl_rig.config import load_rig
from pcnl_rig.errors import ConfigError


def _rig(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "edge-rig.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_a_workspace_range_of_zero_width_is_refused(tmp_path: Path, axis: str) -> None:
    path = _rig(tmp_path, f"[limits.workspace]\n{axis} = [0.25, 0.25]\n")
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    msg = str(err.value)
    assert "edge-rig.toml" in msg and axis in msg and "lower < upper" in msg
    assert "\n" not in msg.strip()


def test_a_narrow_workspace_range_is_accepted_and_holds_its_edges(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path, "[limits.workspace]\nz = [0.25, 0.26]\n"))
    ws = rig.limits.workspace
    assert ws.z == (0.25, 0.26)
    assert ws.contains((0.0, 0.0, 0.25)) and ws.contains((0.0, 0.0, 0.26))  # the box's faces are inside
    assert not ws.contains((0.0, 0.0, 0.2599 + 0.0002))
