"""`pcnl-rig model`: the lumped-parameter needle–tissue model (reproduce the thesis, simulate one insertion)."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "model",
        help="the needle-tissue model: reproduce the thesis, simulate an insertion",
        description="The lumped-parameter needle-tissue model.",
    )
    msub = p.add_subparsers(dest="model_command", metavar="SUBCOMMAND", required=True)
    rep = msub.add_parser("reproduce", help="run the thesis' scenarios and compare with its numbers")
    rep.add_argument("--json", action="store_true", help="print the rows as JSON")
    not_built(rep, "pcnl-rig model reproduce", 3)
    sim = msub.add_parser("simulate", help="simulate one constant-speed insertion")
    not_built(sim, "pcnl-rig model simulate", 3)
