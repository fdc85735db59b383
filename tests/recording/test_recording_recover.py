"""Recovery refuses to do harm (originals untouched when it fails, live files left alone); the recorder announces a
failed write at once and only once the failure is in place; the loader times messages by log_time."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from pcnl_rig.cli import main as cli_main
from pcnl_rig.recording import Recorder, load_run
from pcnl_rig.recording import topics as t
from pcnl_rig.recording.recovery import RecoveryError, is_complete, needs_recovery, recover, recover_folder
from pcnl_rig.recording.scan import scan
from pcnl_rig.recording.schemas import schema_bytes
from pcnl_rig.records import Wrench, WrenchSample


def _crashed_copy(tmp_path: Path, name: str = "cut.mcap") -> Path:
    from recording_helpers import record_run

    full = tmp_path / "full_for_cut.mcap"
    if not full.exists():
        record_run(full, seed=3, chunk_size=16 * 1024)
    cut = tmp_path / name
    cut.parent.mkdir(parents=True, exist_ok=True)
    data = full.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    return cut


def _fingerprint(path: Path) -> tuple[bytes, int, int]:
    st = path.stat()
    return path.read_bytes(), st.st_mtime_ns, st.st_ino


def test_an_original_is_untouched_when_recovery_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = _crashed_copy(tmp_path)
    before = _fingerprint(cut)
    blocker = cut.with_name(cut.name + ".recovering")
    blocker.mkdir()  # the recovered file cannot be written: recovery must fail before touching the original
    (blocker / "x").write_text("occupied")
    with pytest.raises(RecoveryError, match="original file is unchanged"):
        recover(cut)
    assert _fingerprint(cut) == before
    assert not cut.with_name(cut.name + ".crashed").exists()
    assert cli_main(["recover", str(cut)]) == 2
    out, err = capsys.readouterr()
    assert "cannot recover" in out and "could not be recovered" in err and "Traceback" not in out + err
    assert _fingerprint(cut) == before
    # Readers go on with the linear scan of the untouched file.
    assert cli_main(["inspect", str(cut), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["status"] == "crashed" and "cannot recover" in err
    assert _fingerprint(cut) == before


def test_a_file_that_is_not_mcap_is_refused_unchanged(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a recording at all" * 10)
    before = _fingerprint(junk)
    assert not needs_recovery(junk)
    with pytest.raises(RecoveryError, match="not a readable MCAP"):
        recover(junk)
    assert _fingerprint(junk) == before


def test_a_file_still_being_written_is_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "series" / "live.mcap"
    with Recorder(path, run_start={"run_id": "live"}) as rec:
        rec.record_wrench(WrenchSample(1, Wrench(1.0, 2.0, 3.0)), None)
        rec.sync()
        assert not is_complete(path) and not needs_recovery(path)
        before = _fingerprint(path)
        assert recover(path).status == "in_progress"
        assert recover_folder(tmp_path) == []
        assert _fingerprint(path) == before
        rec.stop("success", "")
    assert is_complete(path) and recover(path).status == "complete"


def test_the_run_start_hook_recovers_crashed_files_left_in_the_output_folder(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    crashed = _crashed_copy(tmp_path, "runs/20261216T080000Z_p/trial_001.mcap")
    complete = out / "20261216T080000Z_p" / "series.mcap"
    with Recorder(complete, run_start={"run_id": "ok"}) as rec:
        rec.stop("success", "")
    untouched = _fingerprint(complete)
    notes: list[str] = []
    done = recover_folder(out, notes.append)
    assert [r.path for r in done] == [crashed] and done[0].status == "recovered"
    assert len(notes) == 1 and "trial_001.mcap recovered" in notes[0]
    assert is_complete(crashed) and _fingerprint(complete) == untouched
    assert recover_folder(out) == []  # nothing left to do; the kept .crashed copy is not mistaken for a run


def test_the_loader_times_messages_by_log_time_not_publish_time(tmp_path: Path) -> None:
    """A file from another writer, whose publish_time (the sender's clock) is far from log_time (receipt)."""
    path = tmp_path / "other_writer.mcap"
    t0 = 1_800_000_000_000_000_000
    log_times = [t0 + i * 2_000_000 + (i % 3) * 17 for i in range(50)]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="another-writer/1.0")
        sid = w.register_schema(name="pcnl.Wrench", encoding="jsonschema", data=schema_bytes("pcnl.Wrench"))
        cid = w.register_channel(topic=t.FT300_WRENCH, message_encoding="json", schema_id=sid)
        for i, lt in enumerate(log_times):
            payload = json.dumps({"force": {"x": float(i), "y": 0.0, "z": 0.0}}).encode()
            # The sender's clock: an hour behind and running backwards — only log_time means "when".
            w.add_message(channel_id=cid, log_time=lt, publish_time=t0 - 3_600_000_000_000 - i * 1000, sequence=i,
                          data=payload)
        w.finish()
    df = load_run(path)[t.FT300_WRENCH]
    assert df["log_time_ns"].tolist() == log_times
    assert [round(v * 1e9) for v in df.index] == [lt - log_times[0] for lt in log_times]
    assert df["force.x"].tolist() == [float(i) for i in range(50)]
    # Recovery keeps both times as they were.
    data = path.read_bytes()
    cut = tmp_path / "other_cut.mcap"
    cut.write_bytes(data[: len(data) - 40])  # the footer and part of the summary gone
    recover(cut)
    with open(cut, "rb") as f:
        got = [(m.log_time, m.publish_time) for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert got == [(lt, t0 - 3_600_000_000_000 - i * 1000) for i, lt in enumerate(log_times)]


def test_sync_returns_only_once_the_data_is_in_the_file(tmp_path: Path) -> None:
    path = tmp_path / "synced.mcap"
    with Recorder(path, run_start={}) as rec:
        for i in range(300):
            rec.record_wrench(WrenchSample(1_000 + i, Wrench(float(i), 0.0, 0.0)), None)
        rec.sync()
        res = scan(path)  # another reader, while the recorder is still open
        cid = next(c for c, ch in res.channels.items() if ch.topic == t.FT300_WRENCH_RAW)
        assert len(res.messages[cid]) == 300
        rec.stop("success", "")


_FAILING_CHILD = textwrap.dedent("""
    import json, resource, signal, sys, threading
    from pcnl_rig.recording import Recorder, RecordingError
    from pcnl_rig.records import Wrench, WrenchSample
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG, like a full disk
    resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))
    seen = {}
    def listener(err):
        try:
            rec.check()
            seen["check_raised"] = False
        except RecordingError:
            seen["check_raised"] = True
        seen["failed_set_before_listener_returned"] = rec.failed.is_set()
        seen["thread"] = threading.current_thread().name
        seen["error"] = str(err)
    rec = Recorder(sys.argv[1], run_start={}, on_failure=listener, log_level=None)
    late = []
    rec.add_failure_listener(lambda err: late.append(1))
    i = 0
    while not rec.failed.wait(0.001) and i < 2_000_000:
        for _ in range(200):
            rec.record_wrench(WrenchSample(i, Wrench(float(i), 1.0 / (i + 1), -0.5 * i)), None)
            i += 1
    seen["failed"] = rec.failed.is_set()
    rec.add_failure_listener(lambda err: late.append(2))  # added after the failure: called at once
    seen["late"] = late
    try:
        rec.close()
        seen["close_raised"] = False
    except RecordingError:
        seen["close_raised"] = True
    print(json.dumps(seen))
""")


def test_a_failed_write_is_announced_at_once_and_only_after_it_is_in_place(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    proc = subprocess.run([sys.executable, "-c", _FAILING_CHILD, str(tmp_path / "full_disk.mcap")], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    # The cause named: the OS's own words (a Python write) or the recorder's reading of the file (the MCAP writer
    # says only "I/O error …", or under load "attempted another write after a write method failed").
    assert seen["failed"] is True and ("File too large" in seen["error"] or "file-size limit" in seen["error"]), seen
    assert seen["check_raised"] is True  # the failure is in place before any listener hears of it …
    assert seen["failed_set_before_listener_returned"] is False  # … and `failed` is set only after they ran
    assert seen["thread"].startswith("recorder:") and seen["late"] == [1, 2] and seen["close_raised"] is True


def test_export_and_view_recover_a_crashed_file_first(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for command in (["export"], ["view", "--save", str(tmp_path / "v.rrd")]):
        cut = _crashed_copy(tmp_path, f"{command[0]}.mcap")
        assert needs_recovery(cut)
        assert cli_main([command[0], str(cut), *command[1:]]) == 0
        assert f"{cut.name} recovered" in " ".join(capsys.readouterr().err.split())  # rich wraps long lines
        assert is_complete(cut) and load_run(cut).status == "crashed"
