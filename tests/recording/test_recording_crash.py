"""A recording process killed with SIGKILL mid-run leaves a file that loads, minus at most about a second."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pcnl_rig.cli import main as cli_main
from pcnl_rig.recording import load_run
from pcnl_rig.recording import topics as t

CHILD = Path(__file__).with_name("recording_crash_child.py")
#: The loss bound of the design (flush once a second) plus scheduling slack on a busy 2-core machine.
MAX_LOSS_S = 1.5


@pytest.fixture(scope="module")
def crashed_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, int]:
    """Record in a child process for about 3 s of data, SIGKILL it; return (path, last t_mono sent, last index)."""
    path = tmp_path_factory.mktemp("crash") / "crashed.mcap"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    proc = subprocess.Popen([sys.executable, str(CHILD), str(path)], stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    last_t = last_i = -1
    deadline = time.monotonic() + 60.0  # bounds a hang only
    try:
        assert proc.stdout.readline().strip() == "READY"
        first_t = None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, "child exited early"
            _, ts, idx = line.split()
            last_t, last_i = int(ts), int(idx)
            first_t = first_t or last_t
            if last_t - first_t >= 3_000_000_000:
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    return path, last_t, last_i


def test_crashed_file_loads_with_at_most_about_a_second_lost(crashed_file: tuple[Path, int, int]) -> None:
    path, last_t, last_i = crashed_file
    run = load_run(path)
    assert run.crashed and run.status == "crashed"
    assert "linear scan" in run.recovery_note and "messages" in run.recovery_note
    assert t.RUN_STOP not in run.metadata and run.metadata[t.RUN_START]["run_id"] == "crash-test"
    wr = run[t.FT300_WRENCH_RAW]
    fx = wr["force.x"].to_numpy()
    # What survives is exactly the first N samples, none missing, none altered.
    assert np.array_equal(fx, np.arange(len(fx), dtype=float))
    assert np.array_equal(wr["force.z"].to_numpy(), -0.001 * np.arange(len(fx)))
    lost_s = (last_t - int(wr["t_mono_ns"].iloc[-1])) / 1e9
    assert lost_s <= MAX_LOSS_S, f"lost {lost_s:.2f} s of data ({last_i + 1 - len(fx)} wrench samples)"
    assert len(run[t.UR_STATE]) > 0 and len(run[t.NEEDLE]) > 0
    assert run[t.EVENTS]["name"].tolist() == ["insert"]


def test_inspect_reports_the_crash(crashed_file: tuple[Path, int, int], capsys: pytest.CaptureFixture[str]) -> None:
    path, _, _ = crashed_file
    assert cli_main(["inspect", str(path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "crashed" and report["crashed"] is True
    counts = {tp["topic"]: tp["count"] for tp in report["topics"]}
    assert counts[t.FT300_WRENCH_RAW] == len(load_run(path)[t.FT300_WRENCH_RAW])
    rate = next(tp["rate_hz"] for tp in report["topics"] if tp["topic"] == t.FT300_WRENCH_RAW)
    assert 400 < rate < 600
    assert cli_main(["inspect", str(path)]) == 0
    assert "crashed" in capsys.readouterr().out


def test_rerun_recovers_the_crashed_file(crashed_file: tuple[Path, int, int]) -> None:
    from rerun.chunk import McapReader

    path, _, _ = crashed_file
    expected = len(load_run(path)[t.FT300_WRENCH_RAW])
    rows = 0
    for chunk in McapReader(path, decoders=["raw"], recover=True).stream():
        if chunk.entity_path == t.FT300_WRENCH_RAW:
            rows += chunk.num_rows
    assert rows == expected


def test_a_file_cut_anywhere_loads_a_prefix(tmp_path: Path) -> None:
    from recording_helpers import record_run

    full_path = tmp_path / "full.mcap"
    record_run(full_path, seed=11, chunk_size=16 * 1024)  # small chunks: many cut points fall between them
    full = load_run(full_path)
    data = full_path.read_bytes()
    recovered_any = False
    for frac in np.linspace(0.05, 0.99, 23):
        cut = tmp_path / f"cut_{frac:.2f}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        run = load_run(cut)
        assert run.crashed and "linear scan" in run.recovery_note
        for topic, df in run.topics.items():
            want = full.topics[topic]
            assert len(df) <= len(want)
            assert df["log_time_ns"].tolist() == want["log_time_ns"].iloc[: len(df)].tolist()
            if "force.z" in df.columns:
                assert df["force.z"].tolist() == want["force.z"].iloc[: len(df)].tolist()
        recovered_any = recovered_any or len(run.topics.get(t.FT300_WRENCH, [])) > 0
    assert recovered_any
