"""Shared test configuration.

Tests marked ``hardware`` need a real UR5 / FT300 and run only with ``--hardware``; everything else runs against the
simulated devices and must pass on a machine with no hardware and no network.
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--hardware", action="store_true", default=False, help="also run tests that need real hardware")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--hardware"):
        return
    # Deselect rather than skip: a hardware test that did not run must not count as a passed or skipped test.
    kept = [item for item in items if "hardware" not in item.keywords]
    deselected = [item for item in items if "hardware" in item.keywords]
    if deselected:
        config.hook.pytest_deselected(items=deselected)
        items[:] = kept
