"""Wall times of the shipped sensitivity studies (prints figures; asserts nothing).

    .venv/bin/python benchmarks/sweep.py                 # the three thesis studies at 200 samples + tissue at 10 000
    .venv/bin/python benchmarks/sweep.py --dask local    # the same, also on a local Dask cluster (one worker per core)
    .venv/bin/python benchmarks/sweep.py --quick         # the three studies at 200 samples only
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from pcnl_rig.analysis.sensitivity import dask_client, load_spec, run_study, write_results
from pcnl_rig.analysis.sensitivity.study import StudyResult

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"
STUDIES = ("tissue", "deflection", "grid")


def _run(name: str, samples: int | None, client: object, out: Path) -> tuple[StudyResult, float]:
    spec = load_spec(SWEEPS / f"{name}.toml")
    if samples is not None:
        spec = spec.with_overrides(samples=samples)
    t0 = time.perf_counter()
    result = run_study(spec, client=client)  # type: ignore[arg-type]
    write_results(result, out / f"{name}-{len(result.samples)}")
    return result, time.perf_counter() - t0


def _line(name: str, result: StudyResult, wall: float) -> str:
    n_sobol = 0 if result.sobol_samples is None else len(result.sobol_samples)
    runs = len(result.samples) + n_sobol
    w = result.wall_s
    agree = sum(c.verdict == "agrees" for c in result.checks)
    return (f"{name:<11} {len(result.samples):>6} MC + {n_sobol:>5} Sobol = {runs:>6} runs  "
            f"execute {w['execution']:7.2f} s  analyse {w['analysis']:6.2f} s  total with report {wall:7.2f} s  "
            f"({runs / max(w['execution'], 1e-9):8.0f} runs/s)  findings agreeing {agree}/{len(result.checks)}  "
            f"[{result.where}]")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dask", default=None, help="also run on this scheduler ('local' starts one)")
    parser.add_argument("--quick", action="store_true", help="skip the 10 000-sample tissue study")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        total = 0.0
        print("local, one process:")
        for name in STUDIES:
            result, wall = _run(name, 200, None, out)
            total += wall
            print("  " + _line(name, result, wall), flush=True)
        print(f"  all three at 200 samples: {total:.2f} s (goal < 60 s)")
        if not args.quick:
            result, wall = _run("tissue", 10_000, None, out)
            print("  " + _line("tissue", result, wall), flush=True)
        if args.dask:
            with dask_client(args.dask) as client:
                workers = len(client.scheduler_info()["workers"])
                print(f"Dask at {args.dask} ({workers} workers):")
                for name in STUDIES:
                    result, wall = _run(name, 200, client, out)
                    print("  " + _line(name, result, wall), flush=True)
                if not args.quick:
                    result, wall = _run("tissue", 10_000, client, out)
                    print("  " + _line("tissue", result, wall), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
