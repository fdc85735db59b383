"""The fit recovers known parameters within its confidence intervals (synthetic data with known truth)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from analysis_helpers import model_trace
from support.synthetic_trace import synthetic_trace

from pcnl_rig.analysis.compare import compare_trace
from pcnl_rig.analysis.csv_import import import_csv
from pcnl_rig.analysis.fitting import fit_okamura
from pcnl_rig.analysis.okamura import OkamuraParams
from pcnl_rig.analysis.params_map import from_model_params, to_model_params
from pcnl_rig.analysis.phases import SegmentOptions
from pcnl_rig.analysis.predict import OkamuraPredictor
from pcnl_rig.analysis.trace import trace_from_run
from pcnl_rig.model import preset

# Okamura et al. 2004's bovine-liver values (N, mm, s), with velocity terms so that several speeds identify them.
TRUTH = OkamuraParams(a1_n_per_mm=0.048, a2_n_per_mm2=0.0061, puncture_force_n=2.5, cutting_force_n=0.94,
                      friction_n_per_mm=0.0106, damping_n_s_per_mm2=0.002, retract_friction_n_per_mm=0.012,
                      retract_damping_n_s_per_mm2=0.001)
FITTED = ("a1_n_per_mm", "a2_n_per_mm2", "puncture_force_n", "cutting_force_n", "friction_n_per_mm",
          "damping_n_s_per_mm2", "retract_friction_n_per_mm", "retract_damping_n_s_per_mm2")

DATA = Path(__file__).parent / "data"


def _series(seed: int, fs_hz: float = 500.0) -> list:
    cases = [(2.0, 0.0), (5.0, 0.3), (10.0, -0.2), (20.0, 0.1)]
    return [synthetic_trace(TRUTH, speed, 40.0, contact_mm=c, noise_n=0.02, seed=100 * seed + i, name=f"s{i}",
                            fs_hz=fs_hz)
            for i, (speed, c) in enumerate(cases)]


def test_fit_recovers_known_parameters_within_ci() -> None:
    fit = fit_okamura(_series(seed=1))
    for name in FITTED:
        e = fit.estimates[name]
        assert e.fitted, name
        assert e.ci_low < e.ci_high, name
        assert e.contains(getattr(TRUTH, name)), (name, e, getattr(TRUTH, name))
    # The nuisance contact depths come back too (to a few hundredths of a mm).
    for name, true_c in zip(("s0", "s1", "s2", "s3"), (0.0, 0.3, -0.2, 0.1), strict=True):
        assert fit.contact_depths_mm[name] == pytest.approx(true_c, abs=0.1)


def test_confidence_intervals_have_about_nominal_coverage() -> None:
    # Over 8 independent series x 8 parameters, a 95 % interval should miss about 3 times; allow up to 8.
    misses = 0
    for seed in range(8):
        fit = fit_okamura(_series(seed=10 + seed, fs_hz=250.0))
        misses += sum(not fit.estimates[n].contains(getattr(TRUTH, n)) for n in FITTED)
    assert misses <= 8


def test_one_speed_fixes_velocity_terms_and_says_so() -> None:
    traces = [synthetic_trace(TRUTH, 5.0, 40.0, contact_mm=0.1 * i, seed=i, name=f"r{i}") for i in range(3)]
    fit = fit_okamura(traces)
    assert not fit.estimates["damping_n_s_per_mm2"].fitted
    assert any("one speed" in n for n in fit.notes)
    # The friction then carries the velocity part at that speed: C_p + b_p·v.
    combined = TRUTH.friction_n_per_mm + TRUTH.damping_n_s_per_mm2 * 5.0
    assert fit.estimates["friction_n_per_mm"].value == pytest.approx(combined, rel=0.02)


def test_fit_without_puncture_fits_what_the_runs_show_and_names_the_rest() -> None:
    soft = OkamuraParams(0.05, 0.0, 100.0, 0.5, 0.01)  # threshold never reached: loading all the way
    trace = synthetic_trace(soft, 5.0, 20.0)
    fit = fit_okamura([trace])
    assert any("no puncture found" in n for n in fit.notes), fit.notes
    assert not fit.estimates["puncture_force_n"].fitted and fit.estimates["puncture_force_n"].method == "none"
    # Either reading of the runs (one loading curve, or a hidden puncture at the contact) reproduces the insertion.
    c = compare_trace(trace, OkamuraPredictor(fit.params))
    assert c.rmse_insertion_n < 3 * 0.02, c.rmse_insertion_n


def test_fit_of_model_runs_gives_back_the_model_parameters() -> None:
    base = preset("gel10")
    traces = [model_trace(base, speed, 50.0, seed=i, name=f"m{i}") for i, speed in enumerate((2.0, 5.0, 10.0, 20.0))]
    fit = fit_okamura(traces)
    truth = from_model_params(base)
    for name, rel in (("cutting_force_n", 0.05), ("friction_n_per_mm", 0.05), ("retract_friction_n_per_mm", 0.05),
                      ("damping_n_s_per_mm2", 0.1), ("retract_damping_n_s_per_mm2", 0.1)):
        assert fit.estimates[name].value == pytest.approx(getattr(truth, name), rel=rel), name
    # The measured peak includes the tip's contact damping and friction, so it sits a little above the model's
    # elastic threshold.
    assert truth.puncture_force_n <= fit.estimates["puncture_force_n"].value <= 1.1 * truth.puncture_force_n
    params = to_model_params(fit.params, base, max_depth_mm=50.0)
    layer, ref = params.tissue.layers[0], base.tissue.layers[0]
    assert layer.cutting_force_n == pytest.approx(ref.cutting_force_n, rel=0.05)
    assert layer.friction_coulomb_pos_n_m == pytest.approx(ref.friction_coulomb_pos_n_m, rel=0.05)
    assert layer.friction_viscous_pos_n_s_m2 == pytest.approx(ref.friction_viscous_pos_n_s_m2, rel=0.05)
    assert layer.contact_stiffness / layer.stiffness == pytest.approx(ref.contact_stiffness / ref.stiffness)
    assert np.isclose(layer.thickness_m, max(ref.thickness_m, 0.055))


def test_jackknife_widens_intervals_when_runs_differ() -> None:
    # Five runs of one speed whose friction differs from run to run by far more than the noise can explain.
    frictions = [0.008, 0.010, 0.012, 0.014, 0.016]
    traces = [synthetic_trace(OkamuraParams(0.048, 0.0061, 2.5, 0.94, c, retract_friction_n_per_mm=0.012), 5.0,
                              40.0, seed=i, name=f"h{i}", fs_hz=250.0) for i, c in enumerate(frictions)]
    narrow = fit_okamura(traces, jackknife=False).estimates["friction_n_per_mm"]
    wide = fit_okamura(traces).estimates["friction_n_per_mm"]
    assert narrow.method == "jacobian" and wide.method == "jackknife"
    assert wide.stderr > 5 * narrow.stderr
    assert not narrow.contains(0.0125) or not narrow.contains(0.0115)  # too narrow to cover the spread
    assert wide.ci_low < min(frictions[1:]) and wide.ci_high > max(frictions[:-1])


def test_the_covariance_marks_what_the_data_do_not_determine() -> None:
    from pcnl_rig.analysis.fitting import _covariance

    rng = np.random.default_rng(3)
    x = rng.normal(size=200)
    # Columns of very different scale (N/mm² against mm), two of them the same direction, one no sample depends on.
    jac = np.column_stack([1e3 * x, rng.normal(size=200), 1e-3 * x, np.zeros(200)])
    cov = _covariance(jac, 0.25)
    var = np.diag(cov)
    assert np.isnan(var[0]) and np.isnan(var[2])  # only their combination is determined, neither alone
    assert np.isfinite(var[1]) and var[1] > 0
    assert var[3] == 0.0  # a nuisance left where it started, not a reason to call the rest undetermined
    # A well-posed problem gets the textbook s² (JᵀJ)⁻¹, whatever the column scales.
    well = np.column_stack([1e3 * x, rng.normal(size=200), 1e-3 * rng.normal(size=200)])
    np.testing.assert_allclose(_covariance(well, 0.25), np.linalg.inv(well.T @ well) * 0.25, rtol=1e-6)


def test_a_puncture_hidden_in_the_noise_is_fitted_as_one_depth_and_covered() -> None:
    # Gel-like runs whose 1 N puncture drop sits in FT300-level noise (σ 0.5 N at 100 Hz), registered at the surface
    # as a rig trial is: no run's drop is detected (the drop is set above what the runs show), so the puncture
    # depth is profiled; the threshold, cutting force and friction come back inside their intervals, and the depth
    # is the one that made the data.
    gel = OkamuraParams(a1_n_per_mm=1.0, a2_n_per_mm2=0.0, puncture_force_n=1.5, cutting_force_n=0.5,
                        friction_n_per_mm=0.017, damping_n_s_per_mm2=0.0, retract_friction_n_per_mm=0.03,
                        retract_damping_n_s_per_mm2=0.0)
    options = SegmentOptions(puncture_drop_n=50.0, surface_depth_mm=0.0, speed_mm_s=5.0)
    misses = 0
    for seed in range(4):
        traces = [synthetic_trace(gel, 5.0, 40.0, contact_mm=0.0, noise_n=0.5, fs_hz=100.0, seed=10 * seed + i,
                                  name=f"r{i}") for i in range(4)]
        fit = fit_okamura(traces, options)
        assert fit.notes[0].startswith("the puncture is not seen in every run"), fit.notes
        est = fit.estimates
        assert est["puncture_depth_mm"].method == "profile"
        assert est["puncture_depth_mm"].contains(1.5), (seed, est["puncture_depth_mm"])
        assert fit.params.puncture_force_n == est["puncture_force_n"].value  # the set written is the one reported
        misses += sum(not est[k].contains(v) for k, v in (("puncture_force_n", 1.5), ("cutting_force_n", 0.5),
                                                          ("friction_n_per_mm", 0.017)))
    assert misses <= 1  # 12 intervals at 95 %: seeded, none missed


def test_a_puncture_profiled_in_one_noisy_rig_trial_keeps_the_cutting_forces_interval() -> None:
    # The /needle samples (t, depth, force) of a simulated-rig gel trial from a loaded run, where the fit reads the
    # puncture at the contact.  That reading's loading curve rests on the samples before the puncture: left free in
    # the intervals, a1 and a2 traded against the contact depth and the contact depth against the cutting force, and
    # the cutting force (0.475 N, fitted from 199 samples of advance) got no interval at all.
    run = import_csv(DATA / "gel-rig-trial-loaded.csv.gz")
    trace = trace_from_run(run)
    # As `fit` segments a rig trial: registered at the surface, at the protocol speed, inside the insert phase.
    options = SegmentOptions(puncture_drop_n=5.0, surface_depth_mm=0.0, speed_mm_s=20.0,
                             stroke_window_s=(2.474413829, 5.007031436))
    fit = fit_okamura([trace], options)
    assert fit.notes[0].startswith("the puncture is not seen in every run"), fit.notes
    cut = fit.estimates["cutting_force_n"]
    assert cut.fitted and 0.15 <= cut.value <= 1.3, cut
    assert cut.ci_low <= cut.value <= cut.ci_high and cut.ci_high - cut.ci_low < 0.7, cut
    # One run at 20 mm/s: the loading is a few noisy samples; the threshold is said to be not determined.
    assert not fit.estimates["puncture_force_n"].fitted
    # The retraction (50 mm/s on the rig) is fitted from where the friction has turned: 0.026 N/mm at depth.
    retract = fit.estimates["retract_friction_n_per_mm"]
    assert retract.ci_low > 0.01, retract
