"""The ``pcnl-rig`` subcommands, one module each.

Every module has ``add_parser(subparsers)``, which adds its parser and sets ``func`` to a function taking the parsed
arguments and returning the exit code.  Modules import their heavy dependencies inside that function, so
``pcnl-rig --help`` stays fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

#: Order of the commands in ``pcnl-rig --help``.
COMMAND_MODULES = ("demo", "check", "run", "sim", "inspect", "export", "compare", "fit", "sweep", "model", "view",
                   "recover")

Handler = Callable[[argparse.Namespace], int]

