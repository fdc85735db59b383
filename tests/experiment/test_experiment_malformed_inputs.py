"""Malformed protocols, rig files and command lines: each refused by ``pcnl-rig run`` before anything connects.

Every case must end with exit code 2, one line on stderr naming the file, the field, the value and what is allowed,
no traceback, and nothing written outside ``--out``.  The rig file points at addresses where nothing listens, so a
case that got past validation would try to connect and exit 3 instead (the baseline shows it does).
"""

from __future__ import annotations

import copy
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import fast_protocol_dict, write_protocol

from pcnl_rig.cli import main

Data = dict[str, Any]


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rig_text(**robot: object) -> str:
    lines = ["[robot]", 'host = "127.0.0.1"', f"rtde_port = {_closed_port()}", f"dashboard_port = {_closed_port()}",
             "connect_timeout_s = 0.5", *(f"{k} = {v}" for k, v in robot.items()),
             "[ft300]", 'port = "/nonexistent/ttyFT300"']
    return "\n".join(lines) + "\n"


@dataclass
class Case:
    """One malformed input: how to break the valid files, and what the error must name."""

    name: str
    protocol: Callable[[Data], object] | None = None
    protocol_text: Callable[[str], str | bytes] | None = None
    rig_text: Callable[[str], str] | None = None
    args: Callable[[Path], list[str]] | None = None
    expect: list[str] = field(default_factory=list)
    #: Which file the message must name: "protocol", "rig" (a field in it), "protocol file" (the file as a whole: no
    #: field to name), or "" (a command-line option).
    names: str = "protocol"


def _set(section: str, **values: object) -> Callable[[Data], object]:
    return lambda d: d[section].update(values)


def _site(**values: object) -> Callable[[Data], object]:
    return lambda d: d["sites"][0].update(values)


CASES = [
    Case("bool for a depth", _set("insertion", depth_mm=True), expect=["insertion.depth_mm", "True", "a number"]),
    Case("string for a count", _set("zeroing", samples="100"),
         expect=["zeroing.samples", "'100'", "whole number", "≤ 10000"]),
    Case("typo in a key", _set("insertion", dwel_s=1.0), expect=["insertion.dwel_s", "did you mean dwell_s?"]),
    Case("site name escapes --out", _site(name="/../../../../escaped"),
         expect=["sites[0].name", "'/../../../../escaped'", "letters, digits"]),
    Case("site name with a folder", _site(name="a/b"), expect=["sites[0].name", "'a/b'", "letters, digits"]),
    Case("site name with a newline", protocol_text=lambda t: t.replace('name = "V1"', 'name = "V\\n1"'),
         expect=["sites[0].name", "'V\\n1'", "letters, digits"]),
    Case("site name with NUL", protocol_text=lambda t: t.replace('name = "V1"', 'name = "V\\u00001"'),
         expect=["sites[0].name", "'V\\x001'", "letters, digits"]),
    Case("50 MB description",
         protocol_text=lambda t: t.replace('description = "', 'description = "' + "x" * 50_000_000),
         expect=["too large", "≤ 262144 bytes"], names="protocol file"),
    Case("long description", _set("protocol", description="x" * 3000),
         expect=["protocol.description", "at most 2000 characters"]),
    Case("not UTF-8", protocol_text=lambda t: t.replace("# The thesis", "# Th\xe9se").encode("latin-1"),
         expect=["not UTF-8", "byte 0x", "save it as UTF-8"], names="protocol file"),
    Case("TOML syntax error", protocol_text=lambda t: t.replace("[gel]", "[gel"),
         expect=["not valid TOML", "line {line of [gel}", "fix that line"], names="protocol file"),
    Case("NaN in a site", _site(surface=[0.4, float("nan"), 0.1]),
         expect=["sites[0].surface[1]", "nan", "finite number", "≤ 2"]),
    Case("infinite speed", _set("series", speeds_mm_s=[float("inf")]),
         expect=["series.speeds_mm_s[0]", "inf", "finite number", "≤ 1000"]),
    Case("negative speed", _set("series", speeds_mm_s=[-5.0]),
         expect=["series.speeds_mm_s[0]", "-5.0", "> 0 and ≤ 1000"]),
    Case("depth past the protocol's limit", lambda d: (d["limits"].update(max_depth_mm=15.0),
                                                       d["series"].update(depths_mm=[20.0])),
         expect=["series.depths_mm[0]", "20.0", "≤ limits.max_depth_mm = 15.0"]),
    Case("force limit looser than the rig", _set("limits", max_force_n=80.0),
         expect=["limits.max_force_n", "80.0", "≤ 60.0 N"]),
    Case("unknown table", lambda d: d.update(extra={"a": 1}), expect=["extra", "unknown key", "top-level tables"]),
    Case("missing batch", lambda d: d["gel"].pop("batch"), expect=["gel.batch", "(missing)", "required"]),
    Case("unknown on_trip", _set("series", on_trip="maybe"), expect=["series.on_trip", "'maybe'", "'stop'"]),
    Case("unknown after-trip rule", lambda d: d.update(after_trip={"insert": "wiggle"}),
         expect=["after_trip.insert", "'wiggle'", "'retract'"]),
    Case("bool for repeats", _set("series", repeats=True), expect=["series.repeats", "True", "whole number"]),
    Case("fraction for a count", _set("zeroing", samples=100.5), expect=["zeroing.samples", "100.5", "whole number"]),
    Case("string in a list of depths", _set("series", depths_mm=["50"]),
         expect=["series.depths_mm[0]", "'50'", "write a number without quotes"]),
    Case("protocol name with a path", _set("protocol", name="../x"),
         expect=["protocol.name", "'../x'", "letters, digits"]),
    Case("date for a number", protocol_text=lambda t: t.replace("cure_time_h = 24.0", "cure_time_h = 1979-05-27"),
         expect=["gel.cure_time_h", "1979-05-27", "a number"]),
    Case("staleness in the protocol", _set("limits", force_stale_s=0.5),
         expect=["limits.force_stale_s", "0.5", "rig file"]),
    Case("huge repeats", _set("series", repeats=10**30), expect=["series.repeats", "≤ 100"]),
    Case("more trials than sites", _set("series", depths_mm=[10.0, 15.0, 20.0, 25.0, 30.0]),
         expect=["'series'", "5 trials", "at most 4 trials"]),
    Case("sites too close", lambda d: d["sites"][1].update(surface=[0.40, -0.115, 0.10], volume="V1"),
         expect=["sites[1].surface", "not fresh gel", "≥ 15.0 mm apart"]),
    Case("workspace upside down", lambda d: d["limits"]["workspace"].update(x=[0.6, 0.2]),
         expect=["limits.workspace", "lower bound 0.6 must be below upper bound 0.2", "lower < upper"]),
    Case("a list where a table belongs", lambda d: d.update(insertion=[1, 2]),
         expect=["insertion", "[1, 2]", "a [table]"]),
    Case("NaN rotation in the rig's tcp_offset",
         rig_text=lambda t: t + "[tool]\ntcp_offset = [0.0, 0.0, 0.262, 0.0, nan, 0.0]\n",
         expect=["tool.tcp_offset[4]", "nan", "finite number", "≤ 6.28319"], names="rig"),
    Case("tcp_offset too short", rig_text=lambda t: t + "[tool]\ntcp_offset = [0.0, 0.0, 0.262]\n",
         expect=["tool.tcp_offset", "a list of 3", "exactly 6 items"], names="rig"),
    Case("tcp_offset in mm", rig_text=lambda t: t + "[tool]\ntcp_offset = [0.0, 0.0, 262.0, 0.0, 0.0, 0.0]\n",
         expect=["tool.tcp_offset[2]", "262.0", "≤ 1"], names="rig"),
    Case("string for a port", rig_text=lambda t: t.replace("[ft300]", 'secondary_port = "thirty"\n[ft300]'),
         expect=["robot.secondary_port", "'thirty'", "≤ 65535"], names="rig"),
    Case("old stale_cycles key", rig_text=lambda t: t.replace("[ft300]", "stale_cycles = 10\n[ft300]"),
         expect=["robot.stale_cycles", "10", "robot_stale_s"], names="rig"),
    Case("host with a space", rig_text=lambda t: t.replace('host = "127.0.0.1"', 'host = "lab ur5"'),
         expect=["robot.host", "'lab ur5'", "host name or IP address"], names="rig"),
    Case("bool for a rig limit", rig_text=lambda t: t + "[limits]\nmax_force_n = true\n",
         expect=["limits.max_force_n", "True", "> 0"], names="rig"),
    Case("rig file is a folder", args=lambda tmp: ["--rig", str(tmp)], expect=["is a folder"], names=""),
    Case("protocol file missing", args=lambda tmp: [str(tmp / "nope.toml")], expect=["nope.toml", "not found"],
         names=""),
    Case("protocol is a device", args=lambda tmp: ["/dev/null"], expect=["/dev/null", "not a regular file"],
         names=""),
    Case("operator with a control character", args=lambda tmp: ["--operator", "A.\x1b[2JName"],
         expect=["'--operator'", "control characters", "at most 200 printable characters"]),
    Case("--out is a file", args=lambda tmp: ["--out", str(tmp / "p.toml")], expect=["--out", "is a file"],
         names=""),
]


def _valid_protocol() -> Data:
    data = fast_protocol_dict()
    data["gel"]["batch"] = "G-2026-12-16"  # no placeholder warning: stderr holds only the error
    return data


def _tree(root: Path, skip: Path) -> set[Path]:
    return {p for p in root.rglob("*") if not p.is_relative_to(skip)}


def _run(tmp_path: Path, case: Case, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, Path, Path]:
    data = copy.deepcopy(_valid_protocol())
    if case.protocol is not None:
        case.protocol(data)
    protocol = write_protocol(tmp_path, data)
    if case.protocol_text is not None:
        text = case.protocol_text(protocol.read_text(encoding="utf-8"))
        protocol.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    rig = tmp_path / "rig.toml"
    base = _rig_text()
    rig.write_text(case.rig_text(base) if case.rig_text is not None else base, encoding="utf-8")
    out = tmp_path / "out"
    argv = ["run", str(protocol), "--rig", str(rig), "--operator", "T. Tech", "--out", str(out)]
    if case.args is not None:
        extra = case.args(tmp_path)
        if extra and not extra[0].startswith("--"):
            argv[1] = extra.pop(0)
        for i in range(0, len(extra), 2):
            argv[argv.index(extra[i]) + 1] = extra[i + 1]
    capsys.readouterr()
    code = main(argv)
    return code, capsys.readouterr().err, protocol, rig


def test_the_baseline_passes_validation_and_fails_to_connect(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    code, err, _, _ = _run(tmp_path, Case("baseline"), capsys)
    assert code == 3, err  # a device error: validation passed, nothing is listening
    assert "Traceback" not in err


def test_there_are_at_least_thirty_cases() -> None:
    assert len(CASES) >= 30


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_malformed_input_is_refused_before_motion(case: Case, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    before = _tree(tmp_path, tmp_path / "out")
    code, err, protocol, rig = _run(tmp_path, case, capsys)
    message = err.strip()
    assert code == 2, err
    assert "Traceback" not in err
    assert message.startswith("error: ") and "\n" not in message, err  # one line
    if case.names:
        assert str(rig if case.names == "rig" else protocol) in message
    written = protocol.read_bytes().decode("utf-8", "replace").splitlines()
    # "{line of X}": the 1-based line of the written file where X starts (the line the error must name).
    for word in case.expect:
        if "{line of " in word:
            mark = word[word.index("{line of ") + 9:word.index("}")]
            line = next(i for i, text in enumerate(written, 1) if text.startswith(mark))
            word = word.replace(f"{{line of {mark}}}", str(line))
        assert word in message, f"{word!r} not in {message!r}"
    if case.names in ("protocol", "rig"):
        assert "field '" in message and "(allowed: " in message
    # Nothing written outside --out (the inputs the test itself wrote excepted), and no recording anywhere.
    after = _tree(tmp_path, tmp_path / "out")
    assert after - before <= {protocol, rig}, after - before
    assert not list(tmp_path.rglob("*.mcap"))
