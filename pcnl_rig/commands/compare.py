"""`pcnl-rig compare`: compare measured forces of runs with the model."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "compare",
        help="compare measured forces of runs with the model",
        description="compare measured forces of runs with the model.",
    )
    not_built(p, "pcnl-rig compare", 8)
