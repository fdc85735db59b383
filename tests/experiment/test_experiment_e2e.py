"""End to end over the real doubles (SimRig: UR controller on local TCP sockets, FT300 on a pseudo-terminal), through
the production UR5 and FT300 drivers: a full series, and every fault ending with the arm stopped, a run_stop naming
the cause, and nothing recorded lost.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from experiment_helpers import TEST_LIMITS

from pcnl_rig.config import rig_from_dict
from pcnl_rig.experiment.devices import connect_rig
from pcnl_rig.experiment.index import read_index
from pcnl_rig.experiment.plan import build_plan
from pcnl_rig.experiment.protocol import Protocol
from pcnl_rig.experiment.runner import Runner, SeriesResult
from pcnl_rig.model.presets import friction_scaled, preset
from pcnl_rig.recording.loader import load_run
from pcnl_rig.records import RobotState
from pcnl_rig.sim_doubles.simrig import SimRig
from pcnl_rig.sim_doubles.world import GelScene

pytestmark = pytest.mark.timeout(120)


def _sim(protocol: Protocol, params: object = "gel10", seed: int = 3) -> SimRig:
    scene = GelScene.from_sites([s.surface for s in protocol.sites])
    return SimRig(scene, params=params, seed=seed, limits=TEST_LIMITS)


def _runner(sim: SimRig, protocol: Protocol, out: Path, robot_stale_s: float | None = None, **kw: Any) -> Runner:
    # The simulated rig's file already allows for a busy machine (SimRig's stream timing); a test may tighten it.
    rig = sim.rig
    if robot_stale_s is not None:
        data = rig.model_dump()
        data["limits"]["robot_stale_s"] = robot_stale_s
        rig = rig_from_dict(data)
    plan = build_plan(protocol, rig, start=sim.home_pose())
    return Runner(lambda: connect_rig(rig), plan, out, {"operator": "e2e", "protocol_bytes": b"# p"}, config=rig,
                  **kw)


def _when(runner: Runner, cond: Callable[[RobotState], bool], action: Callable[[], None]) -> None:
    """Run ``action`` once, from the robot's state stream, the first time ``cond(state)`` holds during the run."""
    fired = threading.Event()
    original = runner._on_state

    def hook(state: RobotState) -> None:
        original(state)
        if not fired.is_set() and cond(state):
            fired.set()
            threading.Thread(target=action, daemon=True).start()

    runner._on_state = hook  # type: ignore[method-assign]


def _depth_over(runner: Runner, mm: float) -> Callable[[RobotState], bool]:
    return lambda s: runner._trial is not None and runner.monitor.last_depth_mm > mm


def _assert_files_complete(result: SeriesResult) -> None:
    """Every file has its run_stop and loads without recovery; the index has a row per trial run."""
    series = load_run(result.series_path)
    assert not series.crashed and series.status == result.status
    rows = read_index(result.index_path)
    assert [int(r["trial"]) for r in rows] == [t.trial.index for t in result.trials]
    for t, row in zip(result.trials, rows, strict=True):
        run = load_run(t.path)
        assert not run.crashed
        assert run.status == t.status == row["status"]
        assert run.metadata["run_stop"]["dropped_total"] == 0  # nothing recorded was lost
        assert "rig.toml" in run.attachments and "protocol.toml" in run.attachments


def _arm_at_rest(sim: SimRig) -> None:
    speed = float(np.linalg.norm(np.asarray(sim.ur.tcp_speed[:3])))
    assert speed < 1e-4, f"the arm is still moving at {speed * 1000:.2f} mm/s"


def test_full_series_succeeds_and_every_file_loads(tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    protocol = make_protocol()
    with _sim(protocol) as sim:
        result = _runner(sim, protocol, tmp_path / "s").run()
        _arm_at_rest(sim)
    assert result.status == "success", result.reason
    _assert_files_complete(result)
    in_gel, in_air = [], []
    for t in result.trials:
        run = load_run(t.path)
        needle = run["/needle"]
        assert needle["depth_mm"].max() == pytest.approx(t.trial.depth_mm, abs=1.0)
        assert len(run["/ft300/wrench"]) > 50 and len(run["/ur/state"]) > 50
        assert run.metadata["run_start"]["operator"] == "e2e"
        assert run.metadata["run_start"]["devices"]["ft300"]["serial_number"]
        advancing = needle["velocity_mm_s"] > 1.0
        in_gel.append(needle[advancing & (needle["depth_mm"] > 3.0)]["axial_force_n"])
        in_air.append(needle[needle["depth_mm"] < -2.0]["axial_force_n"])
        # The waits last at least what the protocol says, in seconds (a busy machine only lengthens them).
        phases = run["/experiment/events"].query("kind == 'phase'")
        starts = dict(zip(phases["name"], phases.index, strict=True))
        assert starts["retract"] - starts["dwell"] >= protocol.insertion.dwell_s
        assert starts["zero"] - starts["settle"] >= protocol.approach.settle_s
    # Resistance to insertion reads as a positive axial force (the sign convention end to end).  Pooled over the
    # trials: the sensor's noise (σ ≈ 0.5 N per sample) would make one short trial's mean a coin toss.
    gel, air = pd.concat(in_gel), pd.concat(in_air)
    assert gel.mean() > air.mean() + 0.2, (gel.mean(), air.mean(), len(gel))


def test_a_hold_of_the_ur_double_at_the_surface_crossing_leaves_no_hole_in_the_needle_record(
        tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    # A loaded machine once held the UR double 104 ms while a 160 mm/s needle crossed the gel surface: the world the
    # FT300 double reads stood still, the force samples of the hold were paired with depths carried from before it,
    # and the recording had no sample in the 5 mm below the surface ("first contact: not determined").  Held here on
    # purpose, the record must go on at the sensor's 100 Hz and the needle's speed through the hold.
    speed_mm_s = 160.0

    def fast(d: dict[str, Any]) -> None:
        d["insertion"].update(speed_mm_s=speed_mm_s)
        d["series"].update(speeds_mm_s=[speed_mm_s], depths_mm=[20.0])

    protocol = make_protocol(fast)
    with _sim(protocol) as sim:
        runner = _runner(sim, protocol, tmp_path / "s")

        def hold() -> None:
            release = threading.Event()
            held = sim.ur.hold_off(release)
            try:
                held.wait(30.0)
                time.sleep(0.12)  # the hold's length: what a busy machine did to the double, not a wait for anything
            finally:
                release.set()

        _when(runner, lambda s: runner._phase == "insert" and runner.monitor.last_depth_mm > -2.0, hold)
        result = runner.run()
        _arm_at_rest(sim)
    assert result.status == "success", result.reason
    run = load_run(result.trials[0].path)
    phases = run["/experiment/events"].query("kind == 'phase'")
    starts = dict(zip(phases["name"], phases.index, strict=True))
    states = run["/ur/state"].loc[starts["insert"]:starts["dwell"]]
    assert np.diff(states.index.to_numpy()).max() >= 0.1, "the UR double was not held during the stroke"
    needle = run["/needle"].loc[starts["insert"]:starts["dwell"]]
    t, depth = needle.index.to_numpy(), needle["depth_mm"].to_numpy()
    # Bounds with room for a busy machine's jitter (a frame stamped on arrival a period late), far from the failure:
    # the old world and fusion gave samples standing at 1.05 mm through the hold, then the needle 16 mm further.
    assert np.diff(t).max() < 0.05, "the force record has a hole"
    assert np.diff(depth).max() < 4 * speed_mm_s * 0.01, np.diff(depth).max()  # 1.6 mm a sensor period
    assert np.count_nonzero((depth > 0.0) & (depth <= 5.0)) >= 1  # the first-contact window has its samples


def _stiff_gel() -> Any:
    """Gel with 30× the shaft friction: tens of newtons within 20 mm, to cross a force limit for real."""
    return friction_scaled(preset("gel10"), 30)


def test_force_over_limit_stops_arm_retracts_and_records_trip(tmp_path: Path,
                                                              make_protocol: Callable[..., Protocol]) -> None:
    def tighten(d: dict[str, Any]) -> None:
        d["limits"].update(max_force_n=4.0)
        d["series"].update(depths_mm=[30.0])  # the trip (~8 mm) comes long before the target

    protocol = make_protocol(tighten)
    with _sim(protocol, params=_stiff_gel()) as sim:
        runner = _runner(sim, protocol, tmp_path / "s")
        result = runner.run()
        _arm_at_rest(sim)
    assert result.status == "fail" and "force" in result.reason
    first = result.trials[0]
    assert first.trip is not None and first.trip.monitor == "force"
    assert first.trip.value > 4.0
    assert first.retracted  # the needle came back out to the travel height
    assert first.trip.stop_latency_ms < 100.0  # a bound against hangs; the figure itself is benchmarks/safety.py's
    _assert_files_complete(result)
    run = load_run(first.path)
    assert "force" in str(run.metadata["run_stop"]["reason"])
    trips = run["/experiment/events"]
    assert "safety_trip" in set(trips["kind"])
    # The arm stopped where it tripped, far short of its 30 mm target.  The overshoot itself (0.1 mm at 20 mm/s) is
    # benchmarks/safety.py's figure; this bound only allows for a busy machine descheduling the doubles.
    deepest = run["/needle"]["depth_mm"].max()
    assert deepest < first.trip.depth_at_trip_mm + 8.0
    assert deepest < 30.0 - 5.0


def test_depth_limit_is_the_tighter_of_protocol_and_rig(tmp_path: Path,
                                                       make_protocol: Callable[..., Protocol]) -> None:
    """The protocol's 15 mm stops the arm, short of the rig's 25 mm: the monitor enforces the tighter limit.

    The plan aims at 30 mm, past both limits, as a plan that bypassed validation (or an arm that overshoots) would:
    the safety monitor is the last line, and must not be the looser one.
    """
    protocol = make_protocol(lambda d: (d["limits"].update(max_depth_mm=15.0), d["series"].update(depths_mm=[30.0])))
    limits = TEST_LIMITS.model_copy(update={"max_depth_mm": 25.0})
    scene = GelScene.from_sites([s.surface for s in protocol.sites])
    with SimRig(scene, params="gel10", seed=3, limits=limits) as sim:
        assert sim.rig.limits.max_depth_mm == 25.0
        runner = _runner(sim, protocol, tmp_path / "s")
        result = runner.run()
        _arm_at_rest(sim)
        deepest_after = 1000.0 * (protocol.sites[0].surface[2] - sim.ur.tcp_pose.z)
    first = result.trials[0]
    assert first.trip is not None and first.trip.monitor == "depth", result.reason
    assert first.trip.limit == 15.0
    assert 15.0 <= first.trip.value < 20.0
    run = load_run(first.path)
    deepest = float(run["/needle"]["depth_mm"].max())
    assert deepest < 20.0, deepest  # stopped by the protocol's 15 mm, far short of the rig's 25 mm
    assert first.retracted and deepest_after < 0.0  # the default after a depth trip in insert: pull out
    _assert_files_complete(result)


@pytest.mark.parametrize("rule", ["retract", "hold"])
def test_ft300_stream_stall_in_dwell_follows_the_protocols_after_trip_rule(
        rule: str, tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    def edit(d: dict[str, Any]) -> None:
        d["insertion"].update(dwell_s=4.0)
        d["after_trip"] = {"dwell": rule}

    protocol = make_protocol(edit)
    with _sim(protocol) as sim:
        runner = _runner(sim, protocol, tmp_path / "s")
        # Stall once the dwell has begun: the needle is at full depth (15 mm… 10 mm here) and still.
        _when(runner, lambda s: runner._phase == "dwell", lambda: sim.ft300.set_faults(stall=True))
        result = runner.run()
        _arm_at_rest(sim)
        tip_z = sim.ur.tcp_pose.z  # the double's own arm: where the needle really is
    first = result.trials[0]
    assert first.trip is not None and first.trip.monitor == "stale_force", result.reason
    assert result.status == "fail" and "stale_force" in result.reason
    assert len(result.trials) == 1  # a silent sensor ends the series whatever on_trip says
    run = load_run(first.path)
    stop = run.metadata["run_stop"]
    if rule == "retract":
        # Pulled out without force sensing (nothing to sense with), the depth and workspace limits still watching.
        assert first.retracted and "out of the gel" in first.needle_left
        assert tip_z > first.trial.site.surface[2] + 0.005
    else:
        assert not first.retracted and "in the gel" in first.needle_left
        assert tip_z < first.trial.site.surface[2] - 0.005
    assert stop["needle_left"] == first.needle_left and stop["retracted"] == first.retracted
    _assert_files_complete(result)


def test_rtde_drop_stops_and_records(tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    protocol = make_protocol(lambda d: d["series"].update(depths_mm=[40.0]))
    with _sim(protocol) as sim:
        # A hardware rig's limit: no robot state for 100 ms is a stale stream.  The link drops and the controller stays
        # silent for 0.5 s after it: longer than the limit (a drop the driver recovers from within the limit is, by
        # the one-limit-per-stream rule, no trip).
        runner = _runner(sim, protocol, tmp_path / "s", robot_stale_s=0.1)

        def drop() -> None:
            sim.ur.stall_stream(0.5)
            sim.ur.drop_connections()

        _when(runner, _depth_over(runner, 5.0), drop)
        try:
            result = runner.run()
        except Exception as err:  # a lost link may surface as the driver's error: it must still be recorded
            result = None
            error: Exception | None = err
        else:
            error = None
        _arm_at_rest(sim)
    out = tmp_path / "s"
    series = load_run(out / "series.mcap")
    assert series.status == "fail"
    trial = load_run(next(out.glob("trial_001_*.mcap")))
    assert trial.status == "fail"
    reason = str(trial.metadata["run_stop"]["reason"])
    assert any(word in reason for word in ("stale_robot", "program_stopped", "RTDE", "Connection")), reason
    if result is not None:
        assert result.trials[0].status == "fail"
    else:
        assert error is not None


def test_protective_stop_ends_series_without_retract(tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    protocol = make_protocol()
    with _sim(protocol) as sim:
        runner = _runner(sim, protocol, tmp_path / "s")
        _when(runner, _depth_over(runner, 5.0), sim.ur.inject_protective_stop)
        result = runner.run()
        _arm_at_rest(sim)
    first = result.trials[0]
    assert first.trip is not None and first.trip.monitor == "protective_stop"
    assert not first.retracted
    assert len(result.trials) == 1 and "protective" in result.reason
    _assert_files_complete(result)


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="SIGINT needs the main thread")
def test_ctrl_c_twice_stops_motion_then_closes_files(tmp_path: Path,
                                                     make_protocol: Callable[..., Protocol]) -> None:
    protocol = make_protocol(lambda d: d["series"].update(depths_mm=[40.0]))
    with _sim(protocol) as sim:
        runner = _runner(sim, protocol, tmp_path / "s")

        def two_sigints() -> None:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)

        _when(runner, _depth_over(runner, 10.0), two_sigints)
        result = runner.run()
        _arm_at_rest(sim)
        depth_now = runner.monitor.last_depth_mm
    assert result.status == "abort" and "Ctrl-C" in result.reason
    assert runner.monitor.interrupt_stop_ns > 0
    assert depth_now < 20.0  # stopped near 10 mm, well short of the 40 mm target
    assert result.trials[0].status == "abort"
    _assert_files_complete(result)


def test_exception_inside_runner_stops_arm_and_records(tmp_path: Path, make_protocol: Callable[..., Protocol],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    protocol = make_protocol(lambda d: d["series"].update(depths_mm=[40.0]))
    with _sim(protocol) as sim:
        runner = _runner(sim, protocol, tmp_path / "s")
        original = runner._show
        state = {"deep": False}
        _when(runner, _depth_over(runner, 10.0), lambda: state.update(deep=True))

        def broken() -> None:
            if state["deep"]:
                raise RuntimeError("injected bug in the runner's display")
            original()

        monkeypatch.setattr(runner, "_show", broken)
        with pytest.raises(RuntimeError, match="injected bug"):
            runner.run()
        _arm_at_rest(sim)
        depth_now = runner.monitor.last_depth_mm
    assert depth_now < 25.0
    out = tmp_path / "s"
    trial = load_run(next(out.glob("trial_001_*.mcap")))
    assert trial.status == "fail" and "injected bug" in str(trial.metadata["run_stop"]["reason"])
    assert load_run(out / "series.mcap").status == "fail"
    assert read_index(out / "index.csv")[0]["status"] == "fail"
