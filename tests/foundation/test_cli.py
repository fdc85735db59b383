"""The command line: help for every subcommand, --version, and plain failures for what is not built."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pcnl_rig import __version__
from pcnl_rig.cli import build_parser, main
from pcnl_rig.commands import COMMAND_MODULES

PRODUCT_COMMANDS = ["demo", "check", "run", "sim", "inspect", "export", "compare", "fit", "sweep", "model", "view",
                    "recover"]


def test_help_lists_every_product_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in PRODUCT_COMMANDS:
        assert f"    {name}" in out
    assert list(COMMAND_MODULES) == PRODUCT_COMMANDS


@pytest.mark.parametrize("argv", [[c] for c in PRODUCT_COMMANDS] + [["sim", "serve"], ["model", "reproduce"]])
def test_each_subcommand_has_its_own_help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    assert f"usage: pcnl-rig {' '.join(argv)}" in capsys.readouterr().out


def test_version_flag_prints_the_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"pcnl-rig {__version__}"


def test_rig_errors_print_a_message_not_a_traceback(tmp_path: object, capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()

    def boom(_: object) -> int:
        from pcnl_rig.errors import ConfigError

        raise ConfigError("rig.toml: [robot] field 'robot.host' = '': required")

    args = parser.parse_args(["demo"])
    args.func = boom
    import pcnl_rig.cli as cli

    original = cli.build_parser
    try:
        cli.build_parser = lambda: _FixedParser(args)  # type: ignore[assignment]
        code = main([])
    finally:
        cli.build_parser = original
    err = capsys.readouterr().err
    assert code == 2
    assert "[robot]" in err and "robot.host" in err and "Traceback" not in err


class _FixedParser:
    def __init__(self, args: object) -> None:
        self._args = args

    def parse_args(self, argv: object) -> object:
        return self._args


def test_console_script_runs_as_a_process() -> None:
    proc = subprocess.run([sys.executable, "-m", "pcnl_rig.cli", "--version"], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert __version__ in proc.stdout


def test_exit_codes_are_listed_in_every_help(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--help"], *([c, "--help"] for c in PRODUCT_COMMANDS)):
        with pytest.raises(SystemExit):
            main(argv)
        text = " ".join(capsys.readouterr().out.split())  # argparse reflows the epilog
        for words in ("0 success", "1 a trial failed or tripped", "2 usage or validation error",
                      "3 device or connection error", "4 a trial had no tissue contact", "129/130/143"):
            assert words in text, (argv, words)


def test_exit_codes_map_each_kind_of_outcome() -> None:
    from pathlib import Path

    from pcnl_rig.errors import (
        ConfigError,
        DeviceFault,
        ExitCode,
        RigConnectionError,
        RigTimeoutError,
        SafetyTrip,
        exit_code_for,
        exit_code_for_signal,
    )
    from pcnl_rig.experiment.results import SeriesResult
    from pcnl_rig.experiment.session import series_exit_code
    from pcnl_rig.experiment.status import Status
    from pcnl_rig.recording.recorder import RecordingError

    assert [int(c) for c in ExitCode] == [0, 1, 2, 3, 4, 129, 130, 143]
    assert exit_code_for(ConfigError("bad")) == 2
    assert exit_code_for(RigConnectionError("gone")) == exit_code_for(DeviceFault("no")) == 3
    assert exit_code_for(RigTimeoutError("slow")) == 3
    assert exit_code_for(SafetyTrip("trip")) == exit_code_for(RecordingError("disk full")) == 1
    import signal

    assert [exit_code_for_signal(s) for s in (signal.SIGHUP, signal.SIGINT, signal.SIGTERM)] == [129, 130, 143]

    def series(status: Status, signum: int = 0) -> SeriesResult:
        return SeriesResult(status, "", Path("."), [], Path("i"), Path("s"), signal=signum)

    assert series_exit_code(series(Status.SUCCESS)) == 0
    assert series_exit_code(series(Status.FAIL)) == 1
    assert series_exit_code(series(Status.NO_CONTACT)) == 4
    assert series_exit_code(series(Status.ABORT, signal.SIGTERM)) == 143
    assert series_exit_code(series(Status.ABORT, signal.SIGHUP)) == 129


def test_a_usage_error_exits_2_and_a_bad_file_exits_2_in_one_line(tmp_path: object) -> None:
    from pathlib import Path

    assert isinstance(tmp_path, Path)
    bad = tmp_path / ("a-folder-with-a-long-name-" + "x" * 60) / "protocol.toml"
    bad.parent.mkdir()
    bad.write_text("[protocol]\nname = 1\n", encoding="utf-8")
    usage = subprocess.run([sys.executable, "-m", "pcnl_rig.cli", "run"], capture_output=True, text=True)
    assert usage.returncode == 2
    piped = subprocess.run([sys.executable, "-m", "pcnl_rig.cli", "run", str(bad), "--dry-run"], capture_output=True,
                           text=True)
    assert piped.returncode == 2
    lines = piped.stderr.strip().splitlines()
    # Piped: not wrapped at 80 columns, so the long path stays whole on the line that names it.
    assert any(str(bad) in line for line in lines), piped.stderr
    assert "Traceback" not in piped.stderr
