"""`pcnl-rig view`: open a recorded run in the rerun viewer."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "view", help="open a recorded run in the rerun viewer", description="open a recorded run in the rerun viewer."
    )
    not_built(p, "pcnl-rig view", 6)
