"""`pcnl-rig export`: export a recorded run to CSV or Parquet."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "export", help="export a recorded run to CSV or Parquet", description="export a recorded run to CSV or Parquet."
    )
    not_built(p, "pcnl-rig export", 6)
