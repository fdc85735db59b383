"""`pcnl-rig sim serve`: run the simulated devices as a process, for demos and other tools' CI.

The first line printed is JSON saying where the doubles serve and where the fault-control endpoint listens; a rig file
pointing at them follows (and is written to ``--rig-out`` when given), so another tool can connect with
``--rig that.toml``.  Faults: ``--fault NAME=VALUE`` at start, the control endpoint while it runs
(:mod:`pcnl_rig.sim_doubles.fault_control`).  It runs until interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pcnl_rig.model import ModelParams


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sim",
        help="run the simulated UR5 and FT300 (wire-level doubles)",
        description="Simulated devices: wire-level doubles backed by the needle-tissue model.",
    )
    simsub = p.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", required=True)
    serve = simsub.add_parser(
        "serve",
        help="start the doubles and print where they serve (JSON, first line) and a rig file",
        description="Start the simulated UR controller and FT300 around one shared gel world, print where they "
        "serve as JSON on the first line, then a rig file pointing at them; run until interrupted.",
    )
    serve.add_argument("--only", choices=["ur", "ft300"], help="start only one double")
    serve.add_argument("--params", default="gel10", help="model preset name or parameter TOML (default: gel10)")
    serve.add_argument(
        "--frequency",
        type=float,
        default=125.0,
        choices=[125.0, 500.0],
        help="RTDE frequency: 125 (CB3) or 500 (e-Series)",
    )
    serve.add_argument("--seed", type=int, default=0, help="seed of the sensor noise and injected faults")
    serve.add_argument("--rig-out", type=Path, help="also write the rig file here")
    serve.add_argument("--no-noise", action="store_true", help="a noiseless, unbiased sensor")
    serve.add_argument("--host", default="127.0.0.1",
                       help="loopback address the UR double listens on (default 127.0.0.1; e.g. 127.0.0.2)")
    serve.add_argument("--controller-ports", action="store_true",
                       help="the UR double listens on a real controller's ports (29999, 30001-30004, 30011-30013) "
                       "instead of ephemeral ones, for clients with fixed ports such as ur_rtde")
    serve.add_argument("--fault", action="append", default=[], metavar="NAME=VALUE",
                       help="inject a fault from the start (repeatable), e.g. ft300.crc_error_rate=0.05, "
                       "ft300.stall=true, ft300.unplugged=true, ur.protective_stop_at_s=2, ur.jitter_s=0.004; "
                       "see the README")
    serve.add_argument("--control-port", type=int, default=0,
                       help="TCP port of the fault-control endpoint on 127.0.0.1 (default: any free port)")
    serve.add_argument("--gel-under", type=Path, action="append", default=[], metavar="PROTOCOL",
                       help="also put fresh gel under every site of this protocol that has none in the default scene "
                            "(repeatable; the default scene covers the shipped protocols)")
    serve.set_defaults(func=serve_forever)


def _load_params(spec: str) -> ModelParams:
    from pcnl_rig.model import model_params

    return model_params(spec)


def serve_forever(args: argparse.Namespace) -> int:
    from pcnl_rig.config import rig_to_toml
    from pcnl_rig.experiment.protocol import load_protocol
    from pcnl_rig.sim_doubles.fault_control import ControlServer, FaultControl, parse_assignments
    from pcnl_rig.sim_doubles.simrig import SIM_STALE_S, SimRig
    from pcnl_rig.sim_doubles.world import GelScene

    ft300_faults, ur_faults = parse_assignments(args.fault)  # a bad --fault is refused before anything starts

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    ft300_options: dict[str, object] = {"faults": ft300_faults}
    if args.no_noise:
        ft300_options["noise"] = False
    if not args.host.startswith("127."):
        print(f"pcnl-rig sim serve: --host {args.host}: allowed a loopback address 127.x.y.z", file=sys.stderr)
        return 2
    ur_options = {"faults": ur_faults, "host": args.host, "controller_ports": args.controller_ports}
    scene = GelScene.default()
    for path in args.gel_under:  # read before anything starts: a bad protocol is refused like everywhere else
        scene = scene.with_gel_under([site.surface for site in load_protocol(path).sites])
    with SimRig(
        scene,
        params=_load_params(args.params),
        seed=args.seed,
        ur_frequency_hz=args.frequency,
        with_ur=args.only in (None, "ur"),
        with_ft300=args.only in (None, "ft300"),
        ft300_options=ft300_options,
        ur_options=ur_options,
    ) as sim, ControlServer(FaultControl(sim.ft300, sim.ur), args.control_port) as control:
        info = sim.addresses.as_dict()
        info["control"] = control.announce()
        rig_text = (
            "# A rig file for the simulated devices of 'pcnl-rig sim serve' (they stop when it does).\n"
            f"# Its stream timing allows {SIM_STALE_S:g} s of silence: doubles on a shared machine can be descheduled\n"
            "# for up to a second, as real devices never are. Hardware rig files keep 0.1 s (rigs/example.toml).\n"
            + rig_to_toml(sim.rig)
        )
        if args.rig_out is not None:
            args.rig_out.write_text(rig_text, encoding="utf-8")
            info["rig_file"] = str(args.rig_out)
        print(json.dumps(info), flush=True)
        print(rig_text, flush=True)
        sys.stdout.flush()
        while not stop.wait(0.5):
            pass
    return 0
