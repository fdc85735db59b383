"""Fixtures for the FT300 tests."""

from __future__ import annotations

import pytest
from ft300_helpers import Collector


@pytest.fixture
def collector() -> Collector:
    return Collector()
