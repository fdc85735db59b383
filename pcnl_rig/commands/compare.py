"""`pcnl-rig compare`: compare measured forces of runs with the model."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pcnl_rig.analysis.cli_support import TrialStatus
    from pcnl_rig.analysis.compare import TrialComparison
    from pcnl_rig.analysis.predict import Predictor
    from pcnl_rig.recording.loader import Run

#: Columns of the printed table (key in TrialComparison.summary(), header).
_COLUMNS = (
    ("trial", "trial"), ("status", "status"), ("speed_mm_s", "v mm/s"), ("max_depth_mm", "depth mm"),
    ("measured_peak_force_n", "peak meas N"), ("predicted_peak_force_n", "peak pred N"),
    ("diff_peak_force_n", "Δpeak N"), ("measured_peak_depth_mm", "@ mm"), ("measured_n_punctures", "punct."),
    ("measured_first_puncture_force_n", "1st punct N"), ("measured_steady_slope_n_per_mm", "slope meas N/mm"),
    ("predicted_steady_slope_n_per_mm", "slope pred N/mm"), ("rmse_n", "RMSE N"), ("correlation", "r"),
)


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from pcnl_rig.analysis.cli_options import CSV_HELP, add_run_options

    p = sub.add_parser(
        "compare",
        help="compare measured forces of runs with the model",
        description="Compare the measured axial force of one run or a series with the needle–tissue model: segment "
                    "the phases, then per trial the peak force and its depth, the punctures, the steady-phase slope "
                    "(friction per unit length), RMSE and correlation, and the differences. Prints a table (or "
                    "JSON) and writes a self-contained HTML report with PNG plots. " + CSV_HELP,
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN",
                   help="recordings (.mcap), CSV files, a series folder (its trial recordings), its index.csv, or a "
                        "folder of series folders (runs/: every series in it)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--params", type=Path, metavar="P.toml",
                     help="model parameter set (e.g. the output of 'pcnl-rig fit'); default: the run's recorded "
                          "/model/prediction if it has one, else the gel10 preset")
    src.add_argument("--preset", metavar="NAME", help="a named model parameter set (thesis, gel10, kidney)")
    p.add_argument("--no-align", action="store_true",
                   help="use the run's depth as is (registered to the surface) instead of moving the model's surface "
                        "to the detected contact")
    p.add_argument("--json", action="store_true", help="print the per-trial figures as JSON")
    p.add_argument("--out", type=Path, default=Path("compare-report"), metavar="DIR",
                   help="directory of the HTML report and PNGs (default: %(default)s)")
    p.add_argument("--no-report", action="store_true", help="do not write the report")
    add_run_options(p)
    p.set_defaults(func=run_compare)


@dataclass
class _Compared:
    """The outcome of every RUN: compared (with its status), left out for its status, or not comparable."""

    trials: list[TrialComparison] = field(default_factory=list)
    statuses: list[str | None] = field(default_factory=list)
    excluded: list[dict[str, str]] = field(default_factory=list)
    failed: list[dict[str, object]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def not_compared(self, trial: str, error: str) -> None:
        self.failed.append({"trial": trial, "error": error})
        self.notes.append(f"{trial}: not compared — {error}")


def run_compare(args: argparse.Namespace) -> int:
    from pcnl_rig.analysis.cli_support import (
        DELTA_SIGN,
        excluded_notes,
        prepare_output,
        print_excluded,
        print_json,
        print_table,
        print_versus_line,
    )
    from pcnl_rig.analysis.compare import compare_trace, series_summary
    from pcnl_rig.analysis.reference import fit_line, versus_line
    from pcnl_rig.analysis.report import write_report

    if not args.no_report:
        prepare_output(args.out, "--out", folder=True)
    done = _compare_each(args)
    trials = done.trials
    # The reference: a straight line fitted on the compared runs themselves.
    line = fit_line([t.trace for t in trials], [t.seg for t in trials])
    line_trials = [compare_trace(t.trace, line, t.options, punctures=t.seg.punctures) for t in trials]
    vs_line = versus_line(trials, line_trials)
    report = None
    if not args.no_report:
        report = write_report(trials, args.out, title=f"Measured vs model: {len(trials)} trial(s)",
                              notes=[*excluded_notes(done.excluded), *done.notes], versus_line=vs_line)
    rows = [_row(t.summary(), s) for t, s in zip(trials, done.statuses, strict=True)]
    if args.json:
        print_json({"trials": rows, "excluded": done.excluded, "failed": done.failed,
                    "summary": series_summary(trials), "versus_line": vs_line,
                    "report": str(report) if report else None, "notes": done.notes})
        return 2 if done.failed else 0
    print_excluded(done.excluded)
    print_table("measured vs predicted", rows, _COLUMNS)
    print(DELTA_SIGN)
    print_versus_line(vs_line, "the prediction against a straight line fitted on these runs")
    for n in done.notes:
        print(f"note: {n}")
    if report is not None:
        print(f"report: {report}")
    return 2 if done.failed else 0


def _compare_each(args: argparse.Namespace) -> _Compared:
    """Load and compare every RUN, leaving out the trials that did not end with success (unless
    ``--include-failed``).

    :raises RigError: no run was compared (:class:`ConfigError` when every one was left out for its status).
    """
    from pcnl_rig.analysis.cli_support import (
        all_excluded_error,
        excluded_row,
        expand_run_paths,
        load_runs,
        run_labels,
        segment_options,
        trial_status,
    )
    from pcnl_rig.analysis.compare import compare_run
    from pcnl_rig.errors import RigError

    options = segment_options(args)
    given = _given_predictor(args)
    unrecorded: list[dict[str, str]] = []
    indexed: dict[Path, TrialStatus] = {}
    paths = expand_run_paths(args.runs, unrecorded, indexed)
    done = _Compared()
    for f in unrecorded:
        done.not_compared(f["trial"], f["error"])
    for path, label in zip(paths, run_labels(paths), strict=True):
        try:
            (run,) = load_runs([path], args)
        except RigError as err:
            # An unreadable recording is one trial not compared, not a reason to refuse the others.
            done.not_compared(label, str(err))
            continue
        status = trial_status(run, indexed.get(path))
        if not (status.successful or args.include_failed):
            done.excluded.append(excluded_row(label, status))
            continue
        predictor = given or _recorded_or_default(args, run, done.notes)
        try:
            done.trials.append(compare_run(run, predictor, options, name=label))
            done.statuses.append(status.status)
        except RigError as err:
            # One trial whose detection fails is reported as such; the others are still compared.
            done.not_compared(path.name, str(err))
    if not done.trials:
        if done.excluded and not done.failed:
            raise all_excluded_error(done.excluded)
        n = len(done.excluded)
        also = f"; {n} excluded for their status (--include-failed uses them)" if n else ""
        raise RigError("no run could be compared: " + "; ".join(str(f["error"]) for f in done.failed) + also)
    return done


def _row(summary: dict[str, Any], status: str | None) -> dict[str, Any]:
    """A trial's figures with its status beside its name (None: an imported file, which has none)."""
    return {"trial": summary.pop("trial"), "status": status, **summary}


def _given_predictor(args: argparse.Namespace) -> Predictor | None:
    """The predictor of ``--params`` or ``--preset``, read before any run is loaded; None without either."""
    from pcnl_rig.analysis.predict import ModelPredictor
    from pcnl_rig.model import model_params

    spec = args.params if args.params is not None else args.preset
    if spec is None:
        return None
    label = args.params.name if args.params is not None else args.preset
    return ModelPredictor(model_params(spec), align_contact=not args.no_align, label=f"model ({label})")


def _recorded_or_default(args: argparse.Namespace, run: Run, notes: list[str]) -> Predictor:
    """The run's recorded ``/model/prediction`` if it has one, else the gel10 preset (said once in ``notes``)."""
    from pcnl_rig.analysis.predict import ModelPredictor, RecordedPredictor
    from pcnl_rig.model import preset

    if "/model/prediction" in run.topics and not run.topics["/model/prediction"].empty:
        return RecordedPredictor(run.topics["/model/prediction"])
    if not any("gel10" in n for n in notes):
        notes.append("no --params given and no recorded prediction: compared with the gel10 preset")
    return ModelPredictor(preset("gel10"), align_contact=not args.no_align, label="model (gel10)")
