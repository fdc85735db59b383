"""Truth benchmark: the analysis measured on simulated series whose truth is known.

    .venv/bin/python benchmarks/truth.py [--quick] [--series N] [--sets gel10,stiff,...] [--speeds 5,20,60,160]
                                         [--depths 20,60,150] [--out DIR] [--keep]

Each *series* is one parameter set (``pcnl_rig.sim_doubles.offline_series.TRUTH_SETS``) × speeds × depths × 2
repeats, recorded offline (``record_series``: the doubles' physics and sensor model, the runner's plan, fusion and
recorder, in simulated time) with its own seed.  Then, exactly as a user would, through the functions the commands
call:

- ``pcnl-rig fit`` of repeat 1, repeat 2 held out (``--holdout``): ``measured_run`` per trial, then
  ``validate.fit_and_validate`` (which calls ``fitting.fit_okamura``) on the gel10 base, default options;
- ``pcnl-rig compare --params TRUE.toml --no-align`` of every trial: ``compare.compare_run`` with
  ``ModelPredictor(true params, align_contact=False)``;
- the run summary: the ``run_stop`` figures the runner writes (``experiment/metrics.py::insertion_metrics``).

Tables: (a) per fitted parameter the truth (``params_map.from_model_params`` of the true set), mean estimate and
error, median 95 % half-width, coverage over the series, and how often it was not determined; (b) puncture
detection per speed against the model's own punctures (±2 mm), the true drop against the detector's threshold;
(c) peaks against the truth and the prediction, and the held-out peaks against the fit's interval for an unseen
insertion; (d) whether ``compare`` and the run summary agree on the same trial.  Every analysis call sits in one
small function below (``fit_series``, ``compare_trial``, ``summary_figures``, ``insert_events``), so the numbers can
be regenerated after the analysis changes; nothing here fixes the analysis.

Wall time on the 2-core development machine: ``--quick`` (144 trials) about 1 min; ``--series 40 --speeds 5,20,160
--depths 20,60`` (5 sets, 2400 trials) 24 min; the default (4800 trials, depths to 150 mm) about an hour.
Recording is ~0.3 s a trial (a 5 mm/s, 60 mm trial ~1 s); most of the rest is the fit.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcnl_rig.analysis.cli_support import expand_run_paths, run_labels
from pcnl_rig.analysis.compare import TrialComparison, compare_run
from pcnl_rig.analysis.csv_import import load_any
from pcnl_rig.analysis.detection import InsertionEvents, moving_average
from pcnl_rig.analysis.params_map import from_model_params
from pcnl_rig.analysis.phases import SegmentOptions
from pcnl_rig.analysis.predict import ModelPredictor
from pcnl_rig.analysis.rig_trial import insert_phase_events, measured_run, rig_insertion
from pcnl_rig.analysis.validate import FitResult, fit_and_validate
from pcnl_rig.errors import RigError
from pcnl_rig.model import ModelParams, preset
from pcnl_rig.recording.loader import Run
from pcnl_rig.sim_doubles.offline_series import TRUTH_SETS, TrialTruth, read_truth, record_series

#: A detected puncture within this much depth of a true one counts as found (mm).
MATCH_MM = 2.0
#: The fit's parameters, in the order of the table, with the short names printed.
PARAMETERS = (("a1_n_per_mm", "stiffness a1 N/mm"), ("puncture_force_n", "puncture force N"),
              ("puncture_depth_mm", "puncture depth mm"), ("cutting_force_n", "cutting force N"),
              ("friction_n_per_mm", "friction C_p N/mm"), ("damping_n_s_per_mm2", "viscous b_p N·s/mm²"),
              ("retract_friction_n_per_mm", "retract C_n N/mm"), ("retract_damping_n_s_per_mm2", "retract b_n N·s/mm²"))
FULL = {"series": 40, "sets": tuple(TRUTH_SETS), "speeds": (5.0, 20.0, 60.0, 160.0), "depths": (20.0, 60.0, 150.0)}
QUICK = {"series": 4, "sets": ("gel10", "stiff", "two_layer"), "speeds": (5.0, 20.0, 160.0), "depths": (20.0, 60.0)}


# ------------------------------------------------------------------------------------------- the analysis calls
OPTIONS = SegmentOptions()  # what `fit` and `compare` use without segmentation flags (a test keeps them equal)


def load_series(folder: Path) -> tuple[list[Path], list[str], list[Run]]:
    """The series' trial files as the commands find them (its index.csv), their labels and the loaded runs."""
    paths = expand_run_paths([folder])
    runs = [load_any(p) for p in paths]
    return paths, run_labels(paths), runs


def fit_series(runs: Sequence[Run], labels: Sequence[str], fit_idx: Sequence[int], hold_idx: Sequence[int],
               base: ModelParams) -> FitResult:
    """``pcnl-rig fit RUNS --holdout HELD`` (commands/fit.py): rig trials segmented by their recordings."""
    measured = [measured_run(r, OPTIONS, name) for r, name in zip(runs, labels, strict=True)]
    rig_runs = {m.trace.name: m for m in measured if m.registered}
    return fit_and_validate([measured[i].trace for i in fit_idx], [measured[i].trace for i in hold_idx], base,
                            options=OPTIONS, with_model=True, rig_runs=rig_runs)


def compare_trial(run: Run, label: str, params: ModelParams) -> TrialComparison:
    """``pcnl-rig compare RUN --params TRUE.toml --no-align`` (commands/compare.py)."""
    return compare_run(run, ModelPredictor(params, align_contact=False, label=f"model ({params.name})"), OPTIONS,
                       name=label)


def summary_figures(run: Run) -> dict[str, Any]:
    """The run summary's figures of a trial (``run_stop``, written by ``insertion_metrics`` when it was recorded)."""
    stop = run.metadata.get("run_stop") or {}
    depths = str(stop.get("puncture_depths_mm") or "")
    return {"peak_force_n": float(stop.get("peak_force_n", math.nan)),
            "puncture_depths_mm": tuple(float(d) for d in depths.split(";") if d),
            "status": str(stop.get("status", ""))}


def insert_events(run: Run) -> InsertionEvents | None:
    """The insert phase's detection (``detection.insertion_events`` via ``rig_trial``): threshold and smoothing."""
    ins = rig_insertion(run)
    found = insert_phase_events(run, ins) if ins is not None else None
    return found[0] if found is not None else None


# ------------------------------------------------------------------------------------------- bookkeeping
@dataclass
class TrialRow:
    set_name: str
    series: int
    truth: TrialTruth
    summary: dict[str, Any]
    comparison: TrialComparison | None
    compare_error: str
    events: InsertionEvents | None
    true_drops: list[tuple[float, float, float]]  # per true puncture: depth, drop at model steps, drop as sampled


@dataclass
class SeriesResult:
    set_name: str
    series: int
    fit: FitResult | None
    fit_error: str
    #: The speeds of the fitted runs' phases (mm/s): the insertion's (when there is one) and the retraction's.
    speeds: dict[str, float] = field(default_factory=dict)
    held_out: list[tuple[TrialComparison, TrialTruth]] = field(default_factory=list)
    #: The model's axial force at each fitted trial's first puncture (N): what the fit's threshold measures.
    puncture_force_n: float = math.nan


def true_drops(truth: TrialTruth, smooth_n: int) -> list[tuple[float, float, float]]:
    """Each true puncture's drop within :data:`MATCH_MM` of travel after it: on the model's steps, and on the
    noise-free samples seen through the detector's smoothing (the best the detector could see)."""
    out = []
    lo, hi = truth.insert_t_s
    mt, md, mf = truth.model_t_s, truth.model_depth_mm, truth.model_force_n
    m = (truth.needle_t_s >= lo) & (truth.needle_t_s < hi)
    st = truth.needle_t_s[m]
    nd = np.interp(st, mt, md) if mt.size else np.zeros(st.size)
    nf = moving_average(truth.needle_force_n[m], max(1, smooth_n))
    for p in truth.punctures:
        # The window after the puncture: until the tip is MATCH_MM deeper (the insert phase only).
        beyond = np.flatnonzero((mt > p.t_s) & (md > p.depth_mm + MATCH_MM))
        t_end = float(mt[beyond[0]]) if beyond.size else hi
        before = (mt <= p.t_s) & (mt >= lo) & (md >= p.depth_mm - 0.5)
        after = (mt > p.t_s) & (mt <= t_end)
        model_drop = float(mf[before].max() - mf[after].min()) if before.any() and after.any() else math.nan
        near = (st <= p.t_s + 0.02) & (nd >= p.depth_mm - 1.0)
        tail = (st > p.t_s) & (st <= t_end)
        seen = float(nf[near].max() - nf[tail].min()) if near.any() and tail.any() else math.nan
        out.append((p.depth_mm, model_drop, seen))
    return out


def depths_for(params: ModelParams, depths: Sequence[float]) -> list[float]:
    """The depths a set is inserted to: none deeper than its tissue (the thesis set is 50 mm thick)."""
    thick = 1000.0 * params.tissue.total_thickness_m
    return sorted({min(float(d), round(thick, 1)) for d in depths})


# ------------------------------------------------------------------------------------------- the run
def progress(msg: str, final: bool = False) -> None:
    """One progress line on stderr: rewritten in place on a terminal; elsewhere only the lines that end a step."""
    if sys.stderr.isatty():
        sys.stderr.write("\r" + msg[:150].ljust(150))
    elif final:
        sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def run_set(set_name: str, n_series: int, speeds: Sequence[float], depths: Sequence[float], root: Path, keep: bool,
            t_start: float, index: int, n_sets: int) -> tuple[list[TrialRow], list[SeriesResult]]:
    params = TRUTH_SETS[set_name]
    base = preset("gel10")  # `fit`'s default base set
    rows: list[TrialRow] = []
    series_out: list[SeriesResult] = []
    for s in range(n_series):
        folder = root / set_name / f"series_{s:03d}"
        n_trials = len(speeds) * len(depths) * 2
        done = [0]

        def tick(truth: TrialTruth, s: int = s, n_trials: int = n_trials, done: list[int] = done) -> None:
            done[0] += 1
            progress(f"[set {index + 1}/{n_sets} {set_name}] series {s + 1}/{n_series}: recorded trial "
                     f"{done[0]}/{n_trials} ({truth.speed_mm_s:g} mm/s, {truth.depth_mm:g} mm)  "
                     f"elapsed {time.monotonic() - t_start:.0f} s")

        record_series(folder, params, speeds, depths, repeats=2, seed=1000 * (index + 1) + s, progress=tick)
        progress(f"[set {index + 1}/{n_sets} {set_name}] series {s + 1}/{n_series}: recorded {n_trials} trials, "
                 f"analysing  (elapsed {time.monotonic() - t_start:.0f} s)", final=True)
        _, labels, runs = load_series(folder)
        truths = [read_truth(r) for r in runs]
        for run, label, truth in zip(runs, labels, truths, strict=True):
            try:
                c: TrialComparison | None = compare_trial(run, label, params)
                err = ""
            except RigError as e:
                c, err = None, str(e)
            ev = insert_events(run)
            rows.append(TrialRow(set_name, s, truth, summary_figures(run), c, err, ev,
                                 true_drops(truth, ev.band.smooth_n if ev is not None else 1)))
        fit_idx = [i for i, t in enumerate(truths) if t.repeat == 1]
        hold_idx = [i for i, t in enumerate(truths) if t.repeat == 2]
        try:
            fit: FitResult | None = fit_series(runs, labels, fit_idx, hold_idx, base)
            ferr = ""
        except RigError as e:
            fit, ferr = None, str(e)
        fitted_speeds = [phase_speeds(runs[i]) for i in fit_idx]
        insert_speeds = {v["insert"] for v in fitted_speeds}
        res = SeriesResult(set_name, s, fit, ferr, {
            "insert": insert_speeds.pop() if len(insert_speeds) == 1 else math.nan,
            "retract": float(np.median([v["retract"] for v in fitted_speeds]))})
        if fit is not None:
            res.held_out = list(zip(fit.holdout_model, [truths[i] for i in hold_idx], strict=True))
        res.puncture_force_n = float(np.nanmean([force_at_puncture(truths[i]) for i in fit_idx]))
        series_out.append(res)
        if not keep:
            shutil.rmtree(folder)
    return rows, series_out


# ------------------------------------------------------------------------------------------- tables
def fmt(v: float, digits: int = 4) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def table(title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    print(f"\n{title}")
    print("  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(header, widths, strict=True))))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))))


#: A friction term whose velocity term the fit fixed at 0 carries ``C + b·v`` at the one speed of its phase (the
#: fit's note says so): its truth is that sum, not ``C`` alone.
VELOCITY_TERM = {"friction_n_per_mm": "damping_n_s_per_mm2", "retract_friction_n_per_mm": "retract_damping_n_s_per_mm2"}


def force_at_puncture(truth: TrialTruth) -> float:
    """The model's axial force at the trial's first puncture: the loading force the fit's threshold measures (the
    model's own threshold is on the elastic contact force; the axial force also holds the tip's damping)."""
    if not truth.punctures:
        return math.nan
    t = truth.punctures[0].t_s
    before = (truth.model_t_s <= t + 1e-9) & (truth.model_t_s >= t - 0.05)
    return float(np.max(truth.model_force_n[before])) if before.any() else math.nan


def true_value(truth: Any, key: str, fit: FitResult, speeds: dict[str, float],
               puncture_force_n: float = math.nan) -> float:
    """The truth of what the fit reports as ``key`` in this series (see :data:`VELOCITY_TERM`)."""
    if key == "puncture_force_n" and math.isfinite(puncture_force_n):
        return puncture_force_n
    value = float(getattr(truth, key))
    damping = VELOCITY_TERM.get(key)
    if damping is not None and fit.fit.estimates[damping].method == "fixed":
        speed = speeds["retract" if key.startswith("retract") else "insert"]
        value += float(getattr(truth, damping)) * speed
    return value


def phase_speeds(run: Run) -> dict[str, float]:
    """The insertion and retraction speeds of a trial (mm/s), from its ``run_start`` phases."""
    phases = {p["name"]: p for p in run.metadata["run_start"]["phases"]}
    return {"insert": float(phases["insert"]["speed_mm_s"]), "retract": float(phases["retract"]["speed_mm_s"])}


def table_parameters(set_name: str, series: list[SeriesResult]) -> None:
    truth = from_model_params(TRUTH_SETS[set_name])
    fits = [(s.fit, s.speeds, s.puncture_force_n) for s in series if s.fit is not None]
    failed = [s.fit_error for s in series if s.fit is None]
    rows = []
    for key, label in PARAMETERS:
        plain = float(getattr(truth, key))
        vals, errs, halves, effective = [], [], [], set()
        covered = with_ci = undetermined = fixed = poor = 0
        for f, speeds, fp in fits:
            e = f.fit.estimates[key]
            true = true_value(truth, key, f, speeds, fp)
            effective.add(round(true, 12))
            vals.append(e.value)
            errs.append(e.value - true)
            if key in f.fit.poorly_determined:
                poor += 1
            if e.method == "fixed":
                fixed += 1
                continue
            if not (math.isfinite(e.ci_low) and math.isfinite(e.ci_high)):
                undetermined += 1
                continue
            with_ci += 1
            halves.append(0.5 * (e.ci_high - e.ci_low))
            covered += int(e.ci_low <= true <= e.ci_high)
        others = sorted(v for v in effective if abs(v - plain) > 1e-12)
        # One truth per series where it is measured from the series (the model's force at its punctures): the range.
        shown = fmt(plain) + (f" ({fmt(others[0])}*)" if len(others) == 1 else
                              f" ({fmt(others[0])}–{fmt(others[-1])}*)" if others else "")
        rows.append([label, shown, fmt(float(np.mean(vals))) if vals else "–",
                     fmt(float(np.mean(errs))) if errs else "–",
                     fmt(float(np.median(halves))) if halves else "–",
                     f"{covered}/{with_ci}" + (f" ({100 * covered / with_ci:.0f} %)" if with_ci else ""),
                     str(undetermined), str(fixed), str(poor)])
    table(f"(a) {set_name}: fitted parameters over {len(fits)} series (fit of repeat 1; {len(failed)} fit(s) failed)",
          ["parameter", "truth", "mean est.", "mean error", "median ±95%", "coverage", "not det.", "fixed", "poor"],
          rows)
    print("   truth: params_map.from_model_params of the true set; (x*): C + b·v at the phase's one speed, where "
          "the fit fixed b at 0 (errors and coverage against it); puncture force: the model's axial force at the "
          "fitted trials' first puncture (its threshold is on the elastic part)")
    if TRUTH_SETS[set_name].tissue.layers[1:]:
        print("   the true set has more than one layer: the truth is its first layer's (the fit has one layer)")
    for msg in sorted(set(failed))[:3]:
        print(f"   fit failed: {msg}")


def _matches(detected: Sequence[float], true: Sequence[float]) -> tuple[int, int]:
    """(true punctures found, detections that are a true puncture), each within ±MATCH_MM."""
    found = sum(1 for t in true if any(abs(d - t) <= MATCH_MM for d in detected))
    right = sum(1 for d in detected if any(abs(d - t) <= MATCH_MM for t in true))
    return found, right


def table_punctures(set_name: str, rows: list[TrialRow]) -> None:
    by_speed: dict[float, list[TrialRow]] = defaultdict(list)
    for r in rows:
        by_speed[r.truth.speed_mm_s].append(r)
    out = []
    for speed in sorted(by_speed):
        rs = by_speed[speed]
        n_true = n_det = found = right = n_detectable = found_detectable = 0
        drops_model, drops_seen, thresholds = [], [], []
        for r in rs:
            detected = [p.depth_mm for p in r.comparison.punctures] if r.comparison is not None else \
                list(r.summary["puncture_depths_mm"])
            true = list(r.truth.puncture_depths_mm)
            f, g = _matches(detected, true)
            n_true += len(true)
            n_det += len(detected)
            found += f
            right += g
            thr = r.events.band.puncture_drop(None) if r.events is not None else math.nan
            thresholds.append(thr)
            for depth, d_model, d_seen in r.true_drops:
                drops_model.append(d_model)
                drops_seen.append(d_seen)
                if math.isfinite(d_seen) and d_seen >= thr:
                    n_detectable += 1
                    found_detectable += int(any(abs(d - depth) <= MATCH_MM for d in detected))
        out.append([f"{speed:g}", str(len(rs)), str(n_true), str(n_det),
                    f"{found / n_true:.2f}" if n_true else "–", f"{right / n_det:.2f}" if n_det else "–",
                    fmt(float(np.nanmedian(drops_model)), 3) if drops_model else "–",
                    fmt(float(np.nanmedian(drops_seen)), 3) if drops_seen else "–",
                    fmt(float(np.nanmedian(thresholds)), 3) if thresholds else "–",
                    str(n_true - n_detectable),
                    f"{found_detectable / n_detectable:.2f}" if n_detectable else "–"])
    table(f"(b) {set_name}: puncture detection against the model's punctures (±{MATCH_MM:g} mm)",
          ["mm/s", "trials", "true", "detected", "recall", "precision", "true drop N", "seen drop N",
           "threshold N", "not detectable", "recall detectable"], out)
    print("   true drop: on the model's 2 ms steps; seen: the noise-free 100 Hz samples through the detector's "
          "smoothing; threshold: the noise band (detection.py)")


def _noise_free_prediction_peak(c: TrialComparison) -> float:
    """The largest predicted force over the insertion as predicted (no sensor noise, no smoothing)."""
    m = c.seg.insertion_mask & np.isfinite(c.predicted)
    return float(c.predicted[m].max()) if m.any() else math.nan


def table_peaks(set_name: str, rows: list[TrialRow], series: list[SeriesResult]) -> None:
    by_speed: dict[float, list[TrialRow]] = defaultdict(list)
    for r in rows:
        by_speed[r.truth.speed_mm_s].append(r)
    held: dict[float, list[tuple[TrialComparison, TrialTruth, FitResult]]] = defaultdict(list)
    for s in series:
        if s.fit is not None:
            for c, t in s.held_out:
                held[t.speed_mm_s].append((c, t, s.fit))
    out = []
    for speed in sorted(by_speed):
        rs = by_speed[speed]
        cs = [r.comparison for r in rs]
        true = np.array([r.truth.peak_force_n for r in rs])
        sampled = np.array([r.truth.sampled_peak_force_n for r in rs])
        summ = np.array([r.summary["peak_force_n"] for r in rs])
        meas = np.array([c.measured_figures.peak_force_n if c else math.nan for c in cs])
        pred = np.array([c.predicted_figures.peak_force_n if c else math.nan for c in cs])
        bare = np.array([_noise_free_prediction_peak(c) if c else math.nan for c in cs])
        # The uncertainty compare states for its predicted peak (a 95 % range), where it states one.
        lo_p = np.array([getattr(c.predicted_figures, "peak_low_n", math.nan) if c else math.nan for c in cs])
        hi_p = np.array([getattr(c.predicted_figures, "peak_high_n", math.nan) if c else math.nan for c in cs])
        half_p = 0.5 * (hi_p - lo_p)
        stated = np.isfinite(half_p) & (half_p > 0)
        z_pred = np.abs(meas - pred)[stated] / half_p[stated]
        in_pred = int(np.sum((meas >= lo_p) & (meas <= hi_p)))
        zs, cover_meas, cover_true = [], 0, 0
        for c, t, fit in held.get(speed, []):
            if fit.interval is None:
                continue
            lo, hi = fit.interval.peak(c.predicted_figures.peak_force_n)
            half = 0.5 * (hi - lo)
            zs.append(abs(t.peak_force_n - 0.5 * (hi + lo)) / half if half > 0 else math.nan)
            cover_meas += int(lo <= c.measured_figures.peak_force_n <= hi)
            cover_true += int(lo <= t.peak_force_n <= hi)
        n_held = len(zs)
        out.append([f"{speed:g}", str(len(rs)), fmt(float(np.mean(true)), 3),
                    fmt(float(np.nanmean(sampled - true)), 3), fmt(float(np.nanmean(summ - true)), 3),
                    fmt(float(np.nanstd(summ - true)), 3),
                    fmt(float(np.nanmean(meas - true)), 3), fmt(float(np.nanmean(bare - true)), 3),
                    fmt(float(np.nanmean(pred - true)), 3), fmt(float(np.nanmean(meas - pred)), 3),
                    f"{int(stated.sum())}: {fmt(float(np.median(z_pred)), 3)}, {in_pred}" if stated.any() else "–",
                    str(n_held), fmt(float(np.nanmedian(zs)), 3) if zs else "–",
                    f"{cover_meas}/{n_held}" if n_held else "–", f"{cover_true}/{n_held}" if n_held else "–"])
    table(f"(c) {set_name}: peak force (N) against the truth and the prediction (true set), and the held-out "
          "repeat against the fit's interval for an unseen insertion",
          ["mm/s", "trials", "true", "sampled−true", "summary−true", "sd", "compare−true", "model−true", "pred−true",
           "meas−pred", "stated: |meas−pred|/half, ∋", "held out", "|true−centre|/half", "fit ∋ meas",
           "fit ∋ true"], out)
    print("   true: the largest noise-free force of the insert phase on the model's steps; sampled: the same at the "
          "100 Hz samples; summary: run_stop;\n"
          "   compare: its measured peak; model: the largest force ModelPredictor(true set, align_contact=False) "
          "predicts along the trace; pred: compare's\n"
          "   predicted peak; stated: trials whose predicted peak has a 95 % range, the median |meas − pred| in its "
          "half-widths, and how many\n"
          "   measured peaks it holds; fit: the held-out repeat's interval for an unseen insertion (validate.py)")


def table_agreement(rows_by_set: dict[str, list[TrialRow]]) -> None:
    out = []
    for set_name, rows in rows_by_set.items():
        n = len(rows)
        compared = [(r, r.comparison) for r in rows if r.comparison is not None]
        dpeak = np.array([c.measured_figures.peak_force_n - r.summary["peak_force_n"] for r, c in compared])
        peak_same = int(np.sum(np.abs(dpeak) <= 1e-6))
        differ = np.abs(dpeak[np.abs(dpeak) > 1e-6])
        by_speed: dict[float, int] = defaultdict(int)
        for (r, _), dp in zip(compared, dpeak, strict=True):
            if abs(dp) > 1e-6:
                by_speed[r.truth.speed_mm_s] += 1
        punct_same = 0
        for r, c in compared:
            mine = tuple(round(p.depth_mm, 1) for p in c.punctures)
            theirs = tuple(round(d, 1) for d in r.summary["puncture_depths_mm"])
            punct_same += int(len(mine) == len(theirs) and all(abs(a - b) <= 0.051 for a, b in zip(mine, theirs,
                                                                                                strict=True)))
        statuses: dict[str, int] = defaultdict(int)
        for r in rows:
            statuses[r.summary["status"]] += 1
        errors = {r.compare_error for r in rows if r.compare_error}
        out.append([set_name, str(n), str(len(compared)), f"{peak_same}/{len(compared)}",
                    f"{fmt(float(np.median(differ)), 3)} / {fmt(float(np.max(differ)), 3)}" if differ.size else "–",
                    ", ".join(f"{v:g}: {k}" for v, k in sorted(by_speed.items())) or "–",
                    f"{punct_same}/{len(compared)}", ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())),
                    "; ".join(sorted(errors))[:60] or "–"])
    table("(d) compare against the run summary on the same trial",
          ["set", "trials", "compared", "same peak", "|Δpeak| median / max N", "differ at mm/s", "same punctures",
           "run_stop status",
           "compare errors"], out)


def load_line(when: str) -> str:
    one, five, fifteen = os.getloadavg()
    cores = os.cpu_count() or 1
    state = "quiet" if one < 0.5 * cores else "loaded"
    return f"{when}: load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1/5/15 min) on {cores} cores: {state}"


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--quick", action="store_true", help=f"a small run: {QUICK}")
    p.add_argument("--series", type=int, help=f"series per parameter set (default {FULL['series']})")
    p.add_argument("--sets", help=f"comma-separated parameter sets (default {','.join(FULL['sets'])})")  # type: ignore[arg-type]
    p.add_argument("--speeds", help="comma-separated insertion speeds, mm/s")
    p.add_argument("--depths", help="comma-separated depths, mm (capped at each set's tissue thickness)")
    p.add_argument("--out", type=Path, help="where the series are recorded (default: a temporary folder)")
    p.add_argument("--keep", action="store_true", help="keep the recordings (with --out)")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(argv)
    conf: dict[str, Any] = dict(QUICK if args.quick else FULL)
    if args.series is not None:
        conf["series"] = args.series
    if args.sets:
        conf["sets"] = tuple(s.strip() for s in args.sets.split(",") if s.strip())
    if args.speeds:
        conf["speeds"] = tuple(float(v) for v in args.speeds.split(","))
    if args.depths:
        conf["depths"] = tuple(float(v) for v in args.depths.split(","))
    unknown = [s for s in conf["sets"] if s not in TRUTH_SETS]
    if unknown:
        print(f"unknown set(s) {', '.join(unknown)}; known: {', '.join(TRUTH_SETS)}", file=sys.stderr)
        return 2
    print("command: " + " ".join([Path(sys.executable).name, *sys.argv]))
    print(load_line("start"))
    print(f"series per set {conf['series']}, sets {', '.join(conf['sets'])}, speeds {conf['speeds']} mm/s, depths "
          f"{conf['depths']} mm, 2 repeats (repeat 1 fitted, repeat 2 held out)")
    tmp = None
    root = args.out
    if root is None:
        tmp = tempfile.mkdtemp(prefix="pcnl-truth-")
        root = Path(tmp)
    t0 = time.monotonic()
    rows_by_set: dict[str, list[TrialRow]] = {}
    series_by_set: dict[str, list[SeriesResult]] = {}
    try:
        for i, set_name in enumerate(conf["sets"]):
            depths = depths_for(TRUTH_SETS[set_name], conf["depths"])
            rows, series = run_set(set_name, conf["series"], conf["speeds"], depths, root, args.keep or False, t0,
                                   i, len(conf["sets"]))
            rows_by_set[set_name], series_by_set[set_name] = rows, series
    finally:
        sys.stderr.write("\n")
        if tmp is not None and not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    for set_name in rows_by_set:
        depths = depths_for(TRUTH_SETS[set_name], conf["depths"])
        print(f"\n=== {set_name}: {len(rows_by_set[set_name])} trials, depths {depths} mm")
        table_parameters(set_name, series_by_set[set_name])
        table_punctures(set_name, rows_by_set[set_name])
        table_peaks(set_name, rows_by_set[set_name], series_by_set[set_name])
    table_agreement(rows_by_set)
    print(f"\nwall time {time.monotonic() - t0:.0f} s")
    print(load_line("end"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
