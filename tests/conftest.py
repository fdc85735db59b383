"""Shared test configuration.

Tests marked ``hardware`` need a real UR5 / FT300 and run only with ``--hardware``; everything else runs against the
simulated devices and must pass on a machine with no hardware and no network.
"""

from __future__ import annotations

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run: a test run must be deterministic (a failure found once is a
# failure every time, and CI never goes red by chance).  Explore with `--hypothesis-profile explore` locally.
settings.register_profile("deterministic", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", max_examples=1000)
settings.load_profile("deterministic")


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
