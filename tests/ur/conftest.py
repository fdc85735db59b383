"""Fixtures for the UR tests: a controller double on ephemeral ports, and a facade connected to it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from pcnl_rig.drivers.ur.ur5 import UR5
from pcnl_rig.sim_doubles.ur import URControllerDouble


@pytest.fixture
def double() -> Iterator[URControllerDouble]:
    with URControllerDouble(frequency_hz=500.0, seed=1) as d:
        yield d


def make_ur5(d: URControllerDouble, **kwargs: object) -> UR5:
    """A facade pointed at the double (not yet connected)."""
    options: dict[str, object] = {"frequency_hz": d.frequency_hz, "watchdog_min_hz": 5.0}
    options.update(kwargs)
    return UR5(d.host, rtde_port=d.rtde_port, dashboard_port=d.dashboard_port,
               secondary_port=d.secondary_port, **options)  # type: ignore[arg-type]


@pytest.fixture
def ur5(double: URControllerDouble) -> Iterator[UR5]:
    with make_ur5(double) as robot:
        yield robot
