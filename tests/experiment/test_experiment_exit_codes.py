"""A series' process exit code, the one rule of ``run`` and ``demo``: every status and stopping signal to its code
(the README's table).  An abort without a recorded signal is a Ctrl-C that arrived as ``KeyboardInterrupt`` before
the runner's signal handlers were installed: it still exits 130, never as a failed trial."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from pcnl_rig.errors import ExitCode
from pcnl_rig.experiment.results import SeriesResult
from pcnl_rig.experiment.session import series_exit_code
from pcnl_rig.experiment.status import Status


def _result(status: Status, signum: int = 0) -> SeriesResult:
    return SeriesResult(status, "", Path("."), [], Path("index.csv"), Path("series.mcap"), signal=signum)


@pytest.mark.parametrize(("status", "signum", "code"), [
    (Status.SUCCESS, 0, 0),
    (Status.FAIL, 0, 1),
    (Status.NO_CONTACT, 0, 4),
    (Status.ABORT, 0, 130),
    (Status.ABORT, int(signal.SIGINT), 130),
    (Status.ABORT, int(signal.SIGTERM), 143),
    (Status.ABORT, int(signal.SIGHUP), 129),
])
def test_each_series_outcome_has_its_documented_exit_code(status: Status, signum: int, code: int) -> None:
    assert series_exit_code(_result(status, signum)) == code
    assert isinstance(series_exit_code(_result(status, signum)), ExitCode)
