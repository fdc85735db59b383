"""Fixtures of the experiment tests: a fast protocol (short depths, quick moves) built from the shipped one."""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from pcnl_rig.config import LimitsConfig
from pcnl_rig.experiment.protocol import Protocol, protocol_from_dict

ROOT = Path(__file__).resolve().parents[2]
DEPTH_PROTOCOL = ROOT / "protocols" / "thesis-depth-series.toml"


#: A rig whose stale-stream limit allows the fast protocol's 1 s.
TEST_LIMITS = LimitsConfig(force_stale_s=1.0)


def fast_protocol_dict() -> dict[str, Any]:
    """The thesis' depth series, shrunk to run in a few seconds: 10/15/20 mm at 40 mm/s, short waits."""
    data = copy.deepcopy(tomllib.loads(DEPTH_PROTOCOL.read_text(encoding="utf-8")))
    data["protocol"]["name"] = "fast-test-series"
    data["approach"].update(clearance_mm=15.0, standoff_mm=5.0, speed_mm_s=150.0, acceleration_mm_s2=1500.0,
                            settle_s=0.05)
    data["zeroing"]["samples"] = 10
    data["insertion"].update(speed_mm_s=40.0, acceleration_mm_s2=1500.0, dwell_s=0.1)
    data["retraction"].update(speed_mm_s=150.0, acceleration_mm_s2=1500.0)
    data["series"].update(speeds_mm_s=[40.0], depths_mm=[10.0, 15.0, 20.0])
    # Generous stale limits: the test machine is shared and busy; a real stall is indefinite and still trips them.
    data["limits"].update(force_stale_s=1.0, robot_stale_s=1.0)
    return data


@pytest.fixture
def make_protocol() -> Callable[..., Protocol]:
    """Build a fast protocol; ``edit(data)`` may change the mapping first."""

    def make(edit: Callable[[dict[str, Any]], object] | None = None) -> Protocol:
        data = fast_protocol_dict()
        if edit is not None:
            edit(data)
        return protocol_from_dict(data, "<fast protocol>")

    return make
