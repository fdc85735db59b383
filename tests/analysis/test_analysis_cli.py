"""`pcnl-rig compare` and `pcnl-rig fit` end to end, on CSV files written from model simulations and on the liver
insertions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from analysis_helpers import LIVER, model_trace

from pcnl_rig.cli import main
from pcnl_rig.model import load_params, preset


def _csv(path: Path, speed: float, depth: float, seed: int) -> Path:
    tr = model_trace(preset("gel10"), speed, depth, seed=seed, name=path.stem, dt_s=4e-3)
    # A foreign file: its own column names, time in ms, force in mN.
    pd.DataFrame({"t_ms": tr.t_s * 1e3, "pos_mm": tr.depth_mm, "F_mN": tr.force_n * 1e3}).to_csv(path, index=False)
    return path


CSV_OPTS = ["--csv-columns", "t_ms,pos_mm,F_mN", "--units", "ms,mm,mN"]


@pytest.fixture(scope="module")
def csvs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("csv")
    return [_csv(d / f"run{i}.csv", speed, 40.0, i) for i, speed in enumerate((5.0, 10.0, 20.0, 10.0))]


def test_fit_writes_a_parameter_set_that_compare_accepts(csvs: list[Path], tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fitted.toml"
    rc = main(["fit", *map(str, csvs[:3]), "--holdout", str(csvs[3]), "--out", str(out), "--json", *CSV_OPTS])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    est = res["estimates"]
    assert est["cutting_force_n"]["ci_low"] <= est["cutting_force_n"]["value"] <= est["cutting_force_n"]["ci_high"]
    assert est["friction_n_per_mm"]["value"] == pytest.approx(0.015, rel=0.05)
    held = res["holdout_model"]["trials"][0]
    assert held["trial"] == "run3"
    assert held["rmse_n"] < 0.06  # the held-out run is the same material: error ≈ noise (0.02 N) + mapping
    params = load_params(out)  # the model's own loader accepts the file
    assert params.tissue.layers[0].cutting_force_n == pytest.approx(est["cutting_force_n"]["value"])

    rep = tmp_path / "rep"
    rc = main(["compare", str(csvs[3]), "--params", str(out), "--json", "--out", str(rep), *CSV_OPTS])
    assert rc == 0
    cmp = json.loads(capsys.readouterr().out)
    assert cmp["trials"][0]["rmse_n"] == pytest.approx(held["rmse_n"], rel=0.05)
    assert Path(cmp["report"]).is_file()


def test_compare_prints_a_table(csvs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["compare", str(csvs[0]), "--preset", "gel10", "--out", str(tmp_path / "r"), *CSV_OPTS])
    assert rc == 0
    text = capsys.readouterr().out
    assert "run0" in text and "RMSE N" in text and "report:" in text


def test_bad_column_is_a_clean_error(csvs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["compare", str(csvs[0]), "--no-report", "--csv-columns", "t_ms,depth,F_mN"])
    assert rc == 2
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert "no column 'depth'" in err and "columns in the file: t_ms, pos_mm, F_mN" in err


def test_liver_fit_predicts_held_out_insertions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = [LIVER / f"liver2_insertion{n}.csv.gz" for n in (20, 21, 22, 23)]
    rc = main(["fit", *map(str, files), "--split", "--out", str(tmp_path / "liver.toml"), "--json", "--no-model"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["runs"] == ["liver2_insertion20", "liver2_insertion22"]
    for row in res["holdout_structure"]["trials"]:
        measured = pd.read_csv(LIVER / f"{row['trial']}.csv.gz")["force_N"].to_numpy()
        # Better than predicting no force at all, and the shape follows the measurement.
        assert row["rmse_n"] < 0.6 * float(np.sqrt(np.mean(measured**2)))
        assert row["correlation"] > 0.8


def test_cli_defaults_match_the_segmentation_defaults() -> None:
    import argparse

    from pcnl_rig.analysis.cli_options import add_run_options
    from pcnl_rig.analysis.phases import SegmentOptions

    p = argparse.ArgumentParser()
    add_run_options(p)
    a = p.parse_args([])
    d = SegmentOptions()
    assert (a.contact_threshold, a.puncture_drop, a.puncture_window, a.knee, a.knee_window) == (
        d.contact_threshold_n, d.puncture_drop_n, d.puncture_window_mm, d.knee_ratio, d.knee_window_mm)
