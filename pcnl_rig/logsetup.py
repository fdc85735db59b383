"""Logging for the command line: rich console output on stderr, levels chosen by -v / -q."""

from __future__ import annotations

import logging

from rich.console import Console
from rich.logging import RichHandler

#: One console for everything the CLI prints on stderr (logs, progress, errors).
stderr_console = Console(stderr=True)


def setup_logging(verbosity: int = 0) -> None:
    """Configure the root logger once: WARNING by default, INFO with -v, DEBUG with -vv, ERROR with -q."""
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    handler = RichHandler(console=stderr_console, show_path=False, rich_tracebacks=False, markup=False)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    # Libraries we use are chatty at INFO.
    for noisy in ("matplotlib", "distributed", "asyncio", "PIL", "fsspec"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))
