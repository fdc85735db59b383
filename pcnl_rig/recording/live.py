"""``--live foxglove|rerun``: the command-line options and the live view they open (light to import)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pcnl_rig.recording.bind import LOCALHOST

LiveKind = Literal["foxglove", "rerun"]


@dataclass(frozen=True, slots=True)
class LiveOptions:
    """Which live view, and where it listens (``port`` None: the tool's usual port, 8765 / 9876)."""

    kind: LiveKind
    host: str = LOCALHOST
    port: int | None = None


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--live``, ``--live-bind`` and ``--live-port`` to a command's parser."""
    p.add_argument("--live", choices=["foxglove", "rerun"],
                   help="serve the run live: to Foxglove (WebSocket server, connect to ws://127.0.0.1:8765) or to "
                        "rerun (a viewer, or without a display a gRPC server at rerun+http://127.0.0.1:9876/proxy)")
    p.add_argument("--live-bind", default=LOCALHOST, metavar="HOST",
                   help="address the live view listens on (default 127.0.0.1: this machine only; anything else "
                        "lets others on the network watch, and prints a warning)")
    p.add_argument("--live-port", type=int, metavar="PORT", help="port of the live view (default 8765 / 9876)")


def live_options(args: argparse.Namespace) -> LiveOptions | None:
    """The live view asked for on the command line, if any."""
    kind = getattr(args, "live", None)
    if kind is None:
        return None
    return LiveOptions(kind, args.live_bind, args.live_port)


def open_live_view(options: LiveOptions, directory: Path) -> Any:
    """The live view of ``options``, a context manager to hold over the whole series and pass as ``view=``.

    :raises RigError: the server or viewer could not be started.
    """
    # Imported here: the viewer SDKs are heavy (rerun ~0.35 s) and this module loads with the CLI, for --live.
    if options.kind == "foxglove":
        from pcnl_rig.recording.foxglove_live import DEFAULT_PORT, FoxgloveLive

        return FoxgloveLive(host=options.host, port=DEFAULT_PORT if options.port is None else options.port)
    import logging

    from pcnl_rig.recording.rerun_sink import RerunSink, has_display
    from pcnl_rig.recording.rerun_viewer import DEFAULT_PORT as RERUN_PORT

    port = RERUN_PORT if options.port is None else options.port
    display = has_display()
    sink = RerunSink(spawn=display, serve=not display, host=options.host, port=port)
    if not display:
        host = LOCALHOST if options.host in ("0.0.0.0", "::") else options.host
        logging.getLogger(__name__).warning("no display for a rerun viewer: serving the run live instead; watch it "
                                            "with 'rerun rerun+http://%s:%d/proxy'", host, port)
    return sink
