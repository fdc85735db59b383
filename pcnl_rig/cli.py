"""The ``pcnl-rig`` command line."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from types import FrameType

from pcnl_rig import __version__
from pcnl_rig.commands import COMMAND_MODULES
from pcnl_rig.errors import EXIT_CODE_HELP, ExitCode, RigError, exit_code_for, exit_code_for_signal
from pcnl_rig.logsetup import print_error, setup_logging

EXIT_OK = ExitCode.OK
EXIT_ERROR = ExitCode.USAGE
EXIT_NO_CONTACT = ExitCode.NO_CONTACT
EXIT_INTERRUPTED = ExitCode.SIGINT


class Terminated(BaseException):
    """SIGTERM or SIGHUP outside a run (a run handles them itself, as Ctrl-C): unwind, then exit 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pcnl-rig",
        description="Rig controller, data logger and simulated devices for robotic needle-insertion experiments "
                    "(UR5 arm + Robotiq FT300 force-torque sensor, ballistic gel).",
        epilog=EXIT_CODE_HELP + ". The same for every command.",
    )
    parser.add_argument("--version", action="version", version=f"pcnl-rig {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"pcnl_rig.commands.{name}")
        module.add_parser(sub)
    for command in sub.choices.values():  # every subcommand's --help lists the same exit codes
        command.epilog = ((command.epilog + "\n\n") if command.epilog else "") + EXIT_CODE_HELP + "."
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pcnl-rig``; returns the process exit code (:class:`~pcnl_rig.errors.ExitCode`)."""
    parser = build_parser()
    args = parser.parse_args(argv)  # a usage error exits 2 (argparse's own, = ExitCode.USAGE)
    setup_logging(-1 if args.quiet else args.verbose)
    try:
        with _terminate_on_signals():
            return int(args.func(args))
    except RigError as err:
        # Expected mistakes and faults: a message for the person at the rig, no traceback.
        print_error(str(err))
        return int(exit_code_for(err))
    except KeyboardInterrupt:
        print_error("interrupted (Ctrl-C)")
        return int(ExitCode.SIGINT)
    except Terminated as term:
        print_error(f"stopped by {signal.Signals(term.signum).name}")
        return int(exit_code_for_signal(term.signum))


@contextlib.contextmanager
def _terminate_on_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP end any command as :class:`Terminated` (a run installs its own, gentler handlers)."""
    signums = [s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None]
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _terminate) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
