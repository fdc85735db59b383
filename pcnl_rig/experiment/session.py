"""One series from the command line: connect, run with a live display, print the summary — `pcnl-rig run`'s body."""

from __future__ import annotations

import contextlib
import logging
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

from rich import box
from rich.console import Console
from rich.table import Table

from pcnl_rig.config import RigConfig
from pcnl_rig.errors import ExitCode, exit_code_for_signal
from pcnl_rig.experiment.devices import connect_rig
from pcnl_rig.experiment.metrics import TrialMetrics
from pcnl_rig.experiment.plan import Plan
from pcnl_rig.experiment.predict import model_params, trial_predictor
from pcnl_rig.experiment.progress import ProgressSink, RichProgress
from pcnl_rig.experiment.results import SeriesResult
from pcnl_rig.experiment.run_metadata import RunInfo
from pcnl_rig.experiment.runner import Runner
from pcnl_rig.experiment.status import Status
from pcnl_rig.logsetup import stderr_console
from pcnl_rig.paths import inside, path_component
from pcnl_rig.recording.live import LiveOptions, open_live_view

if TYPE_CHECKING:
    from pcnl_rig.recording.rerun_sink import RerunSink

log = logging.getLogger(__name__)


def series_dir(out_dir: Path, protocol_name: str) -> Path:
    """A new directory for one series: ``<out>/<UTC date-time>_<protocol>`` (never reused)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    name = path_component(protocol_name)
    path = Path(out_dir) / f"{stamp}_{name}"
    n = 1
    while path.exists():
        n += 1
        path = Path(out_dir) / f"{stamp}_{name}_{n}"
    return inside(Path(out_dir), path)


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


def run_series(plan: Plan, rig: RigConfig, *, protocol_path: Path, rig_path: Path | None, operator: str,
               notes: str, out_dir: Path, view: bool = False, model: str = "gel10",
               console: Console | None = None, quiet: bool = False, live: LiveOptions | None = None) -> SeriesResult:
    """Connect the rig of ``rig``, run ``plan`` with a live display, print the summary and the files written.

    :raises RigError: a device could not be reached, or failed (recorded as ``fail`` in the series file first).
    """
    console = console or stderr_console
    directory = series_dir(out_dir, plan.protocol.name)
    info: RunInfo = {"operator": operator, "notes": notes, "protocol_path": str(protocol_path),
                            "rig_path": str(rig_path or ""), "model": model,
                            "protocol_bytes": Path(protocol_path).read_bytes()}
    progress: ProgressSink = ProgressSink() if quiet else RichProgress(console)
    with contextlib.ExitStack() as stack:
        # One live view serves every trial's recording in turn; closed after the series.
        sink = stack.enter_context(_view_sink(directory)) if view else None
        sink = stack.enter_context(open_live_view(live, directory)) if live is not None else sink  # --live
        stack.enter_context(progress)
        predictor = trial_predictor(plan.protocol, model_params(model))  # /model/prediction, as the demo records
        runner = Runner(lambda: connect_rig(rig), plan, directory, info, config=rig, progress=progress, view=sink,
                        predictor=predictor)
        result = runner.run()
    console.print(summary_table(result))
    console.print(f"recordings: {result.out_dir}  (index: {result.index_path.name}; inspect a trial with "
                  f"'pcnl-rig inspect FILE')")
    return result


def series_exit_code(result: SeriesResult) -> ExitCode:
    """The process exit code of a series (the same rule for ``run`` and ``demo``)."""
    if result.signal:
        return exit_code_for_signal(result.signal)
    return {Status.SUCCESS: ExitCode.OK, Status.NO_CONTACT: ExitCode.NO_CONTACT,
            Status.ABORT: ExitCode.SIGINT}.get(result.status, ExitCode.TRIAL_FAILED)


def _view_sink(directory: Path) -> RerunSink:
    """The live rerun view of ``--view``: a viewer where there is a display, else ``.rrd`` files in ``directory``."""
    from pcnl_rig.recording.rerun_sink import live_view

    sink = live_view(directory / "view.mcap")
    if sink.save_path is not None:
        log.warning("no display for a live viewer: the rerun view is saved beside the recordings (%s); open it "
                    "with 'rerun FILE.rrd'", directory)
    return sink
