"""`split_alternate` and `fit --split`: which files are fitted and which held out (never both)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from analysis_helpers import model_trace

from pcnl_rig.analysis.validate import split_alternate
from pcnl_rig.cli import main
from pcnl_rig.model import preset


def test_split_alternates_within_each_group() -> None:
    names = ["liver2_insertion21", "liver1_insertion00", "liver2_insertion20", "liver1_insertion01",
             "liver1_insertion02", "liver2_insertion22", "single"]
    fit, hold = split_alternate(names)
    assert set(fit).isdisjoint(hold)
    assert sorted(fit + hold) == list(range(len(names)))
    assert sorted(names[i] for i in fit) == ["liver1_insertion00", "liver1_insertion02", "liver2_insertion20",
                                              "liver2_insertion22", "single"]
    assert sorted(names[i] for i in hold) == ["liver1_insertion01", "liver2_insertion21"]


def test_split_of_one_file_holds_nothing_out() -> None:
    assert split_alternate(["a1"]) == ([0], [])


def test_fit_split_holds_out_the_odd_files_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = []
    for i, speed in enumerate((5.0, 10.0, 20.0, 10.0, 5.0)):
        tr = model_trace(preset("gel10"), speed, 40.0, seed=i, name=f"run{i}", dt_s=4e-3)
        p = tmp_path / f"run{i}.csv"
        pd.DataFrame({"time_s": tr.t_s, "displacement_mm": tr.depth_mm, "force_N": tr.force_n}).to_csv(p, index=False)
        files.append(str(p))
    rc = main(["fit", *files, "--split", "--no-model", "--out", str(tmp_path / "f.toml"), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    fitted = set(res["runs"])
    held = {t["trial"] for t in res["holdout_structure"]["trials"]}
    assert fitted == {"run0", "run2", "run4"}
    assert held == {"run1", "run3"}
    assert not fitted & held  # a held-out file that was also fitted would flatter the model


def test_a_group_is_the_name_without_its_whole_trailing_number() -> None:
    # run7 … run10 are one group of four (the number's width changes at 10): half fitted, half held out.
    names = ["run7", "run8", "run9", "run10"]
    fit, hold = split_alternate(names)
    assert len(fit) == 2 and len(hold) == 2
    assert set(fit).isdisjoint(hold) and sorted(fit + hold) == [0, 1, 2, 3]
