"""`pcnl-rig demo`: run the thesis' 20 mm/s depth series on the embedded simulated rig and report it."""

from __future__ import annotations

import argparse
from pathlib import Path

from pcnl_rig.recording.live import add_live_arguments, live_options


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="run the thesis' 20 mm/s depth series on the embedded simulated rig and report it",
        description="Start the simulated UR5 and FT300 (wire-level doubles on local sockets and a pseudo-terminal), "
                    "run the thesis' 20 mm/s series to 50, 100 and 150 mm through the production drivers, runner "
                    "and safety monitors, then print a summary and write a measured-versus-model report.",
    )
    p.add_argument("--out", type=Path, default=Path("runs"), help="where the recordings and report go "
                                                                  "(default: ./runs)")
    p.add_argument("--protocol", type=Path, default=None, help="another protocol to demo "
                                                               "(default: protocols/thesis-depth-series.toml)")
    p.add_argument("--model", default="gel10", help="model preset or parameter file (default: gel10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated noise (default: 0)")
    add_live_arguments(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from pcnl_rig.commands.series_summary import print_series
    from pcnl_rig.experiment.demo import DEMO_PROTOCOL, run_demo
    from pcnl_rig.experiment.progress import RichProgress
    from pcnl_rig.experiment.session import series_exit_code
    from pcnl_rig.logsetup import stderr_console
    from pcnl_rig.paths import writable_folder

    writable_folder(args.out)  # before the doubles start
    protocol = args.protocol or DEMO_PROTOCOL
    stderr_console.print(f"[bold]pcnl-rig demo[/]: {protocol.name} on the simulated rig (UR controller double + "
                         f"FT300 double, model '{args.model}', seed {args.seed})")
    result = run_demo(args.out, protocol_path=protocol, model=args.model, seed=args.seed,
                      progress=RichProgress(stderr_console), live=live_options(args))
    print_series(result.series, stderr_console, report=result.report)
    stderr_console.print(f"demo finished in {result.elapsed_s:.0f} s: {result.series.status}")
    return int(series_exit_code(result.series))
