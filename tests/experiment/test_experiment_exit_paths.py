"""Exit paths on the simulated rig with the production drivers: the disk filling up mid-insertion, and SIGTERM / SIGHUP
from outside the process — each must stop the arm, say why, and leave every file it can still write finalized.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from experiment_helpers import TEST_LIMITS, fast_protocol_dict, inserting, write_protocol
from waits import wait_until

from pcnl_rig.experiment.devices import connect_rig
from pcnl_rig.experiment.plan import build_plan
from pcnl_rig.experiment.protocol import Protocol
from pcnl_rig.experiment.runner import Runner
from pcnl_rig.recording.loader import RunLoadError, load_run
from pcnl_rig.records import RobotState
from pcnl_rig.sim_doubles.simrig import SimRig
from pcnl_rig.sim_doubles.world import GelScene

pytestmark = [pytest.mark.timeout(120), pytest.mark.skipif(sys.platform == "win32", reason="POSIX only")]

PCNL = [sys.executable, "-m", "pcnl_rig.cli"]
#: The FT300 streams at 100 Hz: one sample period.
SAMPLE_PERIOD_MS = 10.0


@contextlib.contextmanager
def _file_size_limit() -> Iterator[Callable[[int], None]]:
    """A real "disk full" for this process: RLIMIT_FSIZE makes any write past the limit fail (EFBIG).

    SIGXFSZ, which would kill the process, is ignored so the write fails instead; both are restored after.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    previous = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        yield lambda n: resource.setrlimit(resource.RLIMIT_FSIZE, (n, hard))
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, previous)


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals need the main thread")
def test_disk_full_mid_insertion_stops_the_arm_within_one_sample_period(
        tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    def slow(d: dict[str, Any]) -> None:
        # 40 mm at 5 mm/s: 8 s of insertion, many flushes of the file (the series' speeds are the trials' speeds;
        # the insertion's speed_mm_s alone left these at 40 mm/s, one second of insertion)
        d["series"].update(speeds_mm_s=[5.0], depths_mm=[40.0, 20.0])

    protocol = make_protocol(slow)
    scene = GelScene.from_sites([s.surface for s in protocol.sites])
    out = tmp_path / "s"
    with _file_size_limit() as limit_files_to, SimRig(scene, seed=3, limits=TEST_LIMITS) as sim:
        rig = sim.rig
        runner = Runner(lambda: connect_rig(rig), build_plan(protocol, rig, start=sim.home_pose()), out,
                        {"operator": "disk-full", "protocol_bytes": b"# p"}, config=rig)
        full = threading.Event()
        original = runner._on_state

        def fill_disk_once_inserting(state: RobotState) -> None:
            original(state)
            if not full.is_set() and runner._phase == "insert" and runner.fusion.depth_mm > 3.0:
                full.set()
                # The trial's file may not grow by one more byte: its next flush (≤ 1 s away) fails.
                limit_files_to(next(out.glob("trial_001_*.mcap")).stat().st_size + 1)

        runner._on_state = fill_disk_once_inserting  # type: ignore[method-assign]
        result = runner.run()
        speed = float(np.linalg.norm(np.asarray(sim.ur.tcp_speed[:3])))
        tip_z = sim.ur.tcp_pose.z
        sim_overruns = sim.ur.overruns  # cycles the double skipped while held off the CPU (for the failure message)
    assert full.is_set()
    first = result.trials[0]
    trip = first.trip
    assert trip is not None and trip.monitor == "recording", result.reason
    # The writer (foxglove-sdk's MCAP writer) names an I/O error without the OS's words for it: the recorder adds them.
    assert "last depth" in trip.message and "failed" in trip.message and first.trial.slug in trip.message
    assert "file-size limit" in trip.message, trip.message
    # The stop went out within one sample period of the write that failed (the writer reports at once).
    print(f"disk full: failed write → stop written {trip.stop_latency_ms:.3f} ms, at {trip.depth_at_trip_mm:.1f} mm "
          f"(robot state {trip.state_age_ms:.1f} ms old), overshoot {trip.overshoot_mm:.2f} mm")
    assert trip.stop_latency_ms < SAMPLE_PERIOD_MS, trip.stop_latency_ms
    assert 3.0 < trip.depth_at_trip_mm < 35.0  # mid-insertion, far short of the 40 mm target
    assert first.trial.speed_mm_s == 5.0
    # The overshoot is counted from the latest robot state the rig had; on a busy machine that state can be old
    # (4.9 mm once at 40 mm/s: the process held off the CPU for ~0.1 s while the arm went on), and the arm went on
    # for that long before anything could stop it.
    known_late_mm = first.trial.speed_mm_s * max(trip.state_age_ms, 0.0) / 1e3
    assert trip.overshoot_mm < 2.0 + known_late_mm, (trip, sim_overruns)
    # The protocol's rule after a trip in insert: pull out; then the series stops (the disk is still full).
    assert first.retracted and "out of the gel" in first.needle_left
    assert tip_z > first.trial.site.surface[2] and speed < 1e-4
    assert len(result.trials) == 1 and result.status == "fail"
    assert "could not be finished" in first.reason
    # The series file (small, still under the limit) says what happened; the trial's file is recoverable.
    series = load_run(result.series_path)
    assert series.status == "fail" and not series.crashed
    events = series["/experiment/events"]
    end = events[events["name"] == "trial_end"].iloc[0]
    assert "recording" in str(end["fields.reason"]) and "last depth" in str(end["fields.reason"])
    assert "out of the gel" in str(end["fields.needle_left"])
    with contextlib.suppress(RunLoadError):
        trial = load_run(first.path)
        assert trial.crashed  # cut short by the full disk: loaded by recovery, never finalized






@pytest.fixture
def sim_serve(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """`pcnl-rig sim serve` as its own process, one per test; yields the rig file it wrote.

    Not shared: a signalled run leaves the needle wherever the signal found it (in the gel, on a loaded machine), and
    the next run's preflight rightly refuses to start from there.
    """
    rig_path = tmp_path_factory.mktemp("sim") / "sim.toml"
    serve = subprocess.Popen([*PCNL, "sim", "serve", "--rig-out", str(rig_path)], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
    try:
        assert serve.stdout is not None
        json.loads(serve.stdout.readline())  # the first line says where the doubles serve: they are up
        yield rig_path
    finally:
        os.kill(serve.pid, signal.SIGTERM)
        serve.wait(timeout=30)


@pytest.mark.parametrize(("signum", "code", "words"), [
    (signal.SIGINT, 130, "Ctrl-C"),  # a real Ctrl-C from outside, twice
    (signal.SIGTERM, 143, "SIGTERM"),
    (signal.SIGHUP, 129, "SIGHUP"),
])
def test_a_stop_signal_twice_stops_the_arm_and_closes_the_files(sim_serve: Path, tmp_path: Path, signum: int,
                                                                code: int, words: str) -> None:
    """SIGTERM and SIGHUP take the Ctrl-C path: the arm stopped, every file closed with an ``abort`` run_stop naming
    the signal, exit 128 + signal; the second signal must not cut that short."""
    data = fast_protocol_dict()
    data["series"]["depths_mm"] = [60.0]
    data["insertion"]["speed_mm_s"] = 20.0  # 3 s of insertion: time to signal it
    protocol = write_protocol(tmp_path, data)
    out = tmp_path / "runs"
    run = subprocess.Popen([*PCNL, "run", str(protocol), "--rig", str(sim_serve), "--operator", "T. Tech",
                            "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: inserting(out) or run.poll() is not None, timeout_s=60.0, what="the insertion to start")
        assert run.poll() is None, run.communicate()
        run.send_signal(signum)
        run.send_signal(signum)  # a second one escalates nothing: the files still close
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == code, err
    assert "Traceback" not in err
    series_dir = next(out.iterdir())
    series = load_run(series_dir / "series.mcap")
    stop = series.metadata["run_stop"]
    assert series.status == "abort" and words in str(stop["reason"])
    assert stop["signal"] == signal.Signals(signum).name
    trial = load_run(next(series_dir.glob("trial_001_*.mcap")))
    assert trial.status == "abort" and not trial.crashed and words in str(trial.metadata["run_stop"]["reason"])
    state = trial["/ur/state"]
    assert abs(float(state["tcp_speed.2"].iloc[-1])) < 1e-4  # the arm was at rest when the file closed
    assert trial["/needle"]["depth_mm"].max() < 55.0  # stopped short of the 60 mm target
    assert words in err


def test_a_tripped_trial_exits_1_and_a_dry_run_exits_0(sim_serve: Path, tmp_path: Path) -> None:
    data = fast_protocol_dict()
    data["limits"]["max_force_n"] = 1.0  # below the gel's first contact (and within the sensor's noise)
    data["series"]["depths_mm"] = [20.0]
    protocol = write_protocol(tmp_path, data)
    dry = subprocess.run([*PCNL, "run", str(protocol), "--rig", str(sim_serve), "--dry-run"], capture_output=True,
                         text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    run = subprocess.run([*PCNL, "run", str(protocol), "--rig", str(sim_serve), "--operator", "T. Tech", "--out",
                          str(tmp_path / "runs")], capture_output=True, text=True, timeout=90)
    assert run.returncode == 1, run.stderr
    assert "safety trip (force)" in run.stderr and "Traceback" not in run.stderr
    assert "'gel.batch' = 'EDIT-ME' is a placeholder" in dry.stderr + run.stderr  # warned before motion
