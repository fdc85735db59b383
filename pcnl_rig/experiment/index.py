"""The series index: one row per trial with its status and headline figures (CSV, rewritten after every trial)."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path

from pcnl_rig.recording.recorder import RecordingError

INDEX_COLUMNS = (
    "trial", "site", "speed_mm_s", "depth_mm", "repeat", "status", "reason", "file", "peak_force_n",
    "peak_depth_mm", "puncture_depth_mm", "n_punctures", "puncture_depths_mm", "steady_mean_force_n", "max_depth_mm",
    "predicted_peak_n", "model_peak_n", "model_peak_low_n", "model_peak_high_n", "detectable_drop_n",
    "puncture_detectable", "trip_monitor", "trip_value", "trip_limit", "stop_latency_ms", "overshoot_mm", "retracted",
    "needle_left", "start_wall_ns", "duration_s",
)


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def write_index(path: Path, rows: Sequence[dict[str, object]]) -> None:
    """Write the whole index atomically (temp file + rename), so a crash never leaves half a CSV.

    :raises RecordingError: it could not be written (disk full, folder gone); the previous index is kept.
    """
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(INDEX_COLUMNS), extrasaction="ignore")
            writer.writeheader()
            for row in rows:
                writer.writerow({k: _cell(row.get(k)) for k in INDEX_COLUMNS})
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as err:
        raise RecordingError(f"cannot write the series index {path}: {err.strerror or err}") from err


def read_index(path: str | Path) -> list[dict[str, str]]:
    """Read a series index back (strings; pandas.read_csv works as well)."""
    with Path(path).open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
