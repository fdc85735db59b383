"""The offline recorder of simulated series (sim_doubles/offline_series.py) against what it stands in for.

An offline trial must be what the real-time doubles and the runner would have recorded, where the analysis looks:
the ``/needle`` sample rate and the noise in air, depth registered to the surface, the noise-free force at depth
equal to the model's, the status and the phases, the insert phase found by the analysis — and, for one short trial
recorded both ways, the real doubles (SimRig through the runner) and the offline recording agree within noise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pcnl_rig.analysis.rig_trial import measured_run, rig_insertion
from pcnl_rig.analysis.trace import NEEDLE_TOPIC
from pcnl_rig.config import LimitsConfig
from pcnl_rig.experiment.devices import connect_rig
from pcnl_rig.experiment.index import read_index
from pcnl_rig.experiment.plan import build_plan
from pcnl_rig.experiment.predict import predict_curve, trial_predictor
from pcnl_rig.experiment.protocol import Protocol, check_protocol
from pcnl_rig.experiment.runner import Runner
from pcnl_rig.model import preset
from pcnl_rig.recording import load_run
from pcnl_rig.recording.loader import Run
from pcnl_rig.sim_doubles.offline_series import (
    TRUTH_SETS,
    TrialTruth,
    offline_rig,
    read_truth,
    record_series,
    record_trial,
    series_protocol,
)
from pcnl_rig.sim_doubles.simrig import SIM_STALE_S, SimRig
from pcnl_rig.sim_doubles.world import GelScene

PHASES = ["travel", "approach", "settle", "zero", "insert", "dwell", "retract"]
SIGMA_N = 0.5  # the FT300 double's Fz noise


def _needle(run: Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    frame = run.topics[NEEDLE_TOPIC]
    return (np.asarray(frame.index, dtype=float), frame["depth_mm"].to_numpy(dtype=float),
            frame["axial_force_n"].to_numpy(dtype=float))


def _phase_times(run: Run) -> dict[str, float]:
    ev = run.topics["/experiment/events"]
    ph = ev[ev["kind"] == "phase"]
    return dict(zip(ph["name"].astype(str), np.asarray(ph.index, dtype=float), strict=True))


def _in_air(run: Run) -> np.ndarray:
    """The axial force with the needle at rest in air, zeroed: the zero phase after its offset is taken, and the
    insert phase's samples more than 1 mm above the surface."""
    t, d, f = _needle(run)
    ph = _phase_times(run)
    ins = rig_insertion(run)
    assert ins is not None
    air = ((t >= ins.t_start_s) & (t < ins.t_end_s) & (d < -1.0))
    return f[air | ((t >= ph["settle"]) & (t < ph["insert"]))]


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> tuple[TrialTruth, Run]:
    path = tmp_path_factory.mktemp("offline") / "trial.mcap"
    truth = record_trial(path, "gel10", 20.0, 40.0, seed=7)
    return truth, load_run(path)


# ------------------------------------------------------------------------------------------ one offline trial
def test_the_needle_stream_has_the_sensor_rate_and_its_noise_in_air(trial: tuple[TrialTruth, Run]) -> None:
    _, run = trial
    t, _, _ = _needle(run)
    assert np.median(np.diff(t)) == pytest.approx(0.01, abs=1e-6)
    assert np.max(np.diff(t)) < 0.0101  # no gaps
    state = np.asarray(run.topics["/ur/state"].index, dtype=float)
    assert np.median(np.diff(state)) == pytest.approx(0.008, abs=1e-6)  # a CB3's 125 Hz
    air = _in_air(run)
    assert air.size > 120
    # σ of ~150 samples of N(0, 0.5): within ±0.1 N with p > 0.999; the zero leaves a mean within 4σ/√n.
    assert np.std(air) == pytest.approx(SIGMA_N, abs=0.1)
    assert abs(np.mean(air)) < 4 * SIGMA_N / np.sqrt(air.size) + 0.05


def test_depth_is_registered_to_the_surface(trial: tuple[TrialTruth, Run]) -> None:
    truth, run = trial
    t, d, _ = _needle(run)
    ins = rig_insertion(run)
    assert ins is not None
    stroke = (t >= ins.t_start_s) & (t < ins.t_end_s)
    ph = _phase_times(run)
    at_rest = (t >= ph["settle"]) & (t < ph["insert"])
    assert d[at_rest] == pytest.approx(-10.0, abs=1e-6)  # zeroed at the stand-off
    assert -10.0 < d[stroke][0] < -9.5  # the first sample of the stroke (the doubles': −9.82 to −9.96 mm)
    # The arm stops at 40 mm; a sample's depth carried at the state's speed overshoots by up to ~0.05 mm, as the
    # runner's fusion does on the doubles (their recordings: 30.016–30.018, 60.000–60.048 mm).
    z = run.topics["/ur/state"]["tcp_pose.z"].to_numpy()
    assert 1000.0 * (0.10 - z.min()) == pytest.approx(40.0, abs=1e-6)
    assert np.max(d) == pytest.approx(40.0, abs=0.1)
    assert run.metadata["run_stop"]["max_depth_mm"] == pytest.approx(40.0, abs=0.1)
    # The noise-free force is zero with the tip in air and rises from the surface: the surface is depth 0.
    assert np.all(truth.needle_force_n[d < -0.05] == 0.0)
    first = np.flatnonzero(truth.needle_force_n > 0.05)[0]
    assert 0.0 <= d[first] <= 0.5
    # The model's puncture lies where the model says for this speed (gel10: ~1.5 mm below the surface).
    assert len(truth.punctures) == 1
    assert truth.punctures[0].depth_mm == pytest.approx(1.5, abs=0.2)


def test_the_noise_free_force_at_depth_is_the_models(trial: tuple[TrialTruth, Run]) -> None:
    truth, run = trial
    _, d, f = _needle(run)
    curve = predict_curve(preset("gel10"), 20.0, 40.0, accel_mm_s2=2000.0, standoff_mm=10.0)
    stroke = curve.t_s <= curve.t_s[np.argmax(curve.depth_mm)]
    steady = (d >= 5.0) & (d <= 38.0) & (run.topics[NEEDLE_TOPIC]["velocity_mm_s"].to_numpy() > 19.9)
    model = np.interp(d[steady], curve.depth_mm[stroke], curve.axial_force_n[stroke])
    # The doubles' world steps at 2 ms and the sensor reads the newest 8 ms cycle: 0.16 mm of lag at 20 mm/s.
    assert np.max(np.abs(truth.needle_force_n[steady] - model)) < 0.02
    # What was recorded is that force, plus the sensor's offset after zeroing, plus its noise.
    resid = f[steady] - truth.needle_force_n[steady] - truth.needle_offset_n[steady]
    assert abs(np.mean(resid)) < 4 * SIGMA_N / np.sqrt(resid.size)
    assert np.std(resid) == pytest.approx(SIGMA_N, abs=0.1)
    assert np.all(np.abs(truth.needle_offset_n) < 0.5)  # bias and drift taken out by the zero, up to its error
    # The truth at the model's own step agrees with its value at the samples.
    assert truth.peak_force_n >= truth.sampled_peak_force_n > 1.4
    assert np.interp(truth.needle_t_s[steady], truth.model_t_s, truth.model_force_n) == pytest.approx(
        truth.needle_force_n[steady], abs=0.02)


def test_status_phases_and_the_analysis_finds_the_insert_phase(trial: tuple[TrialTruth, Run]) -> None:
    truth, run = trial
    assert run.status == "success" and truth.status == "success"
    assert not run.crashed
    assert list(_phase_times(run)) == PHASES
    start, stop = run.metadata["run_start"], run.metadata["run_stop"]
    assert start["speed_mm_s"] == 20.0 and start["depth_mm"] == 40.0 and start["kind"] == "trial"
    assert stop["trial_status"] == "success" and stop["retracted"] is True
    ins = rig_insertion(run)
    assert ins is not None and ins.speed_mm_s == 20.0 and ins.depth_mm == 40.0
    assert (ins.t_start_s, ins.t_end_s) == pytest.approx(truth.insert_t_s, abs=1e-6)
    measured = measured_run(run)
    assert measured.registered and measured.options.surface_depth_mm == 0.0
    # The truth is a record of its own, which the analysis does not read; it comes back whole.
    assert set(run.metadata) == {"run_start", "run_stop", "truth"}
    back = read_truth(run)
    assert back.punctures == truth.punctures
    assert np.array_equal(back.needle_force_n, truth.needle_force_n)
    assert back.needle_force_n.size == len(run.topics[NEEDLE_TOPIC])
    assert back.params() == TRUTH_SETS["gel10"]


def test_a_seed_gives_the_same_recording(tmp_path: Path, trial: tuple[TrialTruth, Run]) -> None:
    again = record_trial(tmp_path / "again.mcap", "gel10", 20.0, 40.0, seed=7)
    _, _, f0 = _needle(trial[1])
    _, _, f1 = _needle(load_run(again.path))
    assert np.array_equal(f0, f1)
    other = record_trial(tmp_path / "other.mcap", "gel10", 20.0, 40.0, seed=8)
    assert not np.array_equal(f0, _needle(load_run(other.path))[2])


def test_no_gel_under_the_site_is_no_contact(tmp_path: Path) -> None:
    truth = record_trial(tmp_path / "air.mcap", "gel10", 20.0, 20.0, seed=3, gel=False)
    run = load_run(truth.path)
    assert truth.status == run.status == "no_contact"
    assert "no contact" in run.metadata["run_stop"]["reason"]
    assert not truth.punctures and np.all(truth.needle_force_n == 0.0)


def test_a_series_is_laid_out_as_the_runners(tmp_path: Path) -> None:
    truths = record_series(tmp_path / "series", "stiff", [20.0, 60.0], [20.0], repeats=1, seed=2)
    rows = read_index(tmp_path / "series" / "index.csv")
    assert [r["file"] for r in rows] == [t.path.name for t in truths]
    assert [r["file"] for r in rows] == ["trial_001_S1_20mms_20mm_r1.mcap", "trial_002_S2_60mms_20mm_r1.mcap"]
    assert all(r["status"] == "success" for r in rows)
    first, second = (load_run(t.path) for t in truths)
    # One rig: the second trial starts with the first trial's zero, the sensor's drift goes on.
    zero = first.topics["/experiment/events"]
    offset = zero[zero["name"] == "zero_offset"][[f"fields.offset.{i}" for i in range(6)]].to_numpy()[0]
    assert second.metadata["run_start"]["zero_offset"] == pytest.approx(list(offset))
    assert truths[0].params_name == "stiff" and truths[0].seed != truths[1].seed
    assert truths[0].punctures[0].depth_mm > 0.5  # the stiff gel: 2.5 N over a stiffer contact


def test_the_generated_protocol_passes_the_runners_checks() -> None:
    protocol, text = series_protocol([5.0, 160.0], [20.0, 150.0], repeats=2)
    check_protocol(protocol, offline_rig(), "<offline>")
    assert b"[[sites]]" in text and protocol.n_trials == 8


# ------------------------------------------------------------------------------------------ against the doubles
def _one_trial_protocol() -> tuple[Protocol, bytes]:
    return series_protocol([40.0], [30.0], 1, name="offline-vs-doubles", overrides={
        "approach": {"clearance_mm": 20.0, "settle_s": 0.1},
        "insertion": {"dwell_s": 0.2},
        "retraction": {"speed_mm_s": 100.0, "acceleration_mm_s2": 1000.0},
    })


def _figures(run: Run) -> dict[str, float]:
    t, d, f = _needle(run)
    ins = rig_insertion(run)
    assert ins is not None
    stroke = (t >= ins.t_start_s) & (t < ins.t_end_s)
    deep = stroke & (d >= 10.0) & (d <= 28.0)
    ph = _phase_times(run)
    return {"insert_s": ins.t_end_s - ins.t_start_s, "insert_samples": float(stroke.sum()),
            "sigma_air": float(np.std(_in_air(run))), "deep_mean": float(np.mean(f[deep])),
            "deep_n": float(deep.sum()), "max_depth": float(np.max(d[stroke])),
            "start_depth": float(d[stroke][0]), "zero_s": ph["insert"] - ph["zero"]}


@pytest.mark.timeout(120)
def test_an_offline_trial_and_the_real_doubles_agree_within_noise(tmp_path: Path) -> None:
    protocol, text = _one_trial_protocol()
    site = protocol.sites[0]
    sim = SimRig(GelScene.from_sites([site.surface]), params="gel10", seed=4,
                 limits=LimitsConfig(force_stale_s=SIM_STALE_S, robot_stale_s=SIM_STALE_S))
    with sim:
        rig = sim.rig
        plan = build_plan(protocol, rig, start=sim.home_pose())
        runner = Runner(lambda: connect_rig(rig), plan, tmp_path / "real",
                        {"operator": "t", "protocol_bytes": text, "model": "gel10"}, config=rig,
                        predictor=trial_predictor(protocol, preset("gel10")))
        result = runner.run()
        start = sim.home_pose()
    assert result.status == "success", result.reason
    real = load_run(result.trials[0].path)
    truth = record_trial(tmp_path / "offline.mcap", "gel10", 40.0, 30.0, seed=4, protocol=protocol,
                         protocol_bytes=text, start=start)
    off = load_run(truth.path)
    assert off.status == real.status == "success"
    assert list(_phase_times(off)) == list(_phase_times(real)) == PHASES
    assert set(off.topics) == set(real.topics)
    assert set(real.metadata["run_start"]) <= set(off.metadata["run_start"])
    assert set(real.metadata["run_stop"]) <= set(off.metadata["run_stop"])
    a, b = _figures(real), _figures(off)
    # Timing: the doubles' own (1.03–1.05 s, 103–105 samples, zeroing 0.995 s on a quiet machine), with room for a
    # busy one, whose runner notices the end of a move late and reads the zeroing's last samples late.
    assert b["insert_s"] == pytest.approx(a["insert_s"], abs=0.1)
    assert b["insert_samples"] == pytest.approx(a["insert_samples"], abs=10)
    assert b["zero_s"] == pytest.approx(a["zero_s"], abs=0.25)
    assert b["start_depth"] == pytest.approx(a["start_depth"], abs=0.3)
    assert b["max_depth"] == pytest.approx(a["max_depth"], abs=0.2)
    for fig in (a, b):
        assert fig["sigma_air"] == pytest.approx(SIGMA_N, abs=0.12)
    # The mean force 10–28 mm deep (~45 samples each): the same within 4 σ of the difference of two means, plus
    # what the sensor's slow drift can add between the zero and the stroke (≲ 0.1 N).
    n = min(a["deep_n"], b["deep_n"])
    assert abs(a["deep_mean"] - b["deep_mean"]) < 4 * SIGMA_N * np.sqrt(2 / n) + 0.1
    # And each is the model's force there (the offline truth) within its own noise.
    t, d, _ = _needle(off)
    deep = (t >= truth.insert_t_s[0]) & (t < truth.insert_t_s[1]) & (d >= 10.0) & (d <= 28.0)
    model_mean = float(np.mean(truth.needle_force_n[deep]))
    for fig in (a, b):
        assert abs(fig["deep_mean"] - model_mean) < 4 * SIGMA_N / np.sqrt(fig["deep_n"]) + 0.1
