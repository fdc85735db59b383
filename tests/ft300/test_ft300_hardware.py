"""The same checks against a real FT300 (deselected unless ``--hardware``; port from FT300_PORT, default auto)."""

from __future__ import annotations

import os

import pytest
from ft300_helpers import Collector

from pcnl_rig.drivers.ft300 import FT300


@pytest.mark.hardware
def test_real_ft300_identity_and_rate(collector: Collector) -> None:
    with FT300.serial(os.environ.get("FT300_PORT", "auto")) as ft:
        assert ft.identity.firmware.startswith("F")
        ft.subscribe(collector)
        ft.start_stream()
        assert collector.wait_count(1, timeout=5)
        t0 = collector.samples[0].t_mono_ns
        assert collector.wait_for(lambda s: s[-1].t_mono_ns - t0 >= 5_000_000_000, timeout=15)
        inside = [s.t_mono_ns for s in collector.samples if s.t_mono_ns - t0 <= 5_000_000_000]
        assert (len(inside) - 1) / ((inside[-1] - t0) / 1e9) == pytest.approx(100.0, rel=0.02)
        ft.zero(100)
        ft.stop_stream()
        assert ft.counters.jams >= 2
