"""Export to CSV and Parquet reloads to the same values; a Run built by hand (from an imported CSV) exports too."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from recording_helpers import record_run

from pcnl_rig.cli import main as cli_main
from pcnl_rig.recording import Run, export_run, load_run
from pcnl_rig.recording import topics as t
from pcnl_rig.recording.export import ExportError


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("exp") / "run.mcap"
    record_run(path, seed=3)
    return path


def same_frame(got: pd.DataFrame, want: pd.DataFrame) -> None:
    assert list(got.columns) == list(want.columns)
    assert np.array_equal(got.index.to_numpy(), want.index.to_numpy())
    for col in want.columns:
        w, g = want[col], got[col]
        if pd.api.types.is_float_dtype(w):
            assert np.array_equal(g.to_numpy(np.float64).view(np.uint64), w.to_numpy(np.float64).view(np.uint64)), col
        else:
            assert [None if pd.isna(x) else x for x in g] == [None if pd.isna(x) else x for x in w], col


def test_parquet_export_reloads_exactly(run_path: Path, tmp_path: Path) -> None:
    run = load_run(run_path)
    files = export_run(run_path, tmp_path / "pq", "parquet")
    assert {f.name for f in files} >= {"ft300_wrench.parquet", "ur_state.parquet", "run_metadata.json",
                                       "protocol.toml"}
    for topic, df in run.topics.items():
        if len(df):
            same_frame(pd.read_parquet(tmp_path / "pq" / f"{topic.strip('/').replace('/', '_')}.parquet"), df)
    meta = json.loads((tmp_path / "pq" / "run_metadata.json").read_text())
    assert meta["status"] == "success" and meta["metadata"]["run_start"]["run_id"] == "test-3"
    assert (tmp_path / "pq" / "attachments" / "rig.toml").read_bytes() == run.attachments["rig.toml"]


def test_csv_export_reloads_to_the_same_floats(run_path: Path, tmp_path: Path) -> None:
    run = load_run(run_path)
    export_run(run, tmp_path / "csv", "csv")
    for topic in (t.FT300_WRENCH_RAW, t.UR_STATE, t.NEEDLE):
        df = pd.read_csv(tmp_path / "csv" / f"{topic.strip('/').replace('/', '_')}.csv", index_col="t_s")
        same_frame(df, run.topics[topic])


def test_export_refuses_to_overwrite_and_cli_exports(run_path: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    assert cli_main(["export", str(run_path), "--format", "csv", "-o", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert str(out / "needle.csv") in printed
    assert cli_main(["export", str(run_path), "--format", "csv", "-o", str(out)]) == 2  # clean error, no traceback
    assert "already exists" in capsys.readouterr().err
    assert cli_main(["export", str(run_path), "--format", "csv", "-o", str(out), "--force"]) == 0
    with pytest.raises(ExportError, match="format"):
        export_run(run_path, out, "xlsx")  # type: ignore[arg-type]


def test_a_run_built_by_hand_exports(tmp_path: Path) -> None:
    df = pd.DataFrame({"depth_mm": [0.0, 1.0, 2.0], "axial_force_n": [0.0, 0.4, 0.9]},
                      index=pd.Index([0.0, 0.2, 0.4], name="t_s"))
    run = Run(topics={t.NEEDLE: df})
    assert run.status == "unknown" and not run.crashed and run.duration_s == 0.4
    files = export_run(run, tmp_path, "csv")
    assert pd.read_csv(files[0], index_col="t_s")["axial_force_n"].tolist() == [0.0, 0.4, 0.9]
    with pytest.raises(KeyError, match="/needle"):
        run["/ft300/wrench"]


def test_loading_something_that_is_not_a_run_is_a_clean_error(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not mcap")
    assert cli_main(["inspect", str(bad)]) == 2
    assert "not a readable MCAP" in capsys.readouterr().err
    assert cli_main(["inspect", str(tmp_path / "missing.mcap")]) == 2
    assert "no recording" in capsys.readouterr().err
