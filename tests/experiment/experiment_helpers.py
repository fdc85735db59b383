"""Helpers shared by the experiment tests (a uniquely named module: every test directory has its own conftest)."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from pcnl_rig.config import LimitsConfig
from pcnl_rig.recording.loader import RunLoadError, load_run
from pcnl_rig.sim_doubles.simrig import SIM_STALE_S

ROOT = Path(__file__).resolve().parents[2]
DEPTH_PROTOCOL = ROOT / "protocols" / "thesis-depth-series.toml"

#: The stale-stream limits of a simulated rig's file (a shared machine can deschedule the doubles for up to a second).
TEST_LIMITS = LimitsConfig(force_stale_s=SIM_STALE_S, robot_stale_s=SIM_STALE_S)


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
    return data



def write_protocol(tmp_path: Path, data: dict[str, Any]) -> Path:
    """Write a protocol mapping as TOML."""
    path = tmp_path / "p.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def inserting(out: Path) -> bool:
    """Has the first trial under ``out`` (a run's ``--out``, written by another process) begun its insert phase?

    Reads the file while it is being written: a file not yet readable, or with no event yet, is "not yet".
    """
    files = list(out.glob("*/trial_001_*.mcap"))
    if not files:
        return False
    try:
        run = load_run(files[0], topics=["/experiment/events"])
    except RunLoadError:
        return False
    ev = run.topics.get("/experiment/events")
    return ev is not None and "name" in ev and "insert" in set(ev["name"])
