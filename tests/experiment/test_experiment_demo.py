"""`pcnl-rig demo`'s machinery on a shortened protocol: doubles, runner, summary and the measured-vs-model report."""

from __future__ import annotations

from pathlib import Path

import pytest
from experiment_helpers import fast_protocol_dict, write_protocol
from rich.console import Console

from pcnl_rig.commands.series_summary import print_series
from pcnl_rig.experiment.demo import DEMO_PROTOCOL, run_demo
from pcnl_rig.experiment.index import read_index
from pcnl_rig.recording.loader import load_run


@pytest.mark.timeout(120)
def test_demo_runs_series_and_writes_report(tmp_path: Path) -> None:
    data = fast_protocol_dict()
    data["series"]["depths_mm"] = [10.0, 20.0]
    protocol = write_protocol(tmp_path, data)
    result = run_demo(tmp_path / "runs", protocol_path=protocol)
    assert result.series.status == "success", result.series.reason
    rows = read_index(result.series.index_path)
    assert [r["status"] for r in rows] == ["success", "success"]
    page = result.report.read_text(encoding="utf-8")
    # Self-contained: one embedded plot per trial plus the series summary, nothing fetched from elsewhere.
    assert page.count("data:image/png;base64,") >= len(result.series.trials) + 1
    assert "src=\"http" not in page
    # Its tables: the per-trial summary (measured against predicted figures) and the statistics over trials.
    assert f"Summary ({len(result.series.trials)} trial(s))" in page and page.count("<table") >= 2
    assert "RMSE" in page and "peak" in page
    for t in result.series.trials:
        png = result.report.parent / f"{t.trial.slug}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f'id="{t.trial.slug}"' in page  # a section per trial, with its measured-vs-model plot
        run = load_run(t.path)
        # The model's curve is recorded beside the measurement, aligned with the insertion.
        pred = run["/model/prediction"]
        assert len(pred) > 10 and pred["depth_mm"].max() == pytest.approx(t.trial.depth_mm, abs=0.5)
        assert t.trial.predicted_peak_n is not None and t.trial.predicted_peak_n > 0
    console = Console(record=True, width=120)
    print_series(result.series, console, report=result.report)
    text = console.export_text()
    assert "series SUCCESS" in text and "report" in text


def test_demo_protocol_ships() -> None:
    assert DEMO_PROTOCOL.is_file()
