"""`pcnl-rig fit`: fit tissue parameters to measured runs."""

from __future__ import annotations

import argparse
from pathlib import Path

_HOLDOUT_COLUMNS = (("trial", "held-out run"), ("measured_peak_force_n", "peak meas N"),
                    ("predicted_peak_force_n", "peak pred N"), ("diff_peak_force_n", "Δpeak N"), ("rmse_n", "RMSE N"),
                    ("rmse_insertion_n", "RMSE ins N"), ("rmse_retraction_n", "RMSE retr N"),
                    ("correlation", "r"))
_FIT_COLUMNS = (("name", "parameter"), ("value", "estimate"), ("ci_low", "95% CI low"), ("ci_high", "95% CI high"),
                ("unit", "unit"), ("fitted", "fitted"), ("ci", "interval"))


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from pcnl_rig.analysis.cli_options import CSV_HELP, add_run_options

    p = sub.add_parser(
        "fit", help="fit tissue parameters to measured runs",
        description="Estimate the tissue parameters (stiffness before puncture, puncture threshold, cutting force, "
                    "friction per unit length and, with several speeds, its velocity term) from one or more runs by "
                    "least squares, with 95 %% confidence intervals, and write a model parameter set (TOML) that "
                    "the model, the doubles and 'pcnl-rig compare --params' accept. Runs given with --holdout are "
                    "not used in the fit; their prediction errors are reported. " + CSV_HELP,
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN",
                   help="runs to fit (.mcap or CSV, a series folder, its index.csv or a folder of series folders)")
    p.add_argument("--holdout", nargs="+", type=Path, default=[], metavar="RUN",
                   help="runs to predict with the fitted set (not used in the fit)")
    p.add_argument("--split", action="store_true",
                   help="hold out every other RUN of each group of files (names equal but for a trailing number)")
    base = p.add_mutually_exclusive_group()
    base.add_argument("--base", type=Path, metavar="P.toml",
                      help="parameter set that gives everything not fitted (needle, damping, …); default gel10")
    base.add_argument("--base-preset", default="gel10", metavar="NAME", help="named base set (default %(default)s)")
    p.add_argument("--out", type=Path, default=Path("fitted.toml"), metavar="FILE",
                   help="where to write the fitted parameter set (default: %(default)s)")
    p.add_argument("--report", type=Path, metavar="DIR", help="also write an HTML report of the fit and hold-out")
    p.add_argument("--no-model", action="store_true",
                   help="predict held-out runs with the fitted structure only (skip the model simulation)")
    p.add_argument("--json", action="store_true", help="print the estimates (and held-out errors) as JSON")
    add_run_options(p)
    p.set_defaults(func=run_fit)


def run_fit(args: argparse.Namespace) -> int:
    from pcnl_rig.analysis.cli_support import (
        expand_run_paths,
        load_runs,
        print_json,
        print_table,
        print_versus_line,
        run_labels,
        segment_options,
    )
    from pcnl_rig.analysis.report import write_report
    from pcnl_rig.analysis.rig_trial import measured_run
    from pcnl_rig.analysis.validate import fit_and_validate, holdout_row, split_alternate
    from pcnl_rig.errors import ConfigError
    from pcnl_rig.model import load_params, preset, save_params

    options = segment_options(args)
    # A rig trial is segmented with what its recording says (protocol speed, surface, the run summary's punctures
    # unless --puncture-drop/--puncture-window say otherwise), as in 'compare'; an imported file with the options.
    fit_paths, hold_paths = expand_run_paths(args.runs), expand_run_paths(args.holdout) if args.holdout else []
    # Names unique over all runs (two series of one protocol have the same trial names): the rig runs are told
    # apart by name below.
    labels = run_labels([*fit_paths, *hold_paths])
    loaded = load_runs([*fit_paths, *hold_paths], args)
    measured = [measured_run(r, options, name) for r, name in zip(loaded, labels, strict=True)]
    fit_runs, hold_runs = measured[:len(fit_paths)], measured[len(fit_paths):]
    rig_runs = {m.trace.name: m for m in (*fit_runs, *hold_runs) if m.registered}
    fit_traces, hold_traces = [m.trace for m in fit_runs], [m.trace for m in hold_runs]
    if args.split:
        if args.holdout:
            raise ConfigError("give either --split or --holdout, not both")
        fi, hi = split_alternate([t.name for t in fit_traces])
        if not hi:
            raise ConfigError("--split needs at least two runs of one group to hold one out")
        fit_traces, hold_traces = [fit_traces[i] for i in fi], [fit_traces[i] for i in hi]
    base = load_params(args.base) if args.base is not None else preset(args.base_preset)
    result = fit_and_validate(fit_traces, hold_traces, base, options=options, with_model=not args.no_model,
                              rig_runs=rig_runs)
    save_params(result.params, args.out)
    report = None
    if args.report is not None:
        report = write_report([], args.report, title=f"Fit of {len(fit_traces)} run(s)", fit=result.fit,
                              holdout=result.holdout_model or result.holdout_structure,
                              notes=[f"fitted parameter set: {args.out}", *result.notes],
                              versus_line=result.versus_line() or None, coverage=result.coverage or None)
    if args.json:
        out = result.as_dict()
        out["params_file"] = str(args.out)
        out["report"] = str(report) if report else None
        print_json(out)
        return 0
    print_table(f"fit of {len(fit_traces)} run(s)", result.fit.table(), _FIT_COLUMNS)
    for n in (*result.fit.notes, *result.notes):
        print(f"note: {n}")
    for label, trials in (("fitted structure", result.holdout_structure), ("model, fitted set", result.holdout_model)):
        if trials:
            rows = [holdout_row(t) for t in trials]
            print_table(f"held-out runs predicted by the {label}", rows, _HOLDOUT_COLUMNS)
            _print_means(rows)
    if result.holdout_line:
        print_versus_line(result.versus_line(), "held-out runs: the model against a straight line fitted on the same "
                                                "runs")
    if result.coverage:
        cov = result.coverage
        print(f"{100 * cov['level']:.0f} % interval for an unseen insertion's peak (from the spread of the "
              f"{cov['fitted_runs']} fitted runs): ±{result.interval.peak_half_width_n if result.interval else 0:.2f} "
              f"N; it covers {cov['covered']} of {cov['held_out']} held-out peaks")
    print(f"parameter set written: {args.out}")
    if report is not None:
        print(f"report: {report}")
    return 0


def _print_means(rows: list[dict[str, object]]) -> None:
    import numpy as np

    def col(k: str) -> np.ndarray:
        return np.array([r[k] for r in rows if isinstance(r[k], float)], dtype=float)

    dp, rm = col("diff_peak_force_n"), col("rmse_n")
    if dp.size and rm.size:
        print(f"held-out mean |Δpeak| {np.mean(np.abs(dp)):.3f} N (mean Δpeak {np.mean(dp):+.3f} N), "
              f"mean RMSE {np.mean(rm):.3f} N over {len(rows)} run(s)")
