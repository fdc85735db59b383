"""`pcnl-rig run`: run an insertion protocol on a rig (or --dry-run it)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from pcnl_rig.recording.live import add_live_arguments, live_options

if TYPE_CHECKING:
    from pcnl_rig.config import RigConfig


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "run",
        help="run an insertion protocol on a rig (or --dry-run it)",
        description="Run an insertion protocol on a rig: validate it completely, then for each trial approach a "
                    "fresh site, settle, zero the sensor, insert at constant speed, dwell and retract, recording each "
                    "trial to its own MCAP file. --dry-run prints the plan and checks it against the limits, moving "
                    "nothing.",
    )
    p.add_argument("protocol", type=Path, help="the protocol file (TOML), e.g. protocols/thesis-depth-series.toml")
    p.add_argument("--rig", type=Path, help="the rig file (TOML); required unless --dry-run (which then checks "
                                            "against the default rig limits)")
    p.add_argument("--operator", help="the operator's name (recorded; most protocols require it)")
    p.add_argument("--notes", default="", help="free-text notes recorded with the run")
    p.add_argument("--dry-run", action="store_true", help="print the plan and check it; move nothing")
    p.add_argument("--view", action="store_true", help="stream the run live to a rerun viewer")
    add_live_arguments(p)
    p.add_argument("--out", type=Path, default=Path("runs"), help="directory for the series' recordings "
                                                                  "(default: ./runs)")
    p.add_argument("--model", default="gel10", help="model preset or parameter file: its predictions are recorded on "
                                                    "/model/prediction and used by the no-contact check "
                                                    "(default: gel10)")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from pcnl_rig.config import RigConfig
    from pcnl_rig.errors import ConfigError
    from pcnl_rig.logsetup import stderr_console

    if args.rig is None and not args.dry_run:
        raise ConfigError("pcnl-rig run: --rig RIG.toml is required to run a protocol (see rigs/example.toml); "
                          "use --dry-run to only check the plan")
    rig = args.rig if args.rig is not None else RigConfig()

    def notify(line: str) -> None:
        stderr_console.print(line, markup=False, highlight=False)

    if args.dry_run:
        return _dry_run(args, rig, notify)
    from pcnl_rig.commands.series_summary import print_series
    from pcnl_rig.experiment.progress import RichProgress
    from pcnl_rig.experiment.session import run_protocol, series_exit_code

    result = run_protocol(args.protocol, rig, out_dir=args.out, operator=args.operator or "", notes=args.notes,
                          model=args.model, progress=RichProgress(stderr_console), view=args.view,
                          live=live_options(args), notify=notify)
    print_series(result, stderr_console)
    return int(series_exit_code(result))


def _dry_run(args: argparse.Namespace, rig: Path | RigConfig, notify: Callable[[str], None]) -> int:
    """Print the plan and its checks, against the rig file or the default rig limits; nothing connects."""
    from rich.console import Console

    from pcnl_rig.config import load_rig
    from pcnl_rig.experiment.dryrun import gel_note, render_plan, require_plan_ok
    from pcnl_rig.experiment.session import plan_protocol
    from pcnl_rig.logsetup import stderr_console

    config = load_rig(rig) if isinstance(rig, Path) else rig
    plan = plan_protocol(args.protocol, config, model=args.model, notify=notify)
    render_plan(plan, Console())
    note = gel_note(plan, config)
    if note is not None:
        Console().print(note)
    if args.rig is None:
        stderr_console.print("note: no --rig given; checked against the default rig limits")
    require_plan_ok(plan, str(args.protocol))
    return 0
