"""`pcnl-rig fit`: fit tissue parameters to measured runs."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pcnl_rig.analysis.cli_support import TrialStatus
    from pcnl_rig.analysis.phases import SegmentOptions
    from pcnl_rig.analysis.rig_trial import MeasuredRun
    from pcnl_rig.analysis.validate import FitResult, FittedSet

_HOLDOUT_COLUMNS = (("trial", "held-out run"), ("measured_peak_force_n", "peak meas N"),
                    ("predicted_peak_force_n", "peak pred N"), ("diff_peak_force_n", "Δpeak N"), ("rmse_n", "RMSE N"),
                    ("rmse_insertion_n", "RMSE ins N"), ("rmse_retraction_n", "RMSE retr N"),
                    ("correlation", "r"))
_FIT_COLUMNS = (("name", "parameter"), ("value", "estimate"), ("ci_low", "95% CI low"), ("ci_high", "95% CI high"),
                ("unit", "unit"), ("fitted", "fitted"), ("ci", "interval"))
_SPLIT_COLUMNS = (("group", "group"), ("fitted", "fitted"), ("held_out", "held out"))


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from pcnl_rig.analysis.cli_options import CSV_HELP, add_run_options

    p = sub.add_parser(
        "fit", help="fit tissue parameters to measured runs",
        description="Estimate the tissue parameters (stiffness before puncture, puncture threshold, cutting force, "
                    "friction per unit length and, with several speeds, its velocity term) from one or more runs by "
                    "least squares, with 95 % confidence intervals, and write a model parameter set (TOML) that "
                    "the model, the doubles and 'pcnl-rig compare --params' accept. Runs given with --holdout are "
                    "not used in the fit; their prediction errors are reported. Rig trials that did not end with "
                    "success are left out and listed (--include-failed uses them). " + CSV_HELP,
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN",
                   help="runs to fit (.mcap or CSV, a series folder, its index.csv or a folder of series folders)")
    p.add_argument("--holdout", nargs="+", type=Path, default=[], metavar="RUN",
                   help="runs to predict with the fitted set (not used in the fit)")
    p.add_argument("--split", action="store_true",
                   help="hold out every other RUN of each group: rig trials of one protocol speed and depth, other "
                        "files whose names are equal but for a trailing number (a group of one is fitted)")
    base = p.add_mutually_exclusive_group()
    base.add_argument("--base", type=Path, metavar="P.toml",
                      help="parameter set that gives everything not fitted (needle, damping, …); default gel10")
    base.add_argument("--base-preset", default="gel10", metavar="NAME", help="named base set (default %(default)s)")
    p.add_argument("--out", type=Path, default=Path("fitted.toml"), metavar="FILE",
                   help="where to write the fitted parameter set (default: %(default)s)")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="also write an HTML report of the fit and the held-out runs (nothing held out: of the fit "
                        "and the fitted runs against the fitted set)")
    p.add_argument("--no-model", action="store_true",
                   help="predict held-out runs with the fitted structure only (skip the model simulation)")
    p.add_argument("--json", action="store_true", help="print the estimates (and held-out errors) as JSON")
    add_run_options(p)
    p.set_defaults(func=run_fit)


@dataclass
class _Inputs:
    """The runs to fit and to predict, after the ones excluded for their status were taken out."""

    fit: list[MeasuredRun]
    hold: list[MeasuredRun]
    #: Per run to fit: a rig trial's protocol speed and depth (its group for --split), None for another file.
    points: list[tuple[float, float] | None]
    excluded: list[dict[str, str]] = field(default_factory=list)
    #: --split: per group, which runs were fitted and which held out.
    split: list[dict[str, str]] = field(default_factory=list)


def run_fit(args: argparse.Namespace) -> int:
    from pcnl_rig.analysis.cli_support import prepare_output, print_excluded, print_table, segment_options
    from pcnl_rig.analysis.validate import fit_runs
    from pcnl_rig.errors import ConfigError
    from pcnl_rig.model import model_params, save_params

    options = segment_options(args)
    if args.split and args.holdout:
        raise ConfigError("give either --split or --holdout, not both")
    # Every output and the base set are checked before any run is loaded: a fit can take minutes.
    prepare_output(args.out, "--out", folder=False)
    if args.report is not None:
        prepare_output(args.report, "--report", folder=True)
    base = model_params(args.base if args.base is not None else args.base_preset)
    inputs = _load_inputs(args, options)
    if args.split:
        _split(inputs)
    if not args.json:
        print_excluded(inputs.excluded, hint=not args.include_failed)
        if inputs.split:
            print_table("--split: fitted and held-out runs per group", inputs.split, _SPLIT_COLUMNS)
    rig_runs = {m.trace.name: m for m in (*inputs.fit, *inputs.hold) if m.registered}
    fitted = fit_runs([m.trace for m in inputs.fit], base, options=options, rig_runs=rig_runs)
    save_params(fitted.params, args.out)
    if not args.json:
        # The estimates first, on screen and on disk: the predictions and the report after them can still fail.
        print_table(f"fit of {len(inputs.fit)} run(s)", fitted.fit.table(), _FIT_COLUMNS)
        for n in (*fitted.fit.notes, *fitted.notes):
            print(f"note: {n}")
        print(f"parameter set written: {args.out}")
    return _predict_and_report(args, inputs, fitted, options, rig_runs)


def _load_inputs(args: argparse.Namespace, options: SegmentOptions) -> _Inputs:
    """Load every RUN and --holdout run; leave out (and list) the trials that did not end with success."""
    from pcnl_rig.analysis.cli_support import (
        all_excluded_error,
        excluded_row,
        expand_run_paths,
        load_runs,
        run_labels,
        trial_status,
    )
    from pcnl_rig.analysis.rig_trial import measured_run, rig_insertion

    unrecorded: list[dict[str, str]] = []
    indexed: dict[Path, TrialStatus] = {}
    fit_paths = expand_run_paths(args.runs, unrecorded, indexed)
    hold_paths = expand_run_paths(args.holdout, unrecorded, indexed) if args.holdout else []
    paths = [*fit_paths, *hold_paths]
    # Names unique over all runs (two series of one protocol have the same trial names): the rig runs are told
    # apart by name in the fit.
    labels = run_labels(paths)
    inputs = _Inputs([], [], [], [{k: u[k] for k in ("trial", "status", "reason")} for u in unrecorded])
    for i, (path, run, label) in enumerate(zip(paths, load_runs(paths, args), labels, strict=True)):
        status = trial_status(run, indexed.get(path))
        if not (status.successful or args.include_failed):
            inputs.excluded.append(excluded_row(label, status))
            continue
        # A rig trial is segmented with what its recording says (protocol speed, surface, the run summary's
        # punctures unless --puncture-drop/--puncture-window say otherwise), as in 'compare'; a file with the options.
        m = measured_run(run, options, label)
        if i >= len(fit_paths):
            inputs.hold.append(m)
            continue
        ins = rig_insertion(run) if m.registered else None
        inputs.fit.append(m)
        inputs.points.append((ins.speed_mm_s, ins.depth_mm) if ins is not None else None)
    if not inputs.fit:
        raise all_excluded_error(inputs.excluded, "run to fit")
    return inputs


def _split(inputs: _Inputs) -> None:
    """--split: hold out every other run of each group (a rig trial's group: its protocol speed and depth)."""
    from pcnl_rig.analysis.validate import split_groups
    from pcnl_rig.errors import ConfigError

    runs = inputs.fit
    groups = split_groups([m.trace.name for m in runs], inputs.points)
    if not any(g.held_out for g in groups):
        raise ConfigError(f"--split needs at least two runs of one group to hold one out: the {len(runs)} run(s) "
                          f"form {len(groups)} group(s) of one (rig trials are grouped by protocol speed and depth, "
                          "other files by their name without its trailing number)")
    inputs.split = [{"group": _group_label(g.key), "fitted": ", ".join(runs[i].trace.name for i in g.fitted),
                     "held_out": ", ".join(runs[i].trace.name for i in g.held_out) or "–"} for g in groups]
    fit = sorted(i for g in groups for i in g.fitted)
    hold = sorted(i for g in groups for i in g.held_out)
    inputs.fit, inputs.hold = [runs[i] for i in fit], [runs[i] for i in hold]
    inputs.points = [inputs.points[i] for i in fit]


def _group_label(key: object) -> str:
    if isinstance(key, tuple):
        return f"{key[0]:g} mm/s to {key[1]:g} mm"
    return f"{key}*"


def _predict_and_report(args: argparse.Namespace, inputs: _Inputs, fitted: FittedSet, options: SegmentOptions,
                        rig_runs: dict[str, MeasuredRun]) -> int:
    """Everything after the estimates: the held-out predictions, the report and the JSON (which, if a step here
    fails, is still printed with the estimates and the error)."""
    from pcnl_rig.analysis.cli_support import print_json
    from pcnl_rig.analysis.validate import FitResult, predict_holdout
    from pcnl_rig.errors import RigError

    def as_json(result: FitResult, report: Path | None) -> dict[str, Any]:
        return {**result.as_dict(), "params_file": str(args.out), "report": str(report) if report else None,
                "excluded": inputs.excluded, "split": inputs.split or None}

    try:
        result = predict_holdout(fitted, [m.trace for m in inputs.hold], options=options,
                                 with_model=not args.no_model, rig_runs=rig_runs)
        if not args.json:
            _print_holdout(result, fitted)
        report = _write_report(args, inputs, result) if args.report is not None else None
    except RigError as err:
        if args.json:
            print_json({**as_json(FitResult(fitted.fit, fitted.params, notes=fitted.notes), None),
                        "error": str(err)})
        raise
    if args.json:
        print_json(as_json(result, report))
    elif report is not None:
        print(f"report: {report}")
    return 0


def _print_holdout(result: FitResult, fitted: FittedSet) -> None:
    from pcnl_rig.analysis.cli_support import DELTA_SIGN, print_table, print_versus_line
    from pcnl_rig.analysis.validate import holdout_row

    for n in result.notes[len(fitted.notes):]:
        print(f"note: {n}")
    for label, trials in (("fitted structure", result.holdout_structure), ("model, fitted set", result.holdout_model)):
        if trials:
            rows = [holdout_row(t) for t in trials]
            print_table(f"held-out runs predicted by the {label}", rows, _HOLDOUT_COLUMNS)
            _print_means(rows)
    if result.best_holdout:
        print(DELTA_SIGN)
    if result.holdout_line:
        print_versus_line(result.versus_line(), "held-out runs: the model against a straight line fitted on the same "
                                                "runs")
    if result.coverage:
        cov = result.coverage
        print(f"{100 * cov['level']:.0f} % interval for an unseen insertion's peak (from the spread of the "
              f"{cov['fitted_runs']} fitted runs): ±{result.interval.peak_half_width_n if result.interval else 0:.2f} "
              f"N; it covers {cov['covered']} of {cov['held_out']} held-out peaks")


def _write_report(args: argparse.Namespace, inputs: _Inputs, result: FitResult) -> Path:
    """The report of the fit and its held-out runs; with nothing held out, of the fit and the fitted runs."""
    from pcnl_rig.analysis.cli_support import excluded_notes
    from pcnl_rig.analysis.report import write_report

    n = len(inputs.fit)
    notes = [f"fitted parameter set: {args.out}", *excluded_notes(inputs.excluded), *result.notes]
    if result.best_holdout:
        return write_report([], args.report, title=f"Fit of {n} run(s)", fit=result.fit, holdout=result.best_holdout,
                            notes=notes, versus_line=result.versus_line() or None, coverage=result.coverage or None)
    return write_report(result.fitted_runs, args.report, title=f"Fit of {n} run(s), nothing held out", fit=result.fit,
                        notes=["nothing was held out: the runs below are the fitted runs, predicted by the fitted "
                               "set — how closely the fit follows its own runs, not how well it predicts others",
                               *notes])


def _print_means(rows: list[dict[str, object]]) -> None:
    import numpy as np

    def col(k: str) -> np.ndarray:
        return np.array([r[k] for r in rows if isinstance(r[k], float)], dtype=float)

    dp, rm = col("diff_peak_force_n"), col("rmse_n")
    if dp.size and rm.size:
        print(f"held-out mean |Δpeak| {np.mean(np.abs(dp)):.3f} N (mean Δpeak {np.mean(dp):+.3f} N), "
              f"mean RMSE {np.mean(rm):.3f} N over {len(rows)} run(s)")
