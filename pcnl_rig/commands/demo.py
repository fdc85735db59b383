"""`pcnl-rig demo`: run the thesis' 20 mm/s depth series on the embedded simulated rig and report it."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="run the thesis' 20 mm/s depth series on the embedded simulated rig and report it",
        description="run the thesis' 20 mm/s depth series on the embedded simulated rig and report it.",
    )
    not_built(p, "pcnl-rig demo", 7)
