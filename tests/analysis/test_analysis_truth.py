"""A small truth benchmark: series recorded offline on the doubles' physics and sensor model, whose truth is known,
analysed as the commands analyse them (see benchmarks/truth.py for the full one and its tables).

Fails when a fitted interval stops covering the value that made the data, when a parameter the series cannot hold
is reported as determined, or when the run summary, index.csv and compare give two numbers for one figure.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from pcnl_rig.analysis.cli_support import expand_run_paths, run_labels
from pcnl_rig.analysis.compare import compare_run
from pcnl_rig.analysis.csv_import import load_any
from pcnl_rig.analysis.predict import RecordedPredictor
from pcnl_rig.analysis.rig_trial import measured_run
from pcnl_rig.analysis.validate import fit_runs
from pcnl_rig.model import preset
from pcnl_rig.sim_doubles.offline_series import TrialTruth, read_truth, record_series

#: The rig's retraction speed in the offline series (the protocol's), mm/s: the fit reports C + b·v there.
RETRACT_MM_S = 50.0


def _force_at_puncture(truth: TrialTruth) -> float:
    """The model's axial force at its first puncture: the loading force the fit's threshold measures."""
    t = truth.punctures[0].t_s
    before = (truth.model_t_s <= t + 1e-9) & (truth.model_t_s >= t - 0.05)
    return float(np.max(truth.model_force_n[before]))


@pytest.fixture(scope="module")
def series(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("truth")
    folders = []
    for seed in (101, 202, 303):
        folder = root / f"s{seed}"
        record_series(folder, "gel10", [5.0, 20.0], [30.0, 60.0], repeats=1, seed=seed)
        folders.append(folder)
    return folders


def test_the_fit_covers_the_gel_that_made_the_data(series: list[Path]) -> None:
    gel = preset("gel10").tissue.layers[0]
    misses: list[str] = []
    for folder in series:
        paths = expand_run_paths([folder])
        runs = [load_any(p) for p in paths]
        truths = [read_truth(r) for r in runs]
        measured = [measured_run(r, None, name) for r, name in zip(runs, run_labels(paths), strict=True)]
        fitted = fit_runs([m.trace for m in measured], preset("gel10"),
                          rig_runs={m.trace.name: m for m in measured})
        est = fitted.fit.estimates
        truth = {
            "puncture_force_n": float(np.mean([_force_at_puncture(t) for t in truths])),
            "cutting_force_n": gel.cutting_force_n,
            "friction_n_per_mm": gel.friction_coulomb_pos_n_m * 1e-3,
            "damping_n_s_per_mm2": gel.friction_viscous_pos_n_s_m2 * 1e-6,
            # One retraction speed: the fit reports the resistance per length at it, and says so.
            "retract_friction_n_per_mm": (gel.friction_coulomb_neg_n_m
                                          + gel.friction_viscous_neg_n_s_m2 * RETRACT_MM_S * 1e-3) * 1e-3,
        }
        assert est["retract_damping_n_s_per_mm2"].method == "fixed"
        for key, value in truth.items():
            e = est[key]
            assert e.fitted and math.isfinite(e.ci_low) and math.isfinite(e.ci_high), (folder.name, key, e)
            if not e.contains(value):
                misses.append(f"{folder.name} {key}: {e.value:.4g} [{e.ci_low:.4g}, {e.ci_high:.4g}] ∌ {value:.4g}")
        # Where the truth is a one-layer gel, nothing is flagged as departing from the structure.
        assert not any("departs from the one-layer structure" in n for n in fitted.fit.notes), fitted.fit.notes
    # 15 intervals at 95 %: seeded, none misses; one would be chance, two a broken interval.
    assert len(misses) <= 1, misses


def test_one_number_for_one_figure_and_no_false_punctures(series: list[Path]) -> None:
    outside = trials = 0
    for folder in series:
        index = {row["file"]: row for row in csv.DictReader((folder / "index.csv").open(encoding="utf-8"))}
        for path in expand_run_paths([folder]):
            run = load_any(path)
            truth = read_truth(run)
            row = index[path.name]
            stop = run.metadata["run_stop"]
            c = compare_run(run, RecordedPredictor(run.topics["/model/prediction"]))
            s = c.summary()
            # The measured peak: one function on the insert phase's samples, everywhere.
            assert s["measured_peak_force_n"] == pytest.approx(float(row["peak_force_n"]), abs=1e-4), path.name
            assert float(row["peak_force_n"]) == pytest.approx(stop["peak_force_n"], abs=1e-4), path.name
            # The model's, taken the same way: compare with the recorded prediction gives the run summary's figure.
            assert s["predicted_peak_force_n"] == pytest.approx(float(row["model_peak_n"]), abs=1e-4), path.name
            assert s["predicted_peak_low_n"] <= s["predicted_peak_force_n"] <= s["predicted_peak_high_n"]
            # The measured peak lies in the 95 % range the model's gives it (the model made the data).
            outside += not (s["predicted_peak_low_n"] <= s["measured_peak_force_n"] <= s["predicted_peak_high_n"])
            trials += 1
            # The gel's puncture drop is below what the FT300 resolves at these speeds and noise: it is said so,
            # and nothing the noise makes is called a puncture.
            assert row["puncture_detectable"] == "no", (path.name, row["puncture_detectable"])
            assert s["puncture_detectable"] == "not detectable at this speed and noise"
            true_depths = [p.depth_mm for p in truth.punctures]
            for d in (p["depth_mm"] for p in s["punctures"]):
                assert any(abs(d - t) <= 2.0 for t in true_depths), (path.name, d, true_depths)
            # The steady-phase slope is there without a detected puncture (the model says where the puncture was).
            assert s["measured_steady_slope_n_per_mm"] is not None and s["predicted_steady_slope_n_per_mm"] is not None
    # 12 peaks against 95 % ranges: about one outside by chance; seeded, one.  More would be a range too narrow.
    assert outside <= 2, (outside, trials)


def test_a_two_layer_tissue_is_said_not_to_fit_one_layer(tmp_path: Path) -> None:
    # 30 mm of gel10 over a layer with twice its cutting force and friction: the one-layer structure averages the two,
    # with intervals that cover neither; the fit must say so instead of reporting a tight wrong value.
    record_series(tmp_path / "s", "two_layer", [5.0, 20.0], [60.0], repeats=1, seed=7)
    paths = expand_run_paths([tmp_path / "s"])
    measured = [measured_run(load_any(p), None, name) for p, name in zip(paths, run_labels(paths), strict=True)]
    fit = fit_runs([m.trace for m in measured], preset("gel10"), rig_runs={m.trace.name: m for m in measured}).fit
    assert any("departs from the one-layer structure" in n for n in fit.notes), fit.notes
    assert {"cutting_force_n", "friction_n_per_mm"} <= set(fit.poorly_determined), fit.poorly_determined
    assert fit.estimates["cutting_force_n"].method.endswith("lack-of-fit")
