"""Recorder behaviour: drops are counted and reported, every exit path leaves a run_stop, flushes happen unasked."""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import pytest

from pcnl_rig.recording import Recorder, RecordingError, load_run
from pcnl_rig.recording import topics as t
from pcnl_rig.recording.scan import scan
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample


class BlockingView:
    """A mock live view whose first add_wrench blocks the writer thread until released."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()
        self.wrenches = 0
        self.closed = False

    def start(self, *, run_id: str, mono_anchor_ns: int) -> None:
        self.run_id = run_id

    def add_wrench(self, t_mono_ns: int, wrench: Wrench) -> None:
        self.wrenches += 1
        if self.wrenches == 1:
            self.entered.set()
            assert self.release.wait(30)

    def add_message(self, topic: str, log_time_ns: int, payload: bytes) -> None: ...
    def add_robot_state(self, state: RobotState) -> None: ...
    def add_needle(self, t_mono_ns: int, depth_mm: float, velocity_mm_s: float, axial_force_n: float) -> None: ...
    def add_prediction(self, t_mono_ns: int, fields: dict[str, float]) -> None: ...
    def add_event(self, t_mono_ns: int, kind: str, name: str) -> None: ...
    def flush(self) -> None: ...

    def close(self) -> None:
        self.closed = True


def sample(i: int) -> WrenchSample:
    return WrenchSample(1_000_000_000 + i * 2_000_000, Wrench(float(i), 0.0, 0.0))


def test_a_full_queue_drops_counts_and_reports(tmp_path: Path) -> None:
    view = BlockingView()
    path = tmp_path / "drops.mcap"
    with Recorder(path, run_start={"run_id": "drops"}, queue_size=10, view=view) as rec:
        rec.record_wrench(sample(0), Wrench())
        assert view.entered.wait(30)  # the writer is now stuck in the view: nothing leaves the queue
        for i in range(1, 26):
            rec.record_wrench(sample(i), Wrench())
        rec.event("note", "events are never dropped")
        stats = rec.stats
        assert stats.dropped == {t.FT300_WRENCH_RAW: 15, t.FT300_WRENCH: 15}
        assert stats.queue_high_water >= 10 and stats.queue_size == 10
        view.release.set()
        rec.stop("success", "done")
    assert view.closed and view.run_id == "drops"
    run = load_run(path)
    assert run[t.FT300_WRENCH_RAW]["force.x"].tolist() == [float(i) for i in range(11)]
    stop = run.metadata[t.RUN_STOP]
    assert stop["dropped"] == {t.FT300_WRENCH_RAW: 15, t.FT300_WRENCH: 15} and stop["dropped_total"] == 30
    assert stop["queue_high_water"] >= 10
    warnings = run[t.LOG]
    assert any("30 messages dropped" in m for m in warnings["message"])
    assert run[t.EVENTS]["name"].tolist() == ["events are never dropped"]


@pytest.mark.parametrize(("exc", "status", "reason"), [
    (ValueError("boom"), "fail", "ValueError: boom"),
    (KeyboardInterrupt(), "abort", "interrupted (Ctrl-C)"),
    (None, "fail", "recorder closed without stop()"),
])
def test_every_exit_path_leaves_a_run_stop(tmp_path: Path, exc: BaseException | None, status: str,
                                           reason: str) -> None:
    path = tmp_path / "exit.mcap"
    try:
        with Recorder(path, run_start={}) as rec:
            rec.record_wrench(sample(0), None)
            if exc is not None:
                raise exc
    except (ValueError, KeyboardInterrupt) as err:
        assert err is exc
    run = load_run(path)
    assert not run.crashed
    assert run.status == status and run.metadata[t.RUN_STOP]["reason"] == reason
    assert len(run[t.FT300_WRENCH_RAW]) == 1 and len(run[t.FT300_WRENCH]) == 0


def test_stop_is_written_once_and_validated(tmp_path: Path) -> None:
    with Recorder(tmp_path / "s.mcap", run_start={}) as rec:
        with pytest.raises(RecordingError, match="not one of"):
            rec.stop("maybe", "")  # type: ignore[arg-type]
        with pytest.raises(RecordingError, match="event kind"):
            rec.event("bogus", "x")
        rec.stop("abort", "operator pressed stop")
        rec.stop("success", "too late")
    run = load_run(tmp_path / "s.mcap")
    assert run.status == "abort" and run.metadata[t.RUN_STOP]["reason"] == "operator pressed stop"


def test_an_existing_recording_is_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "keep.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="already exists"):
        Recorder(path, run_start={})
    assert path.read_bytes() == b"precious"


def test_the_writer_flushes_without_being_asked(tmp_path: Path) -> None:
    path = tmp_path / "flush.mcap"
    with Recorder(path, run_start={}, flush_interval_s=0.1) as rec:
        for i in range(10):
            rec.record_wrench(sample(i), None)
        deadline = time.monotonic() + 20.0  # bounds a hang; the condition is what we wait for
        found = 0
        while time.monotonic() < deadline:
            res = scan(path)
            found = sum(len(m) for cid, m in res.messages.items() if res.channels[cid].topic == t.FT300_WRENCH_RAW)
            if found == 10:
                break
            time.sleep(0.02)
        assert found == 10 and not res.complete
        rec.stop("success", "")


def test_phase_and_sync_fsync(tmp_path: Path) -> None:
    with Recorder(tmp_path / "p.mcap", run_start={}) as rec:
        before = rec.stats.fsyncs
        rec.phase("insert", trial=2, depth_mm=10.0)
        rec.sync()
        assert rec.stats.fsyncs >= before + 2  # one at the phase, one for sync
        res = scan(tmp_path / "p.mcap")
        assert sum(len(m) for m in res.messages.values()) == 1
        rec.stop("success", "")


def test_the_run_s_log_records_go_to_the_log_topic_while_the_recorder_is_open(tmp_path: Path) -> None:
    logger = logging.getLogger("pcnl_rig.test_recorder")
    logger.setLevel(logging.DEBUG)
    path = tmp_path / "log.mcap"
    with Recorder(path, run_start={}) as rec:  # attaches its handler to the root logger by itself
        logger.debug("not recorded")
        logger.warning("force %.1f N", 12.5)
        try:
            raise RuntimeError("sensor gone")
        except RuntimeError:
            logger.exception("read failed")
        rec.stop("success", "")
    logger.warning("after the run")  # the handler is gone with the recorder
    lg = load_run(path)[t.LOG]
    assert lg["message"].iloc[0] == "force 12.5 N" and lg["level"].tolist() == [3, 4]
    assert "RuntimeError: sensor gone" in lg["message"].iloc[1]
    assert set(lg["name"]) == {"pcnl_rig.test_recorder"} and (lg["line"] > 0).all()
    assert (lg["timestamp.sec"] * 1_000_000_000 + lg["timestamp.nsec"] == lg["log_time_ns"]).all()
    with Recorder(tmp_path / "quiet.mcap", run_start={}, log_level=None) as quiet:
        logger.warning("not captured")
        quiet.stop("success", "")
    assert len(load_run(tmp_path / "quiet.mcap")[t.LOG]) == 0


def test_the_sdks_own_write_errors_are_recorded_once_a_second_not_fed_back(tmp_path: Path) -> None:
    # After one file's write fails, every message for it makes the foxglove SDK log "error logging message"; written
    # again by the log handler, each made another (1458 in 84 ms in a series file, which then filled the disk).
    sdk = logging.getLogger("foxglove.log_sink_set")
    ours = logging.getLogger("pcnl_rig.test_recorder")
    path = tmp_path / "storm.mcap"
    with Recorder(path, run_start={}) as rec:
        start = time.monotonic()
        for _ in range(2000):
            sdk.warning("error logging message: %s", "McapError(AttemptedWriteAfterFailure)")
        seconds = time.monotonic() - start  # a few ms; one record per started second of it
        for k in range(3):
            ours.warning("ours %d", k)  # the project's own records are all kept
        rec.stop("success", "")
    lg = load_run(path)[t.LOG]
    assert 1 <= lg["message"].str.startswith("error logging message").sum() <= 1 + int(seconds)
    assert lg["message"].str.startswith("ours").sum() == 3


def test_calls_after_close_are_counted_not_raised(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "late.mcap", run_start={})
    rec.stop("success", "")
    rec.close()
    rec.record_wrench(sample(1), None)
    rec.log("info", "late")
    assert rec.stats.dropped == {t.FT300_WRENCH_RAW: 1, t.FT300_WRENCH: 1, t.LOG: 1}
    rec.close()  # idempotent


def test_a_failing_disk_is_reported_not_hidden(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno
    import os

    from pcnl_rig.recording import recorder as recorder_module

    path = tmp_path / "full_disk.mcap"
    rec = Recorder(path, run_start={"run_id": "disk"})
    rec.record_wrench(sample(0), None)
    rec.sync()

    def no_space(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(recorder_module.os, "fsync", no_space)
    with pytest.raises(RecordingError, match="No space left"):
        rec.sync()
    with pytest.raises(RecordingError, match="failed"):
        rec.phase("retract")
    rec.record_wrench(sample(1), None)
    assert rec.stats.dropped[t.FT300_WRENCH_RAW] == 1 and "No space left" in rec.stats.error
    with pytest.raises(RecordingError, match="writer failed"):
        rec.close()
    monkeypatch.undo()
    run = load_run(path)
    # The disk took the closing records after all: the file says the run failed, and why.
    assert run.status == "fail" and "No space left" in run.metadata[t.RUN_STOP]["reason"]
    assert run[t.FT300_WRENCH_RAW]["force.x"].tolist() == [0.0]


def test_inspect_finds_a_gap_in_a_stream(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from pcnl_rig.cli import main as cli_main

    path = tmp_path / "gap.mcap"
    with Recorder(path, run_start={}) as rec:
        t0 = rec.clock.mono_anchor_ns
        for i in range(1000):
            late = 400_000_000 if i >= 600 else 0  # the sensor went quiet for 0.4 s after sample 600
            rec.record_wrench(WrenchSample(t0 + i * 2_000_000 + late, Wrench()), None)
        rec.stop("success", "")
    assert cli_main(["inspect", str(path), "--json"]) == 0
    topics = {tp["topic"]: tp for tp in json.loads(capsys.readouterr().out)["topics"]}
    gaps = topics[t.FT300_WRENCH_RAW]["gaps"]
    assert len(gaps) == 1
    start_s, length_s = gaps[0]
    assert abs(start_s - 599 * 0.002) < 1e-6 and abs(length_s - 0.402) < 1e-6
    assert topics[t.FT300_WRENCH_RAW]["expected_count"] == 1000


def test_a_process_that_forgets_to_close_still_finishes_the_file(tmp_path: Path) -> None:
    import subprocess
    import sys

    path = tmp_path / "forgot.mcap"
    script = ("import sys\nfrom pcnl_rig.recording import Recorder\nfrom pcnl_rig.records import Wrench, WrenchSample\n"
              "rec = Recorder(sys.argv[1], run_start={})\n"
              "for i in range(100):\n    rec.record_wrench(WrenchSample(i, Wrench(fx=float(i))), None)\n")
    subprocess.run([sys.executable, "-c", script, str(path)], check=True, timeout=120,
                   env={**__import__("os").environ, "PYTHONPATH": str(Path(__file__).parents[2])})
    run = load_run(path)
    assert not run.crashed and run.status == "fail"
    assert run.metadata[t.RUN_STOP]["reason"] == "process exited without closing the recorder"
    assert len(run[t.FT300_WRENCH_RAW]) == 100


def test_every_message_a_full_queue_drops_is_counted_on_its_own_topic(tmp_path: Path) -> None:
    """One sample may be several messages (a robot state is /ur/state and /ur/tcp_pose; a wrench is raw and zeroed):
    per topic, the messages in the file plus those counted as dropped are exactly those offered."""
    view = BlockingView()
    path = tmp_path / "drops_per_topic.mcap"
    with Recorder(path, run_start={"run_id": "drops"}, queue_size=10, view=view) as rec:
        rec.record_wrench(sample(0), Wrench())
        assert view.entered.wait(30)  # the writer is stuck: from here the queue holds 10 items, the rest drop
        for i in range(12):
            rec.record_robot_state(RobotState(1_000_000_000 + i * 8_000_000, i * 0.008, Pose(0.4, 0.0, 0.3)))
        for i in range(1, 5):
            rec.record_wrench(sample(i), Wrench())
        for i in range(3):
            rec.record_needle(1_000_000_000 + i * 10_000_000, float(i), 1.0, 0.5)
        for i in range(2):
            rec.record_prediction(1_000_000_000 + i * 10_000_000, depth_mm=float(i), axial_force_n=0.1)
        view.release.set()
        rec.stop("success", "done")
    offered = {t.UR_STATE: 12, t.UR_TCP_POSE: 12, t.FT300_WRENCH_RAW: 5, t.FT300_WRENCH: 5, t.NEEDLE: 3,
               t.MODEL_PREDICTION: 2}
    run = load_run(path)
    stop = run.metadata[t.RUN_STOP]
    assert stop["dropped"].get(t.UR_STATE, 0) > 0 and stop["dropped"].get(t.NEEDLE, 0) > 0  # both kinds dropped
    for topic, n in offered.items():
        in_file = len(run[topic])
        assert stop["message_counts"].get(topic, 0) == in_file, topic
        assert in_file + stop["dropped"].get(topic, 0) == n, (topic, in_file, stop["dropped"])
    assert stop["dropped_total"] == sum(stop["dropped"].values())
