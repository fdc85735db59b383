"""`pcnl-rig sim serve`: run the simulated devices as a process, for demos and other tools' CI."""

from __future__ import annotations

import argparse

from pcnl_rig.commands import not_built


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sim",
        help="run the simulated UR5 and FT300 (wire-level doubles)",
        description="Simulated devices: wire-level doubles backed by the needle-tissue model.",
    )
    simsub = p.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", required=True)
    serve = simsub.add_parser(
        "serve",
        help="start the doubles and print where they serve (JSON, first line)",
        description="Start the simulated devices and print where they serve.",
    )
    serve.add_argument("--only", choices=["ur", "ft300"], help="start only one double")
    not_built(serve, "pcnl-rig sim serve", 4)
