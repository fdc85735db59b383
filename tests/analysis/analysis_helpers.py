"""Shared builders for the analysis tests: synthetic traces and a demo-like MCAP run from the model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcnl_rig.analysis.trace import NeedleTrace, velocity_from_depth
from pcnl_rig.model import ModelParams, simulate_insertion
from pcnl_rig.recording import Recorder
from pcnl_rig.recording.recorder import RunStatus
from pcnl_rig.timebase import monotonic_ns

LIVER = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "liver-insertions"
if not LIVER.is_dir():  # the checkout may sit elsewhere; the data set lives beside it in /work/shared
    LIVER = Path("/work/shared/data/liver-insertions")


def model_trace(params: ModelParams, speed_mm_s: float, depth_mm: float, *, noise_n: float = 0.02, seed: int = 0,
                name: str = "sim", dt_s: float = 2e-3) -> NeedleTrace:
    """A simulated insertion (with dwell and retraction) plus seeded white force noise."""
    r = simulate_insertion(params, speed_mm_s, depth_mm, dwell_s=1.0, retract=True, dt_s=dt_s, accel_mm_s2=500.0)
    rng = np.random.default_rng(seed)
    t, d = r.t_s, r.tip_depth_mm[0]
    f = r.axial_force_n[0] + rng.normal(0.0, noise_n, t.size)
    return NeedleTrace(name, t, d, velocity_from_depth(t, d), f)


def write_demo_run(path: Path, params: ModelParams, speed_mm_s: float = 10.0, depth_mm: float = 40.0, *,
                   noise_n: float = 0.03, seed: int = 0, with_prediction: bool = True, status: RunStatus = "success",
                   reason: str = "demo trial done") -> Path:
    """A demo-like MCAP: one trial recorded with the Recorder from a model simulation (measured = model + noise),
    ending with ``status`` and ``reason`` in its ``run_stop`` (a failed or no-contact trial's data look the same)."""
    r = simulate_insertion(params, speed_mm_s, depth_mm, dwell_s=0.5, retract=True, dt_s=4e-3, accel_mm_s2=500.0)
    rng = np.random.default_rng(seed)
    force = r.axial_force_n[0] + rng.normal(0.0, noise_n, r.t_s.size)
    base = monotonic_ns()
    start = {"run_id": f"demo-{seed}", "operator": "ci", "protocol_name": "demo", "rig": "sim",
             "speed_mm_s": speed_mm_s, "depth_mm": depth_mm}
    with Recorder(path, run_start=start) as rec:
        # Events on the samples' clock (the simulation's), as a rig run has them: not on the time of writing, which a
        # busy machine stretches into the middle of the insertion.
        rec.phase("insert", trial=1, t_mono_ns=base)
        for i in range(r.t_s.size):
            t_ns = base + int(r.t_s[i] * 1e9)
            rec.record_needle(t_ns, float(r.tip_depth_mm[0, i]), float(r.velocity_mm_s[i]), float(force[i]))
            if with_prediction:
                rec.record_prediction(t_ns, depth_mm=float(r.tip_depth_mm[0, i]),
                                      axial_force_n=float(r.axial_force_n[0, i]))
        # As a rig run frames them: insert until the deepest point, dwell there, retract.
        deepest = int(np.argmax(r.tip_depth_mm[0]))
        leaving = deepest + int(np.argmax(r.tip_depth_mm[0, deepest:] < r.tip_depth_mm[0, deepest] - 1e-6))
        for name, i in (("dwell", deepest), ("retract", leaving)):
            rec.phase(name, trial=1, t_mono_ns=base + int(r.t_s[i] * 1e9))
        rec.phase("done", trial=1, t_mono_ns=base + int(r.t_s[-1] * 1e9) + 1)
        rec.stop(status, reason)
    return path
