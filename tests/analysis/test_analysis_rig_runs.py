"""`compare` on what the simulated rig records (FT300-level noise, σ ≈ 0.5 N at 100 Hz): a series folder as input,
the protocol's speed and depth, the run summary's punctures, the model's prediction through the dwell, and a trial
that cannot be compared reported without refusing the others."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from pcnl_rig.analysis.compare import compare_run
from pcnl_rig.analysis.phases import Phase
from pcnl_rig.analysis.predict import ModelPredictor
from pcnl_rig.analysis.trace import velocity_from_depth
from pcnl_rig.cli import main
from pcnl_rig.experiment.demo import DEMO_PROTOCOL, run_demo
from pcnl_rig.model import preset
from pcnl_rig.recording.loader import load_run


@pytest.fixture(scope="module")
def series(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One 20 mm/s insertion to 40 mm with a 1 s dwell, recorded on the simulated rig with its default noise."""
    d = tmp_path_factory.mktemp("rig")
    text = DEMO_PROTOCOL.read_text(encoding="utf-8").replace("depths_mm = [50.0, 100.0, 150.0]", "depths_mm = [40.0]")
    assert "depths_mm = [40.0]" in text
    protocol = d / "one-trial.toml"
    protocol.write_text(text, encoding="utf-8")
    result = run_demo(d / "runs", protocol_path=protocol)
    assert result.series.status == "success", result.series.reason
    return result.series


def _json(command: str, args: list[str]) -> tuple[int, dict[str, Any]]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main([command, *args, "--json"])
    return rc, json.loads(buf.getvalue())


def _compare_json(args: list[str]) -> tuple[int, dict[str, Any]]:
    return _json("compare", args)


def test_compare_takes_the_series_folder_and_the_protocol_speed(series: Any, tmp_path: Path) -> None:
    rc, res = _compare_json([str(series.out_dir), "--out", str(tmp_path / "rep")])
    assert rc == 0 and res["failed"] == []
    (trial,) = res["trials"]
    assert trial["speed_mm_s"] == pytest.approx(20.0, rel=0.01)  # not the 80 mm/s approach
    assert trial["max_depth_mm"] == pytest.approx(40.0, abs=0.5)  # below the surface, not below a late contact
    # Punctures as the run summary and index.csv give them: the same count and depths.
    row = pd.read_csv(series.index_path, dtype=str, keep_default_na=False).iloc[0]
    assert int(row["n_punctures"]) == trial["measured_n_punctures"]
    assert row["puncture_depths_mm"] == trial["measured_puncture_depths"]
    # The reference line is printed beside the model, per file and as medians.
    assert res["versus_line"]["trials"][0]["trial"] == trial["trial"]
    assert res["versus_line"]["medians"]["rmse_insertion_n"]["line"] > 0


def test_the_model_holds_the_measured_force_through_the_dwell(series: Any) -> None:
    run = load_run(series.trials[0].path)
    c = compare_run(run, ModelPredictor(preset("gel10"), align_contact=False))
    dwell = c.seg.mask(Phase.DWELL) & (c.trace.depth_mm > 39.0)
    assert dwell.sum() > 50
    measured, predicted = np.median(c.trace.force_n[dwell]), np.median(c.predicted[dwell])
    # The simulated rig's force is the same model's: through the dwell the prediction follows it (a dithering stop
    # once flipped the predicted friction to −2 N against +2 N measured).
    assert measured > 0.3
    assert predicted == pytest.approx(measured, rel=0.3)


def test_a_trial_that_cannot_be_compared_does_not_stop_the_others(series: Any, tmp_path: Path) -> None:
    t = np.arange(0, 5, 0.01)
    air = tmp_path / "air.csv"  # moves, never touches anything
    pd.DataFrame({"time_s": t, "displacement_mm": 5 * t, "force_N": np.zeros_like(t)}).to_csv(air, index=False)
    rc, res = _compare_json([str(series.index_path), str(air), "--out", str(tmp_path / "rep")])
    assert rc == 2
    assert len(res["trials"]) == 1
    assert [f["trial"] for f in res["failed"]] == ["air.csv"]
    assert "no tissue contact" in res["failed"][0]["error"]


def test_fit_on_a_rig_recording_without_a_detected_puncture(series: Any, tmp_path: Path) -> None:
    # The situation under test: a puncture the fit does not find.  The gel's ~0.5 N drop is about the FT300's noise
    # at 100 Hz, so whether the default band finds it depends on the noise (one CI run found it in four trials of
    # four); a drop threshold the gel never reaches makes it certain, and is also what a user gives to say "no
    # puncture here": on a rig recording it must replace the run summary's punctures.
    recording = series.trials[0].path
    params = tmp_path / "fit.toml"
    rc, res = _json("fit", [str(recording), "--out", str(params), "--puncture-drop", "5"])
    assert any("the puncture is not seen in every run" in n for n in res["notes"]), res["notes"]
    assert rc == 0 and params.is_file()
    est = res["estimates"]
    # The puncture's depth is then fitted (profiled) with the rest: what the data determine is fitted (the force
    # after the hidden puncture: cutting and friction, and the retraction); the puncture itself is either
    # determined, with an interval that covers gel10's 1.5 N threshold, or said not to be.
    for name in ("cutting_force_n", "friction_n_per_mm", "retract_friction_n_per_mm"):
        assert est[name]["fitted"] and est[name]["value"] > 0, (name, est[name])
    assert est["puncture_depth_mm"]["ci"] == "profile"
    threshold = est["puncture_force_n"]
    assert not threshold["fitted"] or threshold["ci_low"] <= 1.5 <= threshold["ci_high"], threshold
    # The simulated gel is the gel10 preset: after its puncture 0.5 N of cutting force.
    cut = est["cutting_force_n"]
    assert cut["ci_low"] <= 0.5 <= cut["ci_high"], cut
    assert est["puncture_force_n"]["value"] < 3.0 and est["a1_n_per_mm"]["value"] < 10.0, est
    # The fitted set reproduces the recording within the sensor's noise (σ ≈ 0.5 N per sample).
    rc, cmp = _compare_json([str(recording), "--params", str(params), "--no-align", "--no-report"])
    assert rc == 0
    (trial,) = cmp["trials"]
    assert trial["rmse_insertion_n"] < 0.8, trial
    # The fitted set punctures (a set that never did would predict no shaft friction: 0 N while withdrawing).
    assert trial["predicted_retraction_peak_n"] < -0.5, trial


def test_compare_takes_a_folder_of_series_folders(series: Any, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for name in ("20261216T080000Z_demo", "20261216T090000Z_demo"):  # the same protocol twice: same trial names
        shutil.copytree(series.out_dir, runs / name)
    broken = runs / "20261216T100000Z_demo"
    broken.mkdir()
    (broken / "trial_001_x.mcap").write_bytes(b"not an mcap file")
    (broken / "index.csv").write_text("trial,status,reason,file\n1,success,,trial_001_x.mcap\n2,abort,"
                                      "operator stop,\n", encoding="utf-8")
    rc, res = _compare_json([str(runs), "--out", str(tmp_path / "rep")])
    assert rc == 2  # some trials were not compared ...
    # ... but every readable trial of every series was, each under a name that tells the series apart.
    names = [t["trial"] for t in res["trials"]]
    stem = series.trials[0].path.stem
    assert names == [f"20261216T080000Z_demo/{stem}", f"20261216T090000Z_demo/{stem}"]
    failed = {f["trial"]: f["error"] for f in res["failed"]}
    assert set(failed) == {"20261216T100000Z_demo/trial 2", "trial_001_x"}, failed
    assert "no recording (abort: operator stop)" in failed["20261216T100000Z_demo/trial 2"]
    assert "not a readable MCAP" in failed["trial_001_x"]
    assert (tmp_path / "rep" / "report.html").is_file()


def test_the_dwell_prediction_does_not_follow_sub_tenth_mm_jitter_of_a_stop(series: Any) -> None:
    # How a stopping arm can look in a recording (state jitter, the extrapolation between robot states, another
    # controller's deceleration): an overshoot of 0.08 mm that settles back, then ±0.05 mm of seeded jitter through
    # the dwell.  None of it is motion; the predicted friction must stay on the insertion side.
    run = load_run(series.trials[0].path)
    clean = compare_run(run, ModelPredictor(preset("gel10"), align_contact=False))
    tr, seg = clean.trace, clean.seg
    dwell = np.flatnonzero(seg.mask(Phase.DWELL) & (tr.depth_mm > 39.0))
    assert dwell.size > 50
    depth = tr.depth_mm.copy()
    n = dwell.size
    settle = 0.08 * np.exp(-np.arange(n) / 5.0)
    depth[dwell] += settle + np.random.default_rng(7).uniform(-0.05, 0.05, n)
    jittery = replace(tr, depth_mm=depth, velocity_mm_s=velocity_from_depth(tr.t_s, depth))
    predicted = ModelPredictor(preset("gel10"), align_contact=False)(jittery, seg)
    measured = float(np.median(tr.force_n[dwell]))
    assert measured > 0.3
    assert float(np.median(predicted[dwell])) == pytest.approx(measured, rel=0.3)
    assert float(np.min(predicted[dwell[10:-10]])) > 0.0  # never flipped to the retraction side while still


def test_a_puncture_drop_given_replaces_the_run_summarys_punctures(series: Any, tmp_path: Path) -> None:
    # Without options, compare reports the run summary's punctures (the first test); a drop threshold given by the
    # user is used as given on a rig recording too, not silently replaced by the summary's.
    rc, res = _compare_json([str(series.trials[0].path), "--no-report", "--puncture-drop", "5"])
    assert rc == 0
    (trial,) = res["trials"]
    assert trial["measured_n_punctures"] == 0, trial
    rc, res = _compare_json([str(series.trials[0].path), "--no-report", "--puncture-drop", "0.05"])
    assert rc == 0
    (low,) = res["trials"]
    row = pd.read_csv(series.index_path, dtype=str, keep_default_na=False).iloc[0]
    assert low["measured_n_punctures"] > int(row["n_punctures"]), (low, row.to_dict())
