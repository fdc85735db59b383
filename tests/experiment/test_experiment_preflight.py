"""`pcnl-rig check` (issue 31) against the real doubles: a healthy rig passes, each injected fault fails its own check
and names the fix, an unplugged sensor fails in seconds, a bad rig file is a usage error."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from pcnl_rig.cli import main
from pcnl_rig.config import rig_from_dict, rig_to_toml
from pcnl_rig.errors import ExitCode
from pcnl_rig.experiment.preflight import Preflight, Status, reach_checks, run_preflight
from pcnl_rig.sim_doubles.ft300 import FT300Faults
from pcnl_rig.sim_doubles.simrig import SimRig
from pcnl_rig.sim_doubles.ur import URFaults

#: Generous: the doubles share 2 cores with the suite.
TIMEOUT_S = 10.0


def _check(result: Preflight, device: str, name: str) -> Status:
    found = result.find(device, name)
    assert found is not None, f"no check {device}/{name} in {[c.name for c in result.checks]}"
    return found.status


def _only_failure(result: Preflight) -> str:
    failed = result.failed()
    assert len(failed) == 1, f"expected one failed check, got {[(c.name, c.detail) for c in failed]}"
    assert failed[0].fix, "a failed check names the fix"
    return failed[0].name


@pytest.mark.parametrize("frequency", [125.0, 500.0], ids=["cb3", "e-series"])
def test_a_healthy_simulated_rig_passes_every_check(frequency: float) -> None:
    with SimRig(seed=1, ur_frequency_hz=frequency) as sim:
        result = run_preflight(sim.rig, timeout_s=TIMEOUT_S)
    assert result.ok, [(c.name, c.detail) for c in result.failed()]
    for device, name in [("robot", "dashboard reachable"), ("robot", "remote control"), ("robot", "robot mode"),
                         ("robot", "safety"), ("robot", "program state"), ("rtde", "RTDE reachable"),
                         ("rtde", "RTDE protocol"), ("rtde", "input registers"), ("ft300", "sensor reachable"),
                         ("ft300", "identity"), ("limits", "workspace reachable")]:
        assert _check(result, device, name) is Status.OK, (device, name)
    # A loaded machine may deliver a ragged second: the rate may warn, never fail.
    assert _check(result, "ft300", "stream rate") is not Status.FAIL
    assert _check(result, "ft300", "reading at rest") is not Status.FAIL
    safety = result.find("robot", "safety")
    assert safety is not None
    assert safety.detail.startswith("safetystatus" if frequency == 500.0 else "safetymode")


def test_local_control_fails_the_remote_control_check() -> None:
    with SimRig(seed=1, ur_frequency_hz=500.0, ur_options={"faults": URFaults(remote_control=False)}) as sim:
        result = run_preflight(sim.rig, timeout_s=TIMEOUT_S)
    assert _only_failure(result) == "remote control"
    found = result.find("robot", "remote control")
    assert found is not None and "remote control" in found.fix


def test_registers_held_by_a_fieldbus_adapter_fail_the_register_check() -> None:
    with SimRig(seed=1, ur_options={"faults": URFaults(fieldbus_registers=True)}) as sim:
        low = sim.rig.model_copy(update={"robot": sim.rig.robot.model_copy(update={"register_base": 0})})
        result = run_preflight(low, timeout_s=TIMEOUT_S)
        assert run_preflight(sim.rig, timeout_s=TIMEOUT_S).ok  # the upper range stays free: base 24 passes
    assert _only_failure(result) == "input registers"
    found = result.find("rtde", "input registers")
    assert found is not None
    assert "IN_USE" in found.detail or "in use" in found.detail
    assert "register_base = 24" in found.fix


def test_an_unplugged_sensor_fails_in_seconds() -> None:
    with SimRig(seed=1, ft300_options={"faults": FT300Faults(unplugged=True)}) as sim:
        t0 = time.monotonic()
        result = run_preflight(sim.rig, timeout_s=TIMEOUT_S)
        took = time.monotonic() - t0
    assert _only_failure(result) == "sensor reachable"
    found = result.find("ft300", "sensor reachable")
    assert found is not None and "USB RS-485 adapter" in found.fix
    assert result.find("ft300", "stream rate") is None  # nothing more to ask a sensor that is not there
    assert took < 15.0, f"the preflight took {took:.1f} s with the sensor unplugged"


def test_a_workspace_out_of_reach_warns_per_bound_and_fails_when_nothing_is_reachable() -> None:
    far = rig_from_dict({"limits": {"workspace": {"x": [1.5, 1.9], "y": [-0.1, 0.1], "z": [0.0, 0.2]}}})
    checks = {c.name: c for c in reach_checks(far)}
    assert checks["workspace x upper"].status is Status.WARN and checks["workspace x upper"].fix
    assert checks["workspace reachable"].status is Status.FAIL
    assert all(c.status is Status.OK for c in reach_checks(rig_from_dict(
        {"limits": {"workspace": {"x": [0.2, 0.6], "y": [-0.3, 0.3], "z": [0.0, 0.4]}}})))


def test_the_command_prints_json_and_exits_by_the_checks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig_file = tmp_path / "sim.toml"
    with SimRig(seed=1) as sim:
        rig_file.write_text(rig_to_toml(sim.rig), encoding="utf-8")
        assert main(["check", "--rig", str(rig_file), "--json", "--timeout", str(TIMEOUT_S)]) == ExitCode.OK
        out = json.loads(capsys.readouterr().out)
        assert out["ok"] is True and out["exit_code"] == 0
        assert {c["status"] for c in out["checks"]} <= {"ok", "warn"}
        sim.ft300.set_faults(unplugged=True)
        assert main(["check", "--rig", str(rig_file), "--timeout", str(TIMEOUT_S)]) == ExitCode.DEVICE
        text = capsys.readouterr().out
    assert "FAIL  ft300   sensor reachable" in text
    assert "fix: plug in the USB RS-485 adapter" in text
    assert "NOT ready" in text


def test_a_bad_rig_file_is_a_usage_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nrtde_port = 0\n", encoding="utf-8")
    assert main(["check", "--rig", str(bad)]) == ExitCode.USAGE
