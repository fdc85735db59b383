"""`pcnl-rig sim serve` as a process: JSON first line, a rig file other tools can use, clean exit on SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pcnl_rig.config import load_rig
from pcnl_rig.drivers.ft300.facade import FT300
from pcnl_rig.drivers.ur.ur5 import UR5


def start_serve(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "pcnl_rig.cli", "sim", "serve", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(proc: subprocess.Popen[str]) -> int:
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_serve_prints_where_it_serves_and_a_rig_file_our_drivers_run_on(tmp_path: Path) -> None:
    rig_path = tmp_path / "sim-rig.toml"
    proc = start_serve("--rig-out", str(rig_path), "--seed", "3")
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        info = json.loads(first)
        assert info["rig_file"] == str(rig_path)
        assert info["ur"]["rtde_port"] > 0 and info["ft300"]["port"]
        rig = load_rig(rig_path)
        assert rig.robot.rtde_port == info["ur"]["rtde_port"]
        assert rig.ft300.port == info["ft300"]["port"]
        with UR5.from_config(rig.robot, rig.tool) as ur, FT300.from_config(rig.ft300) as ft:
            state = ur.latest_state
            assert state is not None and state.robot_mode == 7  # RUNNING
            assert ft.identity.firmware.startswith("FTS")
            ft.start_stream()
            assert ft.zero(10).force_norm > 1.0  # the simulated sensor has a static bias, as real ones do
    finally:
        code = stop(proc)
    assert code == 0


@pytest.mark.parametrize("only", ["ur", "ft300"])
def test_serve_only_one_double(only: str) -> None:
    proc = start_serve("--only", only)
    try:
        assert proc.stdout is not None
        info = json.loads(proc.stdout.readline())
        other = "ft300" if only == "ur" else "ur"
        assert info[only] is not None and info[other] is None
    finally:
        code = stop(proc)
    assert code == 0
