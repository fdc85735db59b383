"""`pcnl-rig run`: run an insertion protocol on a rig (or --dry-run it)."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "run",
        help="run an insertion protocol on a rig (or --dry-run it)",
        description="run an insertion protocol on a rig (or --dry-run it).",
    )
    not_built(p, "pcnl-rig run", 7)
