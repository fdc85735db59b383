"""Fixtures for the UR tests: a controller double on ephemeral ports, and a facade connected to it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from ur_helpers import make_ur5

from pcnl_rig.drivers.ur.ur5 import UR5
from pcnl_rig.sim_doubles.ur import URControllerDouble


@pytest.fixture
def double() -> Iterator[URControllerDouble]:
    with URControllerDouble(frequency_hz=500.0, seed=1) as d:
        yield d


@pytest.fixture
def ur5(double: URControllerDouble) -> Iterator[UR5]:
    with make_ur5(double) as robot:
        yield robot
