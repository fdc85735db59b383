"""What ``pcnl-rig run`` and ``pcnl-rig demo`` print after a series: one table row per trial and where the files are."""

from __future__ import annotations

import math
from pathlib import Path

from rich import box
from rich.console import Console
from rich.table import Table

from pcnl_rig.experiment.metrics import TrialMetrics
from pcnl_rig.experiment.results import SeriesResult


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:.{digits}f}"


def _model_range(m: TrialMetrics) -> str:
    if math.isnan(m.model_peak_low_n):
        return "—"
    return f"{m.model_peak_low_n:.2f}–{m.model_peak_high_n:.2f}"


def _puncture_cell(m: TrialMetrics) -> str:
    """The first puncture's depth, or why there is none: the model's drop below what the sensor can resolve."""
    if not math.isnan(m.puncture_depth_mm):
        return f"{m.puncture_depth_mm:.1f}"
    return "n/d" if m.puncture_detectable == "no" else "—"


def summary_table(result: SeriesResult) -> Table:
    """One row per trial: status, headline figures and the model's prediction."""
    colour = {"success": "green", "abort": "yellow", "fail": "red", "no_contact": "yellow"}
    title = f"series {result.status.upper()}" + (f": {result.reason}" if result.reason else "")
    table = Table(box=box.SIMPLE_HEAD, title=title,
                  title_style=f"bold {colour.get(result.status, 'white')}",
                  caption="peak N: the largest smoothed force; model N: the model's peak taken the same way, through "
                          "the trial's measured noise (median of seeded draws, 95 % range beside); punct.: the first "
                          "puncture's depth (mm), n/d where the model's drop is below what the sensor resolves at "
                          "that speed and noise", caption_justify="left")
    for col in ("#", "site", "mm/s", "depth", "status", "peak N", "model N", "range", "punct.", "steady N"):
        table.add_column(col, justify="left" if col in ("site", "status") else "right", no_wrap=True)
    for r in result.trials:
        t, m = r.trial, r.metrics
        table.add_row(str(t.index), t.site.name, f"{t.speed_mm_s:g}", f"{t.depth_mm:g}",
                      f"[{colour.get(r.status, 'white')}]{r.status}[/]", _fmt(m.peak_force_n),
                      _fmt(m.model_peak_n), _model_range(m), _puncture_cell(m), _fmt(m.steady_mean_force_n))
    return table


def print_series(result: SeriesResult, console: Console, *, report: Path | None = None) -> None:
    """The summary table, then where the recordings (and the report, if one was written) are."""
    # Piped or captured, a console is 80 columns wide and rich would cut the table's cells to fit; the table is
    # printed at its natural width instead (a terminal keeps its own width).
    if console.is_terminal:
        console.print(summary_table(result))
    else:
        width = console.width
        console.width = max(width, 140)
        try:
            console.print(summary_table(result))
        finally:
            console.width = width
    if report is None:
        console.print(f"recordings: {result.out_dir}  (index: {result.index_path.name}; inspect a trial with "
                      f"'pcnl-rig inspect FILE')")
    else:
        console.print(f"recordings: {result.out_dir}\nreport: {report} (one measured-versus-model PNG per trial)")
