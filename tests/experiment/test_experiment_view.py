"""`pcnl-rig run --view` on a machine without a display saves the live view beside the recordings."""

from __future__ import annotations

from pathlib import Path

import pytest

from pcnl_rig.experiment.session import _view_sink


def test_view_without_a_display_is_saved_as_rrd_beside_the_series(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    sink = _view_sink(tmp_path)
    assert sink.save_path is not None
    assert sink.save_path.parent == tmp_path and sink.save_path.suffix == ".rrd"
