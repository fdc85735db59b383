"""Ctrl-C during a run: stop motion first, then let the runner close the files; a second Ctrl-C changes nothing.

The SIGINT handler only sets a flag (no locks: a handler that took a lock the interrupted code holds would deadlock);
the safety watchdog thread, which polls every couple of milliseconds, sees the flag and stops the arm, and the runner's
loop sees it and ends the run as ``abort``.  While the handler is installed, KeyboardInterrupt is never raised, so no
``finally`` of the runner can be skipped by a second Ctrl-C.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from types import FrameType, TracebackType
from typing import Any


class Interrupted(Exception):
    """The operator asked to stop (Ctrl-C).  Internal to the runner: it ends the run as ``abort``."""


class InterruptGuard:
    """Installs the SIGINT handler for the duration of a run (main thread only; elsewhere it only holds the flag)."""

    def __init__(self) -> None:
        self.requested = False
        self.count = 0
        self._previous: Any = None
        self._installed = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        self.requested = True
        msg = (b"\nCtrl-C: stopping the arm, then closing the files...\n" if self.count == 1 else
               b"\nCtrl-C again: still stopping safely; the files are being closed, please wait.\n")
        with contextlib.suppress(OSError):
            os.write(2, msg)

    def request(self) -> None:
        """Ask for a stop as Ctrl-C would (tests, GUIs)."""
        self._handle(signal.SIGINT, None)

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False
