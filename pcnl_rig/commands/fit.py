"""`pcnl-rig fit`: fit tissue parameters to measured runs."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "fit", help="fit tissue parameters to measured runs", description="fit tissue parameters to measured runs."
    )
    not_built(p, "pcnl-rig fit", 8)
