"""The OS's reason for a failed write, looked up after the writer reported only "I/O error"."""

from __future__ import annotations

from pathlib import Path

import pytest

from pcnl_rig.recording import write_failure
from pcnl_rig.recording.write_failure import os_reason


def test_a_healthy_file_has_no_reason(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        assert os_reason(path, f.fileno()) == ""


def test_a_removed_file_and_a_removed_folder_are_named(tmp_path: Path) -> None:
    folder = tmp_path / "runs"
    folder.mkdir()
    path = folder / "run.mcap"
    path.write_bytes(b"x")
    path.unlink()
    assert "was removed" in os_reason(path, None)
    folder.rmdir()
    assert "no longer exists" in os_reason(path, None)


def test_a_full_disk_is_named_with_its_free_space(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"x")
    # A real full disk cannot be made here without root; the free-space figure is what the OS reports.
    monkeypatch.setattr(write_failure.shutil, "disk_usage", lambda _p: _Usage(1234))
    reason = os_reason(path, None)
    assert "is full" in reason and "1234 bytes free" in reason


class _Usage:
    def __init__(self, free: int) -> None:
        self.free = free
