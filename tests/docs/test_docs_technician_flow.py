"""A technician's day, end to end, following the README's "Pointing it at a real rig" literally.

The commands are read from README.md's section (never copied here) and run in order, each as the shell runs it
(``bash -c``, globs and quotes as typed), from a scratch directory that sees the repository's ``protocols/`` and
``rigs/``: ``pcnl-rig sim serve`` (its default, noisy FT300: σ ≈ 0.5 N at 100 Hz) as a separate process, the dry run,
the velocity series, the depth series right after it on the same rig through the production drivers, ``inspect``,
``export`` and ``compare`` on the whole run folder.  Every command must exit with 0.  Then, from ``compare``'s own
figures (``--json``, the same comparison as its report):

- every trial of both series is compared;
- each insertion speed is the protocol's within 1 % (not the approach's);
- each first-contact force (the largest force within 5 mm below the contact; the drop of the gel's first
  puncture after it is often inside the FT300's noise at 100 Hz, so it need not be detected) lies in the model's
  band: the model's own figure (seen through the same smoothing) ± (0.2 N + 10 % + 4.5 σ of the smoothed noise).
  The simulated gel *is* the model, so what separates the two is the sensor's noise: the figure is the largest of
  the window's samples, so it carries their noise.  At 160 mm/s the 5 mm window holds three or four raw samples
  (σ ≈ 0.5 N each, no smoothing within the 1 mm travel cap): a fixed 0.65 N band there failed about one run in
  four, on a quiet machine as on a busy one (``compare --json`` gives ``smoothed_noise_n`` and
  ``first_contact_samples`` for each trial); at the slow speeds the smoothing brings σ to 0.12–0.22 N;
- puncture counts and depths are identical (to the 0.1 mm printed) between the run's summary table (its
  ``punct.`` column: the first puncture's depth), ``index.csv``
  (columns ``n_punctures``, the count, ``puncture_depth_mm``, the first puncture's depth, and ``puncture_depths_mm``,
  all of them) and the report (``compare``'s ``punctures`` and ``measured_puncture_depths``).

Depends on i16's analysis work (issue 18: detection on FT300 noise, ``compare`` on a run folder, the insertion speed
from the recorded protocol, one puncture definition for summary, index and report).  On a branch without it this test
fails at ``pcnl-rig compare runs`` ("no recording at runs") or at the puncture columns of ``index.csv``: that is the
missing feature, not a reason to skip or weaken the test.
"""

from __future__ import annotations

import csv
import json
import math
import os
import queue
import shlex
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from docs_commands import ROOT, DocCommand, section_commands

pytestmark = pytest.mark.timeout(900)

SECTION = "Pointing it at a real rig"
#: Bounds hangs only (a busy 2-core machine): the depth series itself takes about 40 s.
COMMAND_TIMEOUT_S = 400.0
SERVE_START_TIMEOUT_S = 60.0


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # the venv's pcnl-rig
    env["COLUMNS"] = "200"  # the summary tables on one line each, as on a wide terminal
    return env


def _first_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The first line the process prints, waited for with a deadline (a reader thread: readline has no timeout)."""
    lines: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    stdout = proc.stdout
    threading.Thread(target=lambda: lines.put(stdout.readline()), daemon=True).start()
    try:
        return lines.get(timeout=timeout_s)
    except queue.Empty:
        raise AssertionError(f"sim serve printed nothing within {timeout_s:.0f} s") from None


def _run(command: DocCommand, cwd: Path) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(["bash", "-c", command.text], cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=COMMAND_TIMEOUT_S)
    tail = f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    assert done.returncode == 0, f"{command.where}: exit {done.returncode}\n{tail}"
    return done


def _summary_rows(stderr: str) -> dict[str, list[str]]:
    """The run's summary table: the cells of each trial row, by trial number."""
    rows: dict[str, list[str]] = {}
    for line in stderr.splitlines():
        cells = line.split()
        if len(cells) > 4 and cells[0].isdigit() and cells[4] in ("success", "fail", "abort", "no_contact"):
            rows[cells[0]] = cells
    return rows


def _read_index(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_readme_day_two_series_then_compare_everything(tmp_path: Path) -> None:
    commands = section_commands(ROOT / "README.md", SECTION)
    assert commands and commands[0].text.startswith("pcnl-rig sim serve"), [c.text for c in commands]
    for name in ("protocols", "rigs"):
        (tmp_path / name).symlink_to(ROOT / name)
    serve = subprocess.Popen(shlex.split(commands[0].text), cwd=tmp_path, env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    outputs: dict[str, subprocess.CompletedProcess[str]] = {}
    try:
        where = json.loads(_first_line(serve, SERVE_START_TIMEOUT_S))
        assert where["ur"]["rtde_port"] and where["ft300"]["port"]
        for command in commands[1:]:
            outputs[command.text] = _run(command, tmp_path)
        extra = subprocess.run(["pcnl-rig", "compare", "runs", "--json", "--no-report"], cwd=tmp_path, env=_env(),
                               capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S)
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            serve.wait(timeout=30)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.wait()
    assert serve.returncode == 0, serve.stderr.read() if serve.stderr else ""

    dry = next(o for t, o in outputs.items() if "--dry-run" in t)
    assert "within limits" in dry.stdout and "every site has gel" in dry.stdout
    series = {p.name.split("_", 1)[1]: p for p in sorted((tmp_path / "runs").iterdir()) if p.is_dir()
              and (p / "index.csv").exists()}
    assert set(series) == {"thesis-velocity-series", "thesis-depth-series"}
    index = {name: _read_index(path / "index.csv") for name, path in series.items()}
    assert [len(index["thesis-velocity-series"]), len(index["thesis-depth-series"])] == [5, 3]
    assert all(r["status"] == "success" for rows in index.values() for r in rows), index
    assert any((tmp_path / "export").iterdir())
    assert (tmp_path / "report").is_dir() and any((tmp_path / "report").rglob("*.html"))

    assert extra.returncode == 0, extra.stderr[-3000:]
    compared: list[dict[str, Any]] = json.loads(extra.stdout)["trials"]
    rows_by_slug = {Path(r["file"]).stem: (name, r) for name, rows in index.items() for r in rows}
    matched: dict[str, dict[str, Any]] = {}
    for trial in compared:
        slugs = [s for s in rows_by_slug if s in str(trial["trial"])]
        assert len(slugs) == 1, (trial["trial"], list(rows_by_slug))
        matched[slugs[0]] = trial
    assert set(matched) == set(rows_by_slug), "every trial of both series is compared"

    summaries = {name: _summary_rows(next(o.stderr for t, o in outputs.items()
                                          if f"{name}.toml" in t and "--operator" in t)) for name in series}
    for slug, trial in matched.items():
        name, row = rows_by_slug[slug]
        speed = float(row["speed_mm_s"])
        assert trial["speed_mm_s"] == pytest.approx(speed, rel=0.01), (slug, trial["speed_mm_s"])
        measured, predicted = trial["measured_first_contact_force_n"], trial["predicted_first_contact_force_n"]
        assert measured is not None and predicted is not None, slug
        # The largest of a few samples with σ noise lies within 4.5 σ of the noise-free largest but for ~1e-5.
        allowed = 0.2 + 0.1 * abs(predicted) + 4.5 * trial["smoothed_noise_n"]
        assert abs(measured - predicted) <= allowed, (slug, measured, predicted, allowed,
                                                     trial["first_contact_samples"])
        count = int(row["n_punctures"])
        assert count == len(trial["punctures"]) == trial["measured_n_punctures"], (slug, count, trial["punctures"])
        assert row["puncture_depths_mm"] == trial["measured_puncture_depths"], (slug, row, trial["punctures"])
        # One number for one quantity: the peak, measured and the model's through the same processing, is the same
        # in the run summary, index.csv and compare.
        cells = summaries[name][row["trial"]]
        assert trial["measured_peak_force_n"] == pytest.approx(float(row["peak_force_n"]), abs=1e-4), (slug, row)
        assert cells[5] == f"{float(row['peak_force_n']):.2f}", (slug, cells)
        if trial["predictor"] == "recorded prediction":
            assert trial["predicted_peak_force_n"] == pytest.approx(float(row["model_peak_n"]), abs=1e-4), (slug, row)
        assert cells[6] == f"{float(row['model_peak_n']):.2f}", (slug, cells)
        # The summary's "punct." column is the first puncture's depth ("—" for none, "n/d" where the model's drop is
        # below what the sensor resolves), as index.csv's puncture_depth_mm (columns: #, site, mm/s, depth, status,
        # peak N, model N, range, punct., steady N).
        punct_cell = cells[8]
        if count:
            depth = float(row["puncture_depth_mm"])
            assert round(trial["punctures"][0]["depth_mm"], 1) == round(depth, 1), (slug, trial["punctures"], depth)
            assert punct_cell == f"{depth:.1f}", (slug, punct_cell, depth)
        else:
            assert row["puncture_depth_mm"] in ("", "nan") or math.isnan(float(row["puncture_depth_mm"]))
            expected = ("n/d",) if row["puncture_detectable"] == "no" else ("—", "–", "-")
            assert punct_cell in expected, (slug, punct_cell, row["puncture_detectable"])
