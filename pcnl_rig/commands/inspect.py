"""`pcnl-rig inspect`: summarise a recorded run (topics, counts, rates, status, gaps)."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "inspect",
        help="summarise a recorded run (topics, counts, rates, status, gaps)",
        description="summarise a recorded run (topics, counts, rates, status, gaps).",
    )
    not_built(p, "pcnl-rig inspect", 6)
