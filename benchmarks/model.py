"""Speed figures of the needle–tissue model (printed, never asserted).

Run: .venv/bin/python benchmarks/model.py [--quick]
Goals: steering ≥ 1000× real time with the template grid on (issue 17; issue 3 asked 200×); 200 first-contact
runs < 5 s; stepper ≤ 40 µs per 2 ms step (≥ 50× real time); the 1000-set batch under 1 GiB.
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from pcnl_rig.model import (
    InsertionStepper,
    batch_from_overrides,
    first_contact,
    insertion_profile,
    preset,
    reach_target,
    simulate_insertion,
)


def _best(fn: Callable[[], Any], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _best_cpu(fn: Callable[[], Any], repeat: int) -> float:
    """Best process CPU time: on the shared, loaded machine it shows the cost without other processes' share."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def _tissue_batch(n: int, seed: int = 1) -> Any:
    """A Monte Carlo of the first layer's contact parameters, ±10 % uniform (as in the thesis' sweeps)."""
    base = preset("thesis")
    rng = np.random.default_rng(seed)
    layer = base.tissue.layers[0]
    over = {f"tissue.layers.0.{k}": getattr(layer, k) * rng.uniform(0.9, 1.1, n)
            for k in ("stiffness", "damping", "contact_stiffness", "contact_damping", "puncture_force_n")}
    return batch_from_overrides(base, over)


def bench_steering(repeat: int) -> None:
    # A run costs a few ms, so take the best of many: on the shared machine single runs swing by 3× with the load.
    repeat = max(repeat, 20)
    base = preset("thesis")
    # A target out of reach, so the run lasts the full 10 s; with the template grid on (tube 1.1 mm, tip 0.6 mm).
    for grid in (True, False):
        p = base.model_copy(update={
            "controller": base.controller.model_copy(update={"max_time_s": 10.0}),
            "target": base.target.model_copy(update={"depth_m": 0.5}),
            "needle": base.needle.model_copy(update={"tip_radius_m": 0.6e-3 if grid else base.needle.tip_radius_m}),
            "grid": base.grid.model_copy(update={"enabled": grid})})
        wall = _best(lambda p=p: reach_target(p), repeat)
        cpu = _best_cpu(lambda p=p: reach_target(p), repeat)
        steps = round(10.0 / p.controller.dt_s)
        print(f"steering, one 10 s scenario, grid {'on ' if grid else 'off'} ({steps} steps): {wall * 1e3:8.1f} ms "
              f"wall  → {10.0 / wall:7.0f}× real time; CPU {cpu * 1e3:.1f} ms → {10.0 / cpu:.0f}×  "
              "(goal ≥ 1000× with the grid on)")
    arrive = base.model_copy(update={"deflection": base.deflection.model_copy(update={"force_angle_deg": 90.0})})
    out = reach_target(arrive)
    wall = _best(lambda: reach_target(arrive), repeat)
    t_arr = float(out["arrival_time_s"][0])
    print(f"steering, thesis reach (arrives at {t_arr:.2f} s):       {wall * 1e3:8.1f} ms wall  → "
          f"{t_arr / wall:7.0f}× real time (the needle moves all the way)")


def bench_first_contact(repeat: int) -> None:
    batch = _tissue_batch(200)
    wall = _best(lambda: first_contact(batch, 22.5), repeat)
    print(f"first contact, batch of 200 at 22.5 mm/s:    {wall:8.3f} s wall  (goal < 5 s)")
    wall = _best(lambda: [first_contact(batch, v) for v in (5.8, 9.3, 22.5, 60.0, 160.0)], 1)
    print(f"first contact, batch of 200 × 5 velocities:  {wall:8.3f} s wall")


def bench_throughput(sizes: list[int]) -> None:
    profile = insertion_profile(20.0, 50.0)
    sim_s = float(profile.t_s[-1])
    for n in sizes:
        batch = _tissue_batch(n) if n > 1 else preset("thesis")
        wall = _best(lambda batch=batch: simulate_insertion(batch, 20.0, 50.0), 1 if n >= 200 else 3)
        print(f"insertion 50 mm at 20 mm/s (1 ms steps), B={n:5d}: {wall:8.3f} s wall, "
              f"{n * sim_s / wall:10.0f} simulated s per wall s")


def bench_stepper(n_steps: int) -> None:
    for name in ("gel10", "thesis"):
        stepper = InsertionStepper(preset(name), dt_s=0.002)
        prof = insertion_profile(20.0, 50.0, dwell_s=1.0, retract=True, dt_s=0.002)
        samples = list(zip(prof.t_s.tolist(), prof.depth_m.tolist(), prof.velocity_m_s.tolist(), strict=True))
        reps = max(1, n_steps // len(samples))
        t0 = time.perf_counter()
        for r in range(reps):
            stepper.reset()
            offset = r * (float(prof.t_s[-1]) + 1.0)
            for t, x, v in samples:
                stepper.step(t + offset, x, v)
        wall = time.perf_counter() - t0
        per = wall / (reps * len(samples))
        print(f"stepper ({name:6s}), per 2 ms step:          {per * 1e6:8.1f} µs  → {0.002 / per:7.0f}× real time"
              "  (goal ≤ 40 µs, ≥ 50×)")


def bench_memory() -> None:
    batch = _tissue_batch(1000)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    t0 = time.perf_counter()
    res = simulate_insertion(batch, 20.0, 50.0)
    wall = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"batch of 1000 insertions: {wall:.2f} s; peak traced memory {peak / 2**20:.0f} MiB, process peak RSS "
          f"{rss1 / 1024:.0f} MiB (+{(rss1 - rss0) / 1024:.0f} MiB)  (goal < 1 GiB); result arrays "
          f"{res.axial_force_n.nbytes * 9 / 2**20:.0f} MiB")
    batch = _tissue_batch(1000)
    tracemalloc.start()
    first_contact(batch, 22.5)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"batch of 1000 first contacts: peak traced memory {peak / 2**20:.1f} MiB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, no 1000 batch")
    args = parser.parse_args()
    repeat = 1 if args.quick else 3
    bench_steering(repeat)
    bench_first_contact(repeat)
    bench_throughput([1, 10, 200] if args.quick else [1, 10, 200, 1000])
    bench_stepper(20_000 if args.quick else 100_000)
    if not args.quick:
        bench_memory()


if __name__ == "__main__":
    main()
