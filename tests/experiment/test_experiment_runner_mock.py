"""The runner's state machine and safety logic over the in-process mock rig (no sockets): fast logic tests.

The same behaviours are shown end to end over the real doubles in test_experiment_e2e.py.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import TEST_LIMITS
from support.mock_rig import MockRobot, MockSensor, gel_profile, mock_rig, needle_down

from pcnl_rig.config import RigConfig
from pcnl_rig.experiment.index import read_index
from pcnl_rig.experiment.interrupt import InterruptGuard
from pcnl_rig.experiment.plan import build_plan
from pcnl_rig.experiment.protocol import Protocol
from pcnl_rig.experiment.rig import Rig
from pcnl_rig.experiment.runner import Runner
from pcnl_rig.recording.loader import load_run
from pcnl_rig.records import RobotState


@pytest.fixture
def rig() -> Iterator[tuple[Rig, MockRobot, MockSensor]]:
    start = needle_down(0.40, -0.12, 0.13)
    r, robot, sensor = mock_rig(RigConfig(limits=TEST_LIMITS), start, gel_profile(0.10, stiffness_n_per_mm=0.1))
    yield r, robot, sensor
    sensor.close()
    robot.close()


def _runner(rig: Rig, protocol: Protocol, out: Path, **kw: Any) -> Runner:
    plan = build_plan(protocol, rig.config)
    return Runner(rig, plan, out, {"operator": "test", "protocol_bytes": b"# protocol"}, **kw)


def _watch(robot: MockRobot, when: Callable[[], bool], then: Callable[[], None]) -> None:
    """Run ``then`` once ``when`` turns true (polled from a robot subscription, i.e. on a real state stream)."""
    done = threading.Event()

    def cb(_state: object) -> None:
        if not done.is_set() and when():
            done.set()
            then()

    robot.subscribe(cb)


def _tip_z(robot: MockRobot) -> float:
    state = robot.latest_state()
    return state.tcp_pose.z if state is not None else 1.0


def test_full_series_succeeds_and_files_load(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                             make_protocol: Callable[..., Protocol]) -> None:
    r, robot, _ = rig
    result = _runner(r, make_protocol(), tmp_path / "s").run()
    assert result.status == "success", result.reason
    assert [t.status for t in result.trials] == ["success"] * 3
    rows = read_index(result.index_path)
    assert [row["status"] for row in rows] == ["success"] * 3
    for t, row in zip(result.trials, rows, strict=True):
        run = load_run(t.path)
        assert run.status == "success"
        assert run.metadata["run_start"]["operator"] == "test"
        # The index names each recording relative to the series folder, so the folder can be moved or copied.
        assert not Path(row["file"]).is_absolute()
        assert (result.out_dir / row["file"]).resolve() == t.path.resolve()
        # The deepest tip position reached is the planned depth (mock arm: exact), recorded in the index.
        assert float(row["max_depth_mm"]) == pytest.approx(t.trial.depth_mm, abs=1.0)
        assert float(row["peak_force_n"]) > 0.5
    series = load_run(result.series_path)
    assert series.status == "success"
    assert len(robot.stop_calls) >= 1  # the finally stops the arm on every exit path


def test_a_strokes_last_force_samples_arriving_late_still_count(rig: tuple[Rig, MockRobot, MockSensor],
                                                                tmp_path: Path,
                                                                make_protocol: Callable[..., Protocol]) -> None:
    # Under load the sensor's thread was once held off for the last 85 ms of a 15 mm stroke: the run summary, taken
    # as soon as the move was done, had no force sample past 11.6 mm, and index.csv said so as the trial's depth.
    # Here the sensor is silent from 11 mm on and speaks again only once the arm has been at rest for 0.2 s (robot
    # clock): the stroke's figures must still reach its end.
    r, robot, sensor = rig
    rest_since: list[int] = []

    def hold_the_sensor(state: RobotState) -> None:
        depth_mm = (0.10 - state.tcp_pose.z) * 1000.0
        if not rest_since and not sensor.stalled and depth_mm > 11.0 and state.tcp_speed[2] != 0.0:
            sensor.stalled = True
        elif sensor.stalled and state.tcp_speed[2] == 0.0:
            rest_since.append(state.t_mono_ns)
            if state.t_mono_ns - rest_since[0] >= 200_000_000:
                sensor.stalled = False

    robot.subscribe(hold_the_sensor)
    result = _runner(r, make_protocol(lambda d: d["series"].update(depths_mm=[15.0])), tmp_path / "s").run()
    assert result.status == "success", result.reason
    assert rest_since, "the sensor was never held"
    trial = result.trials[0]
    assert trial.metrics.max_depth_mm == pytest.approx(15.0, abs=0.05)
    # The force measured at full depth is in the stroke's samples: 0.6 N + 0.1 N/mm × 15 mm.
    deepest_pair = trial.insertion[int(trial.insertion[:, 0].argmax())]
    assert deepest_pair[0] == pytest.approx(15.0, abs=0.05)
    assert deepest_pair[1] == pytest.approx(2.1, abs=0.05)
    assert float(read_index(result.index_path)[0]["max_depth_mm"]) == pytest.approx(15.0, abs=0.05)


def test_force_trip_stops_at_once_fails_trial_and_stops_series(rig: tuple[Rig, MockRobot, MockSensor],
                                                                tmp_path: Path,
                                                                make_protocol: Callable[..., Protocol]) -> None:
    r, _, _ = rig

    def edit(d: dict[str, Any]) -> None:
        d["limits"].update(max_force_n=2.4)
        d["series"].update(depths_mm=[20.0, 10.0])

    # 2 N at the puncture (3 mm), then 0.6 N + 0.1 N/mm: a 2.4 N limit is crossed at 18 mm in the first trial.
    protocol = make_protocol(edit)
    result = _runner(r, protocol, tmp_path / "s").run()
    assert result.status == "fail"
    assert "force" in result.reason and "series stopped" in result.reason
    first = result.trials[0]
    assert first.status == "fail" and first.trip is not None and first.trip.monitor == "force"
    assert first.trip.value > 2.4
    assert 17.0 < first.trip.depth_at_trip_mm < 19.5
    assert first.trip.stop_latency_ms < 50.0
    assert first.retracted
    assert len(result.trials) == 1
    run = load_run(first.path)
    assert run.status == "fail"
    assert "force" in str(run.metadata["run_stop"]["reason"])


def test_a_trip_is_handled_and_recorded_even_when_its_figures_cannot_be_computed(
        rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path, make_protocol: Callable[..., Protocol],
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The run summary once raised on a stroke tripped in its first samples (a smoothing window wider than them), and
    # the trial recorded that ValueError instead of the trip, without the retraction: the figures are for the
    # record, the trip's handling must not depend on them.
    from pcnl_rig.experiment import trial_steps

    def broken(*_args: object) -> object:
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(trial_steps, "insertion_metrics", broken)
    r, _, _ = rig
    protocol = make_protocol(lambda d: (d["limits"].update(max_force_n=2.4), d["series"].update(depths_mm=[20.0])))
    result = _runner(r, protocol, tmp_path / "s").run()
    first = result.trials[0]
    assert first.status == "fail" and first.trip is not None and first.trip.monitor == "force", first.reason
    assert first.retracted and "out of the gel" in first.needle_left
    run = load_run(first.path)
    assert "safety trip (force)" in str(run.metadata["run_stop"]["reason"])


def test_force_trip_continue_goes_on_with_fresh_site(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                                      make_protocol: Callable[..., Protocol]) -> None:
    r, _, _ = rig

    def edit(d: dict[str, Any]) -> None:
        d["limits"].update(max_force_n=2.4)
        d["series"].update(on_trip="continue", depths_mm=[10.0, 20.0, 15.0])

    result = _runner(r, make_protocol(edit), tmp_path / "s").run()
    assert [t.status for t in result.trials] == ["success", "fail", "success"]
    assert result.status == "fail"
    assert [t.trial.site.name for t in result.trials] == ["V1", "V2", "V3"]


def test_force_stream_stall_trips(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                  make_protocol: Callable[..., Protocol]) -> None:
    r, robot, sensor = rig
    # Stall at full depth of the first trial (10 mm), with a dwell longer than the stale limit.
    _watch(robot, lambda: _tip_z(robot) < 0.0905, lambda: setattr(sensor, "stalled", True))
    result = _runner(r, make_protocol(lambda d: d["insertion"].update(dwell_s=3.0)), tmp_path / "s").run()
    first = result.trials[0]
    assert first.trip is not None and first.trip.monitor == "stale_force"
    # The protocol's default after a trip in the dwell: pull out, blind (nothing to sense with); the series ends.
    assert first.retracted and "out of the gel" in first.needle_left
    assert _tip_z(robot) > 0.1
    assert result.status == "fail" and len(result.trials) == 1
    assert load_run(first.path).status == "fail"


@pytest.mark.parametrize("listener_s", [0.0, 0.3])
def test_protective_stop_trips_and_never_retracts(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                                  make_protocol: Callable[..., Protocol],
                                                  monkeypatch: pytest.MonkeyPatch, listener_s: float) -> None:
    # listener_s: the trip's handling held up after its stop was written, as a busy machine once did; the stop
    # brings the mock arm to rest within a tick, and the runner must still report the trip, not "the arm stopped
    # short of its target".
    r, robot, _ = rig
    if listener_s:
        record = Runner._on_trip

        def slow(self: Runner, trip: Any) -> None:
            time.sleep(listener_s)  # the hold itself (the fault's length), not a wait for anything
            record(self, trip)

        monkeypatch.setattr(Runner, "_on_trip", slow)
    _watch(robot, lambda: _tip_z(robot) < 0.095, lambda: setattr(robot, "safety_mode", 3))
    result = _runner(r, make_protocol(), tmp_path / "s").run()
    first = result.trials[0]
    assert first.trip is not None and first.trip.monitor == "protective_stop"
    assert not first.retracted
    assert "protective" in result.reason


def test_interrupt_stops_motion_first_then_closes_files(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                                         make_protocol: Callable[..., Protocol]) -> None:
    r, robot, _ = rig
    guard = InterruptGuard()

    def ctrl_c_twice() -> None:
        guard.request()
        guard.request()

    _watch(robot, lambda: _tip_z(robot) < 0.095, ctrl_c_twice)
    runner = _runner(r, make_protocol(), tmp_path / "s", interrupt=guard)
    result = runner.run()
    assert result.status == "abort"
    assert "Ctrl-C" in result.reason
    assert runner.monitor.interrupt_stop_ns > 0
    assert robot.stop_calls and robot.stop_calls[0] <= runner.monitor.interrupt_stop_ns
    first = result.trials[0]
    assert first.status == "abort"
    assert load_run(first.path).status == "abort"
    assert load_run(result.series_path).status == "abort"
    assert read_index(result.index_path)[0]["status"] == "abort"


def test_exception_inside_runner_is_recorded_and_reraised(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                                          make_protocol: Callable[..., Protocol],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    r, robot, _ = rig
    runner = _runner(r, make_protocol(), tmp_path / "s")
    original = runner._wait
    calls = {"n": 0}

    def broken(duration_s: float) -> None:
        calls["n"] += 1
        if calls["n"] == 2:  # the dwell of the first trial: needle in the gel
            raise RuntimeError("bug in the runner")
        original(duration_s)

    monkeypatch.setattr(runner, "_wait", broken)
    n_stops_before = len(robot.stop_calls)
    with pytest.raises(RuntimeError, match="bug in the runner"):
        runner.run()
    assert len(robot.stop_calls) > n_stops_before
    path = tmp_path / "s" / f"{runner.plan.trials[0].slug}.mcap"
    run = load_run(path)
    assert run.status == "fail"
    assert "bug in the runner" in str(run.metadata["run_stop"]["reason"])
    assert load_run(tmp_path / "s" / "series.mcap").status == "fail"
    assert read_index(tmp_path / "s" / "index.csv")[0]["status"] == "fail"


def test_a_contact_check_marks_trials_no_contact(rig: tuple[Rig, MockRobot, MockSensor], tmp_path: Path,
                                                 make_protocol: Callable[..., Protocol]) -> None:
    r, _, _ = rig
    seen: list[int] = []

    def never_touched(trial: Any, samples: Any) -> str:
        seen.append(len(samples))
        return "the force never left the noise band" if trial.index == 2 else ""

    result = _runner(r, make_protocol(), tmp_path / "s", contact_check=never_touched).run()
    assert [t.status for t in result.trials] == ["success", "no_contact", "success"]
    assert result.status == "no_contact" and "2" in result.reason
    assert all(n > 10 for n in seen)  # the check saw each insertion's samples
    rows = read_index(result.index_path)
    assert rows[1]["status"] == "no_contact" and "noise band" in rows[1]["reason"]
    stop = load_run(result.trials[1].path).metadata["run_stop"]
    assert stop["trial_status"] == "no_contact"
