"""`compare` and `fit` honest about their inputs: trials that did not succeed are left out and listed, `fit --split`
groups the rig's repeats by protocol point, outputs are checked before any work, the estimates come first, a fit with
nothing held out still gets its report, and the help and tables say what they mean."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from analysis_helpers import model_trace, write_demo_run

from pcnl_rig.analysis.cli_support import TrialStatus, trial_status
from pcnl_rig.analysis.validate import split_alternate, split_groups
from pcnl_rig.cli import main
from pcnl_rig.experiment.index import read_index, write_index
from pcnl_rig.model import preset
from pcnl_rig.recording.loader import Run
from pcnl_rig.recording.recorder import RunStatus

TRIP = "safety trip: axial force 12.3 N above the 10 N limit"
NO_GEL = "the force never left the sensor's noise band where gel should be"


def _series(folder: Path, trials: list[tuple[float, float, int, RunStatus, str]]) -> Path:
    """A rig-like series folder: one recording per (speed, depth, repeat, status, reason) and its index.csv."""
    folder.mkdir()
    rows = []
    for i, (speed, depth, repeat, status, reason) in enumerate(trials, start=1):
        name = f"trial_{i:03d}_S{i}_{speed:g}mm_s_{depth:g}mm_r{repeat}.mcap"
        write_demo_run(folder / name, preset("gel10"), speed, depth, seed=i, status=status, reason=reason)
        rows.append({"trial": i, "site": f"S{i}", "speed_mm_s": speed, "depth_mm": depth, "repeat": repeat,
                     "status": status, "reason": reason, "file": name})
    write_index(folder / "index.csv", rows)
    return folder


def _csv(path: Path, speed: float, seed: int, *, force_scale: float = 1.0) -> Path:
    tr = model_trace(preset("gel10"), speed, 30.0, seed=seed, name=path.stem, dt_s=4e-3)
    pd.DataFrame({"time_s": tr.t_s, "displacement_mm": tr.depth_mm,
                  "force_N": tr.force_n * force_scale}).to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A series with one successful trial, one that tripped and one that met no gel."""
    return _series(tmp_path_factory.mktemp("mixed") / "series", [
        (10.0, 30.0, 1, "success", "done"), (10.0, 30.0, 2, "fail", TRIP), (10.0, 30.0, 3, "no_contact", NO_GEL)])


@pytest.fixture(scope="module")
def repeats(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two repeats at each of two speeds to 30 mm, and one trial to 40 mm (a group of one)."""
    return _series(tmp_path_factory.mktemp("repeats") / "series", [
        (10.0, 30.0, 1, "success", "done"), (20.0, 30.0, 1, "success", "done"), (10.0, 30.0, 2, "success", "done"),
        (20.0, 30.0, 2, "success", "done"), (10.0, 40.0, 1, "success", "done")])


@pytest.fixture(scope="module")
def csvs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("csv")
    return [_csv(d / f"run{i}.csv", speed, i) for i, speed in enumerate((5.0, 10.0, 20.0))]


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, dict[str, Any]]:
    rc = main([*argv, "--json"])
    return rc, json.loads(capsys.readouterr().out)


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err and "Traceback" not in err, err
    return err


# 1. Trials that did not end with success are left out and listed.

def test_compare_leaves_out_and_lists_the_trials_that_did_not_succeed(mixed: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    rc, res = _json(capsys, ["compare", str(mixed), "--no-report"])
    assert rc == 0
    assert [(t["trial"], t["status"]) for t in res["trials"]] == [("trial_001_S1_10mm_s_30mm_r1", "success")]
    assert res["excluded"] == [
        {"trial": "trial_002_S2_10mm_s_30mm_r2", "status": "fail", "reason": TRIP},
        {"trial": "trial_003_S3_10mm_s_30mm_r3", "status": "no_contact", "reason": NO_GEL}]


def test_compare_prints_the_excluded_trials_before_the_results(mixed: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", str(mixed), "--no-report"]) == 0
    out = capsys.readouterr().out
    excluded, results = out.index("excluded: 2 trial(s)"), out.index("measured vs predicted")
    assert excluded < results
    assert "no_contact" in out[excluded:results] and "safety trip" in out[excluded:results]
    table = out[results:]
    header = next(line for line in table.splitlines() if "v mm/s" in line)
    assert "status" in header
    assert "success" in table and "trial_002" not in table


def test_include_failed_uses_every_trial(mixed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, res = _json(capsys, ["compare", str(mixed), "--no-report", "--include-failed"])
    assert rc == 0 and res["excluded"] == []
    assert [t["status"] for t in res["trials"]] == ["success", "fail", "no_contact"]
    rc, fit = _json(capsys, ["fit", str(mixed), "--include-failed", "--no-model", "--out", str(tmp_path / "f.toml")])
    assert rc == 0 and len(fit["runs"]) == 3


def test_fit_leaves_out_and_lists_the_trials_that_did_not_succeed(mixed: Path, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    rc, res = _json(capsys, ["fit", str(mixed), "--no-model", "--out", str(tmp_path / "f.toml")])
    assert rc == 0
    assert res["runs"] == ["trial_001_S1_10mm_s_30mm_r1"]
    assert [(e["trial"], e["status"]) for e in res["excluded"]] == [
        ("trial_002_S2_10mm_s_30mm_r2", "fail"), ("trial_003_S3_10mm_s_30mm_r3", "no_contact")]
    assert main(["fit", str(mixed), "--no-model", "--out", str(tmp_path / "g.toml")]) == 0
    out = capsys.readouterr().out
    assert out.index("excluded: 2 trial(s)") < out.index("fit of 1 run(s)")


@pytest.mark.parametrize("command", ["compare", "fit"])
def test_every_run_excluded_is_a_one_line_error_naming_the_option(mixed: Path, tmp_path: Path, command: str,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    failed = [str(p) for p in sorted(mixed.glob("trial_00[23]_*.mcap"))]
    rc = main([command, *failed, "--out", str(tmp_path / ("rep" if command == "compare" else "f.toml"))])
    assert rc == 2
    err = _one_line_error(capsys)
    assert "every run" in err and "excluded" in err and "1 fail, 1 no_contact" in err and "--include-failed" in err


def test_csv_files_have_no_status_and_are_used(csvs: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    rc, res = _json(capsys, ["compare", str(csvs[0]), "--no-report", "--preset", "gel10"])
    assert rc == 0 and res["excluded"] == []
    assert [(t["trial"], t["status"]) for t in res["trials"]] == [("run0", None)]


def test_status_of_a_recording_without_run_stop() -> None:
    needle = pd.DataFrame({"depth_mm": [0.0], "axial_force_n": [0.0]})
    crashed = Run(topics={"/needle": needle}, metadata={"run_start": {"speed_mm_s": 10.0}}, crashed=True)
    assert trial_status(crashed) == TrialStatus("crashed", "the recording did not close")
    # The series index says what became of it, when the recording cannot.
    assert trial_status(crashed, TrialStatus("fail", TRIP)) == TrialStatus("fail", TRIP)
    assert trial_status(Run(topics={"/needle": needle})).successful  # another program's file: nothing to go by


# 2. fit --split on the rig's own recordings.

def test_split_takes_the_groups_it_is_given() -> None:
    names = ["trial_001_S1_r1", "trial_002_S2_r1", "trial_003_S1_r2", "trial_004_S2_r2", "trial_005_S3_r1", "liver01",
             "liver02"]
    points = [(10.0, 30.0), (20.0, 30.0), (10.0, 30.0), (20.0, 30.0), (10.0, 40.0), None, None]
    fit, hold = split_alternate(names, points)
    assert [names[i] for i in fit] == ["trial_001_S1_r1", "trial_002_S2_r1", "trial_005_S3_r1", "liver01"]
    assert [names[i] for i in hold] == ["trial_003_S1_r2", "trial_004_S2_r2", "liver02"]
    assert {g.key: (g.fitted, g.held_out) for g in split_groups(names, points)}[(10.0, 40.0)] == ([4], [])
    assert split_alternate(names[:5]) == (list(range(5)), [])  # by name alone: every trial a group of one


def test_fit_split_holds_out_every_other_repeat_of_each_protocol_point(repeats: Path, tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    rc, res = _json(capsys, ["fit", str(repeats), "--split", "--no-model", "--out", str(tmp_path / "f.toml")])
    assert rc == 0
    assert res["runs"] == ["trial_001_S1_10mm_s_30mm_r1", "trial_002_S2_20mm_s_30mm_r1",
                           "trial_005_S5_10mm_s_40mm_r1"]
    assert [t["trial"] for t in res["holdout_structure"]["trials"]] == ["trial_003_S3_10mm_s_30mm_r2",
                                                                        "trial_004_S4_20mm_s_30mm_r2"]
    assert {g["group"]: g["held_out"] for g in res["split"]} == {
        "10 mm/s to 30 mm": "trial_003_S3_10mm_s_30mm_r2", "20 mm/s to 30 mm": "trial_004_S4_20mm_s_30mm_r2",
        "10 mm/s to 40 mm": "–"}
    # Printed: which runs were fitted and which held out, then the held-out errors with the sign of their Δ.
    assert main(["fit", str(repeats), "--split", "--no-model", "--out", str(tmp_path / "g.toml")]) == 0
    out = capsys.readouterr().out
    split = out.index("--split: fitted and held-out runs per group")
    assert split < out.index("fit of 3 run(s)") < out.index("held-out runs predicted")
    assert "10 mm/s to 40 mm" in out[split:] and "held out" in out[split:]
    assert out.index("Δpeak N") < out.index("Δ = predicted − measured")


# 3. Outputs checked before any work starts.

def test_fit_writes_into_a_folder_that_does_not_exist_yet(csvs: list[Path], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    out, report = tmp_path / "new" / "deeper" / "fitted.toml", tmp_path / "also" / "new" / "report"
    rc = main(["fit", *map(str, csvs[:2]), "--holdout", str(csvs[2]), "--no-model", "--out", str(out), "--report",
               str(report)])
    assert rc == 0, capsys.readouterr().err
    assert out.is_file() and (report / "report.html").is_file()


@pytest.mark.parametrize(("argv", "option"), [
    (["fit", "--out", "{blocker}/fitted.toml"], "--out"),
    (["fit", "--out", "{folder}"], "--out"),
    (["fit", "--report", "{blocker}/report"], "--report"),
    (["compare", "--out", "{blocker}/report"], "--out"),
    (["compare", "--out", "{blocker}"], "--out"),
])
def test_an_output_that_cannot_be_written_is_refused_before_any_run_is_loaded(
        argv: list[str], option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder", encoding="utf-8")
    args = [a.format(blocker=blocker, folder=tmp_path) for a in argv]
    # The RUN does not exist: an error about it would mean the runs were loaded before the output was checked.
    rc = main([args[0], str(tmp_path / "missing.mcap"), *args[1:]])
    assert rc == 2
    err = _one_line_error(capsys)
    assert option in err and "missing.mcap" not in err, err


# 4. The estimates come before anything that can fail.

@pytest.mark.parametrize("as_json", [False, True])
def test_estimates_are_printed_and_written_before_a_held_out_run_fails(csvs: list[Path], tmp_path: Path,
                                                                        as_json: bool,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(0.0, 5.0, 0.01)
    air = tmp_path / "air.csv"  # moves, never touches anything: its prediction fails (no contact)
    pd.DataFrame({"time_s": t, "displacement_mm": 5 * t, "force_N": np.zeros_like(t)}).to_csv(air, index=False)
    out = tmp_path / "fitted.toml"
    rc = main(["fit", *map(str, csvs), "--holdout", str(air), "--no-model", "--out", str(out),
               *(["--json"] if as_json else [])])
    assert rc == 2
    captured = capsys.readouterr()
    assert "contact" in captured.err
    assert out.is_file()
    if as_json:
        res = json.loads(captured.out)
        assert res["estimates"]["cutting_force_n"]["value"] > 0 and "contact" in res["error"]
    else:
        assert "fit of 3 run(s)" in captured.out and "cutting_force_n" in captured.out
        assert f"parameter set written: {out}" in captured.out


# 5. A report of a fit with nothing held out.

def test_fit_report_with_nothing_held_out_reports_the_fit(csvs: list[Path], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    report = tmp_path / "report"
    rc = main(["fit", *map(str, csvs), "--no-model", "--out", str(tmp_path / "f.toml"), "--report", str(report)])
    assert rc == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "fit of 3 run(s)" in out and f"report: {report / 'report.html'}" in out
    page = (report / "report.html").read_text(encoding="utf-8")
    assert "Fitted parameters (3 run(s))" in page and "cutting_force_n" in page and "nothing was held out" in page
    for name in ("run0", "run1", "run2"):
        assert f'id="{name}"' in page and (report / f"{name}.png").is_file()


# 6. and 7. What the help and the tables say.

@pytest.mark.parametrize("command", ["compare", "fit"])
def test_help_has_no_doubled_percent_and_names_include_failed(command: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main([command, "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "%%" not in text
    if command == "fit":
        assert "95 % confidence" in text
    assert "--include-failed" in text


def test_compare_says_which_way_delta_points(csvs: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", str(csvs[0]), "--no-report", "--preset", "gel10"]) == 0
    out = capsys.readouterr().out
    assert out.index("Δpeak N") < out.index("Δ = predicted − measured") < out.index("straight line")


def test_fit_lists_a_trial_the_index_has_without_a_recording(mixed: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    series = tmp_path / "series"
    shutil.copytree(mixed, series)
    rows = read_index(series / "index.csv")
    write_index(series / "index.csv", [*rows, {"trial": 4, "status": "abort", "reason": "operator stop", "file": ""}])
    rc, res = _json(capsys, ["fit", str(series), "--no-model", "--out", str(tmp_path / "f.toml")])
    assert rc == 0 and res["runs"] == ["trial_001_S1_10mm_s_30mm_r1"]
    assert {"trial": "series/trial 4", "status": "abort", "reason": "no recording (operator stop)"} in res["excluded"]
