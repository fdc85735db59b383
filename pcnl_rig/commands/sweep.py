"""`pcnl-rig sweep`: run a Monte Carlo sensitivity study."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sweep", help="run a Monte Carlo sensitivity study", description="run a Monte Carlo sensitivity study."
    )
    not_built(p, "pcnl-rig sweep", 9)
