"""A report generated from a demo-like MCAP run (recorded with the Recorder from a model simulation), checked for
its plots and tables; and the comparison figures on that run."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import pytest
from analysis_helpers import write_demo_run

from pcnl_rig.analysis.compare import compare_run
from pcnl_rig.analysis.predict import ModelPredictor, RecordedPredictor
from pcnl_rig.analysis.report import write_report
from pcnl_rig.model import preset
from pcnl_rig.recording import load_run

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("demo")
    params = preset("gel10")
    return [write_demo_run(d / f"trial{i}.mcap", params, speed, depth, seed=i)
            for i, (speed, depth) in enumerate(((5.0, 30.0), (10.0, 40.0), (20.0, 50.0)))]


def test_compare_demo_run_with_its_own_model_agrees(demo_runs: list[Path]) -> None:
    run = load_run(demo_runs[1])
    c = compare_run(run, ModelPredictor(preset("gel10"), align_contact=False))
    # Measured = the same model + 0.03 N noise: the residual is the noise, the curves correlate.
    assert c.rmse_n == pytest.approx(0.03, rel=0.25)
    assert c.correlation > 0.99
    assert abs(c.differences()["peak_force_n"]) < 0.15
    assert c.measured_figures.n_punctures == 1
    assert c.measured_figures.first_puncture_depth_mm == pytest.approx(c.predicted_figures.first_puncture_depth_mm,
                                                                       abs=0.3)
    assert c.measured_figures.steady_slope_n_per_mm == pytest.approx(c.predicted_figures.steady_slope_n_per_mm,
                                                                     rel=0.1)
    assert c.metadata["run_start.run_id"] == "demo-1"
    # The recorded live prediction, aligned on time, gives the same agreement.
    r = compare_run(run, RecordedPredictor(run.topics["/model/prediction"]))
    assert r.rmse_n == pytest.approx(c.rmse_n, rel=0.1)


def test_compare_with_a_wrong_model_disagrees(demo_runs: list[Path]) -> None:
    run = load_run(demo_runs[1])
    c = compare_run(run, ModelPredictor(preset("thesis"), align_contact=False))
    assert c.rmse_n > 0.1


def test_report_is_self_contained_with_plots_and_tables(demo_runs: list[Path], tmp_path: Path) -> None:
    trials = [compare_run(load_run(p), ModelPredictor(preset("gel10"), align_contact=False)) for p in demo_runs]
    path = write_report(trials, tmp_path / "rep", title="Demo series")
    html = path.read_text(encoding="utf-8")
    # Self-contained: every image is inline, nothing is fetched.
    assert not re.search(r"""(src|href)=["'](https?:|file:|//)""", html)
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert len(images) == 1 + len(trials)  # series summary + one per trial
    for b64 in images:
        assert base64.b64decode(b64).startswith(PNG_MAGIC)
    # The summary table has a row per trial, with the figures.
    summary = html.split('<table class="summary">', 1)[1].split("</table>", 1)[0]
    assert summary.count("<tr>") == 1 + len(trials)
    for head in ("peak N (meas)", "RMSE N", "slope N/mm (meas)"):
        assert head in summary
    for t in trials:
        assert t.name in html
        assert (tmp_path / "rep" / f"{t.name}.png").read_bytes().startswith(PNG_MAGIC)
    assert (tmp_path / "rep" / "series.png").is_file()
    assert "run_start.operator" in html  # the run metadata
