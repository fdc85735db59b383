"""The rig file: the shipped example loads, and each kind of mistake is refused with file, field, value and range."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from pcnl_rig.config import RigConfig, load_rig, rig_to_toml
from pcnl_rig.errors import ConfigError, RigError

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "rigs" / "example.toml"


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "rig.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_example_rig_file_loads_into_typed_immutable_objects() -> None:
    rig = load_rig(EXAMPLE)
    assert rig.robot.host == "192.168.1.10"
    assert rig.ft300.port == "/dev/ttyUSB0"
    assert rig.limits.workspace.z == (-0.2, 0.9)
    assert len(rig.tool.tcp_offset) == 6
    with pytest.raises(ValidationError, match="frozen"):
        rig.robot.host = "10.0.0.1"  # type: ignore[misc]


def test_empty_file_gives_safe_defaults(tmp_path: Path) -> None:
    rig = load_rig(write(tmp_path, ""))
    assert rig == RigConfig()
    assert rig.robot.register_base == 24  # the upper register range, free of fieldbus adapters


def test_unknown_key_is_refused_naming_file_and_field(tmp_path: Path) -> None:
    p = write(tmp_path, "[robot]\nhots = '10.0.0.2'\n")
    with pytest.raises(ConfigError) as exc:
        load_rig(p)
    msg = str(exc.value)
    assert str(p) in msg
    assert "robot.hots" in msg
    assert "'10.0.0.2'" in msg
    assert "unknown key" in msg


def test_unknown_section_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="robots"):
        load_rig(write(tmp_path, "[robots]\nhost = 'x'\n"))


def test_wrong_type_is_refused_with_expected_kind(tmp_path: Path) -> None:
    p = write(tmp_path, "[robot]\nrtde_port = 'thirty'\n")
    with pytest.raises(ConfigError) as exc:
        load_rig(p)
    msg = str(exc.value)
    assert "robot.rtde_port" in msg and "'thirty'" in msg and "whole number" in msg and "≤ 65535" in msg


def test_out_of_range_value_names_value_and_allowed_range(tmp_path: Path) -> None:
    p = write(tmp_path, "[robot]\nrtde_frequency_hz = 1000.0\n")
    with pytest.raises(ConfigError) as exc:
        load_rig(p)
    msg = str(exc.value)
    assert "robot.rtde_frequency_hz" in msg
    assert "1000.0" in msg
    assert "≤ 500" in msg


def test_every_problem_of_a_file_is_reported_at_once(tmp_path: Path) -> None:
    p = write(tmp_path, "[limits]\nmax_force_n = -1\nmax_depth_mm = 9999\n[ft300]\ntransport = 'usb'\n")
    with pytest.raises(ConfigError) as exc:
        load_rig(p)
    msg = str(exc.value)
    assert "3 problem(s)" in msg
    assert "limits.max_force_n" in msg and "> 0" in msg
    assert "limits.max_depth_mm" in msg and "≤ 300" in msg
    assert "ft300.transport" in msg and "'serial'" in msg


def test_inverted_workspace_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="lower bound"):
        load_rig(write(tmp_path, "[limits.workspace]\nz = [0.5, 0.1]\n"))


def test_wrong_vector_length_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"tool\.tcp_offset"):
        load_rig(write(tmp_path, "[tool]\ntcp_offset = [0.0, 0.0, 0.2]\n"))


def test_missing_file_and_bad_toml_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_rig(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_rig(write(tmp_path, "[robot\nhost = 1"))


def test_config_errors_are_rig_errors_and_value_errors() -> None:
    assert issubclass(ConfigError, RigError) and issubclass(ConfigError, ValueError)


def test_rendered_rig_file_loads_back_identical(tmp_path: Path) -> None:
    rig = load_rig(EXAMPLE)
    again = load_rig(write(tmp_path, rig_to_toml(rig)))
    assert again == rig


def test_one_limit_per_stream_the_drivers_follow_it() -> None:
    from pcnl_rig.config import rig_from_dict

    rig = rig_from_dict({"robot": {"rtde_frequency_hz": 500.0}, "limits": {"robot_stale_s": 0.05,
                                                                          "force_stale_s": 0.2}})
    # The drivers' own stall detection (their reconnect logic) is derived from the one limit, not a second knob.
    assert rig.robot.stale_cycles == 25 and rig.ft300.stall_timeout_s == 0.2
    assert "stale_cycles" not in rig.robot.model_dump() and "stall_timeout_s" not in rig.ft300.model_dump()
    default = rig_from_dict({})
    # 0.1 s at 125 Hz; built after the first, so a shared default instance mutated by it would show here.
    assert default.robot.stale_cycles == 13 and default.ft300.stall_timeout_s == 0.1


@pytest.mark.parametrize(("text", "words"), [
    ("[tool]\ntcp_offset = [0.0, 0.0, 0.262, nan, 0.0, 0.0]\n", ["tool.tcp_offset[3]", "finite"]),
    ("[tool]\nsensor_frame = [0.0, 0.0, inf, 0.0, 0.0, 0.0]\n", ["tool.sensor_frame[2]", "finite"]),
    ("[limits]\nmax_depth_mm = true\n", ["limits.max_depth_mm", "boolean"]),
    ("[robot]\nrtde_frequency_hz = \"125\"\n", ["robot.rtde_frequency_hz", "without quotes"]),
    ("[limits.workspace]\nz = [-0.2, nan]\n", ["limits.workspace.z[1]", "finite"]),
])
def test_rig_values_are_typed_strictly(tmp_path: Path, text: str, words: list[str]) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_rig(p)
    for word in words:
        assert word in str(exc.value)


def test_a_rig_file_may_say_where_its_gel_is_and_the_dry_run_uses_it(tmp_path: Path) -> None:
    from pcnl_rig.config import rig_from_dict
    from pcnl_rig.experiment.dryrun import gel_note
    from pcnl_rig.experiment.plan import build_plan
    from pcnl_rig.experiment.protocol import load_protocol
    from pcnl_rig.sim_doubles.world import GelScene

    protocol = load_protocol(REPO / "protocols" / "thesis-depth-series.toml")
    hardware = load_rig(EXAMPLE)
    assert hardware.gel is None and gel_note(build_plan(protocol, hardware), hardware) is None  # nothing known
    scene = GelScene.from_sites([protocol.sites[0].surface])  # gel under the first site only
    rig = rig_from_dict({**hardware.model_dump(), "gel": [v.model_dump() for v in scene.as_config()]})
    assert load_rig(write(tmp_path, rig_to_toml(rig))) == rig  # [[gel]] round-trips
    assert GelScene.from_config(rig.gel or ()) == scene
    note = " ".join(str(gel_note(build_plan(protocol, rig), rig)).split())
    assert f"site {protocol.sites[0].name} " not in note and f"site {protocol.sites[1].name} " in note
